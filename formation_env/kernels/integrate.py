"""Integrate: classical RK4 over eqs. 1-6, the PD cascade (eqs. 7-16) at every stage for the
setpoint modes on the paper's airframe (Kutta's RK3 and a discrete cascade on a rotor-level one,
below), vectorised over agents.

The physics is not written here: :func:`formation_env.dynamics.accelerations` (eqs. 1-6) and
:func:`formation_env.control.pd_law` (eqs. 7-16) are compiled from their own source and inlined
per agent. Agents are integrated in blocks of :data:`BLOCK`, the loop over a block's agents in
SIMD lanes. Each agent's update reads only its own values and uses plain IEEE arithmetic (no
fast-math, no libm: sin and cos are :func:`formation_env.dynamics.sincos`), so an agent's
trajectory does not depend on the batch, block or lane it sits in (serial and threaded loops give
the same bits), and the kernel equals the numpy evaluation of the same equations bit for bit.

The command modes (:mod:`formation_env.kernels.records`), from the actions ``a`` (n, A):

* ``RAW``: ``a`` are ``u1..u4`` (N, N·m), held over the call (zero-order hold).
* ``THRUST_TORQUE``: ``u = offset + clip(a, -1, 1) * scale``, held over the call.
* ``POSITION``: the setpoint ``p0 + clip(a, -1, 1) * scale`` (earth frame, ``p0`` the position at the
  start of the call, zero desired velocity and yaw); the PD cascade is evaluated at every RK4
  stage, a continuous-time controller with the setpoint held.
* ``SETPOINT``: ``a`` (n, 7) is the setpoint ``[x, y, z, vx, vy, vz, psi]`` itself, flown the same way.
* ``ROTOR_SPEED`` (rotor-level airframes): rotor speed commands ``offset + clip(a, -1, 1) * scale``.

Rotor-level airframes (:mod:`formation_env.airframes`) go through :func:`advance_rotors`, a
separate compiled loop (the paper's loop above is left as it was, so its code and bits are
unchanged): the state grows by the four rotor speeds, the command becomes rotor speed commands
(through the inverse mixer for ``u1..u4``), and Kutta's third-order method (three stages where
RK4 takes four: a quarter of the rotor loop's work, and converged at the Crazyflie's step, see
docs/physics.md) integrates first-order motor dynamics, the
mixer, eqs. 1-6 (the same :func:`formation_env.dynamics.accelerations`) and the linear body drag
against the environment's wind under rotor commands held over the physics step. A setpoint is
flown by a discrete cascade: the PD cascade, the inverse mixer and the rotor-speed loop evaluated
at the start of every control period (``control_every`` physics steps) and their rotor commands
held until the next, as a flight controller runs; with the commands held, the right-hand side
the integrator sees is smooth, and the step converges at third order. The controller reads the nominal
airframe; the motors, the mixer, eqs. 1-6 and the drag read each agent's own physical
parameters (``Rotors.physics``, the nominal ones or the episode's draws of
:mod:`formation_env.randomisation`).
"""

from __future__ import annotations

import numba
import numba.extending
import numpy as np
from numba import prange

from formation_env.airframes import drag_acceleration, mixer, rotor_command, speed_of_thrust
from formation_env.control import SETPOINT_DIM, pd_law
from formation_env.dynamics import STATE_DIM, accelerations, sincos
from formation_env.kernels.compiling import flat_entries, inline, pick, serial_and_threaded
from formation_env.kernels.records import (
    PHYS_ROWS,
    POSITION,
    RAW,
    ROTOR_SPEED,
    SETPOINT,
    THRUST_TORQUE,
    Command,
    Vehicle,
    World,
)

# The physics calls sincos by name: let compiled code resolve it, inlined.
numba.extending.register_jitable(inline="always")(sincos)
numba.extending.register_jitable(inline="always")(speed_of_thrust)
_acc = inline(accelerations)
_pd = inline(pd_law)
_mix = inline(mixer)
_cmd = inline(rotor_command)
_drag = inline(drag_acceleration)


