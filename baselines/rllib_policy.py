"""A policy trained with ``baselines.train_rllib``, exported with ``torch.export``, with the baselines' interface.

``NAME.pt2`` maps observations (B, D) to deterministic actions (B, A) (the shared RLModule's
Gaussian mean, clipped to [-1, 1]); ``NAME.json`` beside it holds the env settings its spaces
depend on (``env``), the spaces and the run. Loading needs torch only, not Ray.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.common import Policy
from baselines.sb3_policy import SPACE_KEYS, load_meta


class RLlibPolicy(Policy):
    """``act(obs (..., D)) -> (..., A)`` with the exported RLlib module's deterministic action."""

    name = "rllib"

    def __init__(self, path: str, env_or_config: Any):
        super().__init__(env_or_config)
        import torch

        meta = load_meta(path)
        if meta.get("library") != "rllib" or meta.get("format") != "torch.export":
            raise ValueError(
                f"{path!r} is not an RLlib export (its JSON says library={meta.get('library')!r}, "
                f"format={meta.get('format')!r}; expected 'rllib', 'torch.export')"
            )
        want = tuple(meta["observation_shape"])
        if want != (self.layout.dim,):
            raise ValueError(
                f"the policy observes {want} but this config gives ({self.layout.dim},): evaluate it "
                f"with its own settings ({', '.join(SPACE_KEYS)})"
            )
        action_dim = self.action_dim
        if tuple(meta["action_shape"]) != (action_dim,):
            raise ValueError(
                f"the policy acts in {tuple(meta['action_shape'])} but this config's action type "
                f"{self.config.action_type!r} takes ({action_dim},)"
            )
        self.name = os.path.basename(os.path.splitext(path)[0])
        self.meta = meta
        self._torch = torch
        self.module = torch.export.load(path).module()

    def act(self, obs: NDArray) -> NDArray[np.float32]:
        obs = np.asarray(obs, dtype=np.float32)
        flat = np.ascontiguousarray(obs.reshape(-1, obs.shape[-1]))
        with self._torch.no_grad():
            actions = self.module(self._torch.from_numpy(flat)).numpy()
        return np.asarray(actions, dtype=np.float32).reshape(obs.shape[:-1] + (-1,))
