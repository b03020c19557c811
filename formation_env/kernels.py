"""The integrator: classical RK4 over eqs. 1-6, compiled with numba, vectorised over agents.

The physics is not written here: :func:`formation_env.dynamics.accelerations` (eqs. 1-6) and
:func:`formation_env.control.pd_law` (eqs. 7-16) are compiled from their own source and inlined
per agent. Agents are integrated in blocks of :data:`BLOCK`, the loop over a block's agents in
SIMD lanes. Each agent's update reads only its own values and uses plain IEEE arithmetic (no
fast-math, no libm: sin and cos are :func:`formation_env.dynamics.sincos`), so an agent's
trajectory does not depend on the batch, block or lane it sits in (serial and threaded loops give
the same bits), and the kernel equals the numpy evaluation of the same equations bit for bit.

Four modes of command, per call, from the actions ``a`` (n, A):

* ``RAW``: ``a`` are ``u1..u4`` (N, N·m), held over the call (zero-order hold).
* ``THRUST_TORQUE``: ``u = offset + clip(a, -1, 1) * scale``, held over the call.
* ``POSITION``: the setpoint ``p0 + clip(a, -1, 1) * scale`` (earth frame, ``p0`` the position at the
  start of the call, zero desired velocity and yaw); the PD cascade is evaluated at every RK4
  stage, a continuous-time controller with the setpoint held.
* ``SETPOINT``: ``a`` (n, 7) is the setpoint ``[x, y, z, vx, vy, vz, psi]`` itself, flown the same way.

After the physics, :func:`assess` does the rest of an agent step in one pass per environment:
sensing (the observation vectors), collision and crash tests, the reward terms of
:func:`formation_env.rewards.reward_terms`, and the episode's bookkeeping (who is still flying,
the accumulators of the episode metrics, the time to goal, done). :func:`sense` is the sensing
alone. Arrays a batch reuses from step to step live in a :class:`Scratch`.
"""

from __future__ import annotations

import types

import numba
import numba.extending
import numpy as np
from numba import prange

from formation_env.control import pd_law
from formation_env.dynamics import accelerations, sincos
from formation_env.rewards import reward_terms

RAW = 0
THRUST_TORQUE = 1
POSITION = 2
SETPOINT = 3
PARALLEL_THRESHOLD = 512  # agents per call from which the threaded loop pays for its start-up

# The physics calls sincos by name: let compiled code resolve it, inlined.
numba.extending.register_jitable(inline="always")(sincos)
_acc = numba.njit(cache=True, inline="always")(accelerations)
_pd = numba.njit(cache=True, inline="always")(pd_law)
_reward_terms = numba.njit(cache=True, inline="always")(reward_terms)


@numba.njit(cache=True, inline="always")
def _rhs(s, mode, c, K, L, P):
    if mode >= POSITION:
        u1, u2, u3, u4 = _pd(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11],
                             c[0], c[1], c[2], c[3], c[4], c[5], c[6], K, L, P[0], P[4])
    else:
        u1, u2, u3, u4 = c[0], c[1], c[2], c[3]
    a = _acc(s[6], s[7], s[8], s[9], s[10], s[11], u1, u2, u3, u4, P[0], P[1], P[2], P[3], P[4])
    return (s[3], s[4], s[5], a[0], a[1], a[2], s[9], s[10], s[11], a[3], a[4], a[5])


@numba.njit(cache=True, inline="always")
def _axpy(s, k, h):
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3],
            s[4] + h * k[4], s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7],
            s[8] + h * k[8], s[9] + h * k[9], s[10] + h * k[10], s[11] + h * k[11])


@numba.njit(cache=True, inline="always")
def _rk4(s, mode, c, K, L, P, h):
    k1 = _rhs(s, mode, c, K, L, P)
    k2 = _rhs(_axpy(s, k1, 0.5 * h), mode, c, K, L, P)
    k3 = _rhs(_axpy(s, k2, 0.5 * h), mode, c, K, L, P)
    k4 = _rhs(_axpy(s, k3, h), mode, c, K, L, P)
    w = h / 6.0
    return (s[0] + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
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
            s[11] + w * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]))


