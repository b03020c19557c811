"""Checks at the boundary: config fields, actions, seeds and generated layouts.

Pure functions on numbers and arrays (numpy only, so that every module may use them). Each raises
one of the error types below with a message that names the input, the value and what is valid.
``docs/reliability.md`` lists what is checked where.

Numbers: a Python or numpy real scalar (``int``, ``float``, ``np.integer``, ``np.floating``) is
accepted wherever a number is; ``bool`` is not a number here, nor is a complex value or a string.
A float32 or float16 scalar is read as its shortest decimal (``np.float32(0.02)`` is 0.02).
Integers (counts, seeds) must be ``int`` or ``np.integer``: ``3.0`` is refused.
"""

from __future__ import annotations

import cmath
import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

# Caps that keep every table and scratch array of an episode small and every value finite. An
# episode's leader table holds (max_steps + 1) x 4 floats: 10^6 steps are 32 MB.
MAX_EPISODE_STEPS = 1_000_000
MAX_SUBSTEPS = 10_000  # physics steps per agent step
MAX_AGENTS = 10_000  # per environment (a swarm); with the neighbour search by cell list (kernels.sense)
MAX_OBSERVED = 1_000  # neighbour or obstacle slots of an observation
MAX_OBSTACLES = 100_000
MAX_ENV_AGENTS = 10_000_000  # environments x agents of one batched core
MAX_MAGNITUDE = 1e6  # any length (m), time (s), weight, gain or physical constant
MAX_SIM_DT = 1.0  # s
MAX_THRUST_TO_WEIGHT = 100.0
# The dynamics criteria of check_dynamics (see docs/reliability.md).
MAX_ATTITUDE_KICK = 0.5  # rad: attitude change in one physics step under the saturated torque, from rest
MAX_LEAD_TIME = 1e4  # s: kd_x / kp_x, how far ahead of the slot the guidance aims


class InputError(ValueError):
    """An input to formation_env is invalid. The message names it, its value and what is valid."""


class ConfigError(InputError):
    """A configuration field has an invalid value, or fields are inconsistent."""


class ConfigTypeError(ConfigError, TypeError):
    """A configuration field has the wrong type (e.g. ``reward=[]``, ``num_agents=3.0``)."""


class ActionError(InputError):
    """Actions with a wrong shape or a NaN or infinite value; ``env_index`` and ``agent`` (when
    known) say where."""

    def __init__(self, message: str, env_index: int | None = None, agent: int | None = None):
        super().__init__(message)
        self.env_index = env_index
        self.agent = agent


class ActionTypeError(ActionError, TypeError):
    """Actions that are not real numbers (strings, complex, bool, objects)."""


class SeedError(InputError):
    """A reset seed that is negative."""


class SeedTypeError(SeedError, TypeError):
    """A reset seed that is not an integer (or None)."""


class ResetNeeded(RuntimeError):
    """``step`` before the first ``reset``, or past the end of an episode without a reset."""


# --------------------------------------------------------------------- scalars
def short(v: Any, limit: int = 120) -> str:
    """``repr(v)`` cut to ``limit`` characters, for messages about large values."""
    r = repr(v)
    return r if len(r) <= limit else r[: limit - 5] + " ...]"


def is_real(v: Any) -> bool:
    """A real scalar: int, float or a numpy integer or floating scalar; not bool."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _interval(low, high, low_open, high_open) -> str:
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f"{'<' if high_open else '<='} {high:g}"
    return ""


def number(
    name: str,
    v: Any,
    low: float | None = None,
    high: float | None = MAX_MAGNITUDE,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``v`` as a float, if it is a finite real number within the bounds; else ConfigError."""
    what = f"a finite number {_interval(low, high, low_open, high_open)}".rstrip()
    if not is_real(v):
        raise ConfigTypeError(f"{name} must be {what}, got {short(v)} of type {type(v).__name__}")
    # A float32 or float16 scalar is read as its shortest decimal: np.float32(0.02) is 0.02.
    f = float(str(v)) if isinstance(v, np.floating) and v.dtype.itemsize < 8 else float(v)
    if (
        not np.isfinite(f)
        or (low is not None and (f <= low if low_open else f < low))
        or (high is not None and (f >= high if high_open else f > high))
    ):
        raise ConfigError(f"{name} must be {what}, got {short(v)}")
    return f


