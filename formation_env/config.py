"""Configuration: one frozen dataclass, built from a named scenario plus validated overrides.

Every choice the paper leaves open (step sizes, radii, the obstacle layout, reward weights) has
its default here or in the scenario that sets it, and nowhere else.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env import validation as V
from formation_env.actions import ACTION_TYPES as ACTION_TYPE_OBJECTS
from formation_env.actions import ActionType, action_type
from formation_env.airframes import AIRFRAMES, RotorParams, airframe_defaults
from formation_env.apf import APFParams
from formation_env.control import Gains, Limits
from formation_env.dynamics import QuadParams
from formation_env.formation import (
    FORMATIONS,
    SLOT_ASSIGNMENTS,
    LeaderPath,
    Polyline,
    formation_offsets,
    make_path,
    start_block,
)
from formation_env.guidance import RESIDUAL_BASES, RESIDUAL_GATES
from formation_env.observations import ObservationLayout
from formation_env.randomisation import VehicleRandomisation, check_randomisation
from formation_env.rewards import RewardWeights
from formation_env.sensing import SensingNoise
from formation_env.validation import ConfigError, ConfigTypeError
from formation_env.wind import WindParams, check_wind, sample_every
from formation_env.world import Bounds

# The start layouts by name: "line" (abreast behind the formation, in the slots' order across the
# path), "slots" (on the slots) or any other formation name (that shape behind the formation).
START_LAYOUTS = ("line", "slots") + tuple(f for f in FORMATIONS if f != "line")
# derived_bounds: a face of the default flight volume stays where the layout is at least
# BOUNDS_KEEP m inside it, and moves out to BOUNDS_MARGIN m beyond the layout elsewhere (m); it
# samples the leader at most PATH_SAMPLES times.
BOUNDS_KEEP = 1.0
BOUNDS_MARGIN = 3.0
PATH_SAMPLES = 4097
PAIRWISE_POINTS = 1024  # _closest_pair: up to this many, every pair


@dataclass(frozen=True)
class FormationConfig:
    """All settings of a formation environment. Build it with :func:`make_config`."""

    scenario: str = "custom"
    num_agents: int = 3
    formation: str | tuple = "triangle"  # a name of formation.FORMATIONS or (N, 2) offsets (m)
    formation_spacing: float = 1.5  # m between neighbouring slots of a named formation
    altitude: float = 1.0  # m, flight altitude of the formation and the start
    leader_path: Any = "line"  # a LeaderPath, a preset name or a list of (x, y) waypoints
    leader_speed: float | None = None  # m/s, overrides the path's own speed
    start: str | tuple = "line"  # "line" (abreast behind the formation), "slots", a formation name, or (N, 2)
    start_offset: float = 1.5  # m behind the rearmost slot for start="line" or a formation name
    start_noise: float = 0.1  # m, uniform perturbation of each start position in x and y
    obstacles: tuple = ()  # ((x, y, radius), ...) in m, or a callable rng -> (M, 3) per reset
    max_obstacles: int | None = None  # padding of per-reset obstacle arrays (callable obstacles)
    quad_radius: float = 0.15  # m
    sensing_radius: float = 2.0  # m, obstacles (surface) and neighbours (centre) within it are observed
    num_neighbors: int | None = None  # observed neighbour slots; default min(N - 1, 6)
    num_obstacles_observed: int = 4
    action_type: str = "position"
    position_range: tuple[float, float] = (2.0, 1.0)  # m, largest setpoint offset in x/y and in z
    residual_range: tuple[float, float] = (1.0, 0.5)  # m, largest apf_residual correction in x/y and in z
    residual_safety: bool = True  # apf_residual: keep the APF setpoint where the corrected one is not clear
    # m, apf_residual with residual_safety: the corrected setpoint's line must also keep this
    # clearance, or the base setpoint's own where that is less (0: only the check above)
    residual_clearance: float = 0.0
    # m, apf_residual with residual_safety: in that check a neighbour's contact radius grows by
    # this much, since it moves while the setpoint is flown (0: two quadrotor radii)
    residual_neighbor_margin: float = 0.0
    # s, apf_residual with residual_safety: a quadrotor that would touch a sensed neighbour closing
    # in (its contact radius with the margin above) within this time at their present relative
    # velocity is held where it is, its setpoint in the plane its own position (0: never held)
    residual_neighbor_horizon: float = 0.0
    residual_base: str = "apf"  # apf_residual: the setpoint corrected, one of RESIDUAL_BASES
    residual_gate: str = "search"  # apf_residual: where the correction acts, one of RESIDUAL_GATES
    # apf_residual: how many of the sensed obstacles, nearest first, the base setpoint's search
    # takes (None: all num_obstacles_observed); the clearance checks of residual_safety take all
    residual_base_obstacles: int | None = None
    # m, apf_residual: the least surface clearance of an admissible AP in its base setpoint's search,
    # and at the end of a corrected setpoint in residual_safety's check (None: apf.margin, the
    # paper's 0.1); the line-of-sight and APF + PD baselines keep apf.margin
    residual_margin: float | None = None
    # m, apf_residual: a corrected setpoint is kept this far inside the flight volume's x and y
    # faces (``bounds``), or no further out than the base setpoint where that already lies beyond:
    # the correction alone never takes a quadrotor out of the volume (None: not kept)
    residual_geofence: float | None = None
    # The vehicle's fields below, quad, gains, limits, sim_dt and control_dt, left at None take the
    # airframe's own (airframes.airframe_defaults: the paper's 0.02 s step, the Crazyflie's 0.01 s);
    # a mapping replaces those fields of the airframe's own; a value given is flown as given.
    sim_dt: float = None  # type: ignore[assignment]  # s, physics step (RK4; RK3 on a rotor-level airframe)
    # s, the period of a rotor-level airframe's discrete PD cascade (its rotor commands held in
    # between; the Crazyflie's 0.01 s); None on the paper's airframe, whose cascade is continuous
    # (evaluated at every RK4 stage)
    control_dt: float | None = None
    ctrl_dt: float | None = None  # s, agent step; default: the action type's default_ctrl_dt
    episode_seconds: float = 35.0
    success_tolerance: float = 0.1  # m, final formation error that counts as formed
    slot_assignment: str = "fixed"  # "fixed" (quad i flies to slot i) or "hungarian" (matched at reset)
    # agent steps between re-matchings in flight of the live quadrotors to the slots, with
    # "hungarian" (0: the reset's matching holds the episode)
    slot_reassign_every: int = 0
    bounds: Bounds = None  # type: ignore[assignment]  # None: derived from the layout (derived_bounds)
    reward: RewardWeights = field(default_factory=RewardWeights)
    quad: QuadParams = None  # type: ignore[assignment]
    gains: Gains = None  # type: ignore[assignment]
    limits: Limits = None  # type: ignore[assignment]
    apf: APFParams = field(default_factory=APFParams)
    sensing: SensingNoise = field(default_factory=SensingNoise)  # noise, bias, latency (formation_env.sensing)
    # The vehicle (formation_env.airframes): "paper" (default) or "crazyflie", a rotor-level
    # airframe with the rotor parameters ``rotors``.
    airframe: str = "paper"
    rotors: RotorParams = field(default_factory=RotorParams)
    wind: WindParams = field(default_factory=WindParams)  # off by default; needs a rotor-level airframe
    # Per-episode factors of the vehicle's mass, inertia, motor time constant, thrust, drag and of
    # the wind's level (formation_env.randomisation); off by default; needs a rotor-level airframe.
    randomisation: VehicleRandomisation = field(default_factory=VehicleRandomisation)

    @property
    def rotor_level(self) -> bool:
        """The airframe is simulated at rotor level (rotor speeds in the state, drag, wind)."""
        return self.airframe != "paper"

    # ------------------------------------------------------------------ derived
    @property
    def action(self) -> ActionType:
        """The :class:`formation_env.actions.ActionType` of ``action_type``."""
        return action_type(self.action_type)

    @property
    def agent_dt(self) -> float:
        return self.action.default_ctrl_dt if self.ctrl_dt is None else float(self.ctrl_dt)

    @property
    def substeps(self) -> int:
        return int(round(self.agent_dt / self.sim_dt))

    @property
    def control_every(self) -> int:
        """Physics steps between evaluations of a rotor-level airframe's cascade (1 on the paper's)."""
        return 1 if self.control_dt is None else int(round(self.control_dt / self.sim_dt))

    @property
    def wind_every(self) -> int:
        """Physics steps in the turbulence's sample period (formation_env.wind.sample_every)."""
        return sample_every(self.wind, self.sim_dt)

    @property
    def max_steps(self) -> int:
        return int(round(self.episode_seconds / self.agent_dt))

    @property
    def neighbors_observed(self) -> int:
        return min(self.num_agents - 1, 6) if self.num_neighbors is None else int(self.num_neighbors)

    @functools.cached_property
    def residual_apf(self) -> APFParams:
        """``apf_residual``'s APF parameters: ``apf`` with ``residual_margin`` as the least
        clearance of an admissible AP where that is set (the same object where it is not)."""
        return self.apf if self.residual_margin is None else dataclasses.replace(self.apf, margin=self.residual_margin)

    @functools.cached_property
    def observation_layout(self) -> ObservationLayout:
        """Where each quantity sits in an agent's observation (guidance entries for apf_residual)."""
        return ObservationLayout(
            self.neighbors_observed,
            int(self.num_obstacles_observed),
            self.sensing_radius,
            guidance=self.action.observes_guidance,
            rotor_speeds=self.observes_rotor_speeds,
        )

    @property
    def observes_rotor_speeds(self) -> bool:
        """An action below the PD cascade on a rotor-level airframe (``rotor_speed``,
        ``thrust_torque``) observes the rotor speeds: without them it cannot lead the motors."""
        return self.rotor_level and self.action_type in ("rotor_speed", "thrust_torque")

    @property
    def path(self) -> LeaderPath:
        return make_path(self.leader_path, self.leader_speed)

    def offsets(self) -> NDArray[np.float64]:
        """Slot offsets (N, 3) from the leader; z is 0 (the slots fly at ``altitude``)."""
        off = formation_offsets(self.formation, self.num_agents, self.formation_spacing)
        return np.concatenate([off, np.zeros((self.num_agents, 1))], axis=1)

    def start_positions(self) -> NDArray[np.float64]:
        """Nominal start positions (N, 3) before the random perturbation."""
        n = self.num_agents
        if isinstance(self.start, str):
            slots = self.path.position(0.0) + self.offsets()[:, :2]
            if self.start == "slots":
                xy = slots
            elif self.start in FORMATIONS and self.start != "line":
                xy = start_block(self.start, n, self.formation_spacing, slots, self.start_offset)
            elif self.start == "line":
                # Abreast, in the order of the slots across the path, so that no two lanes cross.
                y = np.empty(n)
                y[np.argsort(slots[:, 1], kind="stable")] = (np.arange(n) - (n - 1) / 2) * self.formation_spacing
                xy = np.stack([np.full(n, slots[:, 0].min() - self.start_offset), y + self.path.position(0.0)[1]], -1)
            else:
                raise ValueError(f"unknown start {self.start!r}; valid: {START_LAYOUTS} or an (N, 2) array")
        else:
            xy = np.asarray(self.start, dtype=np.float64)
            if xy.shape != (n, 2) or not np.all(np.isfinite(xy)):
                raise ValueError(f"start positions must be a finite ({n}, 2) array, got shape {xy.shape}")
        return np.concatenate([xy, np.full((n, 1), self.altitude)], axis=1)

    def static_obstacles(self) -> NDArray[np.float64]:
        if callable(self.obstacles):
            raise TypeError("obstacles are generated per reset")
        obs = np.asarray(self.obstacles, dtype=np.float64).reshape(-1, 3) if len(self.obstacles) else np.zeros((0, 3))
        return obs

    @property
    def obstacle_capacity(self) -> int:
        if callable(self.obstacles):
            if self.max_obstacles is None:
                raise ValueError("a callable obstacles= needs max_obstacles= (the padding of the obstacle arrays)")
            return int(self.max_obstacles)
        return len(self.static_obstacles())

    # --------------------------------------------------------------- validation
    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> FormationConfig:
        """Check every field and their consistency (done at construction); raise ConfigError
        (a ValueError; ConfigTypeError, also a TypeError, for a wrong type) naming the field, its
        value and what is valid. Numpy scalars are normalised to Python numbers."""
        _check_fields(self)
        _check_consistency(self)
        return self


