"""Simulation helpers for rotor-level airframes outside an environment: hover, open-loop rotor
commands and the closed-loop step response, through the same compiled loop the environments run
(:func:`formation_env.kernels.advance_rotors`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from formation_env import kernels
from formation_env.airframes import (
    CRAZYFLIE,
    CRAZYFLIE_GAINS,
    CRAZYFLIE_LIMITS,
    CRAZYFLIE_QUAD,
    CRAZYFLIE_SIM_DT,
    RotorParams,
)
from formation_env.control import SETPOINT_DIM, Gains, Limits
from formation_env.dynamics import PHI, STATE_DIM, THETA, QuadParams
from formation_env.kernels.records import ROTOR_SPEED, SETPOINT, Command, Rotors, Vehicle, World, physics_rows


def _world(n: int) -> World:
    return World(max(n, 1), np.zeros((1, 0, 3)), np.zeros((1, 0), dtype=np.bool_), 0.0)


def fly(
    state: NDArray,
    speeds: NDArray,
    commands: NDArray,
    mode: int = SETPOINT,
    dt: float = CRAZYFLIE_SIM_DT,
    substeps: int = 1,
    wind: NDArray | None = None,
    quad: QuadParams = CRAZYFLIE_QUAD,
    rotors: RotorParams = CRAZYFLIE,
    gains: Gains = CRAZYFLIE_GAINS,
    limits: Limits = CRAZYFLIE_LIMITS,
    physics: NDArray | None = None,
    control_every: int = 1,
) -> None:
    """Advance ``state`` (n, 12) and rotor ``speeds`` (n, 4) in place by ``substeps`` RK3 steps of
    ``dt``, the cascade evaluated at the first and every ``control_every``-th: ``commands`` (n, 7)
    setpoints (``mode=SETPOINT``) or (n, 4) rotor speeds in rad/s (``mode=ROTOR_SPEED``); ``wind``
    (3,) m/s, held, or (substeps, 3), one a physics step (default: still air); ``physics`` (n,
    PHYS_ROWS) the vehicles' own physical parameters (default: ``quad`` and ``rotors``, which the
    controller assumes in any case; see :func:`formation_env.kernels.records.physics_rows`)."""
    n = state.shape[0]
    w = np.zeros((1, 1, 3)) if wind is None else np.ascontiguousarray(wind, dtype=np.float64).reshape(1, -1, 3)
    if w.shape[1] not in (1, substeps):
        raise ValueError(f"wind: (3,) or (substeps={substeps}, 3) m/s, got {w.size // 3} rows of 3")
    vehicle = Vehicle(quad.as_array(), gains.as_array(), limits.as_array(quad))
    cmd = np.ascontiguousarray(commands, dtype=np.float64)
    command = Command(mode, np.ones(4), np.zeros(4))
    if mode == ROTOR_SPEED:  # the speeds as given: a = (w - mid) / half, within [-1, 1] for w in range
        mid, half = 0.5 * (rotors.speed_max + rotors.speed_min), 0.5 * (rotors.speed_max - rotors.speed_min)
        command = Command(mode, np.full(4, half), np.full(4, mid))
        cmd = np.ascontiguousarray((cmd - mid) / half)
    params = rotors.as_array()
    phys = physics_rows(quad.as_array(), params, n) if physics is None else np.ascontiguousarray(physics, dtype=float)
    held = np.empty((n, 4))
    kernels.advance_rotors(
        state, Rotors(params, speeds, w, phys, held), cmd, command, np.ones(n, dtype=np.bool_), _world(n), vehicle,
        float(dt), int(substeps), int(control_every),
    )  # fmt: skip


def step_response(
    axis: str,
    size: float = 1.0,
    t_end: float = 10.0,
    dt: float = CRAZYFLIE_SIM_DT,
    quad: QuadParams = CRAZYFLIE_QUAD,
    rotors: RotorParams = CRAZYFLIE,
    gains: Gains = CRAZYFLIE_GAINS,
    limits: Limits = CRAZYFLIE_LIMITS,
):
    """Closed-loop response from hover at z = 1 m (rotors at hover speed) to a setpoint ``size`` m
    away along ``axis``. Returns times (T,), states (T, 12) and rotor speeds (T, 4)."""
    k = "xyz".index(axis)
    s = np.zeros((1, STATE_DIM))
    s[0, 2] = 1.0
    w = np.full((1, 4), rotors.hover_speed(quad))
    sp = np.zeros((1, SETPOINT_DIM))
    sp[0, :3] = s[0, :3]
    sp[0, k] += size
    n = int(round(t_end / dt))
    out, rot = np.empty((n + 1, STATE_DIM)), np.empty((n + 1, 4))
    out[0], rot[0] = s[0], w[0]
    for i in range(n):
        fly(s, w, sp, SETPOINT, dt, 1, None, quad, rotors, gains, limits)
        out[i + 1], rot[i + 1] = s[0], w[0]
    return np.arange(n + 1) * dt, out, rot


def step_response_metrics(size: float = 1.0, **kw) -> dict[str, dict[str, float]]:
    """Rise time (10-90%, s), overshoot (fraction), 2% settling time (s) and largest tilt (deg)
    of the Crazyflie's z and x steps (as :func:`formation_env.simulate.step_response_metrics`)."""
    res = {}
    kw.setdefault("t_end", 20.0)
    for name, axis in (("z", "z"), ("xy", "x")):
        t, s, _ = step_response(axis, size, **kw)
        k = "xyz".index(axis)
        y = (s[:, k] - s[0, k]) / size
        rise = t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)]
        outside = np.flatnonzero(np.abs(y - 1.0) > 0.02)
        settle = t[min(outside[-1] + 1, len(t) - 1)] if len(outside) else 0.0
        res[name] = {
            "rise_time": float(rise),
            "overshoot": float(max(y.max() - 1.0, 0.0)),
            "settling_time": float(settle),
            "max_tilt_deg": float(np.rad2deg(np.abs(s[:, [PHI, THETA]]).max())),
        }
    return res
