"""Gymnasium entry points: the whole formation as one agent, single and vectorised.

    import formation_env, gymnasium
    env = gymnasium.make("formation_env/Formation-v0", scenario="paper_obstacle")
    envs = gymnasium.make_vec("formation_env/Formation-v0", num_envs=64, vectorization_mode="vector_entry_point")

The joint agent observes every quadrotor's observation, concatenated (``N * D``), and acts for
all of them (``N * A``, each quadrotor's action as in the PettingZoo env). Its reward is the mean
of the quadrotors' rewards. The episode is *terminated* as soon as any quadrotor's is (a
collision, crash or leaving the bounds: the formation is lost) and *truncated* at the time limit.
``info`` holds the reward terms (means over the quadrotors), ``slot_error`` and ``clearance``
(per quadrotor, m), with ``slot_assignment="hungarian"`` ``slot`` (each quadrotor's slot index) and, at the end, the metrics of ``baselines.evaluate`` under
``info["formation_episode"]``. ``reset()`` returns the same keys (but ``formation_episode``) with a
fresh episode's values: zero reward terms, the start's slot errors and clearances.
``info["episode"]`` is left to ``gymnasium.wrappers.RecordEpisodeStatistics`` and SB3's
``Monitor``: both work on these envs, as does SB3 PPO on a plain ``SubprocVecEnv`` of them.

The vector env steps all its environments in one call of the batched core and resets them in
the same step (``metadata["autoreset_mode"] = SAME_STEP``): the observation returned for a
finished environment is its next episode's first, and ``info["final_obs"]`` holds the last one;
``info["formation_episode"]`` (with its mask ``info["_formation_episode"]``) holds the finished
episodes' metrics, one array per metric. Its reset infos are empty, like its step infos in a step
where no episode ends.

With a noisy sensing model (docs/sensing.md), ``info["formation_randomisation"]`` holds the
episode's noise levels: in the single env's reset infos and at its end; in the vector env with
the finished episodes' metrics (``{"sensing": {quantity: array}}``, mask
``info["_formation_randomisation"]``); with vehicle randomisation (docs/physics.md) also
``"vehicle"`` (per quadrotor: (num_envs, N) arrays in the vector env) and ``"wind"``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray

from formation_env import validation as V
from formation_env.core import FormationCore, StepResult
from formation_env.dynamics import POS
from formation_env.infos import EPISODE_KEY, RANDOMISATION_KEY, start_measures
from formation_env.render import RenderMixin, RenderOptions, as_render_options, core_frame
from formation_env.rewards import TERMS
from formation_env.scenarios import make_config

ENV_ID = "formation_env/Formation-v0"


def check_batch_actions(actions: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Actions as a float array of ``shape``: raises ActionTypeError unless real numbers,
    ActionError on a wrong shape (the core's step names the environment and agent of a NaN or
    inf; clipping is the core's)."""
    return V.action_array(actions, shape)


class _Joint:
    """The joint view of a core: (B, N*D) observations, (B, N*A) actions, per-environment rewards."""

    def __init__(self, num_envs: int, scenario: str | None, config: dict[str, Any]):
        self.config = make_config(scenario, **config)
        self.core = FormationCore(self.config, num_envs)
        n, a = self.config.num_agents, self.core.action_dim
        low, high = self.core.layout.bounds()
        self.single_observation_space = spaces.Box(np.tile(low, n), np.tile(high, n), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (n * a,), dtype=np.float32)
        self.act_dim = n * a

    def step(self, actions: Any):
        b = self.core.num_envs
        a = check_batch_actions(actions, (b, self.act_dim)).reshape(b, self.config.num_agents, -1)
        r = self.core.step(a)
        obs = r.obs.reshape(b, -1)
        reward = r.reward.mean(axis=1)
        terminated = r.terminated.any(axis=1)
        truncated = r.truncated & ~terminated
        return r, obs, reward, terminated, truncated

    term_names = TERMS

    @staticmethod
    def terms(r: StepResult, env: int) -> dict[str, float]:
        return {k: float(v[env].mean()) for k, v in r.terms.items()}


