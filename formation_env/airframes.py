"""Airframes: the paper's idealised quadrotor (default) and a Crazyflie 2.x at rotor level.

The paper's model takes ``u1..u4`` (collective thrust, three torques) as they are commanded.
A rotor-level airframe adds what sits between a command and those inputs, and the air around it:

* four rotor speeds ``w1..w4`` (rad/s) in the state, each following its command through
  first-order motor dynamics ``dw/dt = (w_cmd - w) / motor_tau``, within ``[speed_min, speed_max]``;
* per-rotor thrust ``f(w) = thrust_lin w + thrust_quad w^2`` (N) and yaw torque ``torque_ratio f``;
* the X-configuration mixer (:func:`mixer`): rotors at ``(+-arm_offset, +-arm_offset)`` in the body
  frame (x forward, y left, z up): 1 front-right, 2 back-right, 3 back-left, 4 front-left,
  ``u1 = f1 + f2 + f3 + f4``, ``u2 = arm_offset (-f1 - f2 + f3 + f4)`` (roll, the sum of ``y_i f_i``),
  ``u3 = arm_offset (-f1 + f2 + f3 - f4)`` (pitch, the sum of ``-x_i f_i``),
  ``u4 = torque_ratio (-f1 + f2 - f3 + f4)``;
* linear body drag ``F = -R diag(drag_xy, drag_xy, drag_z) R^T (v - v_wind)`` (earth frame, ``R``
  body to earth, ``v_wind`` the wind at the quadrotor).

``u1..u4`` from the mixer go into the paper's rigid-body equations
(:func:`formation_env.dynamics.accelerations`, eqs. 1-6) unchanged; the drag acceleration
``F / m`` is added to eqs. 1-3. The rigid body is written once.

Crazyflie 2.x parameters (:data:`CRAZYFLIE`, :data:`CRAZYFLIE_QUAD`): copied from drone-models
(utiasDSL/drone-models, ``drone_models/data/params.toml``, section ``[cf2x_L250]``: a Crazyflie
2.x with the L250 propellers), the parameter set Crazyflow's first-principles simulation flies.
Why this source: it is one identified set for one vehicle (mass, thrust curve, motor dynamics,
drag, thrust limits, all from the same flights), and it makes the speed comparison with Crazyflow
(issue 13, part 7) a comparison of the same vehicle. Units converted from rpm to rad/s
(``rpm = w 60 / (2 pi)``); the file's inertia is marked "TODO" there (a placeholder of its
authors), so it is the least certain number here. ``motor_tau = 1 / rotor_dyn_coef_simple``
(the file's first-order rotor-speed coefficient, 6.8867 1/s). The rotor speed limits are the
speeds of the file's per-motor thrust limits (``thrust_min``, ``thrust_max``).

The elementwise functions (:func:`mixer`, :func:`rotor_command`, :func:`drag_acceleration`) use
arithmetic and ``sqrt`` only: compiled, they inline into the integrator
(:mod:`formation_env.kernels.integrate`) and give the bits the numpy evaluation gives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from formation_env.control import Gains, Limits, pole_placement_gains
from formation_env.dynamics import QuadParams
from formation_env.validation import ConfigError, number, positive

AIRFRAMES = ("paper", "crazyflie")
ROTORS = 4

_RPM = 60.0 / (2.0 * math.pi)  # rpm per rad/s

# drone-models, drone_models/data/params.toml, [cf2x_L250] (copied numbers, converted to SI):
_CF_MASS = 0.0319  # kg, "mass"
_CF_L = 0.03253  # m, "L": each rotor's offset along body x and y (arm 0.046 m at 45 deg)
_CF_J = (16.8e-6, 16.8e-6, 29.8e-6)  # kg m^2, "J" (diagonal; marked TODO in the file)
_CF_RPM2THRUST = (-5.382196214637237e-7, 2.4582929831265485e-10)  # N/rpm, N/rpm^2, "rpm2thrust"[1:]
_CF_THRUST2TORQUE = 0.007350862856566459  # N m per N, "thrust2torque"
_CF_ROTOR_DYN = 6.886705423469015  # 1/s, "rotor_dyn_coef_simple"
_CF_DRAG = (0.01471782, 0.01277641)  # N s/m, -"drag_matrix" diagonal (xy, z), body frame
_CF_THRUST_LIMITS = (0.012817578393224994, 0.12)  # N per motor, "thrust_min", "thrust_max"


def _speed_of_thrust(f: float, lin: float, quad: float) -> float:
    """The rotor speed (rad/s) whose thrust ``lin w + quad w^2`` is ``f`` (the larger root)."""
    return (-lin + math.sqrt(lin * lin + 4.0 * quad * f)) / (2.0 * quad)


_CF_LIN, _CF_QUAD = _CF_RPM2THRUST[0] * _RPM, _CF_RPM2THRUST[1] * _RPM**2


@dataclass(frozen=True)
class RotorParams:
    """A rotor-level airframe beyond the rigid body (which :class:`QuadParams` holds). Defaults:
    the Crazyflie 2.x of drone-models ``[cf2x_L250]`` (see the module docstring)."""

    arm_offset: float = _CF_L  # m, rotor offset along body x and y
    thrust_lin: float = _CF_LIN  # N/(rad/s)
    thrust_quad: float = _CF_QUAD  # N/(rad/s)^2
    torque_ratio: float = _CF_THRUST2TORQUE  # m: yaw torque per N of thrust
    motor_tau: float = 1.0 / _CF_ROTOR_DYN  # s, first-order rotor-speed time constant
    speed_min: float = _speed_of_thrust(_CF_THRUST_LIMITS[0], _CF_LIN, _CF_QUAD)  # rad/s
    speed_max: float = _speed_of_thrust(_CF_THRUST_LIMITS[1], _CF_LIN, _CF_QUAD)  # rad/s
    drag_xy: float = _CF_DRAG[0]  # N s/m, body x and y
    drag_z: float = _CF_DRAG[1]  # N s/m, body z
    # The cascade's rotor-speed loop (a controller setting, kept with the rotors the kernel drives):
    # the PD cascade leads its rotor commands by the measured rotor speeds,
    # w_cmd = clip(w + (motor_tau / speed_loop_tau) (w_des - w)), so that an unsaturated rotor
    # follows w_des with time constant speed_loop_tau; equal to motor_tau: no lead.
    speed_loop_tau: float = 0.03  # s

    def __post_init__(self) -> None:
        for f in fields(self):
            name = f"rotors.{f.name}"
            v = getattr(self, f.name)
            v = number(name, v) if f.name in ("thrust_lin", "drag_xy", "drag_z") else positive(name, v)
            object.__setattr__(self, f.name, v)
        if self.speed_loop_tau > self.motor_tau:
            raise ConfigError(
                f"rotors.speed_loop_tau ({self.speed_loop_tau:g} s) must be at most rotors.motor_tau "
                f"({self.motor_tau:g} s): the rotor-speed loop may lead the motor, not slow it"
            )
        for name in ("drag_xy", "drag_z"):
            if getattr(self, name) < 0:
                raise ConfigError(f"rotors.{name} must be >= 0 N s/m, got {getattr(self, name)}")
        if not self.speed_min < self.speed_max:
            raise ConfigError(
                f"rotors.speed_min ({self.speed_min:g} rad/s) must be below rotors.speed_max ({self.speed_max:g} rad/s)"
            )
        if self.thrust(self.speed_min) <= 0 or self.thrust_lin + 2 * self.thrust_quad * self.speed_min <= 0:
            raise ConfigError(
                f"rotors: thrust {self.thrust_lin:g} w + {self.thrust_quad:g} w^2 must be positive and rising "
                f"from speed_min={self.speed_min:g} rad/s; valid: coefficients and speed_min with f(speed_min) > 0 "
                "and f'(speed_min) > 0"
            )

    def thrust(self, w: float) -> float:
        """Thrust (N) of one rotor at speed ``w`` (rad/s)."""
        return self.thrust_lin * w + self.thrust_quad * w * w

    def speed_of(self, f: float) -> float:
        """Rotor speed (rad/s) that makes thrust ``f`` (N)."""
        return _speed_of_thrust(f, self.thrust_lin, self.thrust_quad)

    def hover_speed(self, quad: QuadParams) -> float:
        """The rotor speed at which four rotors hold ``m g``."""
        return self.speed_of(quad.hover_thrust / ROTORS)

    @property
    def speed_mid_half(self) -> tuple[float, float]:
        """The middle and the half-width of ``[speed_min, speed_max]`` (rad/s): a speed scaled to
        [-1, 1] is ``(w - mid) / half`` (the ``rotor_speed`` action, the observed rotor speeds)."""
        return 0.5 * (self.speed_max + self.speed_min), 0.5 * (self.speed_max - self.speed_min)

    def as_array(self) -> NDArray[np.float64]:
        """``[arm_offset, thrust_lin, thrust_quad, torque_ratio, motor_tau, speed_min, speed_max,
        drag_xy, drag_z, motor_tau / speed_loop_tau]`` for the kernels (ROTOR_* indices)."""
        return np.array(
            [
                self.arm_offset,
                self.thrust_lin,
                self.thrust_quad,
                self.torque_ratio,
                self.motor_tau,
                self.speed_min,
                self.speed_max,
                self.drag_xy,
                self.drag_z,
                self.motor_tau / self.speed_loop_tau,
            ],
            dtype=np.float64,
        )


CRAZYFLIE = RotorParams()
CRAZYFLIE_QUAD = QuadParams(mass=_CF_MASS, ixx=_CF_J[0], iyy=_CF_J[1], izz=_CF_J[2], g=9.81)


def crazyflie_limits(quad: QuadParams = CRAZYFLIE_QUAD, rotors: RotorParams = CRAZYFLIE) -> Limits:
    """What the Crazyflie can do: all four rotors at ``speed_max`` (thrust-to-weight 1.53 with the
    defaults); a torque of two rotors at full thrust and two at hover thrust; 30 deg tilt."""
    f_max, f_hover = rotors.thrust(rotors.speed_max), quad.hover_thrust / ROTORS
    spare = max(f_max - f_hover, 1e-12)
    return Limits(
        max_tilt=float(np.deg2rad(30.0)),
        thrust_to_weight=ROTORS * f_max / quad.hover_thrust,
        max_torque_xy=2.0 * rotors.arm_offset * spare,
        max_torque_z=2.0 * rotors.torque_ratio * spare,
        min_tilt_cos=0.5,
    )


# The cascade retuned for the Crazyflie (docs/control.md, "Crazyflie"). Behind a first-order rotor
# of time constant T (the rotor-speed loop's speed_loop_tau), a PD attitude loop is third order,
# ``T s^3 + s^2 + (kd/I) s + kp/I``; its poles are placed at ``(s + r w)(s^2 + 2 zeta w s + w^2)``,
# which fixes ``w = 1 / (T (r + 2 zeta))`` (the s^2 coefficient is 1/T), ``kd/I = T (1 + 2 zeta r) w^2``
# and ``kp/I = T r w^3``; yaw the same. Altitude keeps the paper's placement (3 rad/s, damping 0.9):
# the attitude loop's stiffness there (kp_z = T r w^3 = 68 1/s^2) overshoots a descent by 0.4 m, since
# the rotors brake with at most 0.53 g (thrust-to-weight 1.53). Position: pole placement on ``xdd = g theta`` at ``w / xy_ratio``, damping
# ``zeta_xy``. The values below gave the shortest 2% settling of a 1 m x step over a grid of the
# four (zeta, r, zeta_xy, xy_ratio) on the linearised chain (docs/control.md).
CF_ZETA, CF_POLE_RATIO, CF_ZETA_XY, CF_XY_RATIO = 0.6, 2.0, 0.9, 4.0


def crazyflie_gains(
    quad: QuadParams = CRAZYFLIE_QUAD,
    rotors: RotorParams = CRAZYFLIE,
    zeta: float = CF_ZETA,
    pole_ratio: float = CF_POLE_RATIO,
    zeta_xy: float = CF_ZETA_XY,
    xy_ratio: float = CF_XY_RATIO,
) -> Gains:
    """PD gains for a rotor airframe whose rotors answer with ``rotors.speed_loop_tau`` (above)."""
    t = rotors.speed_loop_tau
    w = 1.0 / (t * (pole_ratio + 2.0 * zeta))
    kd_i = t * (1.0 + 2.0 * zeta * pole_ratio) * w * w
    kp_i = t * pole_ratio * w**3
    base = pole_placement_gains(quad, wn_xy=w / xy_ratio, zeta=zeta_xy)
    return Gains(
        kp_x=base.kp_x,
        kd_x=base.kd_x,
        kp_y=base.kp_y,
        kd_y=base.kd_y,
        kp_z=base.kp_z,
        kd_z=base.kd_z,
        kp_phi=quad.ixx * kp_i,
        kd_phi=quad.ixx * kd_i,
        kp_theta=quad.iyy * kp_i,
        kd_theta=quad.iyy * kd_i,
        kp_psi=quad.izz * kp_i,
        kd_psi=quad.izz * kd_i,
    )


CRAZYFLIE_LIMITS = crazyflie_limits()
CRAZYFLIE_GAINS = crazyflie_gains()


# ------------------------------------------------------------- elementwise model (numpy and compiled)
def mixer(w1, w2, w3, w4, arm, lin, quad, ratio):
    """X-configuration mixer: rotor speeds (rad/s) -> ``(u1, u2, u3, u4)`` (N, N m)."""
    f1 = lin * w1 + quad * w1 * w1
    f2 = lin * w2 + quad * w2 * w2
    f3 = lin * w3 + quad * w3 * w3
    f4 = lin * w4 + quad * w4 * w4
    return (
        f1 + f2 + f3 + f4,
        arm * ((f3 + f4) - (f1 + f2)),
        arm * ((f2 + f3) - (f1 + f4)),
        ratio * ((f2 + f4) - (f1 + f3)),
    )


def speed_of_thrust(f, lin, quad, wmin, wmax):
    w = (np.sqrt(np.maximum(lin * lin + 4.0 * quad * f, 0.0)) - lin) / (2.0 * quad)
    return np.minimum(np.maximum(w, wmin), wmax)


def rotor_command(u1, u2, u3, u4, arm, lin, quad, ratio, wmin, wmax):
    """The inverse of :func:`mixer`: rotor speeds (rad/s) that make ``u1..u4``, each clipped to
    ``[wmin, wmax]`` (so the inputs they make are the nearest the rotors can)."""
    a = 0.25 * u1
    b = 0.25 * u2 / arm
    c = 0.25 * u3 / arm
    d = 0.25 * u4 / ratio
    return (
        speed_of_thrust(a - b - c - d, lin, quad, wmin, wmax),
        speed_of_thrust(a - b + c + d, lin, quad, wmin, wmax),
        speed_of_thrust(a + b + c - d, lin, quad, wmin, wmax),
        speed_of_thrust(a + b - c + d, lin, quad, wmin, wmax),
    )


def drag_acceleration(vx, vy, vz, wx, wy, wz, sphi, cphi, sth, cth, spsi, cpsi, dxy, dz, m):
    """Linear body drag ``-R diag(dxy, dxy, dz) R^T (v - v_wind) / m`` (earth frame, m/s^2), from
    the sines and cosines of the Euler angles. With equal x and y coefficients it is
    ``-(dxy r + (dz - dxy) (b . r) b) / m``, ``r`` the relative velocity and ``b`` the body z axis
    in the earth frame (the thrust direction of eqs. 1-3)."""
    rx, ry, rz = vx - wx, vy - wy, vz - wz
    bx = cphi * sth * cpsi + sphi * spsi
    by = cphi * sth * spsi - sphi * cpsi
    bz = cphi * cth
    k = (dz - dxy) * (bx * rx + by * ry + bz * rz)
    return -(dxy * rx + k * bx) / m, -(dxy * ry + k * by) / m, -(dxy * rz + k * bz) / m


# The physics step of the Crazyflie, chosen by the convergence test of docs/physics.md ("Crazyflie:
# the physics step"): halving it moves APF + PD trajectories by less than 1 cm.
CRAZYFLIE_SIM_DT = 0.01  # s
# The period of the Crazyflie's discrete cascade (docs/control.md, "Crazyflie"): its rotor commands
# are held for it, as a flight controller holds its motor outputs between loop iterations. 100 Hz,
# the rate of the Crazyflie firmware's position loop (its attitude loop runs at 500 Hz).
CRAZYFLIE_CONTROL_DT = 0.01  # s


# The paper's physics step (docs/paper_notes.md, "Integration": halving it moves APF + PD by less than 1 cm).
PAPER_SIM_DT = 0.02  # s


def airframe_defaults(name: str, rotors: RotorParams = CRAZYFLIE) -> dict:
    """What airframe ``name`` brings where the config leaves a vehicle field at None: ``quad``,
    ``sim_dt``, and ``gains`` and ``limits`` as functions of the (resolved) quad. The paper's are
    its own parameters, gains and limits whatever the quad; a rotor-level airframe's gains and
    limits are placed and sized for the quad flown (:func:`crazyflie_gains`)."""
    if name == "paper":
        return {
            "quad": QuadParams(),
            "gains": lambda quad: Gains(),
            "limits": lambda quad: Limits(),
            "sim_dt": PAPER_SIM_DT,
            "control_dt": None,
        }
    if name != "crazyflie":
        raise ValueError(f"airframe {name!r} has no defaults; valid: {list(AIRFRAMES)}")
    return {
        "quad": CRAZYFLIE_QUAD,
        "gains": lambda quad: crazyflie_gains(quad, rotors),
        "limits": lambda quad: crazyflie_limits(quad, rotors),
        "sim_dt": CRAZYFLIE_SIM_DT,
        "control_dt": CRAZYFLIE_CONTROL_DT,
    }