@inline
def _rhs(s, mode, c, K, L, P):
    if mode >= POSITION:
        u1, u2, u3, u4 = _pd(
            s[0],
            s[1],
            s[2],
            s[3],
            s[4],
            s[5],
            s[6],
            s[7],
            s[8],
            s[9],
            s[10],
            s[11],
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            c[5],
            c[6],
            K,
            L,
            P[0],
            P[4],
        )
    else:
        u1, u2, u3, u4 = c[0], c[1], c[2], c[3]
    a = _acc(s[6], s[7], s[8], s[9], s[10], s[11], u1, u2, u3, u4, P[0], P[1], P[2], P[3], P[4])
    return (s[3], s[4], s[5], a[0], a[1], a[2], s[9], s[10], s[11], a[3], a[4], a[5])


@inline
def _axpy(s, k, h):
    return (
        s[0] + h * k[0],
        s[1] + h * k[1],
        s[2] + h * k[2],
        s[3] + h * k[3],
        s[4] + h * k[4],
        s[5] + h * k[5],
        s[6] + h * k[6],
        s[7] + h * k[7],
        s[8] + h * k[8],
        s[9] + h * k[9],
        s[10] + h * k[10],
        s[11] + h * k[11],
    )


@inline
def _rk4(s, mode, c, K, L, P, h):
    k1 = _rhs(s, mode, c, K, L, P)
    k2 = _rhs(_axpy(s, k1, 0.5 * h), mode, c, K, L, P)
    k3 = _rhs(_axpy(s, k2, 0.5 * h), mode, c, K, L, P)
    k4 = _rhs(_axpy(s, k3, h), mode, c, K, L, P)
    w = h / 6.0
    return (
        s[0] + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        s[1] + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        s[2] + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        s[3] + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        s[4] + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        s[5] + w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        s[6] + w * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
        s[7] + w * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
        s[8] + w * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
        s[9] + w * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]),
        s[10] + w * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
        s[11] + w * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]),
    )


# The integrator works on blocks of BLOCK agents in a work array whose rows (the 12 state
# variables, then the 7 command entries) lie BLOCK apart: with that constant stride the compiler
# proves the rows independent and vectorises the loop over agents (SIMD lanes). Every operation is
# plain IEEE arithmetic (sincos included, no libm call), so a lane gives the bits a scalar loop
# would: an agent's trajectory does not depend on its block, its lane, or the batch.
BLOCK = 64
_ROWS = STATE_DIM + SETPOINT_DIM


@inline
def _rk4_lane(W, i, mode, K, L, P, h):
    """One RK4 step of ``h`` for agent ``i`` of work array ``W``, in place."""
    B = BLOCK
    s = (
        W[i],
        W[B + i],
        W[2 * B + i],
        W[3 * B + i],
        W[4 * B + i],
        W[5 * B + i],
        W[6 * B + i],
        W[7 * B + i],
        W[8 * B + i],
        W[9 * B + i],
        W[10 * B + i],
        W[11 * B + i],
    )
    c = (W[12 * B + i], W[13 * B + i], W[14 * B + i], W[15 * B + i], W[16 * B + i], W[17 * B + i], W[18 * B + i])
    s = _rk4(s, mode, c, K, L, P, h)
    for j in range(12):
        W[j * B + i] = s[j]


@inline
def _rk4_block(W, m, closed, K, L, P, h):
    """One RK4 step for the first ``m`` agents of ``W``; ``closed``: the command rows hold a
    setpoint flown by the PD cascade, else the inputs ``u1..u4`` held. (The branch stays out of
    the loops, so each is straight-line code the compiler vectorises.)"""
    if closed:
        for i in range(m):
            _rk4_lane(W, i, POSITION, K, L, P, h)
    else:
        for i in range(m):
            _rk4_lane(W, i, RAW, K, L, P, h)


