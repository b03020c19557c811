"""Configuration: one frozen dataclass, built from a named scenario plus validated overrides.

Every choice the paper leaves open (step sizes, radii, the obstacle layout, reward weights) has
its default here or in the scenario that sets it, and nowhere else.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from formation_env.actions import ACTION_TYPES as ACTION_TYPE_OBJECTS
from formation_env.actions import ActionType, action_type
from formation_env.apf import APFParams
from formation_env.control import Gains, Limits
from formation_env.dynamics import QuadParams
from formation_env.formation import LeaderPath, formation_offsets, make_path
from formation_env.guidance import RESIDUAL_BASES, RESIDUAL_GATES
from formation_env.observations import ObservationLayout
from formation_env.rewards import RewardWeights
from formation_env.world import Bounds

# Names kept here for the config's readers; the action types themselves live in
# formation_env.actions, the residual's bases and gates in formation_env.guidance.
ACTION_TYPES = tuple(ACTION_TYPE_OBJECTS)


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
    start: str | tuple = "line"  # "line" (abreast behind the origin), "slots", or (N, 2) positions
    start_offset: float = 1.5  # m behind the first slot for start="line"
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
    residual_base: str = "apf"  # apf_residual: the setpoint corrected, one of RESIDUAL_BASES
    residual_gate: str = "search"  # apf_residual: where the correction acts, one of RESIDUAL_GATES
    sim_dt: float = 0.02  # s, RK4 step of the physics
    ctrl_dt: float | None = None  # s, agent step; default: the action type's default_ctrl_dt
    episode_seconds: float = 35.0
    success_tolerance: float = 0.1  # m, final formation error that counts as formed
    bounds: Bounds = field(default_factory=Bounds)
    reward: RewardWeights = field(default_factory=RewardWeights)
    quad: QuadParams = field(default_factory=QuadParams)
    gains: Gains = field(default_factory=Gains)
    limits: Limits = field(default_factory=Limits)
    apf: APFParams = field(default_factory=APFParams)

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
    def max_steps(self) -> int:
        return int(round(self.episode_seconds / self.agent_dt))

    @property
    def neighbors_observed(self) -> int:
        return min(self.num_agents - 1, 6) if self.num_neighbors is None else int(self.num_neighbors)

    @functools.cached_property
    def observation_layout(self) -> ObservationLayout:
        """Where each quantity sits in an agent's observation (guidance entries for apf_residual)."""
        return ObservationLayout(self.neighbors_observed, int(self.num_obstacles_observed), self.sensing_radius,
                                 guidance=self.action.observes_guidance)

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
            elif self.start == "line":
                # Abreast, in the order of the slots across the path, so that no two lanes cross.
                y = np.empty(n)
                y[np.argsort(slots[:, 1], kind="stable")] = (np.arange(n) - (n - 1) / 2) * self.formation_spacing
                xy = np.stack([np.full(n, slots[:, 0].min() - self.start_offset), y + self.path.position(0.0)[1]], -1)
            else:
                raise ValueError(f"unknown start {self.start!r}; valid: 'line', 'slots' or an (N, 2) array")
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
    def validate(self) -> "FormationConfig":
        """Raise ValueError naming the problem if the configuration cannot be flown."""
        if int(self.num_agents) != self.num_agents or self.num_agents < 1:
            raise ValueError(f"num_agents must be a positive integer, got {self.num_agents!r}")
        action_type(self.action_type)  # raises, listing the valid names
        for name in ("sim_dt", "episode_seconds", "quad_radius", "sensing_radius", "altitude", "success_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if self.start_noise < 0 or self.start_offset < 0:
            raise ValueError("start_noise and start_offset must be non-negative")
        dt = self.agent_dt
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"ctrl_dt must be a positive number of seconds, got {self.ctrl_dt!r}")
        ratio = dt / self.sim_dt
        if abs(ratio - round(ratio)) > 1e-9 * max(ratio, 1) or round(ratio) < 1:
            raise ValueError(f"ctrl_dt ({dt} s) must be a whole multiple of sim_dt ({self.sim_dt} s); "
                             f"it is {ratio:.6g} times it")
        if self.max_steps < 1:
            raise ValueError(f"episode_seconds ({self.episode_seconds}) is shorter than one agent step ({dt} s)")
        if self.neighbors_observed < 0 or self.neighbors_observed > self.num_agents - 1:
            raise ValueError(f"num_neighbors must be in [0, {self.num_agents - 1}], got {self.num_neighbors!r}")
        if int(self.num_obstacles_observed) != self.num_obstacles_observed or self.num_obstacles_observed < 0:
            raise ValueError(f"num_obstacles_observed must be a non-negative integer, got {self.num_obstacles_observed!r}")
        if self.residual_base not in RESIDUAL_BASES:
            raise ValueError(f"unknown residual_base {self.residual_base!r}; valid: {RESIDUAL_BASES}")
        if self.residual_gate not in RESIDUAL_GATES:
            raise ValueError(f"unknown residual_gate {self.residual_gate!r}; valid: {RESIDUAL_GATES}")
        for name in ("position_range", "residual_range"):
            pr = tuple(getattr(self, name))
            if len(pr) != 2 or not all(np.isfinite(v) and v > 0 for v in pr):
                raise ValueError(f"{name} must be two positive numbers (xy, z) in m, got {pr!r}")
        path = self.path  # raises on a bad path spec
        offsets = self.offsets()  # raises on a bad formation
        if self.num_agents > 1:
            d = np.linalg.norm(offsets[:, None, :2] - offsets[None, :, :2], axis=-1) + np.eye(self.num_agents) * 1e9
            if d.min() < 2 * self.quad_radius:
                raise ValueError(f"formation slots are {d.min():.3f} m apart, closer than two quadrotor radii "
                                 f"({2 * self.quad_radius} m)")
        start = self.start_positions()
        if not np.all(self.bounds.contains(start)):
            raise ValueError(f"start positions {start.tolist()} lie outside the bounds {self.bounds}")
        if self.altitude <= self.bounds.z[0] or self.altitude >= self.bounds.z[1]:
            raise ValueError(f"altitude {self.altitude} m is outside the bounds' z range {self.bounds.z}")
        if self.num_agents > 1:
            ds = np.linalg.norm(start[:, None, :2] - start[None, :, :2], axis=-1) + np.eye(self.num_agents) * 1e9
            if ds.min() < 2 * (self.quad_radius + self.start_noise):
                raise ValueError(f"start positions are {ds.min():.3f} m apart: they may touch after the "
                                 f"start_noise of {self.start_noise} m")
        if not callable(self.obstacles):
            obs = self.static_obstacles()
            if not np.all(np.isfinite(obs)) or np.any(obs[:, 2] <= 0):
                raise ValueError("obstacles must be finite (x, y, radius) triples with radius > 0")
            if len(obs):
                clear = np.linalg.norm(start[:, None, :2] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
                bad = np.argwhere(clear < self.quad_radius + self.start_noise)
                if len(bad):
                    i, j = bad[0]
                    raise ValueError(f"obstacle {j} {tuple(obs[j])} overlaps the start position of quad_{i} "
                                     f"{tuple(start[i, :2])} (with quad_radius and start_noise)")
        else:
            _ = self.obstacle_capacity
        _ = path
        return self


def _fields() -> list[str]:
    return [f.name for f in dataclasses.fields(FormationConfig)]


def from_dict(values: Mapping[str, Any]) -> FormationConfig:
    """A validated config from a flat mapping; unknown keys raise, listing the valid ones."""
    valid = _fields()
    unknown = sorted(set(values) - set(valid))
    if unknown:
        raise TypeError(f"unknown config key(s) {unknown}; valid keys: {sorted(valid)}")
    v = dict(values)
    for key, cls in (("reward", RewardWeights), ("bounds", Bounds), ("quad", QuadParams),
                     ("gains", Gains), ("limits", Limits), ("apf", APFParams)):
        if isinstance(v.get(key), Mapping):
            sub = dict(v[key])
            names = [f.name for f in dataclasses.fields(cls)]
            bad = sorted(set(sub) - set(names))
            if bad:
                raise TypeError(f"unknown {key} key(s) {bad}; valid: {names}")
            v[key] = cls(**sub)
    for key in ("obstacles",):
        if key in v and not callable(v[key]):
            v[key] = tuple(tuple(float(c) for c in row) for row in np.asarray(v[key], dtype=np.float64).reshape(-1, 3))
    for key in ("formation", "start"):
        if key in v and not isinstance(v[key], str):
            v[key] = tuple(map(tuple, np.asarray(v[key], dtype=np.float64).tolist()))
    for key in ("position_range", "residual_range"):
        if key in v:
            v[key] = tuple(float(x) for x in v[key])
    return FormationConfig(**v).validate()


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
