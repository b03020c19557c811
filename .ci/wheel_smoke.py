"""Smoke test of an installed wheel, run by .ci/wheel_smoke.sh from a folder outside the repository.

    python wheel_smoke.py --repo REPO --version VERSION

Checks that the packages imported are the installed ones (not the repository's), the version
agrees everywhere, the PettingZoo and Gymnasium APIs work, a baseline clears the paper's
obstacle scenario, and the shipped model (from the wheel's package data) loads and acts.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import sys
from pathlib import Path

import numpy as np


def check(cond: bool, what: str) -> None:
    if not cond:
        sys.exit(f"wheel_smoke: FAILED: {what}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repo", required=True, help="the repository the wheel was built from (must not be imported)")
    ap.add_argument("--version", required=True, help="the version in the wheel's file name")
    args = ap.parse_args()
    repo = Path(args.repo).resolve()

    import gymnasium

    import baselines
    import formation_env
    from baselines import APFPDPolicy
    from baselines.evaluate import run_episodes
    from baselines.sb3_policy import SB3Policy, load_meta

    for mod in (formation_env, baselines):
        where = Path(mod.__file__).resolve()
        check(repo not in where.parents, f"{mod.__name__} imported from the repository ({where}), not the wheel")
        check("site-packages" in where.parts, f"{mod.__name__} at {where}, not in site-packages")
    check(
        formation_env.__version__ == importlib.metadata.version("formation_env") == args.version,
        f"versions disagree: formation_env.__version__ {formation_env.__version__!r}, metadata "
        f"{importlib.metadata.version('formation_env')!r}, wheel file {args.version!r}",
    )

    # PettingZoo ParallelEnv with the paper's policy: the whole episode, no quadrotor lost.
    env = formation_env.parallel_env("paper_obstacle")
    policy = APFPDPolicy(env)
    obs, infos = env.reset(seed=0)
    check(
        set(obs) == set(env.possible_agents) and all(np.isfinite(o).all() for o in obs.values()), "reset observations"
    )
    steps, lost = 0, set()
    while env.agents and steps < 10_000:
        obs, rewards, terms, truncs, infos = env.step(policy(obs))
        lost |= {a for a, t in terms.items() if t}
        steps += 1
    check(
        not env.agents and not lost,
        f"APF + PD on paper_obstacle: {steps} steps, agents left {env.agents}, lost {sorted(lost)}",
    )
    env.close()

    # Gymnasium: the registered joint env, a few steps.
    genv = gymnasium.make("formation_env/Formation-v0", scenario="paper_open")
    o, _ = genv.reset(seed=1)
    for _ in range(5):
        o, r, term, trunc, _ = genv.step(genv.action_space.sample())
    check(o.shape == genv.observation_space.shape and np.isfinite(o).all(), "Gymnasium env observations")
    genv.close()

    # The shipped model, from the installed package data.
    model = Path(baselines.__file__).parent / "models" / "ppo_apf_residual.zip"
    check(model.exists(), f"shipped model missing at {model}")
    cfg = formation_env.make_config("paper_obstacle", **load_meta(str(model))["env"])
    ep = run_episodes(SB3Policy(str(model), cfg), cfg, [10_000])[0]
    check(ep["success"] == 1.0 and ep["agents_collided"] == 0, f"shipped model on paper_obstacle: {ep}")
    print(
        f"wheel_smoke: formation_env {formation_env.__version__} from {Path(formation_env.__file__).parent}; "
        f"ParallelEnv + APF + PD {steps} steps, Gymnasium env, shipped model success {ep['success']:.0f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