@inline
def _command(actions, i, mode, scale, offset, state):
    """Agent ``i``'s command (7,) from its action, by ``mode`` (see the module docstring)."""
    if mode == POSITION:
        return (
            state[i, 0] + min(max(actions[i, 0], -1.0), 1.0) * scale[0],
            state[i, 1] + min(max(actions[i, 1], -1.0), 1.0) * scale[1],
            state[i, 2] + min(max(actions[i, 2], -1.0), 1.0) * scale[2],
            0.0,
            0.0,
            0.0,
            0.0,
        )
    if mode == THRUST_TORQUE:
        return (
            offset[0] + min(max(actions[i, 0], -1.0), 1.0) * scale[0],
            offset[1] + min(max(actions[i, 1], -1.0), 1.0) * scale[1],
            offset[2] + min(max(actions[i, 2], -1.0), 1.0) * scale[2],
            offset[3] + min(max(actions[i, 3], -1.0), 1.0) * scale[3],
            0.0,
            0.0,
            0.0,
        )
    if mode == SETPOINT:
        return (actions[i, 0], actions[i, 1], actions[i, 2], actions[i, 3], actions[i, 4], actions[i, 5], actions[i, 6])
    return (actions[i, 0], actions[i, 1], actions[i, 2], actions[i, 3], 0.0, 0.0, 0.0)


@inline
def _track(Q, slot, W, m, B, low):
    """The block's horizontal positions into ``Q``'s ``slot`` (0: the start, s: after substep s),
    and each agent's lowest altitude so far into ``low``."""
    for k in range(m):
        Q[2 * slot * B + k] = W[k]
        Q[(2 * slot + 1) * B + k] = W[B + k]
        if slot > 0 and W[2 * B + k] < low[k]:
            low[k] = W[2 * B + k]


@inline
def _clearance(Q, m, B, substeps, live, lo, agents_per_env, obstacles, obstacle_mask, quad_radius, D0, clear):
    """Each agent's smallest surface clearance at the ends of the substeps, over the obstacles that
    can hold it, into ``clear``: the same numbers as every obstacle at every substep, fewer of them.

    With ``reach`` the farthest the agent got from its start and ``d0`` an obstacle's clearance at
    the start, that obstacle's clearance stays within ``d0 +- reach`` (the triangle inequality),
    so one whose ``d0 - reach`` exceeds the least ``d0 + reach`` is beaten at every substep: its
    distances are never the smallest, and leaving them out changes no bit of the minimum.
    """
    m_obs = obstacles.shape[1]
    for k in range(m):
        env = live[lo + k] // agents_per_env
        x0 = Q[k]
        y0 = Q[B + k]
        reach = 0.0
        for s in range(1, substeps + 1):
            dx = Q[2 * s * B + k] - x0
            dy = Q[(2 * s + 1) * B + k] - y0
            h = np.sqrt(dx * dx + dy * dy)
            if h > reach:
                reach = h
        bound = np.inf
        for j in range(m_obs):
            if obstacle_mask[env, j]:
                dx = x0 - obstacles[env, j, 0]
                dy = y0 - obstacles[env, j, 1]
                D0[j] = np.sqrt(dx * dx + dy * dy) - obstacles[env, j, 2] - quad_radius
                if D0[j] + reach < bound:
                    bound = D0[j] + reach
        # Far above the rounding of d0 and reach (a few ulps of the distances involved).
        bound += 1e-9 * (1.0 + abs(bound) + reach)
        best = np.inf
        for j in range(m_obs):
            if obstacle_mask[env, j] and D0[j] - reach <= bound:
                for s in range(1, substeps + 1):
                    dx = Q[2 * s * B + k] - obstacles[env, j, 0]
                    dy = Q[(2 * s + 1) * B + k] - obstacles[env, j, 1]
                    d = np.sqrt(dx * dx + dy * dy) - obstacles[env, j, 2] - quad_radius
                    if d < best:
                        best = d
        clear[k] = best


@inline
def _capture(W, m, B, live, lo, capture):
    """The block's first rows into ``capture``, each agent its row: the rigid-body states (12),
    and on a rotor-level airframe the rotor speeds after them if ``capture`` has 16 columns."""
    for k in range(m):
        i = live[lo + k]
        for j in range(capture.shape[1]):
            capture[i, j] = W[j * B + k]


