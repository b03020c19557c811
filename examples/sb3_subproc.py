"""SB3 PPO on a plain ``SubprocVecEnv`` over the Gymnasium id (the formation as one agent).

    python examples/sb3_subproc.py --steps 4096 --envs 2

SB3's own episode statistics (``Monitor`` writes ``info["episode"]``) and the env's metrics
(``info["formation_episode"]``) sit side by side. For one policy per quadrotor (parameter
sharing), ``formation_env.sb3.make_vec_env`` is faster: it steps every formation in one call.
"""

from __future__ import annotations

import argparse
import math

import gymnasium
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import SubprocVecEnv

# "module:id": Gymnasium imports formation_env (which registers the id) in each subprocess too.
ENV_ID = "formation_env:formation_env/Formation-v0"


def make_env(rank: int, scenario: str, episode_seconds: float):
    def thunk():
        env = gymnasium.make(ENV_ID, scenario=scenario, episode_seconds=episode_seconds)
        env.reset(seed=rank)
        return Monitor(env)

    return thunk


class Episodes(BaseCallback):
    """Collects the env's metrics and SB3's episode statistics of every finished episode."""

    def __init__(self):
        super().__init__()
        self.metrics: list[dict] = []
        self.monitor: list[dict] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "formation_episode" in info:
                self.metrics.append(info["formation_episode"])
                self.monitor.append(info["episode"])
        return True


def train(
    steps: int = 4096, envs: int = 2, scenario: str = "paper_obstacle", episode_seconds: float = 10.0, seed: int = 0
) -> dict:
    venv = SubprocVecEnv([make_env(seed + k, scenario, episode_seconds) for k in range(envs)])
    try:
        model = PPO("MlpPolicy", venv, n_steps=512, batch_size=256, n_epochs=2, seed=seed, device="cpu")
        cb = Episodes()
        model.learn(steps, callback=cb)
        losses = {k: v for k, v in model.logger.name_to_value.items() if "loss" in k}
    finally:
        venv.close()
    return {"episodes": cb.metrics, "monitor": cb.monitor, "losses": losses, "steps": model.num_timesteps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4096)
    ap.add_argument("--envs", type=int, default=2)
    ap.add_argument("--scenario", default="paper_obstacle")
    args = ap.parse_args()
    out = train(args.steps, args.envs, args.scenario)
    ok = all(math.isfinite(v) for v in out["losses"].values())
    print(
        f"{out['steps']} steps, {len(out['episodes'])} episodes, losses finite: {ok}, "
        f"mean success {np.mean([m['success'] for m in out['episodes']]):.2f}"
    )


if __name__ == "__main__":
    main()
