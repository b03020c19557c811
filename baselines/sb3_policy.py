"""A saved stable-baselines3 model as a policy of the same interface as the baselines.

A model is saved as ``NAME.zip`` with ``NAME.json`` (and, if it was trained on normalised
observations, ``NAME.obs_norm.npz``) beside it: the algorithm, the env settings
its observations and actions depend on (``env``), the training config, the command, the
commit. :func:`load_meta` reads the JSON; ``baselines.evaluate`` applies ``env`` to whatever
scenario it evaluates on, so a policy trained on one scenario runs on any other.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.common import Policy

# Settings that shape the observation or the action: a model must be evaluated with its own.
SPACE_KEYS = ("action_type", "num_neighbors", "num_obstacles_observed", "sensing_radius", "position_range",
              "residual_range", "residual_safety", "residual_base", "residual_gate", "ctrl_dt", "sim_dt")


def meta_path(model_path: str) -> str:
    return os.path.splitext(model_path)[0] + ".json"


def norm_path(model_path: str) -> str:
    """The observation-normalisation statistics saved beside a model trained with VecNormalize."""
    return os.path.splitext(model_path)[0] + ".obs_norm.npz"


def load_meta(model_path: str) -> dict[str, Any]:
    """The JSON saved beside ``model_path``; raises FileNotFoundError naming both files."""
    if not os.path.exists(model_path):
        raise FileNotFoundError(f"no model at {model_path!r}")
    path = meta_path(model_path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"model {model_path!r} has no {path!r} beside it (its algorithm and env settings)")
    with open(path) as f:
        return json.load(f)


def _algo_class(name: str):
    from stable_baselines3 import PPO, SAC

    algos = {"ppo": PPO, "sac": SAC}
    if name not in algos:
        raise ValueError(f"unknown algorithm {name!r} in the model's JSON; valid: {sorted(algos)}")
    return algos[name]


class SB3Policy(Policy):
    """``act(obs (..., D)) -> (..., A)`` with the model's deterministic action."""

    name = "sb3"

    def __init__(self, model_or_path: Any, env_or_config: Any, deterministic: bool = True,
                 obs_norm: tuple[NDArray, NDArray] | None = None):
        super().__init__(env_or_config)
        if isinstance(model_or_path, str):
            meta = load_meta(model_or_path)
            self.model = _algo_class(meta["algo"]).load(model_or_path, device="cpu")
            self.name = os.path.basename(os.path.splitext(model_or_path)[0])
            norm = norm_path(model_or_path)
            if obs_norm is None and os.path.exists(norm):
                with np.load(norm) as z:
                    obs_norm = (z["mean"], z["var"])
        else:
            self.model = model_or_path
        self.deterministic = deterministic
        # VecNormalize's observation statistics, applied as it applies them (clip at 10).
        self.obs_norm = None if obs_norm is None else (np.asarray(obs_norm[0]), np.sqrt(np.asarray(obs_norm[1]) + 1e-8))
        want = self.model.observation_space.shape
        if want != (self.layout.dim,):
            raise ValueError(f"the model observes {want} but this config gives ({self.layout.dim},): evaluate it with "
                             f"its own settings ({', '.join(SPACE_KEYS)})")

    def act(self, obs: NDArray) -> NDArray[np.float32]:
        obs = np.asarray(obs, dtype=np.float32)
        flat = obs.reshape(-1, obs.shape[-1])
        if self.obs_norm is not None:
            flat = np.clip((flat - self.obs_norm[0]) / self.obs_norm[1], -10.0, 10.0).astype(np.float32)
        actions, _ = self.model.predict(flat, deterministic=self.deterministic)
        return np.asarray(actions, dtype=np.float32).reshape(obs.shape[:-1] + (-1,))