def _advance(state, actions, command, live, world, vehicle, dt, substeps, min_clearance, min_z, capture, capture_after):
    """Advance every live agent by ``substeps`` RK4 steps of ``dt``, in place.

    ``state`` (n, 12); ``actions`` (n, A) mapped to commands by ``command`` (a
    :class:`~formation_env.kernels.records.Command`); ``live`` the indices of the agents to
    advance, ascending (the others are left as they are); ``world`` a
    :class:`~formation_env.kernels.records.World`; ``vehicle`` a
    :class:`~formation_env.kernels.records.Vehicle`. Writes the smallest horizontal surface
    clearance to any obstacle and the lowest altitude seen at the ends of the substeps into
    ``min_clearance`` and ``min_z`` (n,), inf for agents not live. With ``capture_after`` in
    ``[0, substeps - 1)``, the live agents' states after that many substeps and one are also
    written to ``capture`` (n, 12) (the state an observation delayed within the step sees).
    """
    min_clearance[:] = np.inf
    min_z[:] = np.inf
    n = live.shape[0]
    agents_per_env, obstacles, obstacle_mask, quad_radius = world
    mode, scale, offset = command
    m_obs = obstacles.shape[1]
    B = BLOCK
    # Parameters as tuples: values, not memory the loop would have to reload.
    K, L, P = vehicle.gains, vehicle.limits, vehicle.params
    Kt = (K[0], K[1], K[2], K[3], K[4], K[5], K[6], K[7], K[8], K[9], K[10], K[11])
    Lt = (L[0], L[1], L[2], L[3], L[4])
    Pt = (P[0], P[1], P[2], P[3], P[4])
    closed = mode >= POSITION
    for blk in prange((n + B - 1) // B):
        lo = blk * B
        m = min(B, n - lo)
        W = np.empty(_ROWS * B)
        Q = np.empty(2 * (substeps + 1) * B)  # each agent's x, y at the start and after each substep
        D0 = np.empty(m_obs)
        clear = np.full(B, np.inf)
        low = np.full(B, np.inf)
        for k in range(m):
            i = live[lo + k]
            for j in range(12):
                W[j * B + k] = state[i, j]
            c = _command(actions, i, mode, scale, offset, state)
            for j in range(7):
                W[(12 + j) * B + k] = c[j]
        _track(Q, 0, W, m, B, low)
        for step in range(substeps):
            _rk4_block(W, m, closed, Kt, Lt, Pt, dt)
            if step == capture_after:
                _capture(W, m, B, live, lo, capture)
            _track(Q, step + 1, W, m, B, low)
        _clearance(Q, m, B, substeps, live, lo, agents_per_env, obstacles, obstacle_mask, quad_radius, D0, clear)
        for k in range(m):
            i = live[lo + k]
            for j in range(12):
                state[i, j] = W[j * B + k]
            min_clearance[i] = clear[k]
            min_z[i] = low[k]


_advance_serial, _advance_threaded = serial_and_threaded(_advance, allocates=True)  # its blocks' work arrays
_advance_serial_entry, _advance_threaded_entry = flat_entries(
    _advance_serial,
    _advance_threaded,
    "state",
    "actions",
    Command,
    "live",
    World,
    Vehicle,
    "dt",
    "substeps",
    "min_clearance",
    "min_z",
    "capture",
    "capture_after",
    namespace=globals(),
    allocates=True,
)
_NO_CAPTURE = np.zeros((0, STATE_DIM))


def advance(state, actions, command, alive, world, vehicle, dt, substeps, min_clearance=None, min_z=None, capture=None):
    """Advance the agents where ``alive`` (n,) holds (the others are left as they are), through
    the serial or the threaded loop; returns ``(min_clearance, min_z)``, each (n,), inf for the
    agents left alone: new arrays, or the ones given. ``capture``: None, or ``(array, after)``
    to have the live agents' states after ``after + 1`` substeps written to ``array`` (n, 12)."""
    n = state.shape[0]
    min_clearance = np.empty(n) if min_clearance is None else min_clearance
    min_z = np.empty(n) if min_z is None else min_z
    live = np.flatnonzero(alive)  # only the live agents fill the blocks
    into, after = (_NO_CAPTURE, -1) if capture is None else capture
    pick(_advance_serial_entry, _advance_threaded_entry, live.shape[0])(
        state, actions, *command, live, *world, *vehicle, dt, substeps, min_clearance, min_z, into, after
    )
    return min_clearance, min_z


# ------------------------------------------------------------------ rotor-level airframes
@inline
def _rhs_rotor(s, c, P, R, wind, Q):
    """Derivative of the 16-d rotor state ``(12 state, 4 rotor speeds)`` under the rotor speed
    commands ``c`` (4), held over the physics step: the rotors, the rigid body and the drag with
    the agent's own physical parameters ``Q`` (rows PHYS_*), the arm of ``R`` (RotorParams) and g of
    ``P`` (QuadParams). With the commands held, the right-hand side is smooth in the state, so the
    third-order step keeps its order."""
    inv_tau = 1.0 / Q[7]
    u1, u2, u3, u4 = _mix(s[12], s[13], s[14], s[15], R[0], Q[4], Q[5], Q[6])
    a = _acc(s[6], s[7], s[8], s[9], s[10], s[11], u1, u2, u3, u4, Q[0], Q[1], Q[2], Q[3], P[4])
    sphi, cphi = sincos(s[6])
    sth, cth = sincos(s[7])
    spsi, cpsi = sincos(s[8])
    d = _drag(s[3], s[4], s[5], wind[0], wind[1], wind[2], sphi, cphi, sth, cth, spsi, cpsi, Q[8], Q[9], Q[0])
    return (
        s[3], s[4], s[5], a[0] + d[0], a[1] + d[1], a[2] + d[2], s[9], s[10], s[11], a[3], a[4], a[5],
        (c[0] - s[12]) * inv_tau, (c[1] - s[13]) * inv_tau, (c[2] - s[14]) * inv_tau, (c[3] - s[15]) * inv_tau,
    )  # fmt: skip


_NR = STATE_DIM + 4  # the rotor state: 12 + 4 rotor speeds


@inline
def _axpy16(s, k, h):
    return (
        s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3],
        s[4] + h * k[4], s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7],
        s[8] + h * k[8], s[9] + h * k[9], s[10] + h * k[10], s[11] + h * k[11],
        s[12] + h * k[12], s[13] + h * k[13], s[14] + h * k[14], s[15] + h * k[15],
    )  # fmt: skip


