"""Ray RLlib: the formation as an RLlib ``MultiAgentEnv`` (new API stack), one policy for every quadrotor.

    from ray.rllib.algorithms.ppo import PPOConfig
    from formation_env.rllib import FormationMultiAgentEnv, FormationMetricsCallback, shared_policy

    config = (PPOConfig()
              .environment(FormationMultiAgentEnv, env_config={"scenario": "paper_obstacle"})
              .multi_agent(**shared_policy())
              .callbacks(FormationMetricsCallback)
              .env_runners(num_env_runners=2))
    algo = config.build_algo()

Needs the ``rllib`` extra (``pip install "formation_env[rllib]"``); ``python -m baselines.train_rllib``
is the command-line front end and ``docs/scale_out.md`` takes it to a Ray cluster.

One :class:`formation_env.core.FormationCore` of one environment per ``MultiAgentEnv`` (RLlib
vectorises by looping over sub-envs, ``num_envs_per_env_runner``); agents ``quad_0 .. quad_{N-1}``
with the PettingZoo env's spaces, actions, rewards and end flags (an agent whose episode ended
leaves the episode; ``terminateds["__all__"]`` when none is left, ``truncateds["__all__"]`` at the
time limit). Unlike ``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv`` over
``formation_env.parallel_env`` (which also works, but calls ``render(mode)``, a signature the
PettingZoo API no longer has), it renders, and hands RLlib no per-step infos, which RLlib would
store for every agent and step: infos are empty but at the end of an episode, when the agents of
its last step get ``info["formation_episode"]``, the metrics of ``baselines.evaluate``. Both
sample at the same rate (RLlib's own work per step is about a hundred times the env's; figures
in ``docs/scale_out.md``). :class:`FormationMetricsCallback` logs those metrics as
``formation/<metric>`` in the training results.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

try:
    from ray.rllib.callbacks.callbacks import RLlibCallback
    from ray.rllib.env.multi_agent_env import MultiAgentEnv
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError(
        "formation_env.rllib needs Ray RLlib: pip install 'formation_env[rllib]' "
        f"(ray[rllib] and torch); importing it failed with: {e}"
    ) from e

from formation_env.core import METRICS, FormationCore
from formation_env.render import core_frame
from formation_env.scenarios import make_config

INFO_KEY = "formation_episode"
POLICY_ID = "shared"


class FormationMultiAgentEnv(MultiAgentEnv):
    """One formation of ``N`` quadrotors as an RLlib ``MultiAgentEnv`` (see the module docstring).

    ``config`` is RLlib's ``env_config``: ``scenario`` (default ``"paper_obstacle"``),
    ``render_mode`` (``"rgb_array"`` or None) and any field of
    :class:`formation_env.config.FormationConfig`, validated as ``formation_env.parallel_env``
    validates them; keyword arguments are merged over it.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, config: Mapping[str, Any] | None = None, **kwargs: Any):
        super().__init__()
        settings = {**dict(config or {}), **kwargs}
        scenario = settings.pop("scenario", None)
        render_mode = settings.pop("render_mode", None)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: ['rgb_array'] or None")
        self.render_mode = render_mode
        self.config = make_config(scenario, **settings)
        self.core = FormationCore(self.config, num_envs=1)
        n = self.config.num_agents
        self.possible_agents = [f"quad_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        low, high = self.core.layout.bounds()
        obs_space = spaces.Box(low, high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.core.action_dim,), dtype=np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        self._actions = np.zeros((1, n, self.core.action_dim))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` seeds its start perturbation (and obstacle layout) as in the
        PettingZoo env, so the same seed gives the same episode."""
        obs = self.core.reset(seeds=[seed])[0]
        self.agents = self.possible_agents[:]
        return {a: obs[i] for i, a in enumerate(self.agents)}, {}

    def step(self, action_dict: Mapping[str, Any]):
        if not self.agents:
            raise RuntimeError("the episode is over (no agent left): call reset() before step()")
        acts = self._actions
        acts[:] = 0.0
        for a in self.agents:
            if a not in action_dict:
                raise ValueError(f"no action for live agent {a!r}; every agent in env.agents needs one")
            acts[0, self._index[a]] = action_dict[a]
        if not np.isfinite(acts).all():
            bad = [a for a in self.agents if not np.isfinite(acts[0, self._index[a]]).all()]
            raise ValueError(f"actions for {bad} contain NaN or infinite values")
        r = self.core.step(acts)
        reward = r.reward[0].tolist()
        terminated = r.terminated[0].tolist()
        truncated = bool(r.truncated[0])
        obs0 = r.obs[0]
        obs, rew, term, trunc = {}, {}, {}, {}
        for a in self.agents:
            i = self._index[a]
            obs[a] = obs0[i]
            rew[a] = reward[i]
            term[a] = terminated[i]
            trunc[a] = truncated and not terminated[i]
        acting = self.agents
        self.agents = [a for a in acting if not (term[a] or trunc[a])]
        term["__all__"] = not self.agents and not truncated
        trunc["__all__"] = truncated
        infos: dict[str, dict] = {}
        if r.done[0]:
            episode = self.core.episode_metrics(0)
            infos = {a: {INFO_KEY: episode} for a in acting}
        return obs, rew, term, trunc, infos

    def render(self) -> NDArray[np.uint8] | None:
        """A top-down frame (H, W, 3) with ``render_mode="rgb_array"``; None otherwise."""
        if self.render_mode != "rgb_array":
            return None
        return core_frame(self.core, 0)


def shared_policy(module_id: str = POLICY_ID) -> dict[str, Any]:
    """Keyword arguments of ``AlgorithmConfig.multi_agent`` for one policy that every quadrotor shares."""
    return {"policies": {module_id}, "policy_mapping_fn": lambda agent_id, episode, **kw: module_id}


class FormationMetricsCallback(RLlibCallback):
    """Logs the env's episode metrics (``info["formation_episode"]``) as ``formation/<metric>``,
    each averaged over RLlib's metrics window; infinite values (a goal never reached, no obstacle
    met) are left out, as ``baselines.evaluate`` leaves them out of its means."""

    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs: Any) -> None:
        if metrics_logger is None:
            return
        metrics = None
        for info in episode.get_infos(-1).values():
            if isinstance(info, dict) and INFO_KEY in info:
                metrics = info[INFO_KEY]
                break
        if metrics is None:
            return
        for k in METRICS:
            v = float(metrics[k])
            if np.isfinite(v):
                metrics_logger.log_value(("formation", k), v)
