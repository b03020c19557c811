"""What every baseline shares: the dict/array interface and the mapping of a setpoint to an action."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from formation_env import observations as O
from formation_env.config import FormationConfig
from formation_env.control import pd_control
from formation_env.guidance import lead_time, led_target, residual_guidance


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
        self.action_dim = 3 if cfg.action_type == "position" else 4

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
    env's action type: directly for ``position``; as the correction of the env's APF setpoint for
    ``apf_residual``; through the PD cascade of :mod:`formation_env.control` (evaluated once per
    agent step) for ``thrust_torque``."""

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
        sp = self.setpoint(obs)
        cfg = self.config
        if cfg.action_type == "position":
            pxy, pz = cfg.position_range
            return np.clip(sp / np.array([pxy, pxy, pz]), -1.0, 1.0).astype(np.float32)
        if cfg.action_type == "apf_residual":  # the correction that turns the env's base setpoint into ours
            base = residual_guidance(obs, self.layout, cfg)[0]
            rxy, rz = cfg.residual_range
            return np.clip((sp - base) / np.array([rxy, rxy, rz]), -1.0, 1.0).astype(np.float32)
        # thrust_torque: the PD cascade on the observed state, the quadrotor at the horizontal origin.
        state = np.zeros(obs.shape[:-1] + (12,))
        state[..., 2] = obs[..., O.ALTITUDE]
        state[..., 3:6] = obs[..., O.VELOCITY]
        state[..., 6:9] = obs[..., O.ATTITUDE]
        state[..., 9:12] = obs[..., O.RATES]
        target = sp.copy()
        target[..., 2] += state[..., 2]
        u = pd_control(state, target, cfg.gains, cfg.limits, cfg.quad)
        lim = cfg.limits
        a = np.stack([2.0 * u[..., 0] / lim.max_thrust(cfg.quad) - 1.0, u[..., 1] / lim.max_torque_xy,
                      u[..., 2] / lim.max_torque_xy, u[..., 3] / lim.max_torque_z], axis=-1)
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def make_policy(name: str, env_or_config: Any, seed: int | None = None) -> Policy:
    """A baseline by name: ``apf``, ``apf_los``, ``pd`` or ``random``; or a saved SB3 model by its path."""
    from baselines.apf_los import APFLOSPolicy
    from baselines.apf_pd import APFPDPolicy
    from baselines.pd import PDPolicy
    from baselines.random_policy import RandomPolicy

    if name == "apf":
        return APFPDPolicy(env_or_config)
    if name == "apf_los":
        return APFLOSPolicy(env_or_config)
    if name == "pd":
        return PDPolicy(env_or_config)
    if name == "random":
        return RandomPolicy(env_or_config, seed=seed)
    if name.endswith(".zip"):
        from baselines.sb3_policy import SB3Policy

        return SB3Policy(name, env_or_config)  # evaluate with the model's own env settings (see evaluate)
    if name.endswith(".pt2"):  # an RLlib export (baselines.train_rllib)
        from baselines.rllib_policy import RLlibPolicy

        return RLlibPolicy(name, env_or_config)
    raise ValueError(f"unknown policy {name!r}; valid: 'apf', 'apf_los', 'pd', 'random' or the path of a saved SB3 model (.zip)")
