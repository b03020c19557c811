"""The baselines by name, and saved models by path: what ``--policy`` accepts."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from baselines.apf_los import APFLOSPolicy
from baselines.apf_pd import APFPDPolicy
from baselines.common import Policy
from baselines.pd import PDPolicy
from baselines.random_policy import RandomPolicy
from baselines.rllib_policy import RLlibPolicy
from baselines.sb3_policy import SB3Policy

# name -> factory(env_or_config, seed)
POLICIES: dict[str, Callable[[Any, int | None], Policy]] = {
    "apf": lambda env, seed: APFPDPolicy(env),
    "apf_los": lambda env, seed: APFLOSPolicy(env),
    "pd": lambda env, seed: PDPolicy(env),
    "random": lambda env, seed: RandomPolicy(env, seed=seed),
}


def policy_names() -> list[str]:
    return list(POLICIES)


def make_policy(name: str, env_or_config: Any, seed: int | None = None) -> Policy:
    """A baseline by name (:data:`POLICIES`), or a saved SB3 model by its path (``.zip``)."""
    if name in POLICIES:
        return POLICIES[name](env_or_config, seed)
    if name.endswith(".zip"):
        return SB3Policy(name, env_or_config)  # evaluate with the model's own env settings (see evaluate)
    if name.endswith(".pt2"):  # an RLlib export (baselines.train_rllib)
        return RLlibPolicy(name, env_or_config)
    raise ValueError(
        f"unknown policy {name!r}; valid: {policy_names()}, the path of a saved SB3 model (.zip) "
        "or of an RLlib export (.pt2)"
    )