_NESTED = (
    ("reward", RewardWeights),
    ("bounds", Bounds),
    ("quad", QuadParams),
    ("gains", Gains),
    ("limits", Limits),
    ("apf", APFParams),
    ("sensing", SensingNoise),
    ("rotors", RotorParams),
    ("wind", WindParams),
    ("randomisation", VehicleRandomisation),
)
# The vehicle's nested fields that take the airframe's own where left at None (_vehicle_fields).
_VEHICLE = {"quad": QuadParams, "gains": Gains, "limits": Limits}


def _known(key: str, cls: type, value: Any) -> Mapping:
    """``value``, a mapping of fields of ``cls``, or a ConfigTypeError naming ``key``."""
    names = [f.name for f in dataclasses.fields(cls)]
    if not isinstance(value, Mapping):
        raise ConfigTypeError(f"{key} must be a {cls.__name__} or a mapping of its fields {names}, got {value!r}")
    bad = sorted(set(value) - set(names), key=str)
    if bad:
        raise ConfigTypeError(f"unknown {key} key(s) {bad}; valid: {names}")
    return value


def _nested(key: str, cls: type, value: Any) -> Any:
    """A nested settings object from itself or a mapping of its fields; errors name ``key``."""
    if isinstance(value, cls):
        return value
    value = _known(key, cls, value)
    try:
        return cls(**value)
    except ConfigError as e:
        raise type(e)(f"{key}: {e}") from None


