"""The paper's quadrotor model (eqs. 1-6) as pure, batch-first functions.

State layout, shape ``(..., 12)``, earth frame with z up::

    index  0  1  2   3   4   5    6      7     8      9         10          11
           x  y  z   vx  vy  vz   phi  theta  psi   phi_dot  theta_dot  psi_dot
           m  m  m   m/s m/s m/s  rad   rad   rad   rad/s     rad/s      rad/s

Input layout, shape ``(..., 4)``: ``u1`` collective thrust (N), ``u2, u3, u4`` roll, pitch and
yaw torques (N·m).

This is the common near-hover model the paper uses: the Euler-angle rates stand in for the
body rates. It is shipped exactly as printed (eqs. 1-6 carry no sign errors).

The equations are written once, in :func:`accelerations`, with elementwise numpy operations
only, so the same source runs vectorised here and compiled per element in
:mod:`formation_env.kernels` (the env's integrator). :func:`step` calls that kernel: there is a
single implementation of the physics and of RK4.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

STATE_DIM = 4 * 3
INPUT_DIM = 4

# Named slices of the state vector: use these instead of bare indices.
POS = slice(0, 3)
VEL = slice(3, 6)
ATT = slice(6, 9)
RATES = slice(9, 12)
STATE_NAMES = (
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot",
)


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of one quadrotor (the paper's, from Mahmood and Kim 2015)."""

    mass: float = 0.4974  # kg
    ixx: float = 0.0086  # kg m^2
    iyy: float = 0.0086  # kg m^2
    izz: float = 0.0172  # kg m^2
    g: float = 9.81  # m/s^2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"QuadParams.{f.name} must be a positive finite number, got {v!r}")

    @property
    def hover_thrust(self) -> float:
        """Thrust u1 (N) that holds a level quadrotor in hover: m g."""
        return self.mass * self.g

    def as_array(self) -> NDArray[np.float64]:
        """``[mass, ixx, iyy, izz, g]`` as the compiled kernels take them."""
        return np.array([self.mass, self.ixx, self.iyy, self.izz, self.g], dtype=np.float64)


def accelerations(phi, theta, psi, phid, thetad, psid, u1, u2, u3, u4, m, ixx, iyy, izz, g):
    """Eqs. 1-6: translational and angular accelerations.

    Works elementwise on numpy arrays and, compiled by numba, on scalars. Returns
    ``(xdd, ydd, zdd, phidd, thetadd, psidd)``.
    """
    cphi = np.cos(phi)
    sphi = np.sin(phi)
    cth = np.cos(theta)
    sth = np.sin(theta)
    cpsi = np.cos(psi)
    spsi = np.sin(psi)
    a = u1 / m
    xdd = (cphi * sth * cpsi + sphi * spsi) * a  # eq. 1
    ydd = (cphi * sth * spsi - sphi * cpsi) * a  # eq. 2
    zdd = -g + cphi * cth * a  # eq. 3
    phidd = thetad * psid * (iyy - izz) / ixx + u2 / ixx  # eq. 4
    thetadd = phid * psid * (izz - ixx) / iyy + u3 / iyy  # eq. 5
    psidd = phid * thetad * (ixx - iyy) / izz + u4 / izz  # eq. 6
    return xdd, ydd, zdd, phidd, thetadd, psidd


def _check(state: ArrayLike, u: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    s = np.asarray(state, dtype=np.float64)
    w = np.asarray(u, dtype=np.float64)
    if s.shape[-1:] != (STATE_DIM,):
        raise ValueError(f"state must have shape (..., {STATE_DIM}), got {s.shape}")
    if w.shape[-1:] != (INPUT_DIM,):
        raise ValueError(f"u must have shape (..., {INPUT_DIM}), got {w.shape}")
    try:
        np.broadcast_shapes(s.shape[:-1], w.shape[:-1])
    except ValueError:
        raise ValueError(f"state {s.shape} and u {w.shape} have batch shapes that do not broadcast") from None
    return s, w


def derivative(state: ArrayLike, u: ArrayLike, params: QuadParams = QuadParams()) -> NDArray[np.float64]:
    """Time derivative of the state, eqs. 1-6. ``state`` (..., 12), ``u`` (..., 4) -> (..., 12)."""
    s, w = _check(state, u)
    acc = accelerations(
        s[..., 6], s[..., 7], s[..., 8], s[..., 9], s[..., 10], s[..., 11],
        w[..., 0], w[..., 1], w[..., 2], w[..., 3],
        params.mass, params.ixx, params.iyy, params.izz, params.g,
    )
    shape = np.broadcast_shapes(s.shape, w.shape[:-1] + (STATE_DIM,))
    out = np.empty(shape, dtype=np.float64)
    out[..., 0:3] = s[..., 3:6]
    out[..., 6:9] = s[..., 9:12]
    for k, a in enumerate(acc[:3]):
        out[..., 3 + k] = a
    for k, a in enumerate(acc[3:]):
        out[..., 9 + k] = a
    return out


def step(
    state: ArrayLike,
    u: ArrayLike,
    params: QuadParams = QuadParams(),
    dt: float = 0.01,
    substeps: int = 1,
) -> NDArray[np.float64]:
    """Advance eqs. 1-6 by ``substeps`` classical RK4 steps of ``dt`` seconds, ``u`` held.

    ``state`` (..., 12) and ``u`` (..., 4) broadcast over their batch dimensions; the result has
    the broadcast shape. The caller's arrays are not modified.
    """
    from formation_env import kernels  # compiled lazily: importing dynamics stays cheap

    s, w = _check(state, u)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    batch = np.broadcast_shapes(s.shape[:-1], w.shape[:-1])
    flat_s = np.ascontiguousarray(np.broadcast_to(s, batch + (STATE_DIM,)).reshape(-1, STATE_DIM)).copy()
    flat_u = np.ascontiguousarray(np.broadcast_to(w, batch + (INPUT_DIM,)).reshape(-1, INPUT_DIM))
    kernels.rk4_open_loop(flat_s, flat_u, params.as_array(), float(dt), int(substeps))
    return flat_s.reshape(batch + (STATE_DIM,))
