"""Vehicle domain randomisation: per-episode factors of a rotor-level airframe's physical
parameters and of the wind's level (all off by default).

Each range is a ``(low, high)`` pair of factors of the nominal value (the config's ``quad``,
``rotors`` and ``wind``); at every reset an environment draws each factor whose range is not a
single point uniformly within it, from its own seeded generator (``FormationCore.rngs[e]``),
after the start perturbation, the obstacle layout and the wind's key; a range that is a single
point is applied as it is and draws nothing, so the default (every range ``(1, 1)``) draws
nothing and changes no bit.

Per quadrotor (a manufacturing and loading spread; every quadrotor of a formation its own):

* ``mass``: the mass ``m`` (and so the weight and the drag's ``F / m``);
* ``inertia``: the three principal moments of inertia, one factor for all three;
* ``motor_tau``: the rotor-speed time constant of all four motors;
* ``thrust``: the rotors' thrust curve ``thrust_lin w + thrust_quad w^2`` and, with it, their
  yaw torque (``torque_ratio`` times the thrust): one factor for both, as a change of air density
  or of propeller wear scales the thrust and the torque coefficients alike;
* ``drag``: both linear body-drag coefficients (``drag_xy``, ``drag_z``).

Per environment (the weather of an episode, shared by its formation):

* ``wind_mean``: the mean wind vector;
* ``wind_turbulence``: the Dryden turbulence's intensities (``w20``) and the gusts' amplitude.

The drawn values act in the physics only: the controller (the PD cascade, the inverse mixer
of the ``thrust_torque`` and ``position`` actions, the baselines) keeps the nominal values, so
the mismatch between the vehicle it was tuned for and the one it flies is what is randomised.
The rotors start each episode at the nominal hover speed (what the controller commands).

These parameters exist on the rotor-level airframes only (the paper's model has no motors, no
drag and no wind): a range that is not ``(1, 1)`` with ``airframe="paper"`` is refused.
"""

from __future__ import annotations

import ctypes
import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation_env import validation as V

# The per-quadrotor factors, in this order everywhere (the rows of RotorLevel.vehicle_factors).
VEHICLE_FACTORS = ("mass", "inertia", "motor_tau", "thrust", "drag")
# The per-environment factors of the wind.
WIND_FACTORS = ("wind_mean", "wind_turbulence")
MAX_FACTOR = 10.0


@dataclass(frozen=True)
class VehicleRandomisation:
    """Ranges ``(low, high)`` of the per-episode factors of the nominal values (see the module
    docstring); ``(1, 1)``: the nominal value, nothing drawn."""

    mass: tuple[float, float] = (1.0, 1.0)
    inertia: tuple[float, float] = (1.0, 1.0)
    motor_tau: tuple[float, float] = (1.0, 1.0)
    thrust: tuple[float, float] = (1.0, 1.0)
    drag: tuple[float, float] = (1.0, 1.0)
    wind_mean: tuple[float, float] = (1.0, 1.0)
    wind_turbulence: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        for name in VEHICLE_FACTORS + WIND_FACTORS:
            zero_ok = name in ("drag",) + WIND_FACTORS  # no drag, still air: meaningful; no mass is not
            what = f"a (low, high) pair of factors with {'0 <=' if zero_ok else '0 <'} low <= high <= {MAX_FACTOR:g}"
            key = f"VehicleRandomisation.{name}"
            lo, hi = V.pair(key, getattr(self, name), 0.0, low_open=not zero_ok, what=what)
            if not lo <= hi <= MAX_FACTOR:
                raise V.ConfigError(f"{key} must be {what}, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (lo, hi))

    @property
    def vehicle_on(self) -> bool:
        """Whether any per-quadrotor factor differs from 1."""
        return any(getattr(self, f) != (1.0, 1.0) for f in VEHICLE_FACTORS)

    @property
    def wind_on(self) -> bool:
        """Whether either wind factor differs from 1."""
        return any(getattr(self, f) != (1.0, 1.0) for f in WIND_FACTORS)

    @property
    def active(self) -> bool:
        return self.vehicle_on or self.wind_on

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def generator_pointers(rng: np.random.Generator) -> tuple[int, int, int, int]:
    """The address of ``rng``'s bit generator state and of its ``next_uint64``, ``next_double``
    and ``next_uint32`` functions (numpy's ctypes interface), by which
    :mod:`formation_env.kernels.draws` draws from it in compiled code; valid while ``rng`` lives."""
    iface = rng.bit_generator.ctypes
    address = ctypes.c_void_p
    return (
        int(iface.state_address),
        int(ctypes.cast(iface.next_uint64, address).value or 0),
        int(ctypes.cast(iface.next_double, address).value or 0),
        int(ctypes.cast(iface.next_uint32, address).value or 0),
    )


def generator_table(rngs: list[np.random.Generator | None]) -> np.ndarray:
    """(4, len(rngs)) uint64: :func:`generator_pointers` of each generator (zeros for ``None``), the
    table :mod:`formation_env.kernels.draws` takes."""
    table = np.zeros((4, len(rngs)), dtype=np.uint64)
    for e, rng in enumerate(rngs):
        if rng is not None:
            table[:, e] = generator_pointers(rng)
    return table


class FactorDraw:
    """The ranges ``names`` of ``ranges``, set up once per core for their draws
    (:meth:`formation_env.rotorcore.RotorLevel.reset_envs`): each range's ``low`` and ``span``
    (``high - low``), and which are ``drawn`` (not a single point)."""

    def __init__(self, ranges: VehicleRandomisation, names: tuple[str, ...]):
        lo_hi = np.array([getattr(ranges, name) for name in names], dtype=np.float64).reshape(len(names), 2)
        self.low, self.span = lo_hi[:, 0].copy(), lo_hi[:, 1] - lo_hi[:, 0]
        self.drawn = np.flatnonzero(lo_hi[:, 0] < lo_hi[:, 1])


def check_randomisation(
    r: VehicleRandomisation,
    rotor_level: bool,
    wind_mean: tuple[float, float, float],
    wind_w20: float,
    gust_amplitude: float,
) -> None:
    """The ranges against the airframe and the wind they scale (the fields' own checks are the
    dataclass's)."""
    if not r.active:
        return
    if not rotor_level:
        on = [f for f in VEHICLE_FACTORS + WIND_FACTORS if getattr(r, f) != (1.0, 1.0)]
        raise V.ConfigError(
            f"randomisation {', '.join(f'{f}={getattr(r, f)}' for f in on)}: airframe 'paper' has no motors, drag "
            "or wind, and its loop takes one vehicle for all; valid: airframe='crazyflie' with randomisation, "
            "or every range (1.0, 1.0) (the default)"
        )
    if r.wind_mean != (1.0, 1.0) and not any(wind_mean):
        raise V.ConfigError(
            f"randomisation.wind_mean={r.wind_mean} scales the mean wind, and wind.mean is {tuple(wind_mean)}; "
            "valid: a nonzero wind.mean with it, or wind_mean=(1.0, 1.0)"
        )
    if r.wind_turbulence != (1.0, 1.0) and wind_w20 == 0.0 and gust_amplitude == 0.0:
        raise V.ConfigError(
            f"randomisation.wind_turbulence={r.wind_turbulence} scales the turbulence and the gusts, and "
            "wind.w20 and wind.gust_amplitude are 0; valid: wind.w20 > 0 or wind.gust_amplitude > 0 with it, "
            "or wind_turbulence=(1.0, 1.0)"
        )