def _check_fields(c: FormationConfig) -> None:
    """Each field on its own: type, range, finiteness, shape (normalised in place)."""

    def put(name: str, value: Any) -> None:
        object.__setattr__(c, name, value)

    if not isinstance(c.scenario, str):
        raise ConfigTypeError(f"scenario must be a str (a name), got {c.scenario!r}")
    put(
        "num_agents",
        V.integer("num_agents", c.num_agents, 1, V.MAX_AGENTS, what=f"a positive integer (at most {V.MAX_AGENTS})"),
    )
    n = c.num_agents
    for name in ("formation_spacing", "quad_radius", "sensing_radius", "altitude", "success_tolerance"):
        put(name, V.positive(name, getattr(c, name)))
    for name in ("start_offset", "start_noise"):
        put(name, V.non_negative(name, getattr(c, name)))
    put("episode_seconds", V.positive("episode_seconds", c.episode_seconds))
    if c.ctrl_dt is not None:
        put("ctrl_dt", V.positive("ctrl_dt", c.ctrl_dt))
    if c.leader_speed is not None:
        put("leader_speed", V.positive("leader_speed", c.leader_speed))
    if c.num_neighbors is not None:
        put(
            "num_neighbors",
            V.integer("num_neighbors", c.num_neighbors, 0, n - 1, what=f"in [0, {n - 1}] (an integer or None)"),
        )
    put("num_obstacles_observed", V.integer("num_obstacles_observed", c.num_obstacles_observed, 0, V.MAX_OBSERVED))
    if c.max_obstacles is not None:
        put("max_obstacles", V.integer("max_obstacles", c.max_obstacles, 0, V.MAX_OBSTACLES))
    V.choice("action_type", c.action_type, list(ACTION_TYPE_OBJECTS))
    V.choice("residual_base", c.residual_base, RESIDUAL_BASES)
    V.choice("residual_gate", c.residual_gate, RESIDUAL_GATES)
    if c.residual_base_obstacles is not None:
        m = c.num_obstacles_observed
        put(
            "residual_base_obstacles",
            V.integer(
                "residual_base_obstacles", c.residual_base_obstacles, 0, m,
                what=f"in [0, {m}] (at most num_obstacles_observed; an integer or None)",
            ),
        )  # fmt: skip
    if c.residual_margin is not None:
        put("residual_margin", V.non_negative("residual_margin", c.residual_margin, c.sensing_radius))
    if c.residual_geofence is not None:
        put("residual_geofence", V.non_negative("residual_geofence", c.residual_geofence))
    put("residual_safety", V.flag("residual_safety", c.residual_safety))
    # residual_safety's own settings, each bounded by what it measures against
    shield = {
        "residual_clearance": c.sensing_radius,
        "residual_neighbor_margin": c.sensing_radius,
        "residual_neighbor_horizon": c.episode_seconds,
    }
    for name, high in shield.items():
        value = V.non_negative(name, getattr(c, name), high)
        put(name, value)
        if value and not c.residual_safety:
            raise ConfigError(
                f"{name}={value} is a part of residual_safety's check, which is off; "
                f"valid: residual_safety=True, or {name}=0"
            )
    for name in ("position_range", "residual_range"):
        put(name, V.pair(name, getattr(c, name), 0.0, low_open=True, what="two positive finite numbers (xy, z) in m"))
    for name in ("formation", "start"):
        v = getattr(c, name)
        if not isinstance(v, str):
            xy = V.real_array(name, v, 2, n, what=f"a name or a finite ({n}, 2) array of (x, y) in m")
            put(name, tuple(map(tuple, xy.tolist())))
    if isinstance(c.start, str):
        V.choice("start", c.start, list(START_LAYOUTS))
    V.choice("slot_assignment", c.slot_assignment, list(SLOT_ASSIGNMENTS))
    every = V.integer(
        "slot_reassign_every", c.slot_reassign_every, 0, what="a non-negative integer (agent steps; 0: never)"
    )
    if every and c.slot_assignment != "hungarian":
        raise ConfigError(
            f"slot_reassign_every={every} re-matches quadrotors to slots in flight, which needs "
            f"slot_assignment='hungarian', got {c.slot_assignment!r}; valid: 0 with {c.slot_assignment!r}"
        )
    put("slot_reassign_every", every)
    if isinstance(c.formation, str):
        V.choice("formation", c.formation, list(FORMATIONS))
    if not callable(c.obstacles):
        obs = V.real_array(
            "obstacles", c.obstacles, 3, what="an (M, 3) array of (x, y, radius) rows in m, or a callable rng -> (M, 3)"
        )
        if len(obs) > V.MAX_OBSTACLES:
            raise ConfigError(f"obstacles: {len(obs)} cylinders, more than {V.MAX_OBSTACLES}")
        if np.any(obs[:, 2] <= 0):
            j = int(np.flatnonzero(obs[:, 2] <= 0)[0])
            raise ConfigError(f"obstacles[{j}] = {tuple(obs[j].tolist())} has a radius <= 0; valid: radius > 0")
        put("obstacles", tuple(map(tuple, obs.tolist())))
    elif c.max_obstacles is None:
        raise ConfigError("a callable obstacles= needs max_obstacles= (the padding of the obstacle arrays), got None")
    if not isinstance(c.leader_path, (str, LeaderPath)):
        wp = V.real_array("leader_path", c.leader_path, 2, what="a preset name, a LeaderPath or (x, y) waypoints")
        put("leader_path", tuple(map(tuple, wp.tolist())))
    for key, cls in _NESTED:
        if key not in _VEHICLE and (key != "bounds" or c.bounds is not None):  # None: derived later
            put(key, _nested(key, cls, getattr(c, key)))
    V.choice("airframe", c.airframe, list(AIRFRAMES))
    _vehicle_fields(c, put)


