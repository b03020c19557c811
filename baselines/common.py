"""What every baseline shares: the dict/array interface, and a setpoint flown with the env's
action type (its :meth:`~formation_env.actions.ActionType.from_setpoint`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env.config import FormationConfig
from formation_env.guidance import lead_time, led_target


def _config_of(env_or_config: Any) -> FormationConfig:
    cfg = getattr(env_or_config, "config", env_or_config)
    cfg = getattr(cfg, "config", cfg)  # a wrapper around an env
    if not isinstance(cfg, FormationConfig):
        raise TypeError(f"expected a formation_env env or FormationConfig, got {type(env_or_config).__name__}")
    return cfg


class Policy:
    """Base class: observations (..., D) -> actions (..., A) in [-1, 1], using only the observation."""

    name = "policy"

    def __init__(self, env_or_config: Any):
        self.config = cfg = _config_of(env_or_config)
        self.layout = cfg.observation_layout
        self.action = cfg.action
        self.action_dim = self.action.dim

    def act(self, obs: NDArray) -> NDArray[np.float32]:
        raise NotImplementedError

    def __call__(self, observations: Mapping[str, NDArray]) -> dict[str, NDArray[np.float32]]:
        agents = list(observations)
        if not agents:
            return {}
        acts = self.act(np.stack([np.asarray(observations[a]) for a in agents]))
        return {a: acts[i] for i, a in enumerate(agents)}

    def reset(self, seed: int | None = None) -> None:
        """Called at the start of every episode (stateless baselines ignore it)."""


class SetpointPolicy(Policy):
    """A policy that chooses a position setpoint relative to the quadrotor and flies it with the
    env's action type (:meth:`formation_env.actions.ActionType.from_setpoint`): directly for
    ``position``; as the correction of the env's APF setpoint for ``apf_residual``; through the
    PD cascade (evaluated once per agent step) for ``thrust_torque``."""

    def __init__(self, env_or_config: Any, lead: bool = True):
        super().__init__(env_or_config)
        self.lead_time = lead_time(self.config.gains) if lead else 0.0

    def target(self, obs: NDArray) -> NDArray[np.float64]:
        """The slot target relative to the quadrotor (..., 3), led by the slot velocity."""
        return led_target(obs, self.lead_time)

    def setpoint(self, obs: NDArray) -> NDArray[np.float64]:
        raise NotImplementedError

    def act(self, obs: NDArray) -> NDArray[np.float32]:
        obs = np.asarray(obs, dtype=np.float32)
        return self.action.from_setpoint(self.setpoint(obs), obs, self.config)
