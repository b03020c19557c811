"""Adapters of the ParallelEnv for clients with narrower expectations of ``info``.

:class:`FlatInfo` makes every info value a number: the nested ``reward_terms`` and
``formation_episode`` dicts become ``"reward_terms/formation"``, ``"formation_episode/success"``,
... keys, and the reset infos carry every key a step can return (the metrics as 0 until the
episode's last step). TorchRL's ``PettingZooWrapper`` builds its info spec from the reset infos
and converts each value with ``torch.as_tensor``, so it needs both:

    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    env = PettingZooWrapper(FlatInfo(formation_env.parallel_env(agent_set="fixed")), done_on_any=False)
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.wrappers import BaseParallelWrapper

from formation_env.core import METRICS
from formation_env.env import FormationParallelEnv
from formation_env.infos import EPISODE_KEY


def flatten_info(info: dict[str, Any], sep: str = "/") -> dict[str, Any]:
    """One info with its nested dicts flattened: ``{"a": {"b": 1}}`` -> ``{"a/b": 1}``."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if isinstance(v, dict):
            for kk, vv in flatten_info(v, sep).items():
                out[f"{k}{sep}{kk}"] = vv
        else:
            out[k] = v
    return out


class FlatInfo(BaseParallelWrapper):
    """A :class:`formation_env.FormationParallelEnv` whose infos hold numbers only, the same keys
    at the reset and at every step (see the module docstring). Float metrics are 0.0 until the
    step that ends the episode; the ``bool`` flags stay ``bool``."""

    def __init__(self, env: FormationParallelEnv):
        base = getattr(env, "unwrapped", env)
        if not isinstance(base, FormationParallelEnv):
            raise TypeError(f"FlatInfo wraps a FormationParallelEnv, got {type(base).__name__}")
        super().__init__(env)
        self._pending = {f"{EPISODE_KEY}/{m}": 0.0 for m in METRICS}

    @property
    def agents(self) -> list[str]:
        return self.env.agents

    @property
    def possible_agents(self) -> list[str]:
        return self.env.possible_agents

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, {a: {**flatten_info(i), **self._pending} for a, i in infos.items()}

    def step(self, actions: dict[str, Any]):
        obs, rew, term, trunc, infos = self.env.step(actions)
        return obs, rew, term, trunc, {a: flatten_info(i) for a, i in infos.items()}