def _vehicle_fields(c: FormationConfig, put: Callable[[str, Any], None]) -> None:
    """quad, gains and limits (in this order: the gains and limits are the quad's) and sim_dt:
    None takes the airframe's own, a mapping replaces those fields of it, a value is as given."""
    own = airframe_defaults(c.airframe, c.rotors)
    for name in _VEHICLE:
        value = getattr(c, name)
        if value is None or isinstance(value, Mapping):
            try:
                base = own[name](c.quad) if callable(own[name]) else own[name]
            except ConfigError as e:
                raise type(e)(
                    f"{name}: airframe {c.airframe!r} sizes its own for the quad flown, and for quad={c.quad} "
                    f"they fail: {e}; valid: a quad that airframe can lift, or {name} given"
                ) from None
            value = base if value is None else {**dataclasses.asdict(base), **_known(name, _VEHICLE[name], value)}
        put(name, _nested(name, _VEHICLE[name], value))
    put("sim_dt", own["sim_dt"] if c.sim_dt is None else V.positive("sim_dt", c.sim_dt, V.MAX_SIM_DT))
    if not c.rotor_level:
        if c.control_dt is not None:
            raise ConfigError(
                f"control_dt={c.control_dt!r}: airframe 'paper' evaluates its cascade at every RK4 stage (a "
                "continuous controller, eqs. 7-16); valid: None, or airframe='crazyflie'"
            )
        return
    if c.control_dt is None:  # the airframe's period, or every physics step where a step given is longer
        put("control_dt", max(own["control_dt"], c.sim_dt))
    else:
        put("control_dt", V.positive("control_dt", c.control_dt, V.MAX_SIM_DT))