@inline
def _lin16(s, k1, k2, a, b):
    """``s + a k1 + b k2``, entry by entry."""
    return (
        s[0] + (a * k1[0] + b * k2[0]), s[1] + (a * k1[1] + b * k2[1]), s[2] + (a * k1[2] + b * k2[2]),
        s[3] + (a * k1[3] + b * k2[3]), s[4] + (a * k1[4] + b * k2[4]), s[5] + (a * k1[5] + b * k2[5]),
        s[6] + (a * k1[6] + b * k2[6]), s[7] + (a * k1[7] + b * k2[7]), s[8] + (a * k1[8] + b * k2[8]),
        s[9] + (a * k1[9] + b * k2[9]), s[10] + (a * k1[10] + b * k2[10]), s[11] + (a * k1[11] + b * k2[11]),
        s[12] + (a * k1[12] + b * k2[12]), s[13] + (a * k1[13] + b * k2[13]), s[14] + (a * k1[14] + b * k2[14]),
        s[15] + (a * k1[15] + b * k2[15]),
    )  # fmt: skip


@inline
def _comb16(s, k1, k2, k3, w):
    """Kutta's third-order weights: ``s + w (k1 + 4 k2 + k3)``."""
    return (
        s[0] + w * (k1[0] + 4.0 * k2[0] + k3[0]),
        s[1] + w * (k1[1] + 4.0 * k2[1] + k3[1]),
        s[2] + w * (k1[2] + 4.0 * k2[2] + k3[2]),
        s[3] + w * (k1[3] + 4.0 * k2[3] + k3[3]),
        s[4] + w * (k1[4] + 4.0 * k2[4] + k3[4]),
        s[5] + w * (k1[5] + 4.0 * k2[5] + k3[5]),
        s[6] + w * (k1[6] + 4.0 * k2[6] + k3[6]),
        s[7] + w * (k1[7] + 4.0 * k2[7] + k3[7]),
        s[8] + w * (k1[8] + 4.0 * k2[8] + k3[8]),
        s[9] + w * (k1[9] + 4.0 * k2[9] + k3[9]),
        s[10] + w * (k1[10] + 4.0 * k2[10] + k3[10]),
        s[11] + w * (k1[11] + 4.0 * k2[11] + k3[11]),
        s[12] + w * (k1[12] + 4.0 * k2[12] + k3[12]),
        s[13] + w * (k1[13] + 4.0 * k2[13] + k3[13]),
        s[14] + w * (k1[14] + 4.0 * k2[14] + k3[14]),
        s[15] + w * (k1[15] + 4.0 * k2[15] + k3[15]),
    )


