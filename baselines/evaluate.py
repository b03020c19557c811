"""Any policy x scenario x seeds -> a table of metrics (mean and 95% interval) and JSON.

    python -m baselines.evaluate --policy apf --scenario paper_obstacle --episodes 20 --seed 0 --json out.json
    python -m baselines.evaluate --policy apf --scenario wall --episodes 20 --video results/videos --video-episodes 2

Episodes run side by side in one batched core (``formation_env.core.FormationCore``), each with
its own seed (``seed, seed + 1, ...``): the same physics, to the bit, as the PettingZoo env.
``--video DIR`` also writes one MP4 (a GIF without ffmpeg) for each of the first ``--video-episodes``
episodes, ``POLICY_SCENARIO_seedS.mp4``, drawn from the batch as it flies (the scores do not change).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

from baselines import cli
from baselines.registry import make_policy
from baselines.sb3_policy import NOT_CARRIED, load_meta
from formation_env import validation as V
from formation_env.config import FormationConfig, to_dict
from formation_env.core import METRICS, FormationCore
from formation_env.dynamics import POS
from formation_env.render import EpisodeRecorder, RenderOptions, VideoWriter
from formation_env.scenarios import make_config

# Rates are proportions (Wilson interval); the rest are means (Student t interval).
RATE_METRICS = ("success",)
# Metrics run_episodes adds to the core's (formation_env.core.METRICS), from what each step reports:
# near_margin, the share of the agents' flight time (agent steps they flew) with a clearance
# (StepResult.clearance: to the nearest obstacle or quadrotor surface, least over the physics
# steps) below the APF's margin (config.apf.margin, 0.1 m by default: the least clearance the AP
# search admits).
EPISODE_METRICS = ("near_margin",)


def run_episodes(
    policy,
    config: FormationConfig,
    seeds: Sequence[int],
    batch_size: int = 64,
    record: bool = False,
    progress: bool = False,
    recorder: Any = None,
    cost: dict[str, float] | None = None,
) -> list[dict[str, Any]]:
    """Fly one episode per seed; returns per-episode metrics (and trajectories if ``record``).

    ``policy.act`` maps observations (B, N, D) to actions (B, N, A). A recorded episode holds
    ``positions`` (T+1, N, 3), ``slots`` (T+1, N, 3), ``alive`` (T+1, N) and ``time`` (T+1,).
    ``recorder``: a :class:`formation_env.render.EpisodeRecorder` that draws the episodes of the
    seeds it has sinks for, as the batch flies (it only reads the core).
    ``cost``: a dict to which the wall time of the policy's ``act`` and of the core's ``step``
    (``policy_s``, ``env_s``) and the agent steps they took (``agent_steps``: steps times the
    batch's quadrotors, ended ones included) are added; each batch's first step is left out (it
    may compile the kernels or start their threads).
    """
    seeds = list(seeds)
    cost = {} if cost is None else cost
    for key in ("policy_s", "env_s", "agent_steps"):
        cost.setdefault(key, 0.0)
    results: list[dict[str, Any]] = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=len(seeds),
            desc=f"{getattr(policy, 'name', 'policy')} on {config.scenario}",
            unit="ep",
            file=sys.stderr,
        )
    for start in range(0, len(seeds), batch_size):
        chunk = seeds[start : start + batch_size]
        core = FormationCore(config, num_envs=len(chunk))
        if hasattr(policy, "reset"):
            policy.reset(seed=chunk[0])
        obs = core.reset(seeds=chunk)
        if recorder is not None:
            recorder.begin(core, chunk)
        finished: list[dict[str, Any] | None] = [None] * len(chunk)
        flown = np.zeros(len(chunk))  # agent steps flown, and of them within the APF's margin
        near = np.zeros(len(chunk))
        traj: dict[str, list[Any]] = {
            "positions": [core.state[..., POS].copy()],
            "slots": [core.slots()[0]],
            "alive": [core.alive.copy()],
            "time": [core.time().copy()],
        }
        for k in range(core.max_steps):
            try:
                t0 = time.perf_counter()
                actions = policy.act(obs)
                t1 = time.perf_counter()
                r = core.step(actions)
                if k > 0:
                    cost["policy_s"] += t1 - t0
                    cost["env_s"] += time.perf_counter() - t1
                    cost["agent_steps"] += obs.shape[0] * obs.shape[1]
            except V.ActionError as err:  # name the policy and the episode's seed
                where = f" (seed {chunk[err.env_index]})" if err.env_index is not None else ""
                raise V.ActionError(
                    f"policy {getattr(policy, 'name', type(policy).__name__)!r}{where}: {err}", err.env_index, err.agent
                ) from None
            obs = r.obs
            flown += r.active.sum(axis=1)
            near += (r.active & (r.clearance < config.apf.margin)).sum(axis=1)
            if recorder is not None:
                recorder.capture(r)
            if record:
                traj["positions"].append(core.state[..., POS].copy())
                traj["slots"].append(core.slots()[0])
                traj["alive"].append(core.alive.copy())
                traj["time"].append(core.time().copy())
            for e in np.flatnonzero(r.done).tolist():
                if finished[e] is None:
                    share = near[e] / flown[e] if flown[e] > 0 else math.inf
                    finished[e] = {"seed": int(chunk[e]), **core.episode_metrics(e), "near_margin": share}
                    if bar is not None:
                        bar.update(1)
            if all(f is not None for f in finished):
                break
        if recorder is not None:
            recorder.end()
        done = [f for f in finished if f is not None]  # every episode ends within max_steps
        if record:
            for e, f in enumerate(done):
                end = int(f["length"]) + 1
                f["trajectory"] = {k: np.asarray(v)[:end, e] for k, v in traj.items()}
                f["obstacles"] = core.obstacles[e][core.obstacle_mask[e]].copy()
        results.extend(done)
    if bar is not None:
        bar.close()
    return results


def summarize(episodes: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean and 95% interval of every metric over the episodes.

    Success rate: Wilson score interval. Other metrics: Student t interval of the mean, over the
    episodes where the metric is finite; ``n`` says how many (a time to goal never reached, or a
    clearance with no obstacle, is infinite and left out). The core's metrics, then those of
    :data:`EPISODE_METRICS` that every episode has.
    """
    extra = tuple(m for m in EPISODE_METRICS if episodes and all(m in e for e in episodes))
    return {m: interval([e[m] for e in episodes], rate=m in RATE_METRICS) for m in METRICS + extra}


def interval(values: Any, rate: bool = False) -> dict[str, float]:
    """Mean and 95% interval of one metric's per-episode ``values``, as :func:`summarize` gives
    them: for a ``rate`` (0 or 1 an episode), the Wilson score interval over every episode; else
    the Student t interval of the mean over the finite values."""
    vals = np.asarray(values, dtype=np.float64)
    fin = vals[np.isfinite(vals)]
    n = len(fin)
    if rate:
        k, n_all = int(round(fin.sum())), len(vals)
        ci = stats.binomtest(k, n_all).proportion_ci(confidence_level=0.95, method="wilson")
        low = 0.0 if k == 0 else max(0.0, float(ci.low))
        high = 1.0 if k == n_all else min(1.0, float(ci.high))
        return {"mean": k / n_all, "low": low, "high": high, "n": n_all}
    if n == 0:
        return {"mean": float("nan"), "low": float("nan"), "high": float("nan"), "n": 0}
    mean = float(fin.mean())
    half = float(stats.t.ppf(0.975, n - 1)) * float(fin.std(ddof=1)) / math.sqrt(n) if n > 1 else 0.0
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": n}


def per_agent_step(cost: dict[str, float]) -> dict[str, float]:
    """Microseconds of wall time per agent step of the policy's ``act`` and of the core's
    ``step``, from what :func:`run_episodes` added to ``cost``."""
    n = max(cost["agent_steps"], 1.0)
    return {
        "policy_us": 1e6 * cost["policy_s"] / n,
        "env_us": 1e6 * cost["env_s"] / n,
        "agent_steps": cost["agent_steps"],
    }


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
    "near_margin": "flight time within the APF margin (share)",
}


