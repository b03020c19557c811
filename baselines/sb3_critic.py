"""A centralised critic for SB3's PPO with parameter sharing: the actor reads the agent's own
observation, the value function that and its formation's global state.

``formation_env.sb3.make_vec_env(..., critic_state=True)`` gives every slot its observation
followed by the global state of its formation (``FormationCore.global_state``). With
:class:`CentralisedCriticPolicy` the actor's network takes only the first ``actor_obs_dim``
entries, so the policy it learns flies on its own observation (decentralised execution), while
the value function that PPO's advantages come from sees every quadrotor, the leader and the
obstacles (centralised training; the MAPPO recipe of Yu et al., "The Surprising Effectiveness of
PPO in Cooperative Multi-Agent Games", NeurIPS 2022, there with the state as the critic's input).

At run time (:class:`baselines.sb3_policy.SB3Policy`) the state entries are zeros: the actor does
not read them, and the value function is not used.
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor, MlpExtractor
from torch import nn


class ActorSliceMlpExtractor(MlpExtractor):
    """SB3's :class:`MlpExtractor` whose policy network reads only ``features[..., :actor_dim]``."""

    def __init__(
        self,
        feature_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        actor_dim: int,
        device: th.device | str = "auto",
    ) -> None:
        if not 0 < actor_dim <= feature_dim:
            raise ValueError(f"actor_obs_dim must be in [1, {feature_dim}] (the observation's size), got {actor_dim}")
        super().__init__(feature_dim, net_arch, activation_fn, device)
        self.actor_dim = actor_dim
        # SB3's own policy network, built again for the actor's inputs (its layers only: the
        # generator's draws are those of the layers the actor keeps).
        pi = net_arch.get("pi", []) if isinstance(net_arch, dict) else net_arch
        self.policy_net = MlpExtractor(actor_dim, {"pi": pi}, activation_fn, device).policy_net

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features[..., : self.actor_dim])


class CentralisedCriticPolicy(ActorCriticPolicy):
    """PPO's MLP policy with the actor on the first ``actor_obs_dim`` observation entries and the
    critic on all of them. Needs a flat Box observation and the shared (flatten) features extractor."""

    def __init__(self, *args: Any, actor_obs_dim: int, **kwargs: Any) -> None:
        if isinstance(actor_obs_dim, bool) or not isinstance(actor_obs_dim, int):
            raise TypeError(f"actor_obs_dim must be an int, got {actor_obs_dim!r}")
        self.actor_obs_dim = actor_obs_dim
        if kwargs.get("share_features_extractor") is False:
            raise ValueError("CentralisedCriticPolicy slices the shared features: leave share_features_extractor on")
        if kwargs.get("features_extractor_class", FlattenExtractor) is not FlattenExtractor:
            raise ValueError("CentralisedCriticPolicy slices the observation's entries: keep the FlattenExtractor")
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = ActorSliceMlpExtractor(
            self.features_dim, self.net_arch, self.activation_fn, self.actor_obs_dim, device=self.device
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "actor_obs_dim": self.actor_obs_dim}