def _check_consistency(c: FormationConfig) -> None:
    """The fields together: timing, sizes, the path, the formation, starts, obstacles, the dynamics."""
    n = c.num_agents
    check_wind(c.wind, c.rotor_level, c.sim_dt)
    if c.action.rotor_level and not c.rotor_level:
        raise ConfigError(
            f"action_type {c.action_type!r} commands rotors, and airframe 'paper' has none; valid: "
            f"airframe='crazyflie' with it, or one of {[n for n, a in ACTION_TYPE_OBJECTS.items() if not a.rotor_level]}"
        )
    dt = c.agent_dt
    V.whole_multiple("ctrl_dt", dt, "sim_dt", c.sim_dt)
    if c.control_dt is not None:
        V.whole_multiple("control_dt", c.control_dt, "sim_dt", c.sim_dt)
        V.whole_multiple("ctrl_dt", dt, "control_dt", c.control_dt)
    if c.substeps > V.MAX_SUBSTEPS:
        raise ConfigError(
            f"ctrl_dt / sim_dt = {c.substeps} physics steps per agent step; valid: at most {V.MAX_SUBSTEPS}"
        )
    for part in ("observation", "action"):
        r = getattr(c.sensing, f"{part}_substeps")
        if r >= c.substeps:
            raise ConfigError(
                f"sensing.{part}_substeps={r} physics steps must be fewer than an agent step's (ctrl_dt / "
                f"sim_dt = {c.substeps}); valid: 0 to {c.substeps - 1}, and whole agent steps more as {part}_latency"
            )
    if c.max_steps < 1:
        raise ConfigError(f"episode_seconds ({c.episode_seconds}) is shorter than one agent step (ctrl_dt {dt} s)")
    if c.max_steps > V.MAX_EPISODE_STEPS:
        raise ConfigError(
            f"episode_seconds={c.episode_seconds:g} makes {c.max_steps} agent steps of ctrl_dt={dt:g} s per "
            f"episode; valid: at most {V.MAX_EPISODE_STEPS} (the episode's tables must fit in memory)"
        )
    try:
        path = c.path
        offsets = c.offsets()
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:
        raise ConfigError(f"leader_path, leader_speed, formation or formation_spacing: {e}") from None
    _check_path(c, path)
    if n > 1:
        d = _closest_pair(offsets[:, :2])
        if d.min() < 2 * c.quad_radius:
            raise ConfigError(
                f"formation slots are {d.min():.3f} m apart, closer than two quadrotor radii "
                f"({2 * c.quad_radius} m); valid: formation and formation_spacing whose slots are at "
                f"least 2 quad_radius apart"
            )
    start = c.start_positions()
    if c.bounds is None:
        object.__setattr__(c, "bounds", derived_bounds(c, path, offsets[:, :2], start))
    if c.residual_geofence is not None:
        half = 0.5 * min(c.bounds.x[1] - c.bounds.x[0], c.bounds.y[1] - c.bounds.y[0])
        if c.residual_geofence >= half:
            raise ConfigError(
                f"residual_geofence={c.residual_geofence} m leaves no room inside the bounds {c.bounds}; "
                f"valid: a margin in [0, {half:g}) m, under half their narrower x or y extent"
            )
    if c.altitude <= c.bounds.z[0] or c.altitude >= c.bounds.z[1]:
        raise ConfigError(f"altitude {c.altitude} m is outside the bounds' z range {c.bounds.z}")
    corners = start[:, None, :] + np.array([[sx, sy, 0.0] for sx in (-1, 1) for sy in (-1, 1)]) * c.start_noise
    if not np.all(c.bounds.contains(corners)):
        i = int(np.flatnonzero(~np.all(c.bounds.contains(corners), axis=1))[0])
        raise ConfigError(
            f"start position of quad_{i} {tuple(start[i].tolist())} with start_noise={c.start_noise} m "
            f"is not inside the bounds {c.bounds}; valid: start positions (start, start_offset) within "
            f"the bounds by at least start_noise in x and y"
        )
    if n > 1:
        ds = _closest_pair(start[:, :2])
        if ds.min() < 2 * (c.quad_radius + c.start_noise):
            raise ConfigError(
                f"start positions are {ds.min():.3f} m apart: they may touch after the "
                f"start_noise of {c.start_noise} m; valid: start positions (start, formation_spacing) "
                f"at least 2 (quad_radius + start_noise) apart"
            )
    if not callable(c.obstacles):
        _check_static_obstacles(c, start, destination_slots(c))
    check_randomisation(c.randomisation, c.rotor_level, c.wind.mean, c.wind.w20, c.wind.gust_amplitude)
    if c.rotor_level:
        r, dr = c.rotors, c.randomisation
        # The fastest vehicle of the ranges (a faster motor speeds up the cascade's rotor-speed loop too).
        tau = dr.motor_tau[0]
        assert c.control_dt is not None  # set for every rotor-level airframe (_vehicle_fields)
        V.check_rotor_step(
            r.motor_tau * tau,
            r.speed_loop_tau * tau,
            max(r.drag_xy, r.drag_z) * dr.drag[1] / (c.quad.mass * dr.mass[0]),
            c.sim_dt,
            c.control_dt,
        )
        if dr.active:
            _check_randomised_vehicle(c)
    V.check_dynamics(
        c.quad.mass,
        (c.quad.ixx, c.quad.iyy, c.quad.izz),
        c.quad.g,
        dataclasses.asdict(c.gains),
        c.limits.max_torque_xy,
        c.limits.max_torque_z,
        c.sim_dt,
        c.control_dt,
    )


