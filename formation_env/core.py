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
from formation_env.config import FormationConfig
from formation_env.observations import ObservationLayout, observe
from formation_env.rewards import reward_terms, total
from formation_env.world import crashed as crashed_test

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


class FormationCore:
    """``num_envs`` formation environments stepped together."""

    def __init__(self, config: FormationConfig, num_envs: int = 1):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.config = config.validate()
        c = self.config
        self.num_envs = b = int(num_envs)
        self.num_agents = n = c.num_agents
        self.path = c.path
        self.offsets = c.offsets()
        self.start = c.start_positions()
        self.layout = ObservationLayout(c.neighbors_observed, int(c.num_obstacles_observed), c.sensing_radius)
        self.action_dim = 3 if c.action_type == "position" else 4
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
        self.rngs: list[np.random.Generator | None] = [None] * b
        self._acc = {k: np.zeros(b) for k in ("sq_err", "err_n", "pairs", "ret")}
        self._acc_agents = {k: np.zeros((b, n), dtype=bool) for k in ("obstacle", "agent", "crash")}
        self._min_clear = np.full(b, np.inf)
        self._goal_time = np.full(b, np.inf)
        self._last_err = np.full((b, n), np.nan)
        self._cmd = np.zeros((b * n, 7))
        self._obs = np.zeros((b, n, self.layout.dim), dtype=np.float32)  # the last observation handed out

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
    def reset(self, mask: NDArray | None = None, seeds: Sequence[int | None] | None = None) -> NDArray[np.float32]:
        """Start a new episode in the environments where ``mask`` (B,) holds (default: all).

        ``seeds`` (one per environment of the batch, or per masked one) reseeds their generators;
        ``None`` keeps a generator's stream going (or makes one from fresh entropy the first time).
        Returns the observations (B, N, D) of the whole batch.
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
        c = self.config
        n = self.num_agents
        noise = np.empty((len(idx), n, 2))
        for k, e in enumerate(idx):  # each environment draws from its own generator
            seed = None if seeds is None else seeds[k]
            if seed is not None or self.rngs[e] is None:
                self.rngs[e] = np.random.default_rng(seed)
            rng = self.rngs[e]
            noise[k] = rng.uniform(-c.start_noise, c.start_noise, size=(n, 2))
            if callable(c.obstacles):
                gen = np.asarray(c.obstacles(rng), dtype=np.float64).reshape(-1, 3)
                if len(gen) > self.obstacles.shape[1]:
                    raise ValueError(f"the obstacle generator made {len(gen)} obstacles, more than max_obstacles="
                                     f"{self.obstacles.shape[1]}")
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
        for a in self._acc.values():
            a[idx] = 0.0
        for a in self._acc_agents.values():
            a[idx] = False
        self._min_clear[idx] = np.inf
        self._goal_time[idx] = np.inf
        # Sense the reset environments only; the others keep the observation of their last step.
        obs, err, _, _ = self._sense(idx, self.alive[idx])
        self._last_err[idx] = err
        full = self._obs.copy()
        full[idx] = obs
        self._obs = full
        return full

    def leader(self, t: NDArray | None = None) -> NDArray[np.float64]:
        """The virtual leaders' ``x, y, vx, vy`` (B, 4) at times ``t`` (B,) (default: now)."""
        lp, lv = self.path.sample(self.time() if t is None else t)
        return np.concatenate([lp, lv], axis=-1)

    def observe(self) -> NDArray[np.float32]:
        """Observations (B, N, D) of the current state, the live agents sensed."""
        return self._sense(slice(None), self.alive)[0]

    def _sense(self, envs, sensed):
        """Sense environments ``envs`` (an index or slice), the agents ``sensed`` (len(envs), N) visible."""
        return observe(self.layout, self.state[envs], sensed, self.leader(self.time()[envs]), self.offsets,
                       self.config.altitude, self.obstacles[envs], self.obstacle_mask[envs], self.config.quad_radius)

    # -------------------------------------------------------------------- step
    def commands(self, actions: NDArray) -> NDArray[np.float64]:
        """Physical commands (B*N, 7) for normalised actions (B, N, A), clipped to [-1, 1]."""
        a = np.clip(actions, -1.0, 1.0).reshape(-1, self.action_dim)
        c = self.config
        cmd = self._cmd
        cmd[:] = 0.0
        if c.action_type == "position":
            pxy, pz = c.position_range
            cmd[:, 0:3] = self.state.reshape(-1, 12)[:, 0:3] + a * np.array([pxy, pxy, pz])
        else:
            lim = c.limits
            cmd[:, 0] = (a[:, 0] + 1.0) * 0.5 * lim.max_thrust(c.quad)
            cmd[:, 1:3] = a[:, 1:3] * lim.max_torque_xy
            cmd[:, 3] = a[:, 3] * lim.max_torque_z
        return cmd

    def step(self, actions: NDArray) -> StepResult:
        """Advance every environment by one agent step. ``actions`` (B, N, A) in [-1, 1]."""
        c = self.config
        b, n = self.num_envs, self.num_agents
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (b, n, self.action_dim):
            raise ValueError(f"actions must have shape {(b, n, self.action_dim)}, got {actions.shape}")
        active = self.alive.copy()
        mode = kernels.CLOSED_LOOP if c.action_type == "position" else kernels.OPEN_LOOP
        flat = self.state.reshape(b * n, 12)
        min_clear, min_z = kernels.advance(
            flat, self.commands(actions), mode, active.reshape(-1), n, self.obstacles, self.obstacle_mask,
            c.quad_radius, self._P, self._K, self._L, c.sim_dt, c.substeps)
        min_clear = min_clear.reshape(b, n)
        min_z = min_z.reshape(b, n)
        self.steps += 1

        # One pass senses (the agents that flew in this step), and measures slot errors and distances.
        obs, slot_error, nearest, touching = self._sense(slice(None), active)
        obstacle_collision = active & (min_clear < 0.0)
        agent_collision = active & (nearest < 2.0 * c.quad_radius)
        crash = active & (crashed_test(self.state, c.bounds.z[0]) | (min_z <= c.bounds.z[0]))
        out = active & ~crash & ~self._inside()
        terminated = obstacle_collision | agent_collision | crash | out
        clearance = np.minimum(min_clear, nearest - 2.0 * c.quad_radius)

        terms = reward_terms(c.reward, active, slot_error, obstacle_collision | agent_collision, crash | out,
                             actions, clearance)
        reward = total(terms)
        self.alive &= ~terminated
        truncated = self.steps >= self.max_steps
        done = truncated | ~self.alive.any(axis=1)

        # Episode metrics.
        live = self.alive
        self._last_err = np.where(live, slot_error, np.nan)
        self._acc["sq_err"] += np.nansum(self._last_err**2, axis=1)
        self._acc["err_n"] += live.sum(axis=1)
        self._acc["pairs"] += touching.sum(axis=1)
        self._acc["ret"] += reward.mean(axis=1)
        self._acc_agents["obstacle"] |= obstacle_collision
        self._acc_agents["agent"] |= agent_collision
        self._acc_agents["crash"] |= crash | out
        self._min_clear = np.minimum(self._min_clear, min_clear.min(axis=1))  # inf for agents that did not fly
        at_goal = self.time() >= self.path.duration - 1e-9
        if at_goal.any():
            formed = _formation_error(self._last_err) < c.success_tolerance
            newly = np.isinf(self._goal_time) & formed & at_goal & live.all(axis=1)
            self._goal_time[newly] = self.time()[newly]
        self._obs = obs  # agents already out of the episode observe zeros (the kernel skips them)
        return StepResult(obs, reward, terms, terminated, truncated, active, done, slot_error,
                          clearance, obstacle_collision, agent_collision, crash, out)

    def _inside(self) -> NDArray[np.bool_]:
        """Whether each agent (B, N) is inside the bounds."""
        p = self.state[..., 0:3]
        b = self._bounds
        return ((p[..., 0] >= b[0, 0]) & (p[..., 0] <= b[0, 1]) & (p[..., 1] >= b[1, 0]) & (p[..., 1] <= b[1, 1])
                & (p[..., 2] >= b[2, 0]) & (p[..., 2] <= b[2, 1]))

    # ----------------------------------------------------------------- metrics
    def episode_metrics(self, env: int) -> dict[str, float]:
        """Metrics of environment ``env``'s episode so far (call at its end, before a reset).

        Never NaN: a time to goal never reached, a clearance with no obstacle, an error with no
        agent left are ``inf``.
        """
        c = self.config
        final = float(_formation_error(self._last_err[env : env + 1])[0])
        collided = self._acc_agents["obstacle"][env] | self._acc_agents["agent"][env]
        crashed = self._acc_agents["crash"][env]
        complete = self.path.duration == np.inf or self.time()[env] >= self.path.duration - 1e-9
        success = bool(not collided.any() and not crashed.any() and complete and final < c.success_tolerance)
        n = self._acc["err_n"][env]
        return {
            "success": float(success),
            "obstacle_collisions": float(self._acc_agents["obstacle"][env].sum()),
            "agents_collided": float(collided.sum()),
            "inter_agent_collisions": float(self._acc["pairs"][env]),
            "crashes": float(crashed.sum()),
            "formation_rmse": float(np.sqrt(self._acc["sq_err"][env] / n)) if n else float("inf"),
            "final_formation_error": final,
            "min_obstacle_clearance": float(self._min_clear[env]),
            "time_to_goal": float(self._goal_time[env]),
            "return": float(self._acc["ret"][env]),
            "length": float(self.steps[env]),
        }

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