def whole_multiple(name: str, value: float, of_name: str, of: float, valid: str = "") -> int:
    """How many times ``of`` (s) fits in ``value`` (s), which must be a whole multiple of it, at
    least one (``valid``: what to say is valid instead, appended to the error)."""
    ratio = value / of
    if abs(ratio - round(ratio)) > 1e-9 * max(ratio, 1) or round(ratio) < 1:
        raise ConfigError(
            f"{name} ({value} s) must be a whole multiple of {of_name} ({of} s); it is {ratio:.6g} times it"
            + (f"; valid: {valid}" if valid else "")
        )
    return int(round(ratio))


def positive(name: str, v: Any, high: float | None = MAX_MAGNITUDE) -> float:
    return number(name, v, 0.0, high, low_open=True)


def non_negative(name: str, v: Any, high: float | None = MAX_MAGNITUDE) -> float:
    return number(name, v, 0.0, high)


def integer(name: str, v: Any, low: int | None = None, high: int | None = None, what: str = "") -> int:
    """``v`` as an int, if it is an ``int`` or ``np.integer`` (not bool) within the bounds."""
    what = what or f"an integer {_interval(low, high, False, False)}".rstrip()
    if not isinstance(v, (int, np.integer)) or isinstance(v, (bool, np.bool_)):
        raise ConfigTypeError(f"{name} must be {what}, got {short(v)} of type {type(v).__name__}")
    i = int(v)
    if (low is not None and i < low) or (high is not None and i > high):
        raise ConfigError(f"{name} must be {what}, got {short(v)}")
    return i


def flag(name: str, v: Any) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise ConfigTypeError(f"{name} must be True or False, got {short(v)} of type {type(v).__name__}")
    return bool(v)


def choice(name: str, v: Any, valid: Sequence[str]) -> str:
    if not isinstance(v, str) or v not in valid:
        raise ConfigError(f"unknown {name} {short(v)}; valid: {valid!r}")
    return v


def pair(
    name: str, v: Any, low: float | None = None, low_open: bool = False, ordered: bool = False, what: str = ""
) -> tuple[float, float]:
    """Two finite numbers (a tuple, list or array of length 2); ``ordered``: first below second."""
    desc = what or "two finite numbers"
    if isinstance(v, (str, bytes)) or not isinstance(v, (Sequence, np.ndarray)) or len(v) != 2:
        raise ConfigTypeError(f"{name} must be {desc}, got {short(v)}")
    out = tuple(number(f"{name}[{k}]", x, low, low_open=low_open) for k, x in enumerate(v))
    if ordered and not out[0] < out[1]:
        raise ConfigError(f"{name} must be {desc}, got {short(v)} (low is not below high)")
    return out  # type: ignore[return-value]