def _serial_and_threaded(fn):
    """Two compilations of one source: a serial loop and a threaded one (``prange``).

    Each gets its own name, so that numba's on-disk cache keeps them apart. Division follows
    IEEE (``error_model="numpy"``) instead of raising: the check would stop the compiler from
    vectorising; every divisor here is a validated positive parameter or a floored tilt.
    """
    out = []
    for suffix, parallel in (("serial", False), ("threaded", True)):
        f = types.FunctionType(fn.__code__, fn.__globals__, f"{fn.__name__}_{suffix}", fn.__defaults__)
        f.__qualname__ = f"{fn.__qualname__}_{suffix}"
        out.append(numba.njit(cache=True, parallel=parallel, error_model="numpy")(f))
    return tuple(out)


# The integrator works on blocks of BLOCK agents in a work array whose rows (the 12 state
# variables, then the 7 command entries) lie BLOCK apart: with that constant stride the compiler
# proves the rows independent and vectorises the loop over agents (SIMD lanes). Every operation is
# plain IEEE arithmetic (sincos included, no libm call), so a lane gives the bits a scalar loop
# would: an agent's trajectory does not depend on its block, its lane, or the batch.
BLOCK = 64
_ROWS = 12 + 7


@numba.njit(cache=True, inline="always")
def _rk4_lane(W, i, mode, K, L, P, h):
    """One RK4 step of ``h`` for agent ``i`` of work array ``W``, in place."""
    B = BLOCK
    s = (W[i], W[B + i], W[2 * B + i], W[3 * B + i], W[4 * B + i], W[5 * B + i], W[6 * B + i], W[7 * B + i],
         W[8 * B + i], W[9 * B + i], W[10 * B + i], W[11 * B + i])
    c = (W[12 * B + i], W[13 * B + i], W[14 * B + i], W[15 * B + i], W[16 * B + i], W[17 * B + i], W[18 * B + i])
    s = _rk4(s, mode, c, K, L, P, h)
    for j in range(12):
        W[j * B + i] = s[j]


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, inline="always")
def _command(actions, i, mode, scale, offset, state):
    """Agent ``i``'s command (7,) from its action, by ``mode`` (see the module docstring)."""
    if mode == POSITION:
        return (state[i, 0] + min(max(actions[i, 0], -1.0), 1.0) * scale[0],
                state[i, 1] + min(max(actions[i, 1], -1.0), 1.0) * scale[1],
                state[i, 2] + min(max(actions[i, 2], -1.0), 1.0) * scale[2], 0.0, 0.0, 0.0, 0.0)
    if mode == THRUST_TORQUE:
        return (offset[0] + min(max(actions[i, 0], -1.0), 1.0) * scale[0],
                offset[1] + min(max(actions[i, 1], -1.0), 1.0) * scale[1],
                offset[2] + min(max(actions[i, 2], -1.0), 1.0) * scale[2],
                offset[3] + min(max(actions[i, 3], -1.0), 1.0) * scale[3], 0.0, 0.0, 0.0)
    if mode == SETPOINT:
        return (actions[i, 0], actions[i, 1], actions[i, 2], actions[i, 3], actions[i, 4], actions[i, 5],
                actions[i, 6])
    return (actions[i, 0], actions[i, 1], actions[i, 2], actions[i, 3], 0.0, 0.0, 0.0)


