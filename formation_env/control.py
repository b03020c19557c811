"""Cascaded PD control of the paper (eqs. 7-16), with the four sign corrections of its notes.

Outer loop: position error in the yaw frame -> desired roll and pitch (eqs. 11-16).
Inner loop: attitude PD -> torques ``u2, u3, u4`` (eqs. 8-10); altitude PD -> thrust ``u1``
(eq. 7). The law is written once, in :func:`pd_law`, with elementwise numpy operations, so the
same source runs vectorised here (:func:`pd_control`) and compiled per element inside the
integrator (:mod:`formation_env.kernels`), where it is evaluated at every RK4 stage: a
continuous-time controller, as in the paper's Simulink model, with the setpoint held over one
agent step.

Corrections to the printed equations (see ``docs/paper_notes.md``):

1. eq. 7: ``u1 = m (g + kpz ez + kdz ezd) / (c(phi) c(theta))`` (printed with the sign of the
   bracket reversed, which pushes away from the target height).
2. eq. 11: ``phi_d = -(kpy (yb_d - yb) + kdy (ybd_d - ybd))``: by eq. 2 near hover
   ``ydd ~ -g phi``, so a positive roll moves toward -y.
3. eqs. 14 and 16: ``yb = -x s(psi) + y c(psi)`` (printed without the minus: no rotation).
4. (eq. 20, in :mod:`formation_env.apf`.)

Choices the paper leaves open (all in :class:`Gains` and :class:`Limits`):

* Gains by pole placement on the model linearised at hover. Altitude: ``zdd = kpz ez + kdz ezd``
  exactly (eq. 7 cancels gravity and tilt), so ``kpz = wn^2``, ``kdz = 2 zeta wn``. Attitude:
  ``phidd = u2 / Ixx``, so ``kp = I wn^2``, ``kd = 2 I zeta wn``. Position: with a fast attitude
  loop ``xdd ~ g theta``, so ``kp = wn^2 / g``, ``kd = 2 zeta wn / g``. Bandwidths are spaced
  by a factor of 8 between the position and attitude loops (2 and 16 rad/s), damping 0.9.
  Measured step responses are in ``docs/control.md`` (``python -m baselines.step_response``,
  :func:`formation_env.simulate.step_response_metrics`).
* The desired velocities (``xb_d``, ``yb_d``, ``z_d`` rates) come with the setpoint (zero for a
  plain position setpoint); the desired attitude rates are zero.
* ``xb, yb`` rates are the velocity rotated into the yaw frame (eqs. 13-16 applied to the
  velocity), not the time derivative of eq. 13, which would add ``psi_dot`` terms.
* Saturation, as a real vehicle has it: desired tilt to ``+-max_tilt``; thrust to
  ``[0, thrust_to_weight m g]``; torques to ``+-max_torque_xy`` and ``+-max_torque_z``; the
  tilt compensation ``1/(c(phi)c(theta))`` is capped at ``1/min_tilt_cos``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.dynamics import STATE_DIM, QuadParams, sincos
from formation_env.validation import MAX_THRUST_TO_WEIGHT, ConfigError, non_negative, positive

# Order of the compiled gain and limit vectors.
GAIN_NAMES = (
    "kp_x",
    "kd_x",
    "kp_y",
    "kd_y",
    "kp_z",
    "kd_z",
    "kp_phi",
    "kd_phi",
    "kp_theta",
    "kd_theta",
    "kp_psi",
    "kd_psi",
)
SETPOINT_DIM = 7  # x_d, y_d, z_d, vx_d, vy_d, vz_d, psi_d (earth frame)


def _pd_pair(inertia_or_inv_g: float, wn: float, zeta: float) -> tuple[float, float]:
    return inertia_or_inv_g * wn * wn, inertia_or_inv_g * 2.0 * zeta * wn


def pole_placement_gains(
    params: QuadParams = QuadParams(),
    wn_xy: float = 2.0,
    wn_z: float = 3.0,
    wn_att: float = 16.0,
    wn_yaw: float = 8.0,
    zeta: float = 0.9,
) -> Gains:
    """Gains that put each loop's linearised poles at natural frequency ``wn`` (rad/s), damping ``zeta``."""
    kp_xy, kd_xy = _pd_pair(1.0 / params.g, wn_xy, zeta)
    kp_z, kd_z = _pd_pair(1.0, wn_z, zeta)
    kp_phi, kd_phi = _pd_pair(params.ixx, wn_att, zeta)
    kp_th, kd_th = _pd_pair(params.iyy, wn_att, zeta)
    kp_psi, kd_psi = _pd_pair(params.izz, wn_yaw, zeta)
    return Gains(kp_xy, kd_xy, kp_xy, kd_xy, kp_z, kd_z, kp_phi, kd_phi, kp_th, kd_th, kp_psi, kd_psi)


@dataclass(frozen=True)
class Gains:
    """PD gains of eqs. 7-12: the defaults are ``pole_placement_gains()`` at the paper's parameters.

    Units: x/y rad/m and rad/(m/s); z 1/s^2 and 1/s; attitude N·m/rad and N·m/(rad/s)."""

    kp_x: float = 2.0**2 / 9.81
    kd_x: float = 2 * 0.9 * 2.0 / 9.81
    kp_y: float = 2.0**2 / 9.81
    kd_y: float = 2 * 0.9 * 2.0 / 9.81
    kp_z: float = 9.0
    kd_z: float = 5.4
    kp_phi: float = 0.0086 * 16.0**2
    kd_phi: float = 0.0086 * 2 * 0.9 * 16.0
    kp_theta: float = 0.0086 * 16.0**2
    kd_theta: float = 0.0086 * 2 * 0.9 * 16.0
    kp_psi: float = 0.0172 * 8.0**2
    kd_psi: float = 0.0172 * 2 * 0.9 * 8.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, non_negative(f"Gains.{f.name}", getattr(self, f.name)))

    def as_array(self) -> NDArray[np.float64]:
        return np.array([getattr(self, n) for n in GAIN_NAMES], dtype=np.float64)