def real_array(name: str, v: Any, columns: int, rows: int | None = None, what: str = "") -> NDArray[np.float64]:
    """``v`` as a finite float array of shape (rows, columns) (``rows=None``: any count).

    Nested sequences of real numbers or real arrays only: no regrouping of a flat or ragged list,
    no strings, bools or complex values.
    """
    desc = what or f"a finite ({'M' if rows is None else rows}, {columns}) array"
    if isinstance(v, (str, bytes)):
        raise ConfigTypeError(f"{name} must be {desc}, got {short(v)}")
    try:
        a = np.asarray(v)
    except (TypeError, ValueError):  # ragged rows
        raise ConfigError(f"{name} must be {desc}, got rows of different lengths: {short(v)}") from None
    if a.size == 0 and rows is None:
        return np.zeros((0, columns))
    if a.dtype.kind not in "iuf":
        raise ConfigTypeError(f"{name} must be {desc} of real numbers, got {short(v)} (dtype {a.dtype})")
    if a.ndim != 2 or a.shape[1] != columns or (rows is not None and a.shape[0] != rows):
        raise ConfigError(f"{name} must be {desc}, got shape {a.shape}: {short(v)}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)) or np.abs(a).max() > MAX_MAGNITUDE:
        raise ConfigError(f"{name} must be {desc} of finite values within +-{MAX_MAGNITUDE:g}, got {short(v)}")
    return a


# ---------------------------------------------------------------- dynamics
def rk4_amplification(z: complex) -> float:
    """|R(z)| of classical RK4, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24: one step of y' = lam y
    multiplies y by R(lam dt)."""
    if not abs(z) < 1e3:  # far outside the stability region (|z| < 2.83); z^4 could overflow
        return math.inf
    return abs(1 + z + z * z / 2 + z**3 / 6 + z**4 / 24)


def rk3_amplification(z: complex) -> float:
    """|R(z)| of Kutta's third-order method (the rotor-level airframes' integrator),
    R(z) = 1 + z + z^2/2 + z^3/6: one step of y' = lam y multiplies y by R(lam dt). Its
    stability region meets the negative real axis at -2.5127."""
    if not abs(z) < 1e3:  # far outside the stability region; z^3 could overflow
        return math.inf
    return abs(1 + z + z * z / 2 + z**3 / 6)


def pd_poles(kp: float, kd: float, scale: float) -> tuple[complex, complex]:
    """Roots of ``s^2 + scale kd s + scale kp``: the closed-loop poles of a PD loop on a double
    integrator of gain ``scale`` (1/inertia, or g for the position loops)."""
    b, c = scale * kd, scale * kp  # Python floats: an overflow is inf, then the poles are not finite
    root = cmath.sqrt(complex(b * b - 4 * c))
    return (-b + root) / 2, (-b - root) / 2


def zoh_pd_radius(kp: float, kd: float, scale: float, period: float) -> float:
    """Spectral radius of a PD loop on a double integrator of gain ``scale``, the controller
    evaluated every ``period`` s and held in between (zero-order hold): one period maps
    ``(x, v)`` by ``[[1 - a T^2/2, T - b T^2/2], [-a T, 1 - b T]]``, ``a = scale kp``, ``b = scale kd``.
    The loop is stable when the radius is at most 1."""
    a, b, t = scale * kp, scale * kd, period
    if not (math.isfinite(a) and math.isfinite(b)) or max(abs(a), abs(b)) * t > 1e6:
        return math.inf
    m11, m12, m21, m22 = 1.0 - a * t * t / 2.0, t - b * t * t / 2.0, -a * t, 1.0 - b * t
    tr, det = m11 + m22, m11 * m22 - m12 * m21
    root = cmath.sqrt(complex(tr * tr / 4.0 - det))
    return max(abs(tr / 2.0 + root), abs(tr / 2.0 - root))


def check_dynamics(
    mass: float,
    inertia: tuple[float, float, float],
    g: float,
    gains: dict[str, float],
    max_torque_xy: float,
    max_torque_z: float,
    sim_dt: float,
    control_dt: float | None = None,
) -> None:
    """Raise ConfigError if the physics step cannot stay finite (docs/reliability.md, "Dynamics").

    1. Every PD loop, linearised at hover as in :func:`formation_env.control.pole_placement_gains`
       (altitude ``s^2 + kd_z s + kp_z``; roll, pitch and yaw ``s^2 + kd/I s + kp/I``; x and y,
       with a fast attitude loop, ``s^2 + g kd s + g kp``), is stable as it is evaluated. With
       ``control_dt`` None (the paper's continuous cascade, evaluated at every RK4 stage, so the
       discrete loop is RK4 applied to the linear closed loop): ``|R(lam sim_dt)| <= 1`` for both
       poles. With ``control_dt`` (a rotor-level airframe's discrete cascade, held in between):
       the loop's zero-order-hold map over ``control_dt`` has spectral radius at most 1
       (:func:`zoh_pd_radius`).
    2. The saturated torque turns a quadrotor at rest by at most MAX_ATTITUDE_KICK rad in one
       physics step, or one controller period where it is held longer:
       ``max_torque / (2 I) dt^2`` (this bounds thrust_torque actions, which bypass the gains,
       and makes the inertias' physical floor relative to the torques).
    3. ``kd_x / kp_x`` and ``kd_y / kp_y`` (the lag the guidance leads by) are at most MAX_LEAD_TIME s
       when kp > 0: below that, a position loop does nothing within any episode.
    """
    ixx, iyy, izz = inertia
    loops = (("z", 1.0), ("x", g), ("y", g), ("phi", 1.0 / ixx), ("theta", 1.0 / iyy), ("psi", 1.0 / izz))
    for axis, scale in loops:
        kp, kd = gains[f"kp_{axis}"], gains[f"kd_{axis}"]
        if control_dt is not None:
            radius = zoh_pd_radius(kp, kd, scale, control_dt)
            if not radius <= 1.0 + 1e-12:
                raise ConfigError(
                    f"gains kp_{axis}={kp:g}, kd_{axis}={kd:g} (with the quad's inertia and g) make the {axis} loop "
                    f"diverge with the cascade evaluated every control_dt={control_dt:g} s (held in between: "
                    f"growth {radius:.4g} per period > 1); valid: lower gains or a shorter control_dt"
                )
            continue
        for lam in pd_poles(kp, kd, scale):
            amp = rk4_amplification(lam * sim_dt) if cmath.isfinite(lam) else math.inf
            if not amp <= 1.0 + 1e-12:
                raise ConfigError(
                    f"gains kp_{axis}={kp:g}, kd_{axis}={kd:g} (with the quad's inertia and g) make the {axis} loop "
                    f"diverge at sim_dt={sim_dt:g} s "
                    f"(closed-loop pole {complex(lam):.4g}/s, RK4 amplification {amp:.4g} per step > 1); valid: "
                    f"gains whose poles lam satisfy |R(lam sim_dt)| <= 1 (lower the gains or sim_dt)"
                )
    # A held command turns the quadrotor for a whole period (control_dt, a multiple of sim_dt).
    hold, hold_name = (sim_dt, "sim_dt") if control_dt is None else (control_dt, "control_dt")
    for name, torque, inert in (("ixx", max_torque_xy, ixx), ("iyy", max_torque_xy, iyy), ("izz", max_torque_z, izz)):
        kick = torque / (2.0 * inert) * hold**2
        if not kick <= MAX_ATTITUDE_KICK:
            raise ConfigError(
                f"quad.{name}={inert:g} kg m^2 is too small for the torque limit (limits) {torque:g} N m at "
                f"{hold_name}={hold:g} s: "
                f"the saturated torque turns the quadrotor {kick:.3g} rad in one step; valid: "
                f"torque / (2 {name}) {hold_name}^2 <= {MAX_ATTITUDE_KICK} rad"
            )
    for axis in ("x", "y"):
        kp, kd = gains[f"kp_{axis}"], gains[f"kd_{axis}"]
        if kp > 0 and not kd / kp <= MAX_LEAD_TIME:
            raise ConfigError(
                f"gains kp_{axis}={kp:g}, kd_{axis}={kd:g}: the {axis} loop lags by kd/kp = {kd / kp:.3g} s; "
                f"valid: kp_{axis} = 0 or kd_{axis} / kp_{axis} <= {MAX_LEAD_TIME:g} s"
            )


def check_rotor_step(
    motor_tau: float, speed_loop_tau: float, drag_over_mass: float, sim_dt: float, control_dt: float
) -> None:
    """Raise ConfigError if the rotor loop's RK3 at ``sim_dt`` amplifies a rotor-level airframe's
    fastest real poles, the motor's ``-1/motor_tau`` and the drag's ``-drag/mass`` (stable while
    ``sim_dt / tau <= 2.51``, the real-axis bound of RK3's stability region), or if the
    cascade's rotor-speed loop, evaluated every ``control_dt`` and held in between, grows: one
    period multiplies a rotor's error by ``1 - (motor_tau_nominal / speed_loop_tau)
    (1 - exp(-control_dt / motor_tau))``, which must stay within [-1, 1]. ``motor_tau`` is the
    fastest motor flown and ``speed_loop_tau`` the loop's time constant scaled alike (the
    loop's gain is the nominal ``motor_tau / speed_loop_tau``)."""
    drag_tau = 1.0 / drag_over_mass if drag_over_mass > 0 else math.inf
    for name, tau in (("rotors.motor_tau", motor_tau), ("quad.mass / rotors.drag", drag_tau)):
        amp = rk3_amplification(complex(-sim_dt / tau))
        if not amp <= 1.0 + 1e-12:
            raise ConfigError(
                f"sim_dt={sim_dt:g} s is too long for {name}={tau:g} s: the rotor loop's RK3 amplifies the "
                f"rotor's pole -1/{tau:g} by {amp:.4g} per step; valid: sim_dt <= 2.51 {name}"
            )
    factor = 1.0 - (motor_tau / speed_loop_tau) * (1.0 - math.exp(-control_dt / motor_tau))
    if not abs(factor) <= 1.0 + 1e-12:
        raise ConfigError(
            f"control_dt={control_dt:g} s is too long for rotors.speed_loop_tau={speed_loop_tau:g} s with "
            f"rotors.motor_tau={motor_tau:g} s: the rotor-speed loop, held over control_dt, multiplies a rotor's "
            f"error by {factor:.4g} a period; valid: control_dt with |1 - (motor_tau / speed_loop_tau) "
            "(1 - exp(-control_dt / motor_tau))| <= 1 (a shorter control_dt or a slower speed loop)"
        )


# ------------------------------------------------------------------ layouts
def check_layout(
    obstacles: Any, capacity: int, starts: NDArray, destinations: NDArray | None, quad_radius: float, where: str
) -> NDArray[np.float64]:
    """A generated obstacle layout as a finite (M, 3) array, ``M <= capacity``, radii > 0, none
    touching a start position or a destination slot, both (N, 2) (surface closer than
    ``quad_radius``). ``where`` names the scenario, environment and seed for the message.

    The checks one by one, the first that fails named in the error. A reset first runs them all
    in one compiled pass (:func:`formation_env.kernels.layouts.layout_clear`) and comes here only
    for a layout that does not pass it."""
    try:
        obs = real_array("obstacles", obstacles, 3, what="an (M, 3) array of (x, y, radius) rows")
    except ConfigError as e:
        raise type(e)(f"the obstacle generator of {where} made an invalid layout: {e}") from None
    if len(obs) > capacity:
        raise ConfigError(
            f"the obstacle generator of {where} made {len(obs)} obstacles, more than max_obstacles={capacity}"
        )
    if np.any(obs[:, 2] <= 0):
        j = int(np.flatnonzero(obs[:, 2] <= 0)[0])
        raise ConfigError(
            f"the obstacle generator of {where} made obstacle {j} {tuple(obs[j].tolist())} with a "
            f"radius <= 0; valid: radius > 0"
        )
    for label, points in (("start position", starts), ("destination slot", destinations)):
        if points is None or not len(obs):
            continue
        clear = np.linalg.norm(points[:, None, :] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
        bad = np.argwhere(clear < quad_radius)
        if len(bad):
            i, j = bad[0]
            raise ConfigError(
                f"the obstacle generator of {where} made obstacle {j} {tuple(obs[j].tolist())} on the "
                f"{label} of quad_{i} {tuple(np.round(points[i], 6).tolist())}; valid: surfaces at "
                f"least quad_radius={quad_radius:g} m from every start position and destination slot"
            )
    return obs


# ------------------------------------------------------------------- seeds
def seed(v: Any, name: str = "seed") -> int | None:
    """A reset seed as Gymnasium takes it: None, or a non-negative ``int`` / ``np.integer``."""
    if v is None:
        return None
    if not isinstance(v, (int, np.integer)) or isinstance(v, (bool, np.bool_)):
        raise SeedTypeError(f"{name} must be None or a non-negative integer, got {short(v)} of type {type(v).__name__}")
    if v < 0:
        raise SeedError(f"{name} must be None or a non-negative integer, got {short(v)}")
    return int(v)


# ----------------------------------------------------------------- actions
def action_array(actions: Any, shape: tuple[int, ...], name: str = "actions") -> NDArray[np.float64]:
    """``actions`` as a C-contiguous float64 array of ``shape``: real numbers only (int or float dtypes; not
    bool, complex, strings or objects). Finiteness is checked by :func:`step_actions`."""
    if isinstance(actions, (str, bytes)):
        raise ActionTypeError(f"{name} must be a numeric array of shape {shape}, got {short(actions)}")
    try:
        a = np.asarray(actions)
    except (TypeError, ValueError):
        raise ActionTypeError(f"{name} must be a numeric array of shape {shape}, got {short(actions)}") from None
    if a.dtype.kind not in "iuf":
        raise ActionTypeError(
            f"{name} must be a numeric array of shape {shape} of real numbers (int or float dtype), got dtype {a.dtype}"
        )
    if a.shape != shape:
        raise ActionError(f"{name} must have shape {shape}, got {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float64)


def finite_actions(a: NDArray[np.float64]) -> None:
    """Raise ActionError naming the environment and the agent of the first NaN or infinite action (B, N, A)."""
    if not np.isfinite(a).all():
        e, i = (int(k) for k in np.argwhere(~np.isfinite(a).all(axis=-1))[0])
        raise ActionError(
            f"the action of quad_{i} in environment {e} contains NaN or infinite values: "
            f"{a[e, i].tolist()}; valid: finite numbers (clipped to [-1, 1])",
            env_index=e,
            agent=i,
        )


def step_actions(
    actions: Any, shape: tuple[int, int, int], rngs: list, steps: NDArray[np.int64], max_steps: int
) -> NDArray[np.float64]:
    """What :meth:`formation_env.core.FormationCore.step` checks before it moves anything: every
    environment was reset (its generator ``rngs[e]`` exists) and is within its episode
    (``steps < max_steps``), and the actions (B, N, A) are real, of ``shape`` and finite."""
    if None in rngs:
        never = [e for e, r in enumerate(rngs) if r is None]
        raise ResetNeeded(f"environment(s) {never[:10]} stepped before reset: call reset() first")
    if np.any(steps >= max_steps):
        over = np.flatnonzero(steps >= max_steps)[:10].tolist()
        raise ResetNeeded(
            f"environment(s) {over} reached the end of their episode ({max_steps} steps): "
            f"reset them before stepping again"
        )
    a = action_array(actions, shape)
    finite_actions(a)
    return a