def _check_randomised_vehicle(c: FormationConfig) -> None:
    """Every vehicle of the randomisation ranges can hover, its PD loops (nominal gains on the
    drawn inertia and thrust) are stable as the discrete cascade flies them, and every wind level is
    valid."""
    dr, r, q = c.randomisation, c.rotors, c.quad
    ratio = 4 * r.thrust(r.speed_max) * dr.thrust[0] / (q.mass * dr.mass[1] * q.g)
    if ratio <= 1.0:
        raise ConfigError(
            f"randomisation thrust={dr.thrust} with mass={dr.mass}: the weakest vehicle's thrust-to-weight is "
            f"{ratio:.3g} (nominal {4 * r.thrust(r.speed_max) / q.hover_thrust:.3g}); valid: ranges with "
            "thrust[0] / mass[1] times the nominal thrust-to-weight above 1 (every vehicle can hover)"
        )
    # A torque asked of the nominal vehicle turns the drawn one thrust / inertia times as fast.
    k = dr.inertia[0] / dr.thrust[1]
    try:
        V.check_dynamics(
            q.mass * dr.mass[0],
            (q.ixx * k, q.iyy * k, q.izz * k),
            q.g,
            dataclasses.asdict(c.gains),
            c.limits.max_torque_xy,
            c.limits.max_torque_z,
            c.sim_dt,
            c.control_dt,
        )
    except ConfigError as e:
        raise ConfigError(
            f"randomisation inertia={dr.inertia}, thrust={dr.thrust}: the fastest vehicle of the ranges fails: {e}"
        ) from None
    if dr.wind_on:
        w, hi_mean, hi_turb = c.wind, dr.wind_mean[1], dr.wind_turbulence[1]
        try:
            dataclasses.replace(
                w,
                mean=(hi_mean * w.mean[0], hi_mean * w.mean[1], hi_mean * w.mean[2]),
                w20=hi_turb * w.w20,
                gust_amplitude=hi_turb * w.gust_amplitude,
            )
        except ConfigError as e:
            raise ConfigError(
                f"randomisation wind_mean={dr.wind_mean}, wind_turbulence={dr.wind_turbulence}: the strongest "
                f"wind of the ranges is invalid: {e}"
            ) from None


