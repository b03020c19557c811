"""The PettingZoo ParallelEnv: a batch of one of :class:`formation_env.core.FormationCore`."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from formation_env import validation as V
from formation_env.config import FormationConfig, to_dict
from formation_env.core import FormationCore
from formation_env.dynamics import POS
from formation_env.infos import EPISODE_KEY, RANDOMISATION_KEY, start_measures
from formation_env.kernels import records as R
from formation_env.render import RenderMixin, RenderOptions, as_render_options
from formation_env.rewards import TERMS
from formation_env.scenarios import make_config

RENDER_MODES = ("human", "rgb_array")
# "dynamic": PettingZoo's convention, an agent leaves env.agents when its episode ends; "fixed":
# it stays, as a placeholder, until the whole episode ends (see the class docstring).
AGENT_SETS = ("dynamic", "fixed")


# StepResult fields reported per agent in its info, under the same names (slot error and
# clearance, then the four end flags, as step() reads them from StepResult.real and .events).
_AGENT_INFO = ("slot_error", "clearance", "obstacle_collision", "agent_collision", "crashed", "out_of_bounds")
_INFO_KEYS = ("reward_terms",) + _AGENT_INFO


def _placeholder_info(slot_error: float, clearance: float, active: bool, slot: int | None) -> dict[str, Any]:
    """An info with every step key: zero reward terms, no event, the given measures."""
    info: dict[str, Any] = dict.fromkeys(_INFO_KEYS, False)
    info["reward_terms"] = dict.fromkeys(TERMS, 0.0)
    info["slot_error"], info["clearance"], info["active"] = slot_error, clearance, active
    if slot is not None:
        info["slot"] = slot
    return info


def check_action(agent: str, action: Any, dim: int) -> NDArray[np.float64]:
    """One agent's action as a float array of shape (dim,); raises ActionTypeError unless real
    numbers, ActionError on a wrong shape (the core's step checks for NaN and inf, once for all agents)."""
    return V.action_array(action, (dim,), f"action for {agent}")


class FormationParallelEnv(RenderMixin, ParallelEnv[str, NDArray[np.float32], NDArray[np.float32]]):
    """Quadrotors in a virtual-leader formation, with cylindrical obstacles (PettingZoo Parallel API).

    ``N`` quadrotors (agents ``quad_0 .. quad_{N-1}``) follow slots at fixed offsets from a
    virtual leader that flies a predefined path, avoiding obstacles and one another. The physics
    is the paper's near-hover model (eqs. 1-6) integrated by RK4 at ``sim_dt`` (0.02 s); an agent
    acts every ``ctrl_dt`` (0.1 s for setpoints, 0.02 s for raw thrust and torques).

    ## Action Space

    ``Box(-1, 1, (A,), float32)`` per agent; values outside are clipped to [-1, 1].

    * ``action_type="position"`` (default), ``A = 3``: a position setpoint relative to the
      agent's current position, ``a * (position_range_xy, position_range_xy, position_range_z)``
      (2 m, 2 m, 1 m by default), earth frame, held for one agent step and flown by the PD
      cascade (eqs. 7-16, corrected) evaluated at every RK4 stage; yaw is held at 0.
    * ``action_type="apf_residual"``, ``A = 3``: a correction of the paper's APF + PD setpoint
      (:func:`formation_env.guidance.apf_setpoint`, computed from the agent's last observation):
      the setpoint is that one plus ``a * (residual_range_xy, residual_range_xy, residual_range_z)``
      (1 m, 1 m, 0.5 m), then flown as a ``position`` action (clipped to its range). The
      correction acts only while the APF search runs (a sensed obstacle or quadrotor is near);
      elsewhere the setpoint is the paper's. With ``residual_safety`` (default), a corrected
      setpoint whose straight line from the quadrotor touches a sensed repulsor, or that ends
      closer than the APF margin to one, is replaced by the APF's. ``a = 0`` is the paper's policy.
      With ``residual_base="apf_los"`` the setpoint corrected (and the fallback) is the APF's kept
      to a clear line of sight (:func:`formation_env.guidance.line_of_sight`, not the paper's):
      ``a = 0`` is then ``baselines.APFLOSPolicy``. With ``residual_gate="diverted"`` the
      correction acts only where the search's setpoint is not the slot target itself (so a
      formation at rest between near neighbours keeps the base's precision). With
      ``residual_base_obstacles=k`` the base's search senses only the ``k`` nearest of the
      observed obstacles (the policy and ``residual_safety``'s check see them all): the line of
      sight over eight obstacles stalls in a funnel that it flies through over four.
      ``residual_clearance=c`` asks the corrected line to keep ``c`` from every repulsor too (or
      the base's own clearance where less), and ``residual_neighbor_margin=m`` counts each sensed
      neighbour ``m`` larger in those checks, since it moves while the setpoint is flown. A
      setpoint line does not stop a quadrotor already moving fast: ``residual_neighbor_horizon=t``
      holds a quadrotor where it is (its setpoint in the plane its own position) whenever a sensed
      neighbour, so counted, would touch it within ``t`` s at their present relative velocity.
    * ``action_type="thrust_torque"``, ``A = 4``: ``u1 = (a0 + 1)/2 * u1_max`` (so 0 is hover at a
      thrust-to-weight of 2), ``u2, u3 = a * max_torque_xy``, ``u4 = a3 * max_torque_z``, held over
      the agent step.

    ## Observation Space

    ``Box(low, high, (D,), float32)`` per agent, ``D = 16 + 7 K + 4 M`` (``K`` neighbour slots,
    default ``min(N-1, 6)``; ``M`` obstacle slots, default 4), plus 4 for ``apf_residual``, plus 4
    for ``rotor_speed`` and ``thrust_torque`` on a rotor-level airframe. Earth frame, relative to
    the agent:

    | index | quantity | frame | unit |
    |---|---|---|---|
    | 0-2 | slot error: slot target minus own position | earth | m |
    | 3-5 | own velocity | earth | m/s |
    | 6-8 | slot velocity (the virtual leader's) | earth | m/s |
    | 9-11 | roll, pitch, yaw | Euler ZYX | rad |
    | 12-14 | roll, pitch, yaw rates | Euler | rad/s |
    | 15 | altitude | earth | m |
    | 16+7k .. +2 | neighbour k: position minus own | earth | m |
    | 16+7k+3 .. +5 | neighbour k: velocity minus own | earth | m/s |
    | 16+7k+6 | neighbour k present (1) or empty (0) | - | - |
    | 16+7K+4j .. +1 | obstacle j: centre minus own position (x, y) | earth | m |
    | 16+7K+4j+2 | obstacle j: radius | - | m |
    | 16+7K+4j+3 | obstacle j present (1) or empty (0) | - | - |
    | G .. G+2 | ``apf_residual`` only: the setpoint the action corrects (``residual_base``), minus own position | earth | m |
    | G+3 | ``apf_residual`` only: the correction acts (1: the APF search runs; with ``residual_gate="diverted"``, and its setpoint is not the slot target) or not (0) | - | - |
    | G .. G+3 | ``rotor_speed`` and ``thrust_torque`` on a rotor-level airframe only: the four rotor speeds, each scaled to [-1, 1] over ``[speed_min, speed_max]`` (the motors' lag is what these actions must lead) | rotor | - |

    (``G = 16 + 7K + 4M``.)
    The slot is the agent's own (slot ``i`` for ``quad_i``), or with ``slot_assignment="hungarian"``
    the one the reset matched it to (least total squared distance from the start positions;
    ``info[agent]["slot"]``). ``K = min(N-1, 6)`` at any ``N``: the observation's size does not
    grow with the formation (docs/swarms.md).
    Neighbours: other live quadrotors with centres within ``sensing_radius`` (2 m), nearest first.
    Obstacles: those whose surface lies within ``sensing_radius``, nearest first. Empty slots are
    zeros. Values are clipped to the space's bounds. :class:`formation_env.observations.ObservationLayout`
    (``env.layout``) slices them by name.

    ## Rewards

    The sum of named terms, each in ``info[agent]["reward_terms"]``: ``formation``
    (``exp(-slot error / 1 m)``), ``collision`` (-10 once), ``crash`` (-10 once: ground, flip or
    out of bounds), ``effort`` (-0.01 mean squared action), ``proximity`` (-0.2 as the clearance
    to the nearest surface falls below 0.5 m). Weights: ``reward=dict(...)``.

    ## Starting State

    Level hover at ``altitude`` (1 m), at rest, abreast 1.5 m behind the formation (``start="line"``)
    or on the slots (``start="slots"``), each perturbed uniformly by up to ``start_noise`` (0.1 m)
    in x and y from the generator seeded by ``reset(seed=...)``.

    ## Episode End

    An agent is *terminated* when it hits an obstacle or another quadrotor (surfaces touch; obstacle
    contact is tested at every physics step, agent contact at the end of each agent step), hits the
    ground or flips past 90 degrees, or leaves ``bounds``; it then leaves ``env.agents``, stays where it
    ended and is no longer sensed by the others. All agents are *truncated* after
    ``episode_seconds`` (35 s in the paper's scenarios). The episode is over when ``env.agents``
    is empty; ``step()`` then returns five empty dicts and changes nothing (as PettingZoo's own
    ``aec_to_parallel`` envs do, and as SuperSuit's ``black_death_v3`` needs to end an episode):
    call ``reset()``.

    With ``agent_set="fixed"``, an agent whose episode has ended stays in ``env.agents`` until the
    whole episode ends (every agent ended, or the time limit), for clients that need every agent
    at every step (SuperSuit's vector envs without ``black_death``, AgileRL, TorchRL with
    ``done_on_any=False``, Tianshou). In the step in which it crashes or collides it reports its
    last observation, its reward and the event in its info; at every later step it is a
    placeholder: zero observation, zero reward, an info with zero reward terms, no events,
    ``slot_error`` and ``clearance`` 0 and ``active=False``; its actions are ignored. Its
    ``terminated`` is reported True in the step in which the whole episode ends, with every
    other agent's end (``terminated`` or ``truncated``), and False before: PettingZoo's API
    (``parallel_api_test``) has an agent that reports an end leave ``env.agents``. So the
    placeholder is an absorbing state worth zero (zero reward until a terminal end), which a
    learner that bootstraps values learns as such; ``info["active"]`` masks it out for one that
    prefers to. The default, ``"dynamic"``, is PettingZoo's: the agent reports ``terminated`` in
    the step it ends and leaves ``env.agents``.

    ## Info

    ``info[agent]``: ``reward_terms``, ``slot_error`` (m), ``clearance`` (m, to the nearest obstacle
    or quadrotor surface), ``obstacle_collision``, ``agent_collision``, ``crashed``,
    ``out_of_bounds``, ``active`` (the agent flew in this step: False only for the placeholders of
    ``agent_set="fixed"``), with ``slot_assignment="hungarian"`` also ``slot`` (the index of the
    slot the reset assigned the agent); at the end of the episode also ``formation_episode`` (success,
    collisions, formation RMSE, final formation error, minimum clearance, time to goal, return,
    length), for every agent in the final step. ``info["episode"]`` is not used: it belongs to
    Gymnasium's and SB3's episode-statistics wrappers. With a noisy sensing model
    (``sensing=``, docs/sensing.md), ``formation_randomisation`` holds the episode's noise levels,
    in the reset's infos and beside ``formation_episode`` at the end; with vehicle randomisation
    (``randomisation=``, docs/physics.md) also the drawn vehicles (``"vehicle"``, one entry per
    quadrotor) and wind level (``"wind"``).

    ``reset()`` returns infos with the same keys as a step's (all but ``formation_episode``), with
    a fresh episode's values: every reward term 0, no event (all flags False), ``active`` True,
    and the start's ``slot_error`` and ``clearance`` (``inf`` when there is nothing to clear),
    measured as a step measures them. So clients that build an info spec from the reset
    (TorchRL) keep the step infos.

    ## Arguments

    ``scenario`` (default ``"paper_obstacle"``; see ``formation_env.scenario_names()``), then any
    field of :class:`formation_env.config.FormationConfig` as a keyword: ``num_agents``,
    ``formation``, ``leader_path``, ``obstacles=[(x, y, r), ...]``, ``sensing_radius``,
    ``action_type``, ``sim_dt``, ``ctrl_dt``, ``episode_seconds``, ``reward``, ... Unknown keys raise.
    ``render_mode``: ``"rgb_array"`` (a top-down frame) or ``"human"`` (a matplotlib window).
    ``render_options``: a :class:`formation_env.render.RenderOptions` (or a dict of its fields):
    frame size, what is drawn, colours.
    ``agent_set``: ``"dynamic"`` (default, PettingZoo's) or ``"fixed"`` (see Episode End).

    ``step(actions)`` needs an action for every agent that is flying; an unknown agent name, a
    missing agent, a wrong shape or a NaN/inf value raises; actions for agents whose episode has
    already ended are ignored (not checked).
    """

    metadata = {"render_modes": list(RENDER_MODES), "name": "formation_v0", "is_parallelizable": True, "render_fps": 10}

    def __init__(
        self,
        scenario: str | None = None,
        render_mode: str | None = None,
        render_options: RenderOptions | dict | None = None,
        agent_set: str = "dynamic",
        **overrides: Any,
    ):
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {list(RENDER_MODES)} or None")
        if agent_set not in AGENT_SETS:
            raise ValueError(f"unknown agent_set {agent_set!r}; valid: {list(AGENT_SETS)}")
        self.agent_set = agent_set
        self.config: FormationConfig = make_config(scenario, **overrides)
        self.render_mode = render_mode
        self.render_options = as_render_options(render_options)
        self.core = FormationCore(self.config, num_envs=1)
        self.layout = self.core.layout
        n = self.config.num_agents
        self.possible_agents = [f"quad_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        low, high = self.layout.bounds()
        self._observation_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self._action_spaces = {
            a: spaces.Box(-1.0, 1.0, (self.core.action_dim,), dtype=np.float32) for a in self.possible_agents
        }
        self.state_space = spaces.Box(-1e4, 1e4, (self.core.state_dim,), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.config.agent_dt}
        self._trail: list[NDArray] = []
        self._viewer = None

    # ------------------------------------------------------------------ spaces
    def _check_agent(self, agent: str) -> int:
        try:
            return self._index[agent]
        except (KeyError, TypeError):
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[self.possible_agents[self._check_agent(agent)]]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[self.possible_agents[self._check_agent(agent)]]

    # ------------------------------------------------------------------- reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` (None or a non-negative integer) seeds the start perturbation
        and any generated layout; ``options`` is not used."""
        obs = self.core.reset(seeds=[V.seed(seed)])[0]
        self.agents = self.possible_agents[:]
        self._trail = [self.core.state[0, :, POS].copy()]
        if self.render_mode == "human":
            self.render()
        slot_error, clearance = (v[0].tolist() for v in start_measures(self.core, [0]))
        slot = self._slots()
        infos = {a: _placeholder_info(slot_error[i], clearance[i], True, slot[i]) for i, a in enumerate(self.agents)}
        drawn = self.core.randomisation(0)
        if drawn:
            for info in infos.values():
                info[RANDOMISATION_KEY] = drawn
        return {a: obs[i] for i, a in enumerate(self.agents)}, infos

    def _slots(self) -> list[int | None]:
        """Each agent's slot index for its info (None: not reported, slot i for agent i)."""
        if self.config.slot_assignment == "fixed":
            return [None] * self.num_agents_total
        return self.core.slot_of[0].tolist()

    # -------------------------------------------------------------------- step
    def step(self, actions: dict[str, Any]):
        if not self.agents:
            if self.core.rngs[0] is None:  # never reset: the core has no generator for it yet
                raise V.ResetNeeded("step() before the first reset(): call reset() first")
            return {}, {}, {}, {}, {}  # the episode is over: nothing acts, nothing changes (see Episode End)
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        for a in actions:
            self._check_agent(a)
        alive = self.core.alive[0].tolist()
        flying = [a for a in self.agents if alive[self._index[a]]]
        missing = [a for a in flying if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}; every agent in env.agents needs one")
        dim = self.core.action_dim
        batch = np.zeros((1, self.num_agents_total, dim))
        for a in flying:  # actions for agents whose episode has ended are ignored
            batch[0, self._index[a]] = check_action(a, actions[a], dim)
        r = self.core.step(batch)  # which refuses NaN and inf, naming the agent (quad_i of environment 0)
        acting = self.agents
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        episode = self.core.episode_metrics(0) if r.done[0] else None
        drawn = self.core.randomisation(0) if episode is not None else {}
        # This env's row of every per-agent value as Python lists, in two calls: per-agent numpy
        # scalars would cost more (rows named in formation_env.kernels.records).
        real, events = r.real[:, 0].tolist(), r.events[:, 0].tolist()
        slot_error, clearance, reward = real[R.REAL_SLOT_ERROR], real[R.REAL_CLEARANCE], real[R.REAL_REWARD]
        terms = real[R.REAL_TERMS : R.REAL_TERMS + len(TERMS)]
        terminated = events[R.EVENT_TERMINATED]
        flags = [events[k] for k in (R.EVENT_OBSTACLE, R.EVENT_AGENT, R.EVENT_CRASH, R.EVENT_OUT_OF_BOUNDS)]
        truncated = bool(r.truncated[0])
        per_agent = list(zip(zip(*terms), slot_error, clearance, *flags))
        obs0 = r.obs[0]
        flew = r.active[0].tolist()
        slot = self._slots()
        for a in acting:
            i = self._index[a]
            if flew[i]:
                obs[a] = obs0[i]
                rew[a] = reward[i]
                term[a] = terminated[i]
                trunc[a] = truncated and not term[a]
                row = per_agent[i]
                info = dict(zip(_INFO_KEYS, row))
                info["reward_terms"] = dict(zip(TERMS, row[0]))
                info["active"] = True
                if slot[i] is not None:
                    info["slot"] = slot[i]
            else:  # agent_set="fixed": a placeholder for an agent whose episode ended before
                obs[a] = np.zeros_like(obs0[i])
                rew[a], term[a], trunc[a] = 0.0, True, False
                info = _placeholder_info(0.0, 0.0, False, slot[i])
            if episode is not None:
                info[EPISODE_KEY] = episode
                if drawn:
                    info[RANDOMISATION_KEY] = drawn
            infos[a] = info
        if self.agent_set == "fixed":
            if r.done[0]:
                self.agents = []
            else:  # nobody reports an end before the whole episode's (see Episode End)
                term = dict.fromkeys(acting, False)
        else:
            self.agents = [a for a in acting if not (term[a] or trunc[a])]
        self._trail.append(self.core.state[0, :, POS].copy())
        if self.render_mode == "human":
            self.render()
        return obs, rew, term, trunc, infos

    @property
    def num_agents_total(self) -> int:
        return len(self.possible_agents)

    # ------------------------------------------------------------ the rest
    def state(self) -> NDArray[np.float32]:
        """Global state for centralised critics (see ``FormationCore.global_state``)."""
        return self.core.global_state()[0]

    def config_dict(self) -> dict[str, Any]:
        """The full configuration as a JSON-friendly dict."""
        return to_dict(self.config)