def _advance(state, actions, mode, scale, offset, live, agents_per_env, obstacles, obstacle_mask, quad_radius,
             P, K, L, dt, substeps, min_clearance, min_z):
    """Advance every live agent by ``substeps`` RK4 steps of ``dt``, in place.

    ``state`` (n, 12); ``actions`` (n, A) mapped to commands by ``mode``, ``scale`` and ``offset``
    (see the module docstring); ``live`` the indices of the agents to advance, ascending (the
    others are left as they are); agent ``i`` lives in env ``i // agents_per_env``
    whose cylinders are ``obstacles[env]`` (M, 3: x, y, radius) where ``obstacle_mask[env]``.
    Writes the smallest horizontal surface clearance to any obstacle and the lowest altitude seen
    at the ends of the substeps into ``min_clearance`` and ``min_z`` (n,), inf for agents not live.
    """
    min_clearance[:] = np.inf
    min_z[:] = np.inf
    n = live.shape[0]
    m_obs = obstacles.shape[1]
    B = BLOCK
    # Parameters as tuples: values, not memory the loop would have to reload.
    Kt = (K[0], K[1], K[2], K[3], K[4], K[5], K[6], K[7], K[8], K[9], K[10], K[11])
    Lt = (L[0], L[1], L[2], L[3], L[4])
    Pt = (P[0], P[1], P[2], P[3], P[4])
    closed = mode >= POSITION
    for blk in prange((n + B - 1) // B):
        lo = blk * B
        m = min(B, n - lo)
        W = np.empty(_ROWS * B)
        clear = np.full(B, np.inf)
        low = np.full(B, np.inf)
        for k in range(m):
            i = live[lo + k]
            for j in range(12):
                W[j * B + k] = state[i, j]
            c = _command(actions, i, mode, scale, offset, state)
            for j in range(7):
                W[(12 + j) * B + k] = c[j]
        for _ in range(substeps):
            _rk4_block(W, m, closed, Kt, Lt, Pt, dt)
            for k in range(m):
                env = live[lo + k] // agents_per_env
                for j in range(m_obs):
                    if obstacle_mask[env, j]:
                        dx = W[k] - obstacles[env, j, 0]
                        dy = W[B + k] - obstacles[env, j, 1]
                        d = np.sqrt(dx * dx + dy * dy) - obstacles[env, j, 2] - quad_radius
                        if d < clear[k]:
                            clear[k] = d
                if W[2 * B + k] < low[k]:
                    low[k] = W[2 * B + k]
        for k in range(m):
            i = live[lo + k]
            for j in range(12):
                state[i, j] = W[j * B + k]
            min_clearance[i] = clear[k]
            min_z[i] = low[k]


_advance_serial, _advance_threaded = _serial_and_threaded(_advance)


def advance(state, actions, mode, scale, offset, alive, agents_per_env, obstacles, obstacle_mask, quad_radius,
            P, K, L, dt, substeps, scratch=None):
    """Advance the agents where ``alive`` (n,) holds (the others are left as they are), through
    the serial or the threaded loop; returns ``(min_clearance, min_z)``, each (n,), inf for the
    agents left alone: new arrays, or those of ``scratch`` (a :class:`Scratch`)."""
    n = state.shape[0]
    if scratch is None:
        min_clearance, min_z = np.empty(n), np.empty(n)
    else:
        min_clearance, min_z = scratch.min_clearance, scratch.min_z
    live = np.flatnonzero(alive)  # only the live agents fill the blocks
    fn = _advance_threaded if live.shape[0] >= PARALLEL_THRESHOLD else _advance_serial
    fn(state, actions, mode, scale, offset, live, agents_per_env, obstacles, obstacle_mask, quad_radius,
       P, K, L, dt, substeps, min_clearance, min_z)
    return min_clearance, min_z


_NO_OBSTACLES = np.zeros((1, 0, 3))
_NO_MASK = np.zeros((1, 0), dtype=np.bool_)
_NO_GAINS = np.zeros(12)
_NO_LIMITS = np.ones(5)
_UNIT = np.ones(4)
_ZERO = np.zeros(4)


def rk4_open_loop(state, u, P, dt, substeps):
    """RK4 of eqs. 1-6 with ``u`` (n, 4) held, in place on ``state`` (n, 12)."""
    n = state.shape[0]
    advance(state, np.ascontiguousarray(u, dtype=np.float64), RAW, _UNIT, _ZERO, np.ones(n, dtype=np.bool_),
            max(n, 1), _NO_OBSTACLES, _NO_MASK, 0.0, P, _NO_GAINS, _NO_LIMITS, dt, substeps)


@numba.njit(cache=True, inline="always")
def _keep_nearest(best_d, best_j, k, d, j):
    """Insert item ``j`` at distance ``d`` into the sorted k nearest (ties: the earlier item first)."""
    if d >= best_d[k - 1]:
        return
    q = k - 1
    while q > 0 and best_d[q - 1] > d:
        best_d[q] = best_d[q - 1]
        best_j[q] = best_j[q - 1]
        q -= 1
    best_d[q] = d
    best_j[q] = j


def _assess(state, sensed, leader, offsets, obstacles, obstacle_mask, agents_per_env, num_neighbors, num_obstacles,
            sense_only, prm, obs_bounds, min_clear, min_z, actions, bounds, W, alive, flag_acc, last_err, acc,
            steps, goal_time, max_steps, goal_step, out, real, events, env_out, nb_d, nb_j, ob_d, ob_j):
    """Observations and, unless ``sense_only``, the rest of an agent step, one environment per iteration.

    Inputs: ``state`` (n, 12) with agent ``i`` in env ``i // agents_per_env``; ``sensed`` (n,) the
    agents that flew in the step (they are sensed, tested and rewarded); ``leader`` (B, 4) the
    virtual leaders' ``x, y, vx, vy``; ``offsets`` (N, 2) the slots' offsets; ``obstacles`` (B, M, 3)
    with ``obstacle_mask`` (B, M); ``prm`` ``[altitude of the slots, sensing radius, quadrotor
    radius, agent step (s), success tolerance (m)]``; ``obs_bounds`` (2, D) the observation's low
    and high; ``min_clear``, ``min_z`` (n,) from :func:`advance`; ``actions`` (n, A) the agents' own
    (clipped here for the effort term); ``bounds`` (3, 2); ``W`` the reward weights.

    Writes per agent: ``out`` (n, D) float32 observations clipped to the bounds (zeros for agents
    not sensed); ``real`` (8, n): the slot error (m, inf if not sensed), the clearance to the
    nearest obstacle or quadrotor surface (m), the reward and its five terms; ``events`` (5, n):
    terminated, obstacle collision, agent collision, crash (ground or flip), out of bounds.

    The episode's bookkeeping, in place: ``alive`` (n,) loses the agents that ended, ``flag_acc``
    (n,) ORs their end flags (bits 1 obstacle, 2 agent, 4 crash, 8 out of bounds), ``last_err``
    (n,) holds the slot error of the agents still flying (NaN for the others); per environment,
    ``acc`` (5, B) adds the squared slot errors and their count over the agents still flying, the
    touching pairs, the mean reward, and keeps the least obstacle clearance; ``goal_time`` (B,)
    gets the time (``steps * dt``) of the first step from ``goal_step`` on at which every agent
    flies and the formation's RMS slot error is below the tolerance; ``env_out`` (2, B) gets
    truncated (``steps >= max_steps``) and done (truncated, or no agent left). ``nb_d, nb_j, ob_d,
    ob_j`` are scratch rows (n, max(k, 1)) for the nearest-k insertion.
    """
    n = state.shape[0]
    n_env = n // agents_per_env
    m_obs = obstacles.shape[1]
    k_nb = num_neighbors
    k_ob = num_obstacles
    altitude, sensing_radius, quad_radius, dt, tolerance = prm[0], prm[1], prm[2], prm[3], prm[4]
    low = obs_bounds[0]
    high = obs_bounds[1]
    base_nb = 16
    base_ob = 16 + 7 * k_nb
    contact = 2.0 * quad_radius
    ground = bounds[2, 0]
    for env in prange(n_env):
        first = env * agents_per_env
        ret = 0.0
        flying = 0  # agents still in the episode after this step, and their squared slot errors
        sq = 0.0
        for i in range(first, first + agents_per_env):
            o = out[i]
            if not sensed[i]:  # out of the episode: observes nothing, earns nothing
                for c in range(o.shape[0]):
                    o[c] = 0.0
                for c in range(8):
                    real[c, i] = 0.0
                for c in range(5):
                    events[c, i] = False
                real[0, i] = np.inf
                real[1, i] = np.inf
                if not sense_only:
                    last_err[i] = np.nan
                continue
            slot = i - first
            px, py, pz = state[i, 0], state[i, 1], state[i, 2]
            ex = leader[env, 0] + offsets[slot, 0] - px
            ey = leader[env, 1] + offsets[slot, 1] - py
            ez = altitude - pz
            err = np.sqrt(ex * ex + ey * ey + ez * ez)
            real[0, i] = err
            own = (ex, ey, ez, state[i, 3], state[i, 4], state[i, 5], leader[env, 2], leader[env, 3], 0.0,
                   state[i, 6], state[i, 7], state[i, 8], state[i, 9], state[i, 10], state[i, 11], pz)
            for c in range(16):
                o[c] = min(max(own[c], low[c]), high[c])
            for c in range(base_nb, o.shape[0]):
                o[c] = 0.0
            # Neighbours: the k_nb nearest sensed agents within range, by insertion (ties: lower index first).
            best_d = nb_d[i]
            best_j = nb_j[i]
            best_d[:] = np.inf
            best_j[:] = -1
            nearest = np.inf
            touch = 0
            for j in range(first, first + agents_per_env):
                if j == i or not sensed[j]:
                    continue
                dx = state[j, 0] - px
                dy = state[j, 1] - py
                dz = state[j, 2] - pz
                d = np.sqrt(dx * dx + dy * dy + dz * dz)
                if d < nearest:
                    nearest = d
                if j > i and d < contact:
                    touch += 1
                if k_nb > 0 and d <= sensing_radius:
                    _keep_nearest(best_d, best_j, k_nb, d, j)
            for q in range(k_nb):
                j = best_j[q]
                if j < 0:
                    break
                c0 = base_nb + 7 * q
                for c in range(3):
                    o[c0 + c] = min(max(state[j, c] - state[i, c], low[c0 + c]), high[c0 + c])
                    o[c0 + 3 + c] = min(max(state[j, 3 + c] - state[i, 3 + c], low[c0 + 3 + c]), high[c0 + 3 + c])
                o[c0 + 6] = 1.0
            # Obstacles whose surface is within range, nearest surface first.
            if k_ob > 0:
                best_s = ob_d[i]
                best_o = ob_j[i]
                best_s[:] = np.inf
                best_o[:] = -1
                for j in range(m_obs):
                    if not obstacle_mask[env, j]:
                        continue
                    dx = obstacles[env, j, 0] - px
                    dy = obstacles[env, j, 1] - py
                    s = np.sqrt(dx * dx + dy * dy) - obstacles[env, j, 2]
                    if s <= sensing_radius:
                        _keep_nearest(best_s, best_o, k_ob, s, j)
                for q in range(k_ob):
                    j = best_o[q]
                    if j < 0:
                        break
                    c0 = base_ob + 4 * q
                    o[c0] = min(max(obstacles[env, j, 0] - px, low[c0]), high[c0])
                    o[c0 + 1] = min(max(obstacles[env, j, 1] - py, low[c0 + 1]), high[c0 + 1])
                    o[c0 + 2] = min(max(obstacles[env, j, 2], low[c0 + 2]), high[c0 + 2])
                    o[c0 + 3] = 1.0
            if sense_only:
                continue
            # Collisions, crash, bounds.
            f = 0
            if min_clear[i] < 0.0:
                f |= 1
            if nearest < contact:
                f |= 2
            crash = (pz <= ground or min_z[i] <= ground or abs(state[i, 6]) >= np.pi / 2
                     or abs(state[i, 7]) >= np.pi / 2)
            if crash:
                f |= 4
            elif not (bounds[0, 0] <= px <= bounds[0, 1] and bounds[1, 0] <= py <= bounds[1, 1]
                      and bounds[2, 0] <= pz <= bounds[2, 1]):
                f |= 8
            events[0, i] = f != 0
            events[1, i] = (f & 1) != 0
            events[2, i] = (f & 2) != 0
            events[3, i] = (f & 4) != 0
            events[4, i] = (f & 8) != 0
            clear = min(min_clear[i], nearest - contact)
            real[1, i] = clear
            a_sq = 0.0
            for c in range(actions.shape[1]):
                a = min(max(actions[i, c], -1.0), 1.0)
                a_sq += a * a
            a_sq /= actions.shape[1]
            t = _reward_terms(True, err, (f & 3) != 0, (f & 12) != 0, a_sq, clear, W)
            total = t[0]
            for c in range(5):
                real[3 + c, i] = t[c]
                if c > 0:
                    total += t[c]
            real[2, i] = total
            ret += total
            # The episode's bookkeeping.
            flag_acc[i] |= f
            acc[2, env] += touch
            if min_clear[i] < acc[4, env]:
                acc[4, env] = min_clear[i]
            if f == 0:
                acc[0, env] += err * err
                acc[1, env] += 1.0
                last_err[i] = err
                flying += 1
                sq += err * err
            else:
                alive[i] = False
                last_err[i] = np.nan
        if sense_only:
            continue
        acc[3, env] += ret / agents_per_env
        truncated = steps[env] >= max_steps
        env_out[0, env] = truncated
        env_out[1, env] = truncated or flying == 0
        # The leader has arrived and the whole formation holds its slots: the time to goal.
        if (steps[env] >= goal_step and goal_time[env] == np.inf and flying == agents_per_env
                and np.sqrt(sq / flying) < tolerance):
            goal_time[env] = steps[env] * dt


_assess_serial, _assess_threaded = _serial_and_threaded(_assess)


class Scratch:
    """Arrays a batch's steps reuse, sized once: the nearest-k rows of :func:`_assess` and the
    clearance and altitude minima of :func:`advance`; none of them is in what the core's step returns."""

    def __init__(self, n: int, num_neighbors: int, num_obstacles: int):
        kn, ko = max(int(num_neighbors), 1), max(int(num_obstacles), 1)
        self.nearest = (np.empty((n, kn)), np.empty((n, kn), dtype=np.int64), np.empty((n, ko)),
                        np.empty((n, ko), dtype=np.int64))
        self.min_clearance = np.empty(n)
        self.min_z = np.empty(n)


def sense(state, sensed, leader, offsets, obstacles, obstacle_mask, agents_per_env, num_neighbors, num_obstacles,
          prm, obs_bounds):
    """The observations (n, D) float32 and slot errors (n,) of :func:`_assess` alone (no step:
    no tests, rewards or bookkeeping). ``prm`` as in :func:`_assess` (the first three are used)."""
    n = state.shape[0]
    b = n // agents_per_env
    none_f, none_b = np.zeros(n), np.zeros(n, dtype=np.bool_)
    step = (none_f, none_f, np.zeros((n, 1)), np.zeros((3, 2)), np.ones(7), none_b, np.zeros(n, dtype=np.int64),
            none_f, np.zeros((5, b)), np.zeros(b, dtype=np.int64), np.zeros(b), 0, 0)
    out, real, _, _ = _run(state, sensed, leader, offsets, obstacles, obstacle_mask, agents_per_env, num_neighbors,
                           num_obstacles, True, prm, obs_bounds, step, Scratch(n, num_neighbors, num_obstacles))
    return out, real[0]


def assess(state, sensed, leader, offsets, obstacles, obstacle_mask, agents_per_env, num_neighbors, num_obstacles,
           prm, obs_bounds, min_clear, min_z, actions, bounds, W, alive, flag_acc, last_err, acc, steps, goal_time,
           max_steps, goal_step, scratch):
    """Run :func:`_assess` for a step (arguments as there; ``scratch`` a :class:`Scratch`); returns
    the new arrays ``(obs (n, D) float32, real (8, n), events (5, n), env_out (2, B))``."""
    step = (min_clear, min_z, actions, bounds, W, alive, flag_acc, last_err, acc, steps, goal_time, max_steps,
            goal_step)
    return _run(state, sensed, leader, offsets, obstacles, obstacle_mask, agents_per_env, num_neighbors,
                num_obstacles, False, prm, obs_bounds, step, scratch)


def _run(state, sensed, leader, offsets, obstacles, obstacle_mask, agents_per_env, num_neighbors, num_obstacles,
         sense_only, prm, obs_bounds, step, scratch):
    """Allocate the outputs of :func:`_assess` and run its serial or threaded loop; ``step``: its
    arguments from ``min_clear`` to ``goal_step``."""
    n = state.shape[0]
    b = n // agents_per_env
    out = np.empty((n, obs_bounds.shape[1]), dtype=np.float32)
    real = np.empty((8, n))
    events = np.empty((5, n), dtype=np.bool_)
    env_out = np.empty((2, b), dtype=np.bool_)
    fn = _assess_threaded if n >= PARALLEL_THRESHOLD else _assess_serial
    fn(state, sensed, leader, offsets, obstacles, obstacle_mask, agents_per_env, int(num_neighbors),
       int(num_obstacles), sense_only, prm, obs_bounds, *step, out, real, events, env_out, *scratch.nearest)
    return out, real, events, env_out