@dataclass(frozen=True)
class Limits:
    """What the vehicle saturates: tilt, total thrust, torques."""

    max_tilt: float = np.deg2rad(30.0)  # rad, desired roll and pitch
    thrust_to_weight: float = 2.0  # u1 in [0, thrust_to_weight m g]
    max_torque_xy: float = 0.5  # N·m, |u2|, |u3|
    max_torque_z: float = 0.1  # N·m, |u4|
    min_tilt_cos: float = 0.5  # floor of c(phi)c(theta) in eq. 7's tilt compensation

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, positive(f"Limits.{f.name}", getattr(self, f.name)))
        if not self.max_tilt < np.pi / 2:
            raise ConfigError(f"Limits.max_tilt must be below pi/2 rad, got {self.max_tilt}")
        if not 1.0 < self.thrust_to_weight <= MAX_THRUST_TO_WEIGHT:
            raise ConfigError(
                f"Limits.thrust_to_weight must exceed 1 to hover and be at most {MAX_THRUST_TO_WEIGHT:g}, "
                f"got {self.thrust_to_weight}"
            )
        if self.min_tilt_cos > 1.0:
            raise ConfigError(f"Limits.min_tilt_cos must be in (0, 1], got {self.min_tilt_cos}")

    def max_thrust(self, params: QuadParams) -> float:
        return self.thrust_to_weight * params.hover_thrust

    def as_array(self, params: QuadParams) -> NDArray[np.float64]:
        """``[u1_max, max_tilt, max_torque_xy, max_torque_z, min_tilt_cos]`` for the kernels."""
        return np.array(
            [self.max_thrust(params), self.max_tilt, self.max_torque_xy, self.max_torque_z, self.min_tilt_cos],
            dtype=np.float64,
        )


def pd_law(x, y, z, vx, vy, vz, phi, theta, psi, phid, thetad, psid, xd, yd, zd, vxd, vyd, vzd, psi_d, k, lim, m, g):
    """Eqs. 7-16 (corrected), elementwise. ``k``: gains in GAIN_NAMES order; ``lim``: Limits.as_array.

    Returns ``(u1, u2, u3, u4)``, saturated.
    """
    spsi, cpsi = sincos(psi)
    # Eqs. 13-16: earth frame -> yaw frame. Correction 3: eqs. 14 and 16 need the minus sign.
    ex_b = (xd - x) * cpsi + (yd - y) * spsi
    ey_b = -(xd - x) * spsi + (yd - y) * cpsi
    evx_b = (vxd - vx) * cpsi + (vyd - vy) * spsi
    evy_b = -(vxd - vx) * spsi + (vyd - vy) * cpsi
    theta_d = np.minimum(np.maximum(k[0] * ex_b + k[1] * evx_b, -lim[1]), lim[1])  # eq. 12, as printed
    phi_d = np.minimum(np.maximum(-(k[2] * ey_b + k[3] * evy_b), -lim[1]), lim[1])  # eq. 11, correction 2: minus
    # Eq. 7, correction 1: u1 = m (g + kpz ez + kdz ezd) / (c(phi) c(theta)).
    tilt = np.maximum(sincos(phi)[1] * sincos(theta)[1], lim[4])
    u1 = np.minimum(np.maximum(m * (g + k[4] * (zd - z) + k[5] * (vzd - vz)) / tilt, 0.0), lim[0])
    u2 = np.minimum(np.maximum(k[6] * (phi_d - phi) - k[7] * phid, -lim[2]), lim[2])  # eq. 8, phi_dot_d = 0
    u3 = np.minimum(np.maximum(k[8] * (theta_d - theta) - k[9] * thetad, -lim[2]), lim[2])  # eq. 9
    e_psi = psi_d - psi
    e_psi = e_psi - 2.0 * np.pi * np.floor(e_psi / (2.0 * np.pi) + 0.5)  # wrap to [-pi, pi)
    u4 = np.minimum(np.maximum(k[10] * e_psi - k[11] * psid, -lim[3]), lim[3])  # eq. 10
    return u1, u2, u3, u4


def pd_control(
    state: ArrayLike,
    setpoint: ArrayLike,
    gains: Gains = Gains(),
    limits: Limits = Limits(),
    params: QuadParams = QuadParams(),
) -> NDArray[np.float64]:
    """Inputs ``u1..u4`` (..., 4) that the cascade commands for ``state`` (..., 12).

    ``setpoint`` (..., 3), (..., 6) or (..., 7): desired position (m), optionally desired velocity
    (m/s) and yaw (rad), earth frame; omitted parts are zero.
    """
    s = np.asarray(state, dtype=np.float64)
    sp = np.asarray(setpoint, dtype=np.float64)
    if s.shape[-1:] != (STATE_DIM,):
        raise ValueError(f"state must have shape (..., {STATE_DIM}), got {s.shape}")
    if sp.shape[-1] not in (3, 6, SETPOINT_DIM):
        raise ValueError(f"setpoint must have shape (..., 3), (..., 6) or (..., 7), got {sp.shape}")
    full = np.zeros(sp.shape[:-1] + (SETPOINT_DIM,))
    full[..., : sp.shape[-1]] = sp
    columns = [s[..., i] for i in range(STATE_DIM)] + [full[..., i] for i in range(SETPOINT_DIM)]
    u = pd_law(*columns, gains.as_array(), limits.as_array(params), params.mass, params.g)  # type: ignore[call-arg]
    return np.stack(np.broadcast_arrays(*u), axis=-1)
