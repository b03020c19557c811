"""What a batched core keeps for a rotor-level airframe: the rotor speeds beside the 12-d state,
each environment's wind (:mod:`formation_env.wind`) and each quadrotor's physical parameters (the
nominal ones, or the episode's draws of :mod:`formation_env.randomisation`), with the compiled
step that advances them.

:class:`formation_env.core.FormationCore` holds one :class:`RotorLevel` when its config's
airframe is rotor level (``config.rotor_level``), and none for the paper's airframe, whose step
is left exactly as it was.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env import kernels
from formation_env.airframes import ROTORS
from formation_env.kernels import draws
from formation_env.kernels.records import (
    PHYS_DRAG_XY,
    PHYS_DRAG_Z,
    PHYS_IXX,
    PHYS_IYY,
    PHYS_IZZ,
    PHYS_MASS,
    PHYS_TAU,
    PHYS_THRUST_LIN,
    PHYS_THRUST_QUAD,
    Command,
    Rotors,
    Vehicle,
    World,
    physics_rows,
)
from formation_env.kernels.wind import wind_step
from formation_env.randomisation import VEHICLE_FACTORS, WIND_FACTORS, FactorDraw
from formation_env.wind import (
    GUST_ROWS,
    SAMPLE_ROWS,
    STATE_ROWS,
    WindParams,
    model_coefficients,
    stationary_scales,
    stationary_states,
)


def scaled_wind(wind: WindParams, mean_factor: float, turbulence_factor: float) -> WindParams:
    """``wind`` at a level: its mean times ``mean_factor``, its turbulence intensity (``w20``) and
    gust amplitude times ``turbulence_factor`` (validated as any WindParams)."""
    return dataclasses.replace(
        wind,
        mean=(mean_factor * wind.mean[0], mean_factor * wind.mean[1], mean_factor * wind.mean[2]),
        w20=turbulence_factor * wind.w20,
        gust_amplitude=turbulence_factor * wind.gust_amplitude,
    )


class RotorLevel:
    """Rotor speeds (B, N, 4) rad/s and the wind of ``num_envs`` environments of ``config``."""

    def __init__(self, config: Any, num_envs: int, num_agents: int):
        c = self.config = config
        b, n = num_envs, num_agents
        self.params = c.rotors.as_array()
        self.hover_speed = c.rotors.hover_speed(c.quad)
        self.speeds = np.full((b, n, ROTORS), self.hover_speed)
        # The rotor speed commands flown, held between the cascade's evaluations (set at each agent
        # step's first physics step, so a reset needs none).
        self.held = np.full((b, n, ROTORS), self.hover_speed)
        # Each quadrotor's physical parameters (B N, PHYS_ROWS) and the factors drawn for them
        # (VEHICLE_FACTORS, B, N); each environment's wind factors (WIND_FACTORS, B).
        self.ranges = c.randomisation
        self._quad = c.quad.as_array()
        self.physics = physics_rows(self._quad, self.params, b * n)
        self.vehicle_factors = np.ones((len(VEHICLE_FACTORS), b, n))
        self.wind_factors = np.ones((len(WIND_FACTORS), b))
        self._vehicle_draw = FactorDraw(self.ranges, VEHICLE_FACTORS)
        self._vehicle_drawn, self._wind_drawn = self.ranges.vehicle_on, self.ranges.wind_on  # once, not per reset
        self._wind_draw = FactorDraw(self.ranges, WIND_FACTORS)
        # Which factor scales each physical row (the last: none), for an environment's rows at once.
        self._nominal_rows = physics_rows(self._quad, self.params, 1)[0]
        self._factor_of_row = np.array([0, 1, 1, 1, 3, 3, 5, 2, 4, 4])
        self.wind_on = c.wind.enabled
        if self.wind_on:
            self._wind_every = c.wind_every  # physics steps in the turbulence's sample period
            self._wind_dt = c.sim_dt * self._wind_every
            self._coef = np.tile(model_coefficients(c.wind, c.altitude, self._wind_dt), (b, 1))
            self._mean = np.tile(np.array(c.wind.mean, dtype=np.float64), (b, 1))
            self._state = np.zeros((b, STATE_ROWS))
            self._gust = np.zeros((b, GUST_ROWS))
            self._gust[:, 0] = np.inf
            self._key = np.zeros(b, dtype=np.uint64)
            self._counter = np.zeros(b, dtype=np.uint64)
            self._samples = np.zeros((b, SAMPLE_ROWS))  # the turbulence's clock (kernels.wind)
            self._stationary_scales = stationary_scales(c.wind, c.altitude)
            self.wind = np.zeros((b, c.substeps, 3))  # this agent step's wind, per physics substep
        else:
            self.wind = np.zeros((1, 1, 3))  # still air for every environment

    def reset_envs(self, idx: NDArray[np.int64], generators: NDArray[np.uint64]) -> None:
        """Environments ``idx`` start an episode: each draws from its own generator (``generators``,
        the table of :mod:`formation_env.kernels.draws`), in this order, its wind (a key for the
        compiled draws, with randomisation its level, the turbulence's stationary start; no gust)
        and with randomisation its quadrotors' factors; their rotors at the nominal hover speed.
        Nothing is drawn for what is not randomised."""
        c = self.config
        self.speeds[idx] = self.hover_speed
        if self.wind_on:
            draws.raw(generators, idx, self._key)
            self._counter[idx] = 0
            if self._wind_drawn:
                factors = self._draw_factors(self._wind_draw, idx, 1, generators)[:, :, 0]
                self.wind_factors[:, idx] = factors
                scales = np.empty((len(idx), STATE_ROWS))
                for k, e in enumerate(idx):  # the coefficients of each environment's level
                    wind = scaled_wind(c.wind, *factors[:, k])
                    self._coef[e] = model_coefficients(wind, c.altitude, self._wind_dt)
                    self._mean[e] = wind.mean
                    scales[k] = stationary_scales(wind, c.altitude)
            else:
                scales = self._stationary_scales
            normals = np.empty((len(idx), STATE_ROWS))
            draws.normals(generators, idx, normals)
            self._state[idx] = stationary_states(scales, normals)
            self._gust[idx] = (np.inf, 0.0, 0.0)
            self._samples[idx] = 0.0
            self.wind[idx] = 0.0
        if self._vehicle_drawn:
            b, n = self.speeds.shape[:2]
            factors = self._draw_factors(self._vehicle_draw, idx, n, generators)  # (factors, E, N)
            self.vehicle_factors[:, idx] = factors
            # nominal times factor, row by row (physics_rows' values, in one product)
            with_none = np.concatenate([factors, np.ones((1, len(idx), n))])
            rows = self.physics.reshape(b, n, -1)
            rows[idx] = self._nominal_rows * with_none[self._factor_of_row].transpose(1, 2, 0)

    @staticmethod
    def _draw_factors(factor_draw: FactorDraw, idx: NDArray[np.int64], count: int, generators) -> NDArray:
        """(len(names), E, count): the factors of ``factor_draw`` for environments ``idx``, ``count``
        each: from each environment's generator, for each range in turn, ``count`` uniform draws
        within it (``low + (high - low) u``, as ``rng.uniform(low, high, count)`` draws them), or
        the range's single point without a draw."""
        d = factor_draw.drawn
        out = np.empty((len(factor_draw.low), len(idx), count))
        out[:] = factor_draw.low[:, None, None]
        if len(d):
            u = np.empty((len(idx), len(d) * count))
            draws.uniforms(
                generators, idx, np.repeat(factor_draw.low[d], count), np.repeat(factor_draw.span[d], count), u
            )
            out[d] = u.reshape(len(idx), len(d), count).transpose(1, 0, 2)
        return out

    def advance(
        self,
        state: NDArray,
        actions: NDArray,
        command: Command,
        alive: NDArray,
        world: World,
        vehicle: Vehicle,
        min_clearance: NDArray,
        min_z: NDArray,
        capture: tuple[NDArray, int] | None = None,
        first: int = 0,
        count: int | None = None,
    ):
        """Physics steps ``first`` to ``first + count`` (default: the whole agent step) of every
        environment: the wind over the agent step's substeps (drawn at its first), then the
        rotor-level integrator (``state`` (B N, 12) and the rotor speeds advanced in place;
        ``capture`` as for :func:`formation_env.kernels.advance`, counted from ``first``)."""
        c = self.config
        count = c.substeps - first if count is None else count
        if self.wind_on and first == 0:
            wind_step(
                self._mean, self._coef, self._state, self._gust, self._key, self._counter, c.sim_dt, self.wind,
                self._wind_every, self._samples,
            )  # fmt: skip
        wind = self.wind
        if wind.shape[1] > 1 and (first or count != c.substeps):  # the samples of these physics steps
            wind = np.ascontiguousarray(wind[:, first : first + count])
        b, n = self.speeds.shape[:2]
        rotors = Rotors(
            self.params, self.speeds.reshape(b * n, ROTORS), wind, self.physics, self.held.reshape(b * n, ROTORS)
        )
        return kernels.advance_rotors(
            state, rotors, actions, command, alive, world, vehicle, c.sim_dt, count, c.control_every, first,
            min_clearance, min_z, capture,
        )  # fmt: skip

    def current_wind(self) -> NDArray[np.float64]:
        """(B, 3) m/s: each environment's wind at the end of the last agent step (zero: still air)."""
        w = self.wind[:, -1, :]
        return np.broadcast_to(w, (self.speeds.shape[0], 3)).copy()

    def drawn(self, e: int) -> dict[str, dict[str, Any]]:
        """What environment ``e``'s episode drew (the parts that are randomised): ``"vehicle"``,
        per quadrotor (tuples, entry ``i`` for ``quad_i``), each factor (``<name>_scale``) and the
        values it made (``mass`` kg, ``ixx``, ``iyy``, ``izz`` kg m^2, ``motor_tau`` s,
        ``thrust_lin``, ``thrust_quad``, ``drag_xy``, ``drag_z``); ``"wind"``, the two factors
        (``<name>_scale``) and the wind they made (``mean`` (3,) m/s, ``w20`` m/s,
        ``gust_amplitude`` m/s)."""
        out: dict[str, dict[str, Any]] = {}
        if self._vehicle_drawn:
            n = self.speeds.shape[1]
            rows = self.physics[e * n : (e + 1) * n]
            part: dict[str, Any] = {
                f"{k}_scale": tuple(self.vehicle_factors[j, e].tolist()) for j, k in enumerate(VEHICLE_FACTORS)
            }
            for key, row in (
                ("mass", PHYS_MASS), ("ixx", PHYS_IXX), ("iyy", PHYS_IYY), ("izz", PHYS_IZZ), ("motor_tau", PHYS_TAU),
                ("thrust_lin", PHYS_THRUST_LIN), ("thrust_quad", PHYS_THRUST_QUAD), ("drag_xy", PHYS_DRAG_XY),
                ("drag_z", PHYS_DRAG_Z),
            ):  # fmt: skip
                part[key] = tuple(rows[:, row].tolist())
            out["vehicle"] = part
        if self._wind_drawn and self.wind_on:
            wind = scaled_wind(self.config.wind, *self.wind_factors[:, e])
            out["wind"] = {
                "wind_mean_scale": float(self.wind_factors[0, e]),
                "wind_turbulence_scale": float(self.wind_factors[1, e]),
                "mean": wind.mean,
                "w20": wind.w20,
                "gust_amplitude": wind.gust_amplitude,
            }
        return out
