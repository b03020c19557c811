"""Any policy x scenario x seeds -> a table of metrics (mean and 95% interval) and JSON.

    python -m baselines.evaluate --policy apf --scenario paper_obstacle --episodes 20 --seed 0 --json out.json

Episodes run side by side in one batched core (``formation_env.core.FormationCore``), each with
its own seed (``seed, seed + 1, ...``): the same physics, to the bit, as the PettingZoo env.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Callable, Sequence

import numpy as np

from formation_env.config import FormationConfig, make_config, to_dict
from formation_env.core import METRICS, FormationCore

# Rates are proportions (Wilson interval); the rest are means (Student t interval).
RATE_METRICS = ("success",)


def run_episodes(
    policy,
    config: FormationConfig,
    seeds: Sequence[int],
    batch_size: int = 64,
    record: bool = False,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Fly one episode per seed; returns per-episode metrics (and trajectories if ``record``).

    ``policy.act`` maps observations (B, N, D) to actions (B, N, A). A recorded episode holds
    ``positions`` (T+1, N, 3), ``slots`` (T+1, N, 3), ``alive`` (T+1, N) and ``time`` (T+1,).
    """
    seeds = list(seeds)
    results: list[dict[str, Any]] = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(seeds), desc=f"{getattr(policy, 'name', 'policy')} on {config.scenario}", unit="ep",
                   file=sys.stderr)
    for start in range(0, len(seeds), batch_size):
        chunk = seeds[start : start + batch_size]
        core = FormationCore(config, num_envs=len(chunk))
        if hasattr(policy, "reset"):
            policy.reset(seed=chunk[0])
        obs = core.reset(seeds=chunk)
        finished: list[dict[str, Any] | None] = [None] * len(chunk)
        traj = {"positions": [core.state[..., 0:3].copy()], "slots": [core.slots()[0]], "alive": [core.alive.copy()],
                "time": [core.time().copy()]} if record else None
        for _ in range(core.max_steps):
            r = core.step(policy.act(obs))
            obs = r.obs
            if record:
                traj["positions"].append(core.state[..., 0:3].copy())
                traj["slots"].append(core.slots()[0])
                traj["alive"].append(core.alive.copy())
                traj["time"].append(core.time().copy())
            for e in np.flatnonzero(r.done):
                if finished[e] is None:
                    finished[e] = {"seed": int(chunk[e]), **core.episode_metrics(e)}
                    if bar is not None:
                        bar.update(1)
            if all(f is not None for f in finished):
                break
        if record:
            for e, f in enumerate(finished):
                end = int(f["length"]) + 1
                f["trajectory"] = {k: np.asarray(v)[:end, e] for k, v in traj.items()}
                f["obstacles"] = core.obstacles[e][core.obstacle_mask[e]].copy()
        results.extend(finished)
    if bar is not None:
        bar.close()
    return results


def _t_quantile(df: int) -> float:
    try:
        from scipy.stats import t

        return float(t.ppf(0.975, df))
    except ImportError:  # pragma: no cover - scipy comes with the baselines extra
        return 1.96


def summarize(episodes: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean and 95% interval of every metric over the episodes.

    Success rate: Wilson score interval. Other metrics: Student t interval of the mean, over the
    episodes where the metric is finite; ``n`` says how many (a time to goal never reached, or a
    clearance with no obstacle, is infinite and left out).
    """
    out: dict[str, dict[str, float]] = {}
    for m in METRICS:
        vals = np.array([e[m] for e in episodes], dtype=np.float64)
        fin = vals[np.isfinite(vals)]
        n = len(fin)
        if m in RATE_METRICS:
            k, n_all, z = float(fin.sum()), len(vals), 1.959963984540054
            p = k / n_all
            den = 1 + z * z / n_all
            mid = (p + z * z / (2 * n_all)) / den
            half = z * math.sqrt(p * (1 - p) / n_all + z * z / (4 * n_all * n_all)) / den
            low = 0.0 if k == 0 else max(0.0, mid - half)
            high = 1.0 if k == n_all else min(1.0, mid + half)
            out[m] = {"mean": p, "low": low, "high": high, "n": n_all}
        elif n == 0:
            out[m] = {"mean": float("nan"), "low": float("nan"), "high": float("nan"), "n": 0}
        else:
            mean = float(fin.mean())
            half = _t_quantile(n - 1) * float(fin.std(ddof=1)) / math.sqrt(n) if n > 1 else 0.0
            out[m] = {"mean": mean, "low": mean - half, "high": mean + half, "n": n}
    return out


LABELS = {
    "success": "success rate",
    "obstacle_collisions": "obstacle collisions (agents)",
    "agents_collided": "agents collided",
    "inter_agent_collisions": "inter-agent collisions (pairs)",
    "crashes": "crashes (ground/flip/bounds)",
    "formation_rmse": "formation RMSE (m)",
    "final_formation_error": "final formation error (m)",
    "min_obstacle_clearance": "min obstacle clearance (m)",
    "time_to_goal": "time to goal (s)",
    "return": "return (per agent)",
    "length": "episode length (steps)",
}


def format_table(summary: dict[str, dict[str, float]], title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"{'metric':34s} {'mean':>10s} {'95% interval':>24s} {'n':>5s}")
    for m in METRICS:
        s = summary[m]
        interval = f"[{s['low']:.4g}, {s['high']:.4g}]"
        lines.append(f"{LABELS[m]:34s} {s['mean']:10.4g} {interval:>24s} {s['n']:5d}")
    return "\n".join(lines)


def json_safe(x: Any) -> Any:
    """``x`` with numpy values as Python ones and non-finite floats as None, for strict JSON."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def evaluate(policy_name: str, scenario: str, episodes: int, seed: int = 0, progress: bool = False,
             **overrides: Any) -> dict[str, Any]:
    """Evaluate a named baseline or saved model; returns ``{"summary", "episodes", "config", ...}``."""
    from baselines.common import make_policy

    if policy_name.endswith((".zip", ".pt2")):  # a saved model brings the settings its spaces depend on
        from baselines.sb3_policy import load_meta

        overrides = {**load_meta(policy_name)["env"], **overrides}
    cfg = make_config(scenario, **overrides)
    policy = make_policy(policy_name, cfg, seed=seed)
    eps = run_episodes(policy, cfg, range(seed, seed + episodes), progress=progress)
    return {"policy": policy_name, "scenario": scenario, "episodes_run": episodes, "seed": seed,
            "summary": summarize(eps), "episodes": eps, "config": to_dict(cfg)}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default="apf", help="apf | apf_los | pd | random | path of a saved SB3 model (.zip) or RLlib export (.pt2)")
    ap.add_argument("--scenario", default="paper_obstacle", help="a name of formation_env.scenario_names()")
    ap.add_argument("--episodes", type=int, default=20, help="number of episodes (seeds seed .. seed+episodes-1)")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--json", metavar="FILE", help="write the summary and per-episode metrics here")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be at least 1")
    try:
        res = evaluate(args.policy, args.scenario, args.episodes, args.seed, progress=not args.no_progress)
    except (ValueError, TypeError, FileNotFoundError) as e:
        ap.error(str(e))
    print(format_table(res["summary"], f"{args.policy} on {args.scenario}, {args.episodes} episodes from seed {args.seed}"))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(json_safe(res), f, indent=1)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