@inline
def _rk3_rotor(s, c, P, R, wind, Q, h):
    """One step of Kutta's third-order method (Butcher tableau: c = (0, 1/2, 1), a21 = 1/2,
    a31 = -1, a32 = 2, b = (1, 4, 1) / 6; Hairer, Norsett and Wanner, Solving ODEs I, II.1): three
    evaluations of the right-hand side where RK4 takes four, converged at the Crazyflie's step
    (docs/physics.md, "Crazyflie 2.x at rotor level", its physics step)."""
    k1 = _rhs_rotor(s, c, P, R, wind, Q)
    k2 = _rhs_rotor(_axpy16(s, k1, 0.5 * h), c, P, R, wind, Q)
    k3 = _rhs_rotor(_lin16(s, k1, k2, -h, 2.0 * h), c, P, R, wind, Q)
    return _comb16(s, k1, k2, k3, h / 6.0)


# Work array rows of the rotor loop: the 16 state variables, the 7 command entries, the 3 wind
# components, the PHYS_ROWS physical parameters (from row _PHYS), the 4 rotor speed commands held
# over the physics step (from row _HELD).
_PHYS = _NR + SETPOINT_DIM + 3
_HELD = _PHYS + PHYS_ROWS
_ROWS_ROTOR = _HELD + 4


@inline
def _control_lane(W, i, K, L, P, R):
    """Agent ``i``'s rotor speed commands from the PD cascade at its current state and setpoint,
    into rows ``_HELD``: the cascade's ``u1..u4``, the inverse mixer, then the rotor-speed loop
    (lead the command by the measured speed, within the rotor's range). The controller reads the
    nominal ``P`` (QuadParams) and ``R`` (RotorParams)."""
    B = BLOCK
    u1, u2, u3, u4 = _pd(
        W[i], W[B + i], W[2 * B + i], W[3 * B + i], W[4 * B + i], W[5 * B + i], W[6 * B + i], W[7 * B + i],
        W[8 * B + i], W[9 * B + i], W[10 * B + i], W[11 * B + i],
        W[16 * B + i], W[17 * B + i], W[18 * B + i], W[19 * B + i], W[20 * B + i], W[21 * B + i], W[22 * B + i],
        K, L, P[0], P[4],
    )  # fmt: skip
    d1, d2, d3, d4 = _cmd(u1, u2, u3, u4, R[0], R[1], R[2], R[3], R[5], R[6])
    w1, w2, w3, w4 = W[12 * B + i], W[13 * B + i], W[14 * B + i], W[15 * B + i]
    W[_HELD * B + i] = np.minimum(np.maximum(w1 + R[9] * (d1 - w1), R[5]), R[6])
    W[(_HELD + 1) * B + i] = np.minimum(np.maximum(w2 + R[9] * (d2 - w2), R[5]), R[6])
    W[(_HELD + 2) * B + i] = np.minimum(np.maximum(w3 + R[9] * (d3 - w3), R[5]), R[6])
    W[(_HELD + 3) * B + i] = np.minimum(np.maximum(w4 + R[9] * (d4 - w4), R[5]), R[6])