class FormationGymEnv(RenderMixin, gymnasium.Env[NDArray[np.float32], NDArray[np.float32]]):
    """The formation as one Gymnasium agent (see the module docstring). Same arguments as
    ``formation_env.parallel_env``: ``scenario``, ``render_mode``, ``render_options`` and config overrides."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | None = None,
        render_mode: str | None = None,
        render_options: RenderOptions | dict | None = None,
        **config: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']} or None")
        self._joint = _Joint(1, scenario, config)
        self.config = self._joint.config
        self.core = self._joint.core
        self.observation_space = self._joint.single_observation_space
        self.action_space = self._joint.single_action_space
        self.render_mode = render_mode
        self.render_options = as_render_options(render_options)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.config.agent_dt}
        self._viewer = None
        self._trail: list[NDArray] = []
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        seed = V.seed(seed)  # np.integer too, as the vector env takes it
        super().reset(seed=seed)
        obs = self.core.reset(seeds=[seed])[0].reshape(-1)
        self._done = False
        self._trail = [self.core.state[0, :, POS].copy()]
        if self.render_mode == "human":
            self.render()
        slot_error, clearance = (v[0] for v in start_measures(self.core, [0]))
        info = {
            "reward_terms": {k: 0.0 for k in self._joint.term_names},
            "slot_error": slot_error,
            "clearance": clearance,
        }
        drawn = self.core.randomisation(0)
        if drawn:
            info[RANDOMISATION_KEY] = drawn
        if self.config.slot_assignment != "fixed":
            info["slot"] = self.core.slot_of[0].copy()
        return obs, info

    def step(self, action):
        if self._done:
            raise V.ResetNeeded("step() before reset() or after the episode ended: call reset() first")
        r, obs, reward, terminated, truncated = self._joint.step(np.asarray(action)[None])
        info: dict[str, Any] = {
            "reward_terms": self._joint.terms(r, 0),
            "slot_error": r.slot_error[0].copy(),
            "clearance": r.clearance[0].copy(),
        }
        if self.config.slot_assignment != "fixed":
            info["slot"] = self.core.slot_of[0].copy()
        self._done = bool(terminated[0] or truncated[0])
        if self._done:
            info[EPISODE_KEY] = self.core.episode_metrics(0)
            drawn = self.core.randomisation(0)
            if drawn:
                info[RANDOMISATION_KEY] = drawn
        self._trail.append(self.core.state[0, :, POS].copy())
        if self.render_mode == "human":
            self.render()
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info


class FormationVectorEnv(VectorEnv):
    """``num_envs`` joint-agent formations stepped by one batched core, reset in the same step."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP, "render_fps": 10}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | None = None,
        render_mode: str | None = None,
        render_options: RenderOptions | dict | None = None,
        **config: Any,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: ['rgb_array'] or None")
        self._joint = _Joint(num_envs, scenario, config)
        self.config = self._joint.config
        self.core = self._joint.core
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.render_options = as_render_options(render_options)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.config.agent_dt}
        self.single_observation_space = self._joint.single_observation_space
        self.single_action_space = self._joint.single_action_space
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        seeds: list[int | None]
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            first = V.seed(seed)  # a non-negative integer here, or a clear error
            seeds = [int(first or 0) + i for i in range(self.num_envs)]
        else:
            if isinstance(seed, (str, bytes)) or not isinstance(seed, (list, tuple, np.ndarray)):
                raise V.SeedTypeError(
                    f"seed must be None or a non-negative integer (or a list of {self.num_envs} of them), got {seed!r}"
                )
            seeds = [V.seed(s, f"seed[{k}]") for k, s in enumerate(seed)]
            if len(seeds) != self.num_envs:
                raise V.SeedError(f"expected {self.num_envs} seeds, got {len(seeds)}")
        if seed is not None:
            self._np_random, _ = gymnasium.utils.seeding.np_random(seeds[0])
        obs = self.core.reset(seeds=seeds)
        return obs.reshape(self.num_envs, -1), {}

    def step(self, actions):
        r, obs, reward, terminated, truncated = self._joint.step(actions)
        done = terminated | truncated
        infos: dict[str, Any] = {}
        if done.any():
            idx = np.flatnonzero(done)
            final = np.full(self.num_envs, None, dtype=object)
            for e in idx:
                final[e] = obs[e].copy()
            infos["final_obs"] = final
            infos["_final_obs"] = done.copy()
            metrics = self.core.episode_metrics_of(idx)
            infos[EPISODE_KEY] = {k: np.zeros(self.num_envs) for k in metrics[0]}
            for e, m in zip(idx, metrics):
                for k, v in m.items():
                    infos[EPISODE_KEY][k][e] = v
            infos["_" + EPISODE_KEY] = done.copy()
            drawn = [self.core.randomisation(int(e)) for e in idx]
            if drawn[0]:  # the finished episodes' levels, one array per quantity and kind
                infos[RANDOMISATION_KEY] = {  # per-quadrotor values: (num_envs, N) arrays
                    part: {k: np.zeros((self.num_envs,) + np.shape(v)) for k, v in drawn[0][part].items()}
                    for part in drawn[0]
                }
                for e, d in zip(idx, drawn):
                    for part, values in d.items():
                        for k, v in values.items():
                            infos[RANDOMISATION_KEY][part][k][e] = v
                infos["_" + RANDOMISATION_KEY] = done.copy()
            obs = self.core.reset(mask=done, in_place=True).reshape(self.num_envs, -1)
        return obs, reward.astype(np.float64), terminated, truncated, infos

    def render(self):
        if self.render_mode is None:
            return None
        return np.stack([core_frame(self.core, e, options=self.render_options) for e in range(self.num_envs)])

    def close_extras(self, **kwargs: Any) -> None:
        pass


def register() -> None:
    """Register ``formation_env/Formation-v0`` with Gymnasium (done on ``import formation_env``)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="formation_env.vector:FormationGymEnv",
            vector_entry_point="formation_env.vector:FormationVectorEnv",
            disable_env_checker=False,
        )