def _closest_pair(xy: NDArray) -> NDArray:
    """Each point's distance to its nearest other point (n,), n >= 2: every pair compared up to
    PAIRWISE_POINTS points, a k-d tree above (scipy's cKDTree: no n x n matrix for thousands)."""
    if len(xy) <= PAIRWISE_POINTS:
        d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1) + np.eye(len(xy)) * 1e9
        return d.min(axis=1)
    from scipy.spatial import cKDTree

    return cKDTree(xy).query(xy, k=2)[0][:, 1]


def _check_path(c: FormationConfig, path: LeaderPath) -> None:
    """The leader's position and velocity are finite (2,) vectors over the episode."""
    t = np.array([0.0, c.max_steps * c.agent_dt])
    try:
        pos, vel = path.sample(t)
    except Exception as e:  # a user's LeaderPath object
        raise ConfigError(f"leader_path {c.leader_path!r} cannot be sampled: {type(e).__name__}: {e}") from None
    pos, vel = np.asarray(pos), np.asarray(vel)
    if pos.shape != (2, 2) or vel.shape != (2, 2) or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
        raise ConfigError(
            f"leader_path {c.leader_path!r} must give finite (x, y) positions and velocities, got "
            f"{pos.tolist()} and {vel.tolist()} at t = {t.tolist()} s"
        )
    d = path.duration
    if not (d == np.inf or (np.isfinite(d) and 0 <= d <= V.MAX_MAGNITUDE)):
        raise ConfigError(
            f"leader_path {c.leader_path!r} with leader_speed={c.leader_speed!r} takes {d:g} s to its "
            f"destination; valid: at most {V.MAX_MAGNITUDE:g} s (or a closed path)"
        )
    if np.abs(pos).max() > V.MAX_MAGNITUDE or np.abs(vel).max() > V.MAX_MAGNITUDE:
        raise ConfigError(f"leader_path {c.leader_path!r} (with leader_speed) leaves +-{V.MAX_MAGNITUDE:g} m or m/s")