@inline
def _rk3_rotor_lane(W, i, P, R, h):
    B = BLOCK
    s = (
        W[i], W[B + i], W[2 * B + i], W[3 * B + i], W[4 * B + i], W[5 * B + i], W[6 * B + i], W[7 * B + i],
        W[8 * B + i], W[9 * B + i], W[10 * B + i], W[11 * B + i], W[12 * B + i], W[13 * B + i], W[14 * B + i],
        W[15 * B + i],
    )  # fmt: skip
    c = (W[_HELD * B + i], W[(_HELD + 1) * B + i], W[(_HELD + 2) * B + i], W[(_HELD + 3) * B + i])
    wind = (W[23 * B + i], W[24 * B + i], W[25 * B + i])
    Q = (
        W[26 * B + i], W[27 * B + i], W[28 * B + i], W[29 * B + i], W[30 * B + i], W[31 * B + i], W[32 * B + i],
        W[33 * B + i], W[34 * B + i], W[35 * B + i],
    )  # fmt: skip
    s = _rk3_rotor(s, c, P, R, wind, Q, h)
    # Written out: a loop over the 16 entries of the tuple is not unrolled, and a loop left inside
    # would keep the compiler from vectorising the loop over the agents.
    W[i] = s[0]
    W[B + i] = s[1]
    W[2 * B + i] = s[2]
    W[3 * B + i] = s[3]
    W[4 * B + i] = s[4]
    W[5 * B + i] = s[5]
    W[6 * B + i] = s[6]
    W[7 * B + i] = s[7]
    W[8 * B + i] = s[8]
    W[9 * B + i] = s[9]
    W[10 * B + i] = s[10]
    W[11 * B + i] = s[11]
    W[12 * B + i] = s[12]
    W[13 * B + i] = s[13]
    W[14 * B + i] = s[14]
    W[15 * B + i] = s[15]


@inline
def _rotor_command(actions, i, mode, scale, offset, state, R):
    """Agent ``i``'s command (7,) for the rotor loop: a setpoint (POSITION, SETPOINT) or four
    rotor speed commands (ROTOR_SPEED; RAW and THRUST_TORQUE through the inverse mixer)."""
    if mode == POSITION or mode == SETPOINT:
        return _command(actions, i, mode, scale, offset, state)
    if mode == ROTOR_SPEED:
        return (
            offset[0] + min(max(actions[i, 0], -1.0), 1.0) * scale[0],
            offset[1] + min(max(actions[i, 1], -1.0), 1.0) * scale[1],
            offset[2] + min(max(actions[i, 2], -1.0), 1.0) * scale[2],
            offset[3] + min(max(actions[i, 3], -1.0), 1.0) * scale[3],
            0.0,
            0.0,
            0.0,
        )
    u = _command(actions, i, mode, scale, offset, state)
    w = _cmd(u[0], u[1], u[2], u[3], R[0], R[1], R[2], R[3], R[5], R[6])
    return (w[0], w[1], w[2], w[3], 0.0, 0.0, 0.0)


