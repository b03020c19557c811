"""SuperSuit + SB3: one PPO policy shared by every quadrotor, through SuperSuit's vector envs.

    python examples/supersuit_sb3.py --steps 4096 --envs 4

``agent_set="fixed"`` replaces SuperSuit's ``black_death_v3``: an agent whose episode has ended
stays in ``env.agents`` as a placeholder (zero observation and reward, ``info["active"] = False``)
until the formation's episode ends, so ``pettingzoo_env_to_vec_env_v1`` sees every agent at every
step. (The released ``black_death_v3`` tests ``terminations & truncations`` and so never ends an
episode by itself.) ``formation_env.sb3.make_vec_env`` gives the same parameter sharing without
SuperSuit, stepping all formations in one call.

In the step that ends a formation's episode, SuperSuit merges the next episode's reset infos
over the step's: the per-step keys (``reward_terms``, ``active``, ...) are then the fresh
episode's, and ``info["formation_episode"]`` (not a reset key) the finished episode's metrics.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor

import formation_env


class Episodes(BaseCallback):
    """The env's metrics of every finished formation episode (each slot of it reports them)."""

    def __init__(self, agents: int):
        super().__init__()
        self.agents = agents
        self.metrics: list[dict] = []
        self.placeholders = 0

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        for k in range(0, len(infos), self.agents):  # slots k .. k+N-1 are one formation
            if "formation_episode" in infos[k]:
                self.metrics.append(infos[k]["formation_episode"])
            self.placeholders += sum(not i.get("active", True) for i in infos[k : k + self.agents])
        return True


def make_venv(envs: int, scenario: str = "paper_obstacle", episode_seconds: float = 10.0):
    env = formation_env.parallel_env(scenario, agent_set="fixed", episode_seconds=episode_seconds)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, envs, num_cpus=0, base_class="stable_baselines3")
    return VecMonitor(venv), env.num_agents_total


def train(
    steps: int = 4096, envs: int = 4, scenario: str = "paper_obstacle", episode_seconds: float = 10.0, seed: int = 0
) -> dict:
    venv, n = make_venv(envs, scenario, episode_seconds)
    # SuperSuit's SB3 wrapper has no working seed() (its ConcatVecEnv lacks one), so PPO gets no
    # seed= and the formations are seeded through the ConcatVecEnv's reset; later resets continue
    # each env's seeded stream.
    set_random_seed(seed)
    venv.venv.venv.reset(seed=seed)
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=2, device="cpu")
    cb = Episodes(n)
    model.learn(steps, callback=cb)
    losses = {k: v for k, v in model.logger.name_to_value.items() if "loss" in k}
    venv.close()
    return {"episodes": cb.metrics, "losses": losses, "steps": model.num_timesteps, "placeholders": cb.placeholders}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4096)
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--scenario", default="paper_obstacle")
    args = ap.parse_args()
    out = train(args.steps, args.envs, args.scenario)
    ok = all(math.isfinite(v) for v in out["losses"].values())
    print(
        f"{out['steps']} agent-steps, {len(out['episodes'])} formation episodes, losses finite: {ok}, "
        f"mean success {np.mean([m['success'] for m in out['episodes']]):.2f}"
    )


if __name__ == "__main__":
    main()
