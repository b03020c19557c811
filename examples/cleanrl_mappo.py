"""A CleanRL-style single-file MAPPO: one actor shared by the quadrotors, a centralised critic on
``env.state()``; torch only.

    python examples/cleanrl_mappo.py --steps 4096 --envs 4

``envs`` ParallelEnvs with ``agent_set="fixed"`` (every agent in every step; an ended one is a
placeholder, masked out of the losses with ``info["active"]``), reset by hand when their episode
ends. The critic sees the global state (every quadrotor's state, the leader, the obstacles) plus
the agent's one-hot index, so it values each agent from the whole formation.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

import formation_env


def layer(i: int, o: int, std: float = math.sqrt(2)) -> nn.Linear:
    lin = nn.Linear(i, o)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.zeros_(lin.bias)
    return lin


class Agent(nn.Module):
    def __init__(self, obs_dim: int, state_dim: int, n: int, act_dim: int):
        super().__init__()
        self.actor = nn.Sequential(layer(obs_dim, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, act_dim, 0.01))
        self.log_std = nn.Parameter(torch.full((act_dim,), -0.5))
        self.critic = nn.Sequential(
            layer(state_dim + n, 128), nn.Tanh(), layer(128, 128), nn.Tanh(), layer(128, 1, 1.0)
        )

    def value(self, state_id: torch.Tensor) -> torch.Tensor:
        return self.critic(state_id).squeeze(-1)

    def dist(self, obs: torch.Tensor) -> Normal:
        return Normal(self.actor(obs), self.log_std.exp())


def train(
    steps: int = 4096,
    envs: int = 4,
    rollout: int = 128,
    scenario: str = "paper_obstacle",
    episode_seconds: float = 10.0,
    seed: int = 0,
    lr: float = 3e-4,
    gamma: float = 0.99,
    lam: float = 0.95,
    epochs: int = 4,
    minibatches: int = 4,
    clip: float = 0.2,
) -> dict:
    torch.manual_seed(seed)
    pool = [
        formation_env.parallel_env(scenario, agent_set="fixed", episode_seconds=episode_seconds) for _ in range(envs)
    ]
    ids = pool[0].possible_agents
    n = len(ids)
    obs_dim = pool[0].observation_space(ids[0]).shape[0]
    act_dim = pool[0].action_space(ids[0]).shape[0]
    state_dim = pool[0].state_space.shape[0]
    agent = Agent(obs_dim, state_dim, n, act_dim)
    opt = torch.optim.Adam(agent.parameters(), lr=lr, eps=1e-5)
    eye = np.eye(n, dtype=np.float32)

    def observe(env, o):
        return np.stack([o[a] for a in ids]), np.concatenate([np.repeat(env.state()[None], n, 0), eye], 1)

    resets = [seed + k for k in range(envs)]
    cur = [observe(env, env.reset(seed=resets[k])[0]) for k, env in enumerate(pool)]
    E, T = envs, rollout
    buf = {
        k: np.zeros((T, E, n) + s, np.float32)
        for k, s in (
            ("obs", (obs_dim,)),
            ("state", (state_dim + n,)),
            ("act", (act_dim,)),
            ("logp", ()),
            ("rew", ()),
            ("done", ()),
            ("val", ()),
            ("mask", ()),
        )
    }
    done = np.zeros((E, n), np.float32)
    mask = np.ones((E, n), np.float32)
    losses, episodes, t = [], [], 0
    while t < steps:
        for step in range(T):
            obs = np.stack([c[0] for c in cur])
            state = np.stack([c[1] for c in cur])
            with torch.no_grad():
                d = agent.dist(torch.as_tensor(obs))
                act = d.sample()
                logp = d.log_prob(act).sum(-1)
                val = agent.value(torch.as_tensor(state))
            for k, v in (
                ("obs", obs),
                ("state", state),
                ("act", act.numpy()),
                ("logp", logp.numpy()),
                ("val", val.numpy()),
                ("done", done),
                ("mask", mask),
            ):
                buf[k][step] = v
            for e, env in enumerate(pool):
                o, r, term, trunc, info = env.step({a: np.clip(act[e, i].numpy(), -1, 1) for i, a in enumerate(ids)})
                buf["rew"][step, e] = [r[a] for a in ids]
                # A placeholder's steps (inactive from the next step on) are masked out of the losses.
                mask[e] = [float(info[a]["active"]) for a in ids]
                ended = not env.agents
                done[e] = [float(term[a] or trunc[a]) for a in ids]
                if ended:
                    episodes.append(info[ids[0]]["formation_episode"])
                    resets[e] += envs
                    o, _ = env.reset(seed=resets[e])
                    mask[e] = 1.0
                cur[e] = observe(env, o)
            t += E
        # GAE (CleanRL: done[t] says obs[t] starts a new episode).
        with torch.no_grad():
            next_val = agent.value(torch.as_tensor(np.stack([c[1] for c in cur]))).numpy()
        adv = np.zeros_like(buf["rew"])
        last = 0.0
        for s in reversed(range(T)):
            nv, nd = (next_val, done) if s == T - 1 else (buf["val"][s + 1], buf["done"][s + 1])
            delta = buf["rew"][s] + gamma * nv * (1 - nd) - buf["val"][s]
            last = delta + gamma * lam * (1 - nd) * last
            adv[s] = last
        ret = adv + buf["val"]
        flat = {k: torch.as_tensor(v.reshape((T * E * n,) + v.shape[3:])) for k, v in buf.items()}
        flat["adv"], flat["ret"] = torch.as_tensor(adv.reshape(-1)), torch.as_tensor(ret.reshape(-1))
        size = T * E * n
        for _ in range(epochs):
            perm = torch.randperm(size)
            for mb in perm.chunk(minibatches):
                m = flat["mask"][mb]
                d = agent.dist(flat["obs"][mb])
                logp = d.log_prob(flat["act"][mb]).sum(-1)
                ratio = (logp - flat["logp"][mb]).exp()
                a = flat["adv"][mb]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - clip, 1 + clip))
                v = agent.value(flat["state"][mb])
                vf = 0.5 * (v - flat["ret"][mb]) ** 2
                ent = d.entropy().sum(-1)
                loss = ((pg + 0.5 * vf - 1e-3 * ent) * m).sum() / m.sum().clamp(min=1.0)
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
                opt.step()
                losses.append(loss.item())
    return {"losses": losses, "episodes": episodes, "steps": t}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4096)
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--scenario", default="paper_obstacle")
    args = ap.parse_args()
    out = train(args.steps, args.envs, scenario=args.scenario)
    ok = all(math.isfinite(v) for v in out["losses"])
    print(f"{out['steps']} env-steps, {len(out['episodes'])} episodes, losses finite: {ok}")


if __name__ == "__main__":
    main()