def format_table(summary: dict[str, dict[str, float]], title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"{'metric':34s} {'mean':>10s} {'95% interval':>24s} {'n':>5s}")
    for m in (m for m in summary if m in LABELS):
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


def config_for(policy_name: str, scenario: str, **overrides: Any) -> FormationConfig:
    """The config ``policy_name`` flies ``scenario`` with: a saved model (.zip) brings the settings
    its spaces depend on (its JSON's ``env``), under ``overrides``; so does an RLlib export (.pt2)."""
    if policy_name.endswith((".zip", ".pt2")):
        carried = {k: v for k, v in load_meta(policy_name)["env"].items() if k not in NOT_CARRIED}
        overrides = {**carried, **overrides}
    return make_config(scenario, **overrides)


def policy_stem(policy_name: str) -> str:
    """A policy's name for file names and titles: the name, or a saved model's file name without .zip."""
    return os.path.splitext(os.path.basename(policy_name))[0] if policy_name.endswith(".zip") else policy_name


def video_name(policy_name: str, scenario: str, seed: int) -> str:
    """The file name (no folder, no suffix) of an episode's video."""
    return f"{policy_stem(policy_name)}_{scenario}_seed{seed}"


def evaluate(
    policy_name: str,
    scenario: str,
    episodes: int,
    seed: int = 0,
    progress: bool = False,
    video_dir: str | None = None,
    video_episodes: int = 1,
    render_options: Any = None,
    **overrides: Any,
) -> dict[str, Any]:
    """Evaluate a named baseline or saved model; returns ``{"summary", "episodes", "config", ...}``
    (and ``"videos"``, the files written, with ``video_dir``: one for each of the first
    ``video_episodes`` episodes, at the env's ``render_fps``)."""
    episodes = V.integer("episodes", episodes, 1)
    checked = V.seed(seed)
    if checked is None:
        raise V.SeedTypeError("seed must be a non-negative integer (the first episode's), got None")
    seed = checked
    cfg = config_for(policy_name, scenario, **overrides)
    policy = make_policy(policy_name, cfg, seed=seed)
    recorder = writers = None
    if video_dir is not None:
        os.makedirs(video_dir, exist_ok=True)
        writers = {
            s: VideoWriter(os.path.join(video_dir, video_name(policy_name, scenario, s) + ".mp4"), 1.0 / cfg.agent_dt)
            for s in range(seed, seed + min(video_episodes, episodes))
        }
        if render_options is None:
            render_options = RenderOptions(title=f"{policy_stem(policy_name)} on {scenario}")
        recorder = EpisodeRecorder(writers, render_options)
    cost: dict[str, float] = {}
    eps = run_episodes(policy, cfg, range(seed, seed + episodes), progress=progress, recorder=recorder, cost=cost)
    out = {
        "policy": policy_name,
        "scenario": scenario,
        "episodes_run": episodes,
        "seed": seed,
        "summary": summarize(eps),
        "cost": per_agent_step(cost),
        "episodes": eps,
        "config": to_dict(cfg),
    }
    if writers is not None:
        out["videos"] = [
            {"seed": s, "path": w.path, "frames": w.frames, "note": w.fallback} for s, w in writers.items()
        ]
    return out


