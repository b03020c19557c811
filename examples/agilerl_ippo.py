"""AgileRL: IPPO (one policy per agent group: the quadrotors share one) on the fixed agent set.

    python examples/agilerl_ippo.py --steps 3000       # in .venv-agilerl (make compat)

``agent_set="fixed"`` keeps every quadrotor in every step: an ended one is a placeholder with a
zero observation and reward (``info["active"] = False``) until the formation's episode ends,
so AgileRL never pads a missing agent with NaN (which makes its IPPO loss NaN). The loop below is
AgileRL's own on-policy loop (``agilerl.training.train_multi_agent_on_policy``) for one
environment in the process, without its evolutionary population: AgileRL's
``AsyncPettingZooVecEnv`` replaces the last step's infos with the reset's, which would drop
``info["formation_episode"]``. AgileRL needs ``pettingzoo<1.27`` and its own ``tensordict``
(and imports ``peft``, which it does not declare), hence its own environment.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import torch
from agilerl.algorithms import IPPO

import formation_env


def train(
    steps: int = 3000,
    learn_step: int = 500,
    scenario: str = "paper_obstacle",
    episode_seconds: float = 10.0,
    seed: int = 0,
) -> dict:
    torch.manual_seed(seed)
    env = formation_env.parallel_env(scenario, agent_set="fixed", episode_seconds=episode_seconds)
    ids = env.possible_agents
    agent = IPPO(
        [env.observation_space(a) for a in ids],
        [env.action_space(a) for a in ids],
        agent_ids=ids,
        learn_step=learn_step,
        batch_size=125,
        update_epochs=2,
        lr=3e-4,
        device="cpu",
    )
    obs, _ = env.reset(seed=seed)
    obs = {a: o[None] for a, o in obs.items()}  # AgileRL batches: one environment
    done = {a: np.zeros(1) for a in ids}
    losses: list[float] = []
    episodes: list[dict] = []
    placeholders = 0
    t = 0
    episode = 0
    while t < steps:
        batch: tuple[dict[str, list], ...] = tuple({a: [] for a in ids} for _ in range(6))
        for _ in range(learn_step):
            action, log_prob, _, value = agent.get_action(obs=obs)
            step_actions = {a: np.clip(np.asarray(action[a])[0], -1.0, 1.0) for a in ids}
            next_obs, reward, term, trunc, infos = env.step(step_actions)
            assert set(next_obs) == set(ids)  # the fixed agent set: nobody missing, no NaN padding
            placeholders += sum(not infos[a]["active"] for a in ids)
            for a in ids:
                for field, v in zip(batch, (obs[a], action[a], log_prob[a], np.array([reward[a]]), done[a], value[a])):
                    field[a].append(v)
            # CleanRL's convention, as AgileRL's: done[t] says that obs[t] starts a new episode.
            done = {a: np.array([float(term[a] or trunc[a])]) for a in ids}
            t += 1
            if not env.agents:  # the whole formation's episode is over
                episodes.append(infos[ids[0]]["formation_episode"])
                episode += 1
                next_obs, _ = env.reset(seed=seed + episode)
            obs = {a: o[None] for a, o in next_obs.items()}
        states, actions, log_probs, rewards, dones, values = batch
        loss = agent.learn((states, actions, log_probs, rewards, dones, values, obs, done))
        losses.extend(float(v) for v in _flatten(loss))
    return {"losses": losses, "episodes": episodes, "steps": t, "placeholders": placeholders}


def _flatten(loss) -> list[float]:
    if isinstance(loss, dict):
        return [x for v in loss.values() for x in _flatten(v)]
    if isinstance(loss, (list, tuple)):
        return [x for v in loss for x in _flatten(v)]
    return [float(loss)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--scenario", default="paper_obstacle")
    args = ap.parse_args()
    out = train(args.steps, scenario=args.scenario)
    ok = all(math.isfinite(v) for v in out["losses"])
    print(f"{out['steps']} steps, {len(out['episodes'])} episodes, losses finite: {ok}")


if __name__ == "__main__":
    main()
