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
:mod:`formation_env.kernels` (the env's integrator). :func:`formation_env.simulate.step`
integrates them through that kernel: there is a single implementation of the physics and of RK4.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.validation import ConfigError, positive

STATE_DIM = 4 * 3
INPUT_DIM = 4

# Named entries and slices of the state vector: use these instead of bare indices.
X, Y, Z, VX, VY, VZ, PHI, THETA, PSI, PHI_DOT, THETA_DOT, PSI_DOT = range(STATE_DIM)
U1, U2, U3, U4 = range(INPUT_DIM)
POS = slice(0, 3)
VEL = slice(3, 6)
ATT = slice(6, 9)
RATES = slice(9, 12)
STATE_NAMES = (
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "phi",
    "theta",
    "psi",
    "phi_dot",
    "theta_dot",
    "psi_dot",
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
            object.__setattr__(self, f.name, positive(f"QuadParams.{f.name}", getattr(self, f.name)))
        # Principal moments of any rigid body obey the triangle inequality (equality: a flat body).
        i = sorted((self.ixx, self.iyy, self.izz))
        if i[0] + i[1] < i[2] * (1 - 1e-9):
            raise ConfigError(
                f"QuadParams inertias ixx={self.ixx:g}, iyy={self.iyy:g}, izz={self.izz:g} kg m^2 are "
                "not those of a rigid body; valid: each at most the sum of the other two"
            )

    @property
    def hover_thrust(self) -> float:
        """Thrust u1 (N) that holds a level quadrotor in hover: m g."""
        return self.mass * self.g

    def as_array(self) -> NDArray[np.float64]:
        """``[mass, ixx, iyy, izz, g]`` as the compiled kernels take them."""
        return np.array([self.mass, self.ixx, self.iyy, self.izz, self.g], dtype=np.float64)


# sin and cos on [-pi/4, pi/4] (Cephes' minimax coefficients, highest power first) and pi/2 in
# three parts for the argument reduction (exact products with any |q| < 2^26).
_S0, _S1, _S2, _S3, _S4, _S5 = (
    1.58962301576546568060e-10,
    -2.50507477628578072866e-8,
    2.75573136213857245213e-6,
    -1.98412698295895385996e-4,
    8.33333333332211858878e-3,
    -1.66666666666666307295e-1,
)
_C0, _C1, _C2, _C3, _C4, _C5 = (
    -1.13585365213876817300e-11,
    2.08757008419747316778e-9,
    -2.75573141792967388112e-7,
    2.48015872888517045348e-5,
    -1.38888888888730564116e-3,
    4.16666666666665929218e-2,
)
_PIO2 = (1.57079625129699707031e0, 7.54978941586159635335e-8, 5.39030285815811905290e-15)


def sincos(x):
    """``(sin x, cos x)`` within 2.3e-16 of the libm values for ``|x| < 1e5`` (angles here are
    well inside; 2 ulp where the value exceeds 1e-3), elementwise on numpy arrays and, compiled,
    on scalars.

    Written with arithmetic and ``floor`` only, without branches: compiled, it inlines and
    vectorises over agents, and it gives the same bits in a SIMD lane as in a scalar loop, so a
    batch equals a single environment exactly, and this numpy evaluation equals the kernels.
    """
    q = np.floor(x * 0.63661977236758134308 + 0.5)  # nearest multiple of pi/2
    r = ((x - q * _PIO2[0]) - q * _PIO2[1]) - q * _PIO2[2]  # |r| <= pi/4
    z = r * r
    ps = ((((_S0 * z + _S1) * z + _S2) * z + _S3) * z + _S4) * z + _S5  # Horner
    pc = ((((_C0 * z + _C1) * z + _C2) * z + _C3) * z + _C4) * z + _C5
    s = r + r * z * ps
    c = 1.0 - 0.5 * z + z * z * pc
    k = q - 4.0 * np.floor(0.25 * q)  # quadrant 0..3
    odd = k - 2.0 * np.floor(0.5 * k)  # 1 in quadrants 1 and 3: sin and cos trade places
    sin_sign = 1.0 - 2.0 * np.floor(0.5 * k)  # - in quadrants 2, 3
    cos_sign = 1.0 - 2.0 * np.floor(0.5 * (k + 1.0 - 4.0 * np.floor(0.25 * (k + 1.0))))  # - in 1, 2
    return sin_sign * (odd * c + (1.0 - odd) * s), cos_sign * (odd * s + (1.0 - odd) * c)


def accelerations(phi, theta, psi, phid, thetad, psid, u1, u2, u3, u4, m, ixx, iyy, izz, g):
    """Eqs. 1-6: translational and angular accelerations.

    Works elementwise on numpy arrays and, compiled by numba, on scalars. Returns
    ``(xdd, ydd, zdd, phidd, thetadd, psidd)``.
    """
    sphi, cphi = sincos(phi)
    sth, cth = sincos(theta)
    spsi, cpsi = sincos(psi)
    a = u1 / m
    xdd = (cphi * sth * cpsi + sphi * spsi) * a  # eq. 1
    ydd = (cphi * sth * spsi - sphi * cpsi) * a  # eq. 2
    zdd = -g + cphi * cth * a  # eq. 3
    phidd = thetad * psid * (iyy - izz) / ixx + u2 / ixx  # eq. 4
    thetadd = phid * psid * (izz - ixx) / iyy + u3 / iyy  # eq. 5
    psidd = phid * thetad * (ixx - iyy) / izz + u4 / izz  # eq. 6
    return xdd, ydd, zdd, phidd, thetadd, psidd


def check_state_and_input(state: ArrayLike, u: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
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
    s, w = check_state_and_input(state, u)
    acc = accelerations(
        s[..., PHI],
        s[..., THETA],
        s[..., PSI],
        s[..., PHI_DOT],
        s[..., THETA_DOT],
        s[..., PSI_DOT],
        w[..., U1],
        w[..., U2],
        w[..., U3],
        w[..., U4],
        params.mass,
        params.ixx,
        params.iyy,
        params.izz,
        params.g,
    )
    shape = np.broadcast_shapes(s.shape, w.shape[:-1] + (STATE_DIM,))
    out = np.empty(shape, dtype=np.float64)
    out[..., POS] = s[..., VEL]
    out[..., ATT] = s[..., RATES]
    out[..., VEL] = np.stack(np.broadcast_arrays(*acc[:3]), axis=-1)
    out[..., RATES] = np.stack(np.broadcast_arrays(*acc[3:]), axis=-1)
    return out