def _advance_rotors(
    state,
    speeds,
    wind,
    physics,
    held,
    actions,
    command,
    live,
    world,
    vehicle,
    rotor,
    dt,
    substeps,
    control_every,
    first,
    min_clearance,
    min_z,
    capture,
    capture_after,
):
    """:func:`_advance` for a rotor-level airframe: ``speeds`` (n, 4) rad/s advanced beside
    ``state``; ``wind`` (Bw, Sw, 3) m/s; ``physics`` (n, PHYS_ROWS) each agent's physical
    parameters; ``rotor`` RotorParams.as_array (the controller's); ``held`` (n, 4) the rotor
    speed commands flown, kept between calls. A setpoint is flown by the PD cascade evaluated at
    every ``control_every``-th physics step of the agent step (counted from its start, this call
    beginning at its physics step ``first``), its rotor commands held in between (a discrete
    controller, as the vehicle's firmware runs it); the other modes' rotor commands are held over
    the call."""
    min_clearance[:] = np.inf
    min_z[:] = np.inf
    n = live.shape[0]
    agents_per_env, obstacles, obstacle_mask, quad_radius = world
    mode, scale, offset = command
    m_obs = obstacles.shape[1]
    B = BLOCK
    K, L, P = vehicle.gains, vehicle.limits, vehicle.params
    Kt = (K[0], K[1], K[2], K[3], K[4], K[5], K[6], K[7], K[8], K[9], K[10], K[11])
    Lt = (L[0], L[1], L[2], L[3], L[4])
    Pt = (P[0], P[1], P[2], P[3], P[4])
    Rt = (rotor[0], rotor[1], rotor[2], rotor[3], rotor[4], rotor[5], rotor[6], rotor[7], rotor[8], rotor[9])
    closed = mode == POSITION or mode == SETPOINT
    per_env = wind.shape[0] > 1
    per_step = wind.shape[1] > 1
    for blk in prange((n + B - 1) // B):
        lo = blk * B
        m = min(B, n - lo)
        W = np.empty(_ROWS_ROTOR * B)
        env_of = np.empty(B, dtype=np.int64)
        Q = np.empty(2 * (substeps + 1) * B)  # each agent's x, y at the start and after each substep
        D0 = np.empty(m_obs)
        clear = np.full(B, np.inf)
        low = np.full(B, np.inf)
        for k in range(m):
            i = live[lo + k]
            for j in range(12):
                W[j * B + k] = state[i, j]
            for j in range(4):
                W[(12 + j) * B + k] = speeds[i, j]
            for j in range(PHYS_ROWS):
                W[(_PHYS + j) * B + k] = physics[i, j]
            c = _rotor_command(actions, i, mode, scale, offset, state, Rt)
            for j in range(7):
                W[(16 + j) * B + k] = c[j]
            for j in range(4):
                W[(_HELD + j) * B + k] = held[i, j] if closed else c[j]
            env_of[k] = i // agents_per_env if per_env else 0  # its row of the wind (a division, once)
        _track(Q, 0, W, m, B, low)
        for step in range(substeps):
            ws = step if per_step else 0
            for k in range(m):
                for j in range(3):
                    W[(23 + j) * B + k] = wind[env_of[k], ws, j]
            if closed and (first + step) % control_every == 0:
                for k in range(m):
                    _control_lane(W, k, Kt, Lt, Pt, Rt)
            for k in range(m):
                _rk3_rotor_lane(W, k, Pt, Rt, dt)
            if step == capture_after:
                _capture(W, m, B, live, lo, capture)
            _track(Q, step + 1, W, m, B, low)
        _clearance(Q, m, B, substeps, live, lo, agents_per_env, obstacles, obstacle_mask, quad_radius, D0, clear)
        for k in range(m):
            i = live[lo + k]
            for j in range(12):
                state[i, j] = W[j * B + k]
            for j in range(4):
                speeds[i, j] = W[(12 + j) * B + k]
                held[i, j] = W[(_HELD + j) * B + k]
            min_clearance[i] = clear[k]
            min_z[i] = low[k]


_advance_rotors_serial, _advance_rotors_threaded = serial_and_threaded(_advance_rotors, allocates=True)
_advance_rotors_serial_entry, _advance_rotors_threaded_entry = flat_entries(
    _advance_rotors_serial,
    _advance_rotors_threaded,
    "state",
    "rotors_speeds",
    "rotors_wind",
    "rotors_physics",
    "rotors_held",
    "actions",
    Command,
    "live",
    World,
    Vehicle,
    "rotors_params",
    "dt",
    "substeps",
    "control_every",
    "first",
    "min_clearance",
    "min_z",
    "capture",
    "capture_after",
    namespace=globals(),
    allocates=True,
)


def advance_rotors(
    state,
    rotors,
    actions,
    command,
    alive,
    world,
    vehicle,
    dt,
    substeps,
    control_every=1,
    first=0,
    min_clearance=None,
    min_z=None,
    capture=None,
):
    """:func:`advance` for a rotor-level airframe: ``rotors`` a
    :class:`~formation_env.kernels.records.Rotors` (its ``speeds`` and ``held`` advanced in
    place); a setpoint's cascade evaluated every ``control_every`` physics steps of ``dt``,
    counted from the agent step's start, this call starting at its physics step ``first``."""
    n = state.shape[0]
    min_clearance = np.empty(n) if min_clearance is None else min_clearance
    min_z = np.empty(n) if min_z is None else min_z
    live = np.flatnonzero(alive)
    into, after = (_NO_CAPTURE, -1) if capture is None else capture
    pick(_advance_rotors_serial_entry, _advance_rotors_threaded_entry, live.shape[0])(
        state,
        rotors.speeds,
        rotors.wind,
        rotors.physics,
        rotors.held,
        actions,
        *command,
        live,
        *world,
        *vehicle,
        rotors.params,
        dt,
        substeps,
        control_every,
        first,
        min_clearance,
        min_z,
        into,
        after,
    )
    return min_clearance, min_z