PROG = "python -m baselines.evaluate"


def _main(argv: Sequence[str] | None = None) -> int:
    ap = cli.ArgumentParser(
        prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--policy",
        default="apf",
        type=cli.policy,
        help="apf | apf_los | pd | random | path of a saved SB3 model (.zip) or RLlib export (.pt2)",
    )
    ap.add_argument(
        "--scenario", default="paper_obstacle", type=cli.scenario, help="a name of formation_env.scenario_names()"
    )
    ap.add_argument(
        "--episodes", type=cli.positive_int, default=20, help="number of episodes (seeds seed .. seed+episodes-1)"
    )
    ap.add_argument("--seed", type=cli.non_negative_int, default=0, help="first seed")
    ap.add_argument(
        "--json",
        metavar="FILE",
        type=cli.output_file,
        help="write the summary and per-episode metrics here (its directory must exist)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--video", metavar="DIR", help="write an MP4 (GIF without ffmpeg) of the first episodes here")
    ap.add_argument("--video-episodes", type=int, metavar="K", help="how many episodes --video records (default 1)")
    args = ap.parse_args(argv)
    if args.video_episodes is not None and args.video is None:
        ap.error("--video-episodes needs --video DIR")
    video_episodes = 1 if args.video_episodes is None else args.video_episodes
    if args.video is not None:
        if not 1 <= video_episodes <= args.episodes:
            ap.error(f"--video-episodes must be from 1 to --episodes ({args.episodes}), got {video_episodes}")
        if os.path.exists(args.video) and not os.path.isdir(args.video):
            ap.error(f"--video {args.video!r} exists and is not a folder")
        try:
            import PIL  # noqa: F401  (frames)
        except ImportError:
            ap.error('--video needs Pillow and imageio-ffmpeg: pip install "formation_env[video]"')
    res = evaluate(
        args.policy,
        args.scenario,
        args.episodes,
        args.seed,
        progress=not args.no_progress,
        video_dir=args.video,
        video_episodes=video_episodes,
    )
    print(
        format_table(
            res["summary"], f"{args.policy} on {args.scenario}, {args.episodes} episodes from seed {args.seed}"
        )
    )
    if args.json:
        cli.atomic_write(args.json, json.dumps(json_safe(res), indent=1))
        print(f"wrote {args.json}")
    for v in res.get("videos", []):
        if v["note"]:
            print(v["note"])
        print(f"wrote {v['path']} ({v['frames']} frames)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (a bad argument exits with status 2, an
    expected failure, such as a policy's NaN action, prints one line on stderr and returns 1)."""
    return cli.run(_main, PROG, argv)


if __name__ == "__main__":
    sys.exit(main())
