"""Tianshou: PPO on the Gymnasium env (the formation as one agent), Tianshou's own vector env.

    python examples/tianshou_ppo.py --steps 4096

Tianshou's multi-agent path is AEC (``tianshou.env.PettingZooEnv`` over ``formation_env.env()``):
it reads ``terminated`` of the agent whose turn it is and keeps, for each agent's transition,
the rewards of that AEC step, in which ``parallel_to_aec`` has paid only the cycle's last agent.
With the default agent set it resets at the first crash; with ``agent_set="fixed"`` it no longer
does, but every agent but the last still learns from zero rewards. So, until Tianshou has a
parallel multi-agent wrapper, train the joint agent here (or one shared policy through SB3,
TorchRL or BenchMARL: see the README's table).
"""

from __future__ import annotations

import argparse
import math

import gymnasium
import numpy as np
import torch
from tianshou.algorithm import PPO
from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
from tianshou.algorithm.optim import AdamOptimizerFactory
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv
from tianshou.trainer import OnPolicyTrainerParams
from tianshou.utils.logger.logger_base import LazyLogger
from tianshou.utils.net.common import Net
from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic
from torch.distributions import Independent, Normal

import formation_env  # noqa: F401  (registers formation_env/Formation-v0)

ENV_ID = "formation_env/Formation-v0"


class Losses(LazyLogger):
    """Keeps the update statistics' loss values (Tianshou's trainer logs them here)."""

    def __init__(self):
        super().__init__()
        self.update_interval = 0
        self.losses: list[float] = []

    def write(self, step_type: str, step: int, data: dict) -> None:
        self.losses.extend(float(v) for k, v in _flat(data).items() if "loss" in k and not k.endswith("std"))


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}/"))
        elif isinstance(v, (int, float, np.floating)):
            out[f"{prefix}{k}"] = v
    return out


class Episodes(gymnasium.Wrapper):
    """Appends the env's metrics of every finished episode to a shared list."""

    def __init__(self, env, store: list):
        super().__init__(env)
        self.store = store

    def step(self, action):
        out = self.env.step(action)
        if "formation_episode" in out[4]:
            self.store.append(out[4]["formation_episode"])
        return out


def train(
    steps: int = 4096, envs: int = 4, scenario: str = "paper_obstacle", episode_seconds: float = 10.0, seed: int = 0
) -> dict:
    torch.manual_seed(seed)
    episodes: list[dict] = []
    venv = DummyVectorEnv(
        [
            lambda: Episodes(gymnasium.make(ENV_ID, scenario=scenario, episode_seconds=episode_seconds), episodes)
            for _ in range(envs)
        ]
    )
    venv.seed(seed)
    probe = gymnasium.make(ENV_ID, scenario=scenario, episode_seconds=episode_seconds)
    obs_shape, act_shape = probe.observation_space.shape, probe.action_space.shape
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=obs_shape, hidden_sizes=[64, 64], activation=torch.nn.Tanh),
        action_shape=act_shape,
        unbounded=True,
    )
    critic = ContinuousCritic(
        preprocess_net=Net(state_shape=obs_shape, hidden_sizes=[64, 64], activation=torch.nn.Tanh)
    )
    policy = ProbabilisticActorPolicy(
        actor=actor,
        dist_fn=lambda loc_scale: Independent(Normal(*loc_scale), 1),
        action_space=probe.action_space,
        observation_space=probe.observation_space,
    )
    algo = PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=3e-4), max_grad_norm=0.5)
    collector = Collector(algo, venv, VectorReplayBuffer(1024, envs), exploration_noise=False)
    collector.reset()
    logger = Losses()
    algo.run_training(
        OnPolicyTrainerParams(
            training_collector=collector,
            max_epochs=1,
            epoch_num_steps=steps,
            collection_step_num_env_steps=512,
            batch_size=256,
            update_step_num_repetitions=2,
            test_collector=None,
            test_in_training=False,
            logger=logger,
            show_progress=False,
            verbose=False,
        )
    )
    return {"losses": logger.losses, "episodes": episodes, "steps": steps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4096)
    ap.add_argument("--scenario", default="paper_obstacle")
    args = ap.parse_args()
    out = train(args.steps, scenario=args.scenario)
    ok = all(math.isfinite(v) for v in out["losses"])
    print(f"{out['steps']} steps, {len(out['episodes'])} episodes, losses finite: {ok}")


if __name__ == "__main__":
    main()
