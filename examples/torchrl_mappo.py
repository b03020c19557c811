"""TorchRL: MAPPO (shared actor, centralised critic over all agents' observations) on the ParallelEnv.

    python examples/torchrl_mappo.py --frames 3000

The env goes through ``PettingZooWrapper`` with ``done_on_any=False`` (the episode lasts until
every quadrotor's has ended) and ``agent_set="fixed"`` (so every agent is in every step: an ended
one is a placeholder with zero observation and reward and ``info["active"] = False``), wrapped in
:class:`formation_env.wrappers.FlatInfo`, because TorchRL builds its info spec from the reset
infos and converts each value to a tensor: ``("quad", "info", "formation_episode/success")``
and the other metrics are then in the data, non-zero in the step that ends an episode.
"""

from __future__ import annotations

import argparse
import math

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.envs import PettingZooWrapper, RewardSum, TransformedEnv
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import formation_env
from formation_env.wrappers import FlatInfo

GROUP = "quad"  # TorchRL groups quad_0, quad_1, ... by their name's prefix


def make_env(scenario: str = "paper_obstacle", episode_seconds: float = 10.0, seed: int = 0):
    pz = FlatInfo(formation_env.parallel_env(scenario, agent_set="fixed", episode_seconds=episode_seconds))
    env = PettingZooWrapper(pz, done_on_any=False, use_mask=False, return_state=True, seed=seed)
    return TransformedEnv(env, RewardSum(in_keys=[env.reward_key], out_keys=[(GROUP, "episode_reward")]))


def train(
    frames: int = 3000,
    frames_per_batch: int = 1000,
    scenario: str = "paper_obstacle",
    episode_seconds: float = 10.0,
    seed: int = 0,
    epochs: int = 2,
    minibatch: int = 250,
) -> dict:
    torch.manual_seed(seed)
    env = make_env(scenario, episode_seconds, seed)
    n = env.n_agents if hasattr(env, "n_agents") else len(env.group_map[GROUP])
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    act_dim = env.full_action_spec[GROUP, "action"].shape[-1]
    actor_net = nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=2 * act_dim,
            n_agents=n,
            centralised=False,
            share_params=True,
            depth=2,
            num_cells=64,
            activation_class=nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
        spec=env.full_action_spec[GROUP, "action"],
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
        log_prob_key=(GROUP, "sample_log_prob"),
    )
    critic = TensorDictModule(
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=1,
            n_agents=n,
            centralised=True,
            share_params=True,
            depth=2,
            num_cells=64,
            activation_class=nn.Tanh,
        ),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "state_value")],
    )
    collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=frames, device="cpu")
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch), sampler=SamplerWithoutReplacement(), batch_size=minibatch
    )
    loss = ClipPPOLoss(
        actor_network=actor, critic_network=critic, clip_epsilon=0.2, entropy_coeff=1e-3, normalize_advantage=False
    )
    loss.set_keys(
        reward=env.reward_key,
        action=(GROUP, "action"),
        sample_log_prob=(GROUP, "sample_log_prob"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    opt = torch.optim.Adam(loss.parameters(), 3e-4)
    losses, episodes = [], []
    for data in collector:
        # The group's done flags carry the episode's end to every agent (done_on_any=False).
        data.set(
            ("next", GROUP, "done"),
            data.get(("next", "done")).unsqueeze(-1).expand(data.get(("next", GROUP, "reward")).shape),
        )
        data.set(
            ("next", GROUP, "terminated"),
            data.get(("next", "terminated")).unsqueeze(-1).expand(data.get(("next", GROUP, "reward")).shape),
        )
        with torch.no_grad():
            loss.value_estimator(
                data, params=loss.critic_network_params, target_params=loss.target_critic_network_params
            )
        ended = data.get(("next", "done")).reshape(-1)
        info = data.get(("next", GROUP, "info"))
        for k in ended.nonzero().reshape(-1).tolist():
            episodes.append(
                {
                    key.split("/", 1)[1]: float(info[key][k, 0])
                    for key in info.keys()
                    if key.startswith("formation_episode/")
                }
            )
        buffer.extend(data.reshape(-1))
        for _ in range(epochs):
            for _ in range(frames_per_batch // minibatch):
                out = loss(buffer.sample())
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                opt.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                opt.step()
                losses.append(total.item())
        collector.update_policy_weights_()
    collector.shutdown()
    return {"losses": losses, "episodes": episodes, "frames": frames}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--scenario", default="paper_obstacle")
    args = ap.parse_args()
    out = train(args.frames, scenario=args.scenario)
    ok = all(math.isfinite(v) for v in out["losses"])
    print(f"{out['frames']} frames, {len(out['episodes'])} episodes, losses finite: {ok}")


if __name__ == "__main__":
    main()
