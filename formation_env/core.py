"""The batched simulation behind every entry point: ``B`` environments of ``N`` quadrotors.

State is ``(B, N, 12)``; one :meth:`FormationCore.step` advances every environment by one agent
step (``substeps`` RK4 steps of the physics), moves the virtual leaders, tests collisions and
returns observations, rewards and the per-agent end flags as arrays. The PettingZoo env is a
core with ``B = 1``; the vector and SB3 entry points use larger batches. Nothing here resets by
itself: callers reset the environments whose episode is over with :meth:`FormationCore.reset`
and a mask, each from its own random generator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from formation_env import kernels
from formation_env import validation as V
from formation_env.config import FormationConfig, destination_slots
from formation_env.guidance import repulsors, residual_guidance, safe_setpoint
from formation_env.observations import observe
from formation_env.rewards import TERMS, weights_array

METRICS = (
    "success", "obstacle_collisions", "agents_collided", "inter_agent_collisions", "crashes",
    "formation_rmse", "final_formation_error", "min_obstacle_clearance", "time_to_goal", "return", "length",
)


@dataclass
class StepResult:
    """What one batched step produces. Shapes: B environments, N agents, D observation size."""

    obs: NDArray[np.float32]  # (B, N, D); zeros for agents that were out of the episode already
    reward: NDArray[np.float64]  # (B, N)
    terms: dict[str, NDArray[np.float64]]  # each (B, N)
    terminated: NDArray[np.bool_]  # (B, N): the agent's episode ended in this step
    truncated: NDArray[np.bool_]  # (B,): time limit reached
    active: NDArray[np.bool_]  # (B, N): the agent flew during this step
    done: NDArray[np.bool_]  # (B,): the environment's episode is over
    slot_error: NDArray[np.float64]  # (B, N) m
    clearance: NDArray[np.float64]  # (B, N) m, to the nearest obstacle or quadrotor surface
    obstacle_collision: NDArray[np.bool_]  # (B, N)
    agent_collision: NDArray[np.bool_]  # (B, N)
    crashed: NDArray[np.bool_]  # (B, N): ground or flipped
    out_of_bounds: NDArray[np.bool_]  # (B, N)
    # The same per-agent values packed (the fields above are views of these), for callers that read
    # one environment's row of all of them: (8, B, N) slot_error, clearance, reward and the terms in
    # TERMS order; (5, B, N) terminated, obstacle_collision, agent_collision, crashed, out_of_bounds.
    real: NDArray[np.float64]
    events: NDArray[np.bool_]


class FormationCore:
    """``num_envs`` formation environments stepped together."""

    def __init__(self, config: FormationConfig, num_envs: int = 1):
        num_envs = V.integer("num_envs", num_envs, 1, V.MAX_ENV_AGENTS // config.num_agents)
        self.config = config.validate()
        c = self.config
        self.num_envs = b = int(num_envs)
        self.num_agents = n = c.num_agents
        self.path = c.path
        self.offsets = c.offsets()
        self._offsets_xy = np.ascontiguousarray(self.offsets[:, :2])
        self.start = c.start_positions()
        self._destinations = destination_slots(c)
        self.layout = c.observation_layout
        self.action_dim = 4 if c.action_type == "thrust_torque" else 3
        self.dt = c.agent_dt
        self.max_steps = c.max_steps
        self._P = c.quad.as_array()
        self._K = c.gains.as_array()
        self._L = c.limits.as_array(c.quad)
        self._bounds = c.bounds.as_array()
        m = c.obstacle_capacity
        self.obstacles = np.zeros((b, m, 3))
        self.obstacle_mask = np.zeros((b, m), dtype=bool)
        if not callable(c.obstacles) and m:
            self.obstacles[:] = c.static_obstacles()
            self.obstacle_mask[:] = True
        self.state = np.zeros((b, n, 12))
        self.alive = np.zeros((b, n), dtype=bool)
        self.steps = np.zeros(b, dtype=np.int64)
        self._leader_table = self.leader(np.arange(self.max_steps + 1) * self.dt)
        # The first agent step at which the leader has reached its destination (never, for a closed path).
        d = self.path.duration
        self._goal_step = int(np.ceil((d - 1e-9) / self.dt)) if np.isfinite(d) else np.iinfo(np.int64).max
        self.rngs: list[np.random.Generator | None] = [None] * b
        # Per-environment episode accumulators (5, B), updated by kernels.assess: squared slot errors
        # and their count, touching pairs, mean reward, least obstacle clearance; and the OR of the
        # agents' end flags (bits: 1 obstacle, 2 agent, 4 crash, 8 out of bounds).
        self._acc = np.zeros((5, b))
        self._acc[4] = np.inf
        self._flags = np.zeros((b, n), dtype=np.int64)
        # The kernels' scalars (see kernels._assess) and the scratch arrays every step reuses.
        self._prm = np.array([c.altitude, c.sensing_radius, c.quad_radius, c.agent_dt, c.success_tolerance])
        self._scratch = kernels.Scratch(b * n, self.layout.num_neighbors, self.layout.num_obstacles)
        self._W = weights_array(c.reward)
        if c.action_type in ("position", "apf_residual"):
            self._mode = kernels.POSITION
            pxy, pz = c.position_range
            self._scale, self._offset = np.array([pxy, pxy, pz, 0.0]), np.zeros(4)
            rxy, rz = c.residual_range
            self._residual = np.array([rxy, rxy, rz])
        else:
            self._mode = kernels.THRUST_TORQUE
            half = 0.5 * c.limits.max_thrust(c.quad)
            lim = c.limits
            self._scale = np.array([half, lim.max_torque_xy, lim.max_torque_xy, lim.max_torque_z])
            self._offset = np.array([half, 0.0, 0.0, 0.0])
        self._goal_time = np.full(b, np.inf)
        self._last_err = np.full((b, n), np.nan)
        self._obs = np.zeros((b, n, self.layout.dim), dtype=np.float32)  # the last observation handed out
        # apf_residual: what the APF search made of the last observation (which shows the first two),
        # for the next step: the setpoint relative to the quadrotor (B, N, 3), whether the correction
        # acts (B, N), and the sensed repulsors (positions (B, N, R, 2), contact radii and presence).
        r = self.layout.num_neighbors + self.layout.num_obstacles
        self._guidance = (np.zeros((b, n, 3)), np.zeros((b, n), dtype=bool), np.zeros((b, n, r, 2)),
                          np.zeros((b, n, r)), np.zeros((b, n, r), dtype=bool))

    # ------------------------------------------------------------------ leader
    def time(self) -> NDArray[np.float64]:
        """Episode time (B,) in s."""
        return self.steps * self.dt

    def slots(self, t: NDArray | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Slot positions and velocities (B, N, 3) at times ``t`` (B,) (default: now)."""
        t = self.time() if t is None else t
        lp, lv = self.path.sample(t)
        pos = np.empty((len(t), self.num_agents, 3))
        pos[..., :2] = lp[:, None, :] + self.offsets[None, :, :2]
        pos[..., 2] = self.config.altitude
        vel = np.zeros_like(pos)
        vel[..., :2] = lv[:, None, :]
        return pos, vel

    # ------------------------------------------------------------------- reset
    def reset(self, mask: NDArray | None = None, seeds: Sequence[int | None] | None = None,
              in_place: bool = False) -> NDArray[np.float32]:
        """Start a new episode in the environments where ``mask`` (B,) holds (default: all).

        ``seeds`` (one per environment of the batch, or per masked one) reseeds their generators;
        ``None`` keeps a generator's stream going (or makes one from fresh entropy the first time).
        Returns the observations (B, N, D) of the whole batch: a new array, or with ``in_place``
        the array the last ``step`` or ``reset`` returned, its reset rows overwritten (no copy of
        the batch; for callers that are done with those rows).
        """
        b = self.num_envs
        mask = np.ones(b, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (b,):
            raise ValueError(f"reset mask must have shape ({b},), got {mask.shape}")
        idx = np.flatnonzero(mask)
        if seeds is not None:
            seeds = list(seeds)
            if len(seeds) not in (b, len(idx)):
                raise ValueError(f"expected {b} seeds (or {len(idx)}, one per reset env), got {len(seeds)}")
            if len(seeds) == b and len(idx) != b:
                seeds = [seeds[i] for i in idx]
            seeds = [V.seed(s, f"seeds[{k}]") for k, s in enumerate(seeds)]
        c = self.config
        n = self.num_agents
        noise = np.empty((len(idx), n, 2))
        for k, e in enumerate(idx):  # each environment draws from its own generator
            seed = None if seeds is None else seeds[k]
            if seed is not None or self.rngs[e] is None:
                self.rngs[e] = np.random.default_rng(seed)
            rng = self.rngs[e]
            noise[k] = rng.uniform(-c.start_noise, c.start_noise, size=(n, 2))
            if callable(c.obstacles):  # every generated layout checked, on the starts it flies from
                gen = V.check_layout(c.obstacles(rng), self.obstacles.shape[1], self.start[:, :2] + noise[k],
                                     self._destinations, c.quad_radius,
                                     f"scenario {c.scenario!r} (environment {e}, seed {seed!r})")
                self.obstacles[e] = 0.0
                self.obstacles[e, : len(gen)] = gen
                self.obstacle_mask[e] = False
                self.obstacle_mask[e, : len(gen)] = True
        start = np.zeros((len(idx), n, 12))
        start[:, :, 0:3] = self.start
        start[:, :, 0:2] += noise
        self.state[idx] = start
        self.alive[idx] = True
        self.steps[idx] = 0
        self._acc[:4, idx] = 0.0
        self._acc[4, idx] = np.inf
        self._flags[idx] = 0
        self._goal_time[idx] = np.inf
        # Sense the reset environments only; the others keep the observation of their last step.
        obs, err = self._sense(idx, self.alive[idx])
        if self.layout.guidance:
            for cached, new in zip(self._guidance, self._guide(obs)):
                cached[idx] = new
        self._last_err[idx] = err
        full = self._obs if in_place else self._obs.copy()
        full[idx] = obs
        self._obs = full
        return full

    def leader(self, t: NDArray | None = None) -> NDArray[np.float64]:
        """The virtual leaders' ``x, y, vx, vy`` (B, 4) at times ``t`` (B,) (default: now, from the
        table of the path at every agent step, which the constructor samples once)."""
        if t is None:
            return self._leader_table[self.steps]
        lp, lv = self.path.sample(t)
        return np.concatenate([lp, lv], axis=-1)

    def observe(self) -> NDArray[np.float32]:
        """Observations (B, N, D) of the current state, the live agents sensed."""
        obs = self._sense(slice(None), self.alive)[0]
        if self.layout.guidance:
            self._guide(obs)
        return obs

    def _guide(self, obs: NDArray[np.float32]) -> tuple[NDArray, ...]:
        """apf_residual: the APF + PD setpoint of each observation and whether the correction acts
        (the AP search runs: a repulsor is near; with ``residual_gate="diverted"``, and its setpoint
        is not the slot target), written into the observation's guidance entries; returns them and
        the repulsors they came from (see ``self._guidance``). Agents not sensed (all-zero
        observations) get a zero setpoint and no correction."""
        c = self.config
        reps = repulsors(obs, self.layout, c.quad_radius)
        base, near = residual_guidance(obs, self.layout, c, reps)
        g = self.layout.guidance_slice
        low, high = self.layout._bounds
        obs[..., g.start : g.start + 3] = np.clip(base, low[g][:3], high[g][:3])
        obs[..., g.start + 3] = near
        return (base, near, *reps)

    def _sense(self, envs, sensed):
        """Sense environments ``envs`` (an index or slice), the agents ``sensed`` (len(envs), N) visible."""
        return observe(self.layout, self.state[envs], sensed, self._leader_table[self.steps[envs]], self.offsets,
                       self.config.altitude, self.obstacles[envs], self.obstacle_mask[envs], self.config.quad_radius)

    # -------------------------------------------------------------------- step
    def step(self, actions: NDArray) -> StepResult:
        """Advance every environment by one agent step. ``actions`` (B, N, A), clipped to [-1, 1]."""
        c = self.config
        b, n = self.num_envs, self.num_agents
        # Reset first, within the episode, actions real, of this shape and finite (names env and agent).
        actions = V.step_actions(actions, (b, n, self.action_dim), self.rngs, self.steps, self.max_steps)
        if c.action_type == "apf_residual":
            # The paper's APF + PD setpoint from the observation the agents just had (its guidance
            # entries), corrected. The correction acts where the AP search runs (a repulsor near);
            # elsewhere the setpoint is the baseline's, so that the formation's precision at its slots
            # is the baseline's too.
            base, near, *reps = self._guidance
            setpoint = base + np.clip(actions, -1.0, 1.0) * self._residual * near[..., None]
            if c.residual_safety:  # the APF's own admissibility, applied to the corrected setpoint
                setpoint = safe_setpoint(tuple(reps), c.apf, setpoint, base)
            flat_actions = (setpoint / self._scale[:3]).reshape(b * n, -1)
        else:
            flat_actions = np.ascontiguousarray(actions).reshape(b * n, -1)
        active = self.alive.copy()
        flat_active = active.reshape(-1)
        state = self.state.reshape(b * n, 12)
        min_clear, min_z = kernels.advance(
            state, flat_actions, self._mode, self._scale, self._offset, flat_active, n, self.obstacles,
            self.obstacle_mask, c.quad_radius, self._P, self._K, self._L, c.sim_dt, c.substeps, self._scratch)
        self.steps += 1
        # Sensing, tests, rewards and the episode's bookkeeping (alive, end flags, accumulators,
        # time to goal) in one compiled pass.
        obs, real, events, env_out = kernels.assess(
            state, flat_active, self._leader_table[self.steps], self._offsets_xy, self.obstacles, self.obstacle_mask,
            n, self.layout.num_neighbors, self.layout.num_obstacles, self._prm, self.layout._bounds, min_clear, min_z,
            actions.reshape(b * n, -1), self._bounds, self._W, self.alive.reshape(-1), self._flags.reshape(-1),
            self._last_err.reshape(-1), self._acc, self.steps, self._goal_time, self.max_steps, self._goal_step,
            self._scratch)
        obs = obs.reshape(b, n, -1)
        if self.layout.guidance:
            self._guidance = self._guide(obs)
        self._obs = obs
        real = real.reshape(8, b, n)
        events = events.reshape(5, b, n)
        return StepResult(obs, real[2], dict(zip(TERMS, real[3:])), events[0], env_out[0], active, env_out[1],
                          real[0], real[1], events[1], events[2], events[3], events[4], real, events)

    # ----------------------------------------------------------------- metrics
    def episode_metrics(self, env: int) -> dict[str, float]:
        """Metrics of environment ``env``'s episode so far (call at its end, before a reset).

        Never NaN: a time to goal never reached, a clearance with no obstacle, an error with no
        agent left are ``inf``.
        """
        return self.episode_metrics_of([env])[0]

    def episode_metrics_of(self, envs: Sequence[int] | NDArray) -> list[dict[str, float]]:
        """:meth:`episode_metrics` of several environments at once (one dict each, in order)."""
        envs = np.asarray(envs, dtype=np.int64)
        c = self.config
        final = _formation_error(self._last_err[envs])
        sq, count, pairs, ret, min_clear = (a[envs] for a in self._acc)
        f = self._flags[envs]
        collided = (f & 3) != 0
        crashed = (f & 12) != 0
        complete = np.full(len(envs), self.path.duration == np.inf) | (self.time()[envs] >= self.path.duration - 1e-9)
        success = ~collided.any(axis=1) & ~crashed.any(axis=1) & complete & (final < c.success_tolerance)
        with np.errstate(invalid="ignore", divide="ignore"):
            rmse = np.where(count > 0, np.sqrt(sq / np.maximum(count, 1.0)), np.inf)
        columns = {
            "success": success.astype(float),
            "obstacle_collisions": ((f & 1) != 0).sum(axis=1).astype(float),
            "agents_collided": collided.sum(axis=1).astype(float),
            "inter_agent_collisions": pairs,
            "crashes": crashed.sum(axis=1).astype(float),
            "formation_rmse": rmse,
            "final_formation_error": final,
            "min_obstacle_clearance": min_clear,
            "time_to_goal": self._goal_time[envs],
            "return": ret,
            "length": self.steps[envs].astype(float),
        }
        keys = list(columns)
        return [dict(zip(keys, row)) for row in zip(*(np.asarray(v, dtype=float).tolist() for v in columns.values()))]

    def global_state(self) -> NDArray[np.float32]:
        """Centralised-critic state (B, S): every agent's 12-d state (dead agents zero), alive
        flags, leader position and velocity, time fraction, padded obstacles (x, y, r, present)."""
        slot_pos, slot_vel = self.slots()
        lead = np.concatenate([slot_pos[:, 0, :2] - self.offsets[0, :2], slot_vel[:, 0, :2]], axis=-1)
        s = np.where(self.alive[..., None], self.state, 0.0).reshape(self.num_envs, -1)
        obst = np.concatenate([self.obstacles, self.obstacle_mask[..., None]], axis=-1).reshape(self.num_envs, -1)
        frac = (self.steps / self.max_steps)[:, None]
        return np.clip(np.concatenate([s, self.alive.astype(float), lead, frac, obst], axis=-1), -1e4, 1e4).astype(np.float32)

    @property
    def state_dim(self) -> int:
        return self.num_agents * 13 + 5 + 4 * self.obstacles.shape[1]


def _formation_error(slot_error: NDArray) -> NDArray:
    """RMS slot error over the live agents (B, N) -> (B,); inf where none is alive (NaN marks dead)."""
    ok = ~np.isnan(slot_error)
    count = ok.sum(axis=1)
    sq = np.where(ok, slot_error, 0.0) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt(sq.sum(axis=1) / np.maximum(count, 1)), np.inf)
