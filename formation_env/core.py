"""The batched simulation behind every entry point: ``B`` environments of ``N`` quadrotors.

State is ``(B, N, 12)``; one :meth:`FormationCore.step` advances every environment by one agent
step (``substeps`` RK4 steps of the physics), moves the virtual leaders, tests collisions and
returns observations, rewards and the per-agent end flags as arrays. The PettingZoo env is a
core with ``B = 1``; the vector and SB3 entry points use larger batches. Nothing here resets by
itself: callers reset the environments whose episode is over with :meth:`FormationCore.reset`
and a mask, each from its own random generator.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env import kernels
from formation_env import validation as V
from formation_env.airframes import ROTORS
from formation_env.config import FormationConfig, destination_slots
from formation_env.dynamics import POS, STATE_DIM, X, Y
from formation_env.formation import assign_slots
from formation_env.kernels import draws
from formation_env.kernels.inputs import step_inputs_ok
from formation_env.kernels.layouts import layout_clear, layouts_clear
from formation_env.kernels.records import (
    ACC_MIN_CLEARANCE,
    ACC_ROWS,
    ENV_DONE,
    ENV_TRUNCATED,
    EVENT_AGENT,
    EVENT_CRASH,
    EVENT_OBSTACLE,
    EVENT_OUT_OF_BOUNDS,
    EVENT_ROWS,
    EVENT_TERMINATED,
    FLAG_OBSTACLE,
    FLAGS_COLLIDED,
    FLAGS_CRASHED,
    POSITION,
    REAL_CLEARANCE,
    REAL_REWARD,
    REAL_ROWS,
    REAL_SLOT_ERROR,
    REAL_TERMS,
    SETPOINT,
    Command,
    Episode,
    Formation,
    Rules,
    Vehicle,
    World,
    nearest_scratch,
)
from formation_env.randomisation import generator_pointers, generator_table
from formation_env.rewards import TERMS, weights_array
from formation_env.rotorcore import RotorLevel
from formation_env.sensing import Sensing, hold_action
from formation_env.simulate import observe, sensor_of
from formation_env.threads import start_numba_threads, torch_threads_kept

METRICS = (
    "success",
    "obstacle_collisions",
    "agents_collided",
    "inter_agent_collisions",
    "crashes",
    "formation_rmse",
    "final_formation_error",
    "min_obstacle_clearance",
    "time_to_goal",
    "return",
    "length",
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
    # one environment's row of all of them: rows REAL_* (REAL_ROWS, B, N) and EVENT_* (EVENT_ROWS,
    # B, N) of formation_env.kernels.records.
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
        # Each agent's slot (B, N) and that slot's offset, one row per agent (B N, 2), as the
        # compiled step reads them: slot i for agent i, or the reset's assignment (slot_assignment).
        self.slot_of = np.tile(np.arange(n, dtype=np.int64), (b, 1))
        self._offsets_xy = np.ascontiguousarray(np.tile(self.offsets[:, :2], (b, 1)))
        self.start = c.start_positions()
        self._destinations = destination_slots(c)
        self.layout = c.observation_layout
        self.action = c.action
        self.action_dim = self.action.dim
        self.dt = c.agent_dt
        self.max_steps = c.max_steps
        m = c.obstacle_capacity
        self.obstacles = np.zeros((b, m, 3))
        self.obstacle_mask = np.zeros((b, m), dtype=bool)
        if not callable(c.obstacles) and m:
            self.obstacles[:] = c.static_obstacles()
            self.obstacle_mask[:] = True
        self.state = np.zeros((b, n, STATE_DIM))
        self.alive = np.zeros((b, n), dtype=bool)
        self.steps = np.zeros(b, dtype=np.int64)
        self._leader_table = self.leader(np.arange(self.max_steps + 1) * self.dt)
        # An observation delayed by r < substeps physics steps within the agent step (sensing's
        # observation_substeps): the integrator writes the states after substeps - r of them
        # aside, and they are sensed with the leader as it was then.
        r = c.sensing.observation_substeps
        # (The rotor speeds beside the state where they are observed.)
        width = STATE_DIM + ROTORS * self.layout.rotor_speeds
        self._delayed = (np.zeros((b * n, width)), c.substeps - r - 1) if r else None
        self._leader_delayed = (
            self.leader(np.maximum(np.arange(self.max_steps + 1) * c.substeps - r, 0) * c.sim_dt)
            if r
            else self._leader_table
        )
        # The first agent step at which the leader has reached its destination (never, for a closed path).
        d = self.path.duration
        goal_step = int(np.ceil((d - 1e-9) / self.dt)) if np.isfinite(d) else np.iinfo(np.int64).max
        self.rngs: list[np.random.Generator | None] = [None] * b
        # Where each generator's state and draw functions are, for the compiled draws of a reset
        # (kernels.draws), and the generators the table points to (which it keeps alive); bound
        # again to a copy's own generators.
        self._generators = generator_table([None] * b)
        self._bound: list[np.random.Generator | None] = [None] * b
        self._noise_low = np.full(2 * n, -float(c.start_noise))
        self._noise_span = np.full(2 * n, float(c.start_noise) - -float(c.start_noise))  # as rng.uniform's
        self._goal_time = np.full(b, np.inf)
        self._last_err = np.full((b, n), np.nan)
        self._obs = np.zeros((b, n, self.layout.dim), dtype=np.float32)  # the last observation handed out
        # The episode accumulators (rows ACC_*) and the OR of each agent's end-flag bits, which the
        # compiled step updates in place (the Episode record below), and the kernels' records every step reads.
        self._acc = np.zeros((ACC_ROWS, b))
        self._acc[ACC_MIN_CLEARANCE] = np.inf
        self._flags = np.zeros((b, n), dtype=np.int64)
        self._vehicle = Vehicle(c.quad.as_array(), c.gains.as_array(), c.limits.as_array(c.quad))
        self._command = self.action.command(c)
        self._sensor = sensor_of(self.layout, c.altitude)
        self._rules = Rules(
            c.bounds.as_array(),
            weights_array(c.reward),
            float(c.agent_dt),
            float(c.success_tolerance),
            int(self.max_steps),
            goal_step,
        )
        self._nearest = nearest_scratch(b * n, self.layout.num_neighbors, self.layout.num_obstacles, n)
        self._bind_records()
        self._all_reset = False  # whether every environment has been reset once (has a generator)
        self._min_clearance, self._min_z = np.empty(b * n), np.empty(b * n)
        # The same, over the physics steps flown on the earlier action (sensing's action_substeps).
        self._min_before = (
            (np.empty(b * n), np.empty(b * n)) if c.sensing.action_substeps else (np.empty(0), np.empty(0))
        )
        # A setpoint relative to the quadrotor (POSITION) keeps, past the next step's start until
        # action_substeps switches to the next action, the absolute target it had where it took
        # over: the earlier action is flown as that SETPOINT (x, y, z, zero velocity and yaw).
        relative = c.sensing.action_substeps and self._command.mode == POSITION
        self._held_setpoint = np.zeros((b * n, 7)) if relative else None
        self._action_cache = self.action.new_cache(b, n, self.layout)
        # Noise, bias and latency of the observations and actions (None: exact and immediate).
        self._sensing = (
            Sensing(
                c.sensing,
                self.layout,
                b,
                n,
                self.dt,
                functools.partial(
                    hold_action,
                    self._command,
                    c.quad.mass,
                    c.quad.g,
                    hover_speed=c.rotors.hover_speed(c.quad) if c.rotor_level else 0.0,
                ),
            )
            if c.sensing.active
            else None
        )
        # A rotor-level airframe's rotor speeds and wind (formation_env.rotorcore); None: the paper's.
        self.rotor_level = RotorLevel(c, b, n) if c.rotor_level else None
        if b * n >= kernels.PARALLEL_THRESHOLD:  # the threaded kernels run: their pool now, torch's count kept
            with torch_threads_kept():
                start_numba_threads()
        # The rotor speeds (B, N, 4), written in place, where the observation holds them.
        self._observed_speeds = self.rotor_level.speeds if self.rotor_level and self.layout.rotor_speeds else None

    def _bind_records(self) -> None:
        """The kernels' records that hold the core's own arrays (which are only ever written in
        place): the world (its obstacles, which resets fill) and the episode's bookkeeping (views
        that the compiled step updates)."""
        self._world = World(self.num_agents, self.obstacles, self.obstacle_mask, float(self.config.quad_radius))
        self._episode = Episode(
            self.alive.reshape(-1),
            self._flags.reshape(-1),
            self._last_err.reshape(-1),
            self._acc,
            self.steps,
            self._goal_time,
        )

    # A copy (copy.deepcopy, pickle) copies each array on its own, so records of views would hold
    # copies apart from the core's arrays: they are left out and bound again to the copy's own.
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_world"], state["_episode"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_records()
        self._bound = list(self.rngs)  # the copy's generators are its own, elsewhere in memory
        self._generators = generator_table(self._bound)

    # ------------------------------------------------------------------ leader
    def time(self) -> NDArray[np.float64]:
        """Episode time (B,) in s."""
        return self.steps * np.float64(self.dt)

    def slots(self, t: NDArray | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Each agent's slot position and velocity (B, N, 3) at times ``t`` (B,) (default: now)."""
        t = self.time() if t is None else t
        lp, lv = self.path.sample(t)
        pos = np.empty((len(t), self.num_agents, 3))
        pos[..., :2] = lp[:, None, :] + self.agent_offsets
        pos[..., 2] = self.config.altitude
        vel = np.zeros_like(pos)
        vel[..., :2] = lv[:, None, :]
        return pos, vel

    # ------------------------------------------------------------------- reset
    def reset(
        self, mask: NDArray | None = None, seeds: Sequence[int | None] | None = None, in_place: bool = False
    ) -> NDArray[np.float32]:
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
        if len(idx) == 0:  # nothing to start: the last observations as they are
            return self._obs if in_place else self._obs.copy()
        c = self.config
        n = self.num_agents
        envs = idx.tolist()
        if seeds is not None:  # a new generator where seeded
            for k, e in enumerate(envs):
                if seeds[k] is not None:
                    self.rngs[e] = np.random.default_rng(seeds[k])
        rngs, bound = self.rngs, self._bound
        for e in [e for e in envs if rngs[e] is None or rngs[e] is not bound[e]]:  # new, or set from outside
            rng = rngs[e]
            if rng is None:  # the first reset unseeded: fresh entropy
                rng = rngs[e] = np.random.default_rng()
            bound[e] = rng
            self._generators[:, e] = generator_pointers(rng)
        # Each environment draws from its own generator, in this order: the start perturbation,
        # the layout, the rotor-level airframe's draws, then the sensing's (each part for the whole
        # batch at once in compiled code, the same bits as the generator's own methods).
        flat_noise = np.empty((len(idx), 2 * n))
        draws.uniforms(self._generators, idx, self._noise_low, self._noise_span, flat_noise)
        noise = flat_noise.reshape(len(idx), n, 2)
        if callable(c.obstacles):
            self._draw_layouts(idx, noise, seeds)
        if self.rotor_level is not None:
            self.rotor_level.reset_envs(idx, self._generators)
        start = np.zeros((len(idx), n, STATE_DIM))
        start[:, :, POS] = self.start
        start[:, :, X : Y + 1] += noise
        if c.slot_assignment == "hungarian":  # each env's quadrotors matched to the slots from where they start
            for k, e in enumerate(envs):
                self._match_slots(e, start[k], 0, None)
        self.state[idx] = start
        if self._held_setpoint is not None:  # the hold (a setpoint at the quadrotor) from the start
            self._held_setpoint.reshape(b, n, 7)[idx, :, :3] = start[:, :, POS]
        self.alive[idx] = True
        self.steps[idx] = 0
        self._acc[:, idx] = 0.0
        self._acc[ACC_MIN_CLEARANCE, idx] = np.inf
        self._flags[idx] = 0
        self._goal_time[idx] = np.inf
        # Sense the reset environments only; the others keep the observation of their last step.
        obs, err = self._sense(idx, self.alive[idx])
        if self._sensing is not None:  # draws after the rest of the reset: the starts are unchanged
            self._sensing.reset(obs, idx, self._generators)
        self.action.observed(obs, self._action_cache, idx, c)
        self._last_err[idx] = err
        full = self._obs if in_place else self._obs.copy()
        full[idx] = obs
        self._obs = full
        return full

    def _draw_layouts(self, idx: NDArray[np.int64], noise: NDArray, seeds: Sequence[int | None] | None) -> None:
        """Environments ``idx`` draw their obstacle layouts from their generators (all at once in
        compiled code where the generator can, ``draw_many``); every layout is checked on the
        starts it flies from (the start perturbation ``noise`` (len(idx), N, 2))."""
        c = self.config
        capacity = self.obstacles.shape[1]
        draw_layout: Any = c.obstacles  # a callable layout generator (the config's check)
        starts = self.start[None, :, :2] + noise
        many = getattr(draw_layout, "draw_many", None)
        drawn = many(self._generators, idx) if many is not None else None
        ok = None
        if drawn is not None:
            layouts, counts = drawn
            ok = layouts_clear(layouts, counts, capacity, starts, self._destinations, c.quad_radius, V.MAX_MAGNITUDE)
            if ok.all():  # the usual case: every layout in place at once (each within the capacity)
                w = min(layouts.shape[1], capacity)
                self.obstacles[idx] = 0.0
                self.obstacles[idx, :w] = layouts[:, :w]
                self.obstacle_mask[idx] = np.arange(capacity) < counts[:, None]
                return
        for k, e in enumerate(idx):
            gen = draw_layout(self.rngs[e]) if drawn is None else drawn[0][k, : drawn[1][k]]
            if ok is None or not ok[k]:
                if not layout_clear(gen, capacity, starts[k], self._destinations, c.quad_radius, V.MAX_MAGNITUDE):
                    seed = None if seeds is None else seeds[k]
                    gen = V.check_layout(  # names what fails (or passes what the one pass rounded off)
                        gen, capacity, starts[k], self._destinations, c.quad_radius,
                        f"scenario {c.scenario!r} (environment {e}, seed {seed!r})",
                    )  # fmt: skip
            self.obstacles[e] = 0.0
            self.obstacles[e, : len(gen)] = gen
            self.obstacle_mask[e] = False
            self.obstacle_mask[e, : len(gen)] = True

    def _match_slots(self, env: int, state: NDArray, step: int, live: NDArray | None) -> None:
        """Match env ``env``'s quadrotors at ``state`` (N, 12), those ``live`` (default all), to
        the slots as they are at agent step ``step`` (:func:`formation_env.formation.assign_slots`)."""
        slots = self._leader_table[step, :2] + self.offsets[:, :2]
        self.slot_of[env] = assign_slots(state[:, X : Y + 1], slots, live)
        self.agent_offsets[env] = self.offsets[self.slot_of[env], :2]

    def _rematch_slots(self, active: NDArray) -> None:
        """slot_reassign_every: the environments due re-match the quadrotors that flew the step
        (``active`` (B, N)) where they are now, to the slots where they are now."""
        due = (self.steps % self.config.slot_reassign_every == 0) & active.any(axis=1)
        for e in np.flatnonzero(due):
            self._match_slots(int(e), self.state[e], int(self.steps[e]), active[e])

    def _advance(self, state, before, kernel_actions, active):
        """The agent step's physics steps; returns ``(min_clearance, min_z)``. With sensing's
        ``action_substeps`` (``before`` not None), the first ``r`` of them on the earlier actions
        ``before``, the rest on ``kernel_actions``; the observed state of ``observation_substeps``
        captured in whichever part holds it, the clearances the least of the two parts."""
        c = self.config
        if before is None:
            return self._integrate(
                state, kernel_actions, active, 0, c.substeps, self._delayed, self._min_clearance, self._min_z
            )
        r = c.sensing.action_substeps
        first, then = self._delayed, None
        if self._delayed is not None and self._delayed[1] >= r:  # the observed state lies in the second part
            first, then = None, (self._delayed[0], self._delayed[1] - r)
        command = self._command
        if self._held_setpoint is not None:
            before, command = self._held_setpoint, Command(SETPOINT, command.scale, command.offset)
        mc, mz = self._integrate(state, before, active, 0, r, first, self._min_before[0], self._min_before[1], command)
        if self._held_setpoint is not None:  # as the kernel's POSITION command: from the state now
            scale = self._command.scale[:3]
            self._held_setpoint[:, :3] = state[:, :3] + np.clip(kernel_actions[:, :3], -1.0, 1.0) * scale
        min_clear, min_z = self._integrate(
            state, kernel_actions, active, r, c.substeps - r, then, self._min_clearance, self._min_z
        )
        np.minimum(min_clear, mc, out=min_clear)
        np.minimum(min_z, mz, out=min_z)
        return min_clear, min_z

    def _integrate(self, state, kernel_actions, active, first, count, capture, min_clearance, min_z, command=None):
        """Physics steps ``first`` to ``first + count`` of this agent step under one command (the
        action type's, unless ``command`` is given; the rotor-level airframe's wind drawn for the
        whole agent step at its first)."""
        command = self._command if command is None else command
        if self.rotor_level is None:
            return kernels.advance(
                state,
                kernel_actions,
                command,
                active,
                self._world,
                self._vehicle,
                self.config.sim_dt,
                count,
                min_clearance,
                min_z,
                capture,
            )
        return self.rotor_level.advance(
            state, kernel_actions, command, active, self._world, self._vehicle, min_clearance, min_z, capture,
            first, count,
        )  # fmt: skip

    def leader(self, t: NDArray | None = None) -> NDArray[np.float64]:
        """The virtual leaders' ``x, y, vx, vy`` (B, 4) at times ``t`` (B,) (default: now, from the
        table of the path at every agent step, which the constructor samples once)."""
        if t is None:
            return self._leader_table[self.steps]
        lp, lv = self.path.sample(t)
        return np.concatenate([lp, lv], axis=-1)

    def observe(self) -> NDArray[np.float32]:
        """Observations (B, N, D) of the current state, the live agents sensed: the true ones,
        without the sensing model's noise and latency."""
        obs = self._sense(slice(None), self.alive)[0]
        self.action.observed(obs, None, slice(None), self.config)
        return obs

    def _observe_rotors(self, obs: NDArray[np.float32], speeds: NDArray, sensed: NDArray) -> None:
        """The rotor-speed entries of ``obs`` (..., N, D): ``speeds`` (..., N, 4) rad/s scaled to
        [-1, 1] over the rotors' range, zeros for the agents not ``sensed`` (..., N)."""
        r = self.config.rotors
        mid, half = r.speed_mid_half
        scaled = np.clip((speeds - mid) / half, -1.0, 1.0)
        obs[..., self.layout.rotor_slice] = np.where(sensed[..., None], scaled, 0.0)

    def _sense(self, envs, sensed):
        """Sense environments ``envs`` (an index or slice), the agents ``sensed`` (len(envs), N)
        visible; the rotor speeds too where the observation holds them."""
        obs, err = observe(
            self.layout,
            self.state[envs],
            sensed,
            self._leader_table[self.steps[envs]],
            self.agent_offsets[envs],
            self.config.altitude,
            self.obstacles[envs],
            self.obstacle_mask[envs],
            self.config.quad_radius,
        )
        if self._observed_speeds is not None:
            self._observe_rotors(obs, self._observed_speeds[envs], sensed)
        return obs, err

    # -------------------------------------------------------------------- step
    def step(self, actions: NDArray) -> StepResult:
        """Advance every environment by one agent step. ``actions`` (B, N, A), clipped to [-1, 1]."""
        c = self.config
        b, n = self.num_envs, self.num_agents
        # Reset first, within the episode, actions real, of this shape and finite: tested in compiled
        # code, and only on failure by the validation, which names the environment and the agent.
        shape = (b, n, self.action_dim)
        actions = V.action_array(actions, shape)
        if not (self._all_reset and step_inputs_ok(actions, self.steps, self.max_steps)):
            V.step_actions(actions, shape, self.rngs, self.steps, self.max_steps)
            self._all_reset = True
        where = {"position": self.state[..., X : Y + 1]} if self.action.reads_position else {}
        kernel_actions = self.action.kernel_actions(actions, self._action_cache, c, **where)
        before = None
        if self._sensing is not None:  # the actions given action_latency steps (and action_substeps) ago
            before, kernel_actions = self._sensing.act(kernel_actions)
        active = self.alive.copy()
        flat_active = active.reshape(-1)
        state = self.state.reshape(b * n, STATE_DIM)
        world = self._world
        if self._delayed is not None:  # agents that do not fly are seen where they are
            self._delayed[0][:, :STATE_DIM] = state
            if self._observed_speeds is not None:
                self._delayed[0][:, STATE_DIM:] = self._observed_speeds.reshape(b * n, ROTORS)
        min_clear, min_z = self._advance(state, before, kernel_actions, flat_active)
        self.steps += 1
        if c.slot_reassign_every:  # before the sensing: the step's observation and reward see the new match
            self._rematch_slots(active)
        # Sensing, tests, rewards and the episode's bookkeeping (alive, end flags, accumulators,
        # time to goal) in one compiled pass.
        out, env_flags = kernels.assess(
            state,
            flat_active,
            actions.reshape(b * n, -1),
            min_clear,
            min_z,
            Formation(self._leader_table[self.steps], self._offsets_xy),
            world,
            self._sensor,
            self._rules,
            self._episode,
            self._nearest,
        )
        obs = out.obs.reshape(b, n, -1)
        speeds = self._observed_speeds
        if self._delayed is not None:  # what the sensors saw observation_substeps physics steps ago
            then = Formation(self._leader_delayed[self.steps], self._offsets_xy)
            obs = kernels.sense(self._delayed[0], flat_active, then, world, self._sensor, self._nearest)[0]
            obs = obs.reshape(b, n, -1)
            speeds = None if speeds is None else self._delayed[0][:, STATE_DIM:].reshape(b, n, ROTORS)
        if speeds is not None:
            self._observe_rotors(obs, speeds, active)
        if self._sensing is not None:  # noise, bias, and the observation of observation_latency steps ago
            obs = self._sensing.observe(obs, active)
        self.action.observed(obs, self._action_cache, slice(None), c)
        self._obs = obs
        real = out.real.reshape(REAL_ROWS, b, n)
        events = out.events.reshape(EVENT_ROWS, b, n)
        return StepResult(
            obs,
            real[REAL_REWARD],
            dict(zip(TERMS, real[REAL_TERMS:])),
            events[EVENT_TERMINATED],
            env_flags[ENV_TRUNCATED],
            active,
            env_flags[ENV_DONE],
            real[REAL_SLOT_ERROR],
            real[REAL_CLEARANCE],
            events[EVENT_OBSTACLE],
            events[EVENT_AGENT],
            events[EVENT_CRASH],
            events[EVENT_OUT_OF_BOUNDS],
            real,
            events,
        )

    def randomisation(self, env: int) -> dict[str, dict[str, Any]]:
        """What environment ``env``'s episode drew of the configured ranges: ``"sensing"``, the noise
        levels (:meth:`formation_env.sensing.Sensing.levels`) when the sensing model is noisy;
        ``"vehicle"`` (per quadrotor) and ``"wind"`` with vehicle randomisation
        (:meth:`formation_env.rotorcore.RotorLevel.drawn`); ``{}`` when nothing is drawn."""
        s = self._sensing
        out: dict[str, dict[str, Any]] = {"sensing": s.levels(env)} if s is not None and s.noise.noisy else {}
        if self.rotor_level is not None and self.config.randomisation.active:
            out.update(self.rotor_level.drawn(env))
        return out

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
        sq, count, pairs, ret, min_clear = (a[envs] for a in self._acc)  # rows ACC_*, in order
        f = self._flags[envs]
        collided = (f & FLAGS_COLLIDED) != 0
        crashed = (f & FLAGS_CRASHED) != 0
        complete = np.full(len(envs), self.path.duration == np.inf) | (self.time()[envs] >= self.path.duration - 1e-9)
        success = ~collided.any(axis=1) & ~crashed.any(axis=1) & complete & (final < c.success_tolerance)
        with np.errstate(invalid="ignore", divide="ignore"):
            rmse = np.where(count > 0, np.sqrt(sq / np.maximum(count, 1.0)), np.inf)
        columns = {
            "success": success.astype(float),
            "obstacle_collisions": ((f & FLAG_OBSTACLE) != 0).sum(axis=1).astype(float),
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
        flags, leader position and velocity, time fraction, padded obstacles (x, y, r, present);
        for a rotor-level airframe each agent's state is followed by its 4 rotor speeds as
        fractions of ``rotors.speed_max``."""
        slot_pos, slot_vel = self.slots()
        lead = np.concatenate([slot_pos[:, 0, :2] - self.agent_offsets[:, 0], slot_vel[:, 0, :2]], axis=-1)
        full = self.state
        if self.rotor_level is not None:
            full = np.concatenate([full, self.rotor_level.speeds / self.config.rotors.speed_max], axis=-1)
        s = np.where(self.alive[..., None], full, 0.0).reshape(self.num_envs, -1)
        obst = np.concatenate([self.obstacles, self.obstacle_mask[..., None]], axis=-1).reshape(self.num_envs, -1)
        frac = (self.steps / self.max_steps)[:, None]
        return np.clip(np.concatenate([s, self.alive.astype(float), lead, frac, obst], axis=-1), -1e4, 1e4).astype(
            np.float32
        )

    @property
    def agent_offsets(self) -> NDArray[np.float64]:
        """(B, N, 2) m: the offset of each agent's slot from the leader (a view the step reads)."""
        return self._offsets_xy.reshape(self.num_envs, self.num_agents, 2)

    @property
    def end_flags(self) -> NDArray[np.int64]:
        """(B, N): the OR of each agent's end-flag bits this episode (``formation_env.kernels.records.FLAG_*``), read-only."""
        return _read_only(self._flags)

    @property
    def last_slot_error(self) -> NDArray[np.float64]:
        """(B, N) m: each agent's slot error at its last step in the episode, NaN once it is out; read-only."""
        return _read_only(self._last_err)

    @property
    def goal_time(self) -> NDArray[np.float64]:
        """(B,) s: when each formation held its slots at the destination, inf until then; read-only."""
        return _read_only(self._goal_time)

    @property
    def state_dim(self) -> int:
        per_agent = 13 + (4 if self.rotor_level is not None else 0)
        return self.num_agents * per_agent + 5 + 4 * self.obstacles.shape[1]


def _formation_error(slot_error: NDArray) -> NDArray:
    """RMS slot error over the live agents (B, N) -> (B,); inf where none is alive (NaN marks dead)."""
    ok = ~np.isnan(slot_error)
    count = ok.sum(axis=1)
    sq = np.where(ok, slot_error, 0.0) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt(sq.sum(axis=1) / np.maximum(count, 1)), np.inf)


def _read_only(a: NDArray) -> NDArray:
    view = a.view()
    view.flags.writeable = False
    return view