def derived_bounds(c: FormationConfig, path: LeaderPath, offsets: NDArray, start: NDArray) -> Bounds:
    """The flight volume when ``bounds`` is None: the default :class:`Bounds`, each face moved out
    to BOUNDS_MARGIN beyond the layout where the layout comes closer to it than BOUNDS_KEEP (or
    crosses it). The layout: the start
    positions (with ``start_noise``), the slots along the leader's path over the episode (the
    leader sampled at every agent step, up to PATH_SAMPLES times, and at the path's waypoints);
    the z range (the ground and the ceiling) stays the default's. So a layout well inside the default volume keeps it exactly (every scenario
    of three to six quadrotors: the closest, ``circle``, is 1.15 m inside)."""
    t_end = c.max_steps * c.agent_dt
    t = np.linspace(0.0, t_end, min(c.max_steps + 1, PATH_SAMPLES))
    if isinstance(path, Polyline):  # its corners too, those reached within the episode
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(np.asarray(path.points), axis=0), axis=1))])
        t = np.concatenate([t, np.minimum(cum / path.speed, t_end)])
    lead = np.asarray(path.position(t), dtype=np.float64).reshape(-1, 2)
    lo_xy = np.minimum(lead.min(axis=0) + offsets.min(axis=0), start[:, :2].min(axis=0) - c.start_noise)
    hi_xy = np.maximum(lead.max(axis=0) + offsets.max(axis=0), start[:, :2].max(axis=0) + c.start_noise)
    default = Bounds().as_array()
    box = default.copy()
    out_lo, out_hi = lo_xy < default[:2, 0] + BOUNDS_KEEP, hi_xy > default[:2, 1] - BOUNDS_KEEP
    box[:2, 0] = np.where(out_lo, lo_xy - BOUNDS_MARGIN, default[:2, 0])
    box[:2, 1] = np.where(out_hi, hi_xy + BOUNDS_MARGIN, default[:2, 1])
    (x0, x1), (y0, y1), (z0, z1) = box.tolist()
    return Bounds((x0, x1), (y0, y1), (z0, z1))


def destination_slots(c: FormationConfig) -> NDArray[np.float64] | None:
    """Slot positions (N, 2) where the leader stops (None for a path that never ends)."""
    d = c.path.duration
    if not np.isfinite(d):
        return None
    return c.path.position(d) + c.offsets()[:, :2]


def _check_static_obstacles(c: FormationConfig, start: NDArray, dest: NDArray | None) -> None:
    obs = c.static_obstacles()
    if not len(obs):
        return
    clear = np.linalg.norm(start[:, None, :2] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
    bad = np.argwhere(clear < c.quad_radius + c.start_noise)
    if len(bad):
        i, j = bad[0]
        raise ConfigError(
            f"obstacle {j} {tuple(obs[j])} overlaps the start position of quad_{i} "
            f"{tuple(start[i, :2])} (with quad_radius and start_noise); valid: obstacles whose surfaces "
            f"are at least quad_radius + start_noise from every start position (start, start_offset)"
        )
    if dest is not None:
        clear = np.linalg.norm(dest[:, None, :] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
        bad = np.argwhere(clear < c.quad_radius)
        if len(bad):
            i, j = bad[0]
            raise ConfigError(
                f"obstacles[{j}] = {tuple(obs[j])} covers the destination slot of quad_{i} "
                f"{tuple(np.round(dest[i], 6).tolist())} (the slot where the leader stops); valid: "
                f"surfaces at least quad_radius={c.quad_radius} m from every destination slot"
            )


def _fields() -> list[str]:
    return [f.name for f in dataclasses.fields(FormationConfig)]


def from_dict(values: Mapping[str, Any]) -> FormationConfig:
    """A validated config from a flat mapping; unknown keys raise, listing the valid ones."""
    valid = _fields()
    unknown = sorted(set(values) - set(valid))
    if unknown:
        raise ConfigTypeError(f"unknown config key(s) {unknown}; valid keys: {sorted(valid)}")
    v = dict(values)
    for key, cls in _NESTED:  # the vehicle's mappings go over the airframe's own (_vehicle_fields)
        if key not in _VEHICLE and isinstance(v.get(key), Mapping):
            v[key] = _nested(key, cls, v[key])
    return FormationConfig(**v)


def to_dict(cfg: FormationConfig) -> dict[str, Any]:
    """A JSON-friendly dict of the config (callables and path objects as their repr)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            v = dataclasses.asdict(v)
        elif callable(v) or not isinstance(v, (str, int, float, tuple, list, type(None))):
            v = repr(v)
        out[f.name] = v
    return out
