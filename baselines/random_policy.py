"""Uniform random actions in [-1, 1], from a seeded generator."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.common import Policy


class RandomPolicy(Policy):
    name = "random"

    def __init__(self, env_or_config: Any, seed: int | None = None):
        super().__init__(env_or_config)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, obs: NDArray) -> NDArray[np.float32]:
        obs = np.asarray(obs)
        return self.rng.uniform(-1.0, 1.0, size=obs.shape[:-1] + (self.action_dim,)).astype(np.float32)
