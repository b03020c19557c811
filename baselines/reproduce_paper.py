"""The paper's Figs. 8-10 as measured runs: figures and a summary.

    python -m baselines.reproduce_paper --out results/paper [--episodes 20] [--seed 0]

Flies three runs, each over ``--episodes`` seeds (small random perturbations of the start):

* Fig. 8: ``paper_open`` with PD only (no obstacle);
* Fig. 9: ``paper_obstacle`` with PD only;
* Fig. 10: ``paper_obstacle`` with APF + PD.

For each, a figure of the first seed (trajectories, obstacles, the formation triangle at
intervals, formation error over time) and the measured outcome over every seed, printed and
written to ``summary.json`` and ``summary.md``; and a video of Fig. 10's first seed at twice real
time, ``fig10_paper_obstacle_apf.mp4`` (a GIF without ffmpeg; ``--no-video`` skips it; needs the
``video`` extra).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines import cli
from baselines.evaluate import format_table, json_safe, run_episodes, summarize
from baselines.registry import make_policy
from formation_env import validation as V
from formation_env.render import EpisodeRecorder, VideoWriter
from formation_env.scenarios import make_config

RUNS = (
    ("fig8", "paper_open", "pd", "Fig. 8: no obstacle, PD only"),
    ("fig9", "paper_obstacle", "pd", "Fig. 9: obstacles, PD only"),
    ("fig10", "paper_obstacle", "apf", "Fig. 10: obstacles, APF + PD"),
)
VIDEO_RUN = "fig10"
VIDEO_SPEED = 2.0  # episode seconds per video second
# After the second obstacle: the leader is 2 m past it (x = 10 m at 0.5 m/s).
REFORM_AFTER_S = 20.0


def formation_error(traj: dict[str, np.ndarray]) -> np.ndarray:
    """RMS slot error (T+1,) over the agents still flying; NaN when none is."""
    err = np.linalg.norm(traj["positions"] - traj["slots"], axis=-1)
    alive = traj["alive"]
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.where(alive, err**2, 0.0).sum(-1) / alive.sum(-1))


def reform_error(traj: dict[str, np.ndarray], after: float, before: float) -> float:
    """Largest formation error between ``after`` and ``before`` s (inf if an agent is gone)."""
    t = traj["time"]
    window = (t >= after) & (t <= before)
    if not traj["alive"][window].all():
        return float("inf")
    return float(formation_error(traj)[window].max())


def plot_run(ep: dict[str, Any], title: str, path: str, leader_xy: np.ndarray, quad_radius: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    traj = ep["trajectory"]
    pos, slots, alive, t = traj["positions"], traj["slots"], traj["alive"], traj["time"]
    n = pos.shape[1]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 8), gridspec_kw={"height_ratios": [3, 1.4]})
    ax.plot(leader_xy[:, 0], leader_xy[:, 1], "--", color="0.6", lw=1, label="virtual leader path")
    for x, y, r in ep["obstacles"]:
        ax.add_patch(Circle((x, y), r + quad_radius, color="0.85", zorder=1))
        ax.add_patch(Circle((x, y), r, color="0.35", zorder=2))
    step = max(int(round(4.0 / max(t[1] - t[0], 1e-9))), 1)  # a triangle every 4 s
    for k in range(0, len(t), step):
        if alive[k].all() and n >= 3:
            ax.add_patch(Polygon(pos[k, :, :2], closed=True, fill=False, ec="0.3", lw=0.8, zorder=3))
    for i in range(n):
        live = alive[:, i]
        end = int(np.flatnonzero(live)[-1]) + 1 if live.any() else 1
        end = min(end + 1, len(t))
        ax.plot(pos[:end, i, 0], pos[:end, i, 1], color=colors[i % len(colors)], lw=1.5, label=f"quad_{i}")
        ax.plot(*pos[0, i, :2], "o", color=colors[i % len(colors)], ms=5)
        if not live[-1]:
            ax.plot(*pos[end - 1, i, :2], "x", color="k", ms=10, mew=2)
        else:
            ax.plot(*pos[-1, i, :2], "s", color=colors[i % len(colors)], ms=5)
    final_slots = slots[-1]
    if n >= 3:
        ax.add_patch(Polygon(final_slots[:, :2], closed=True, fill=False, ec="k", ls=":", lw=1, zorder=3))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8, ncol=5)
    err = formation_error(traj)
    ax2.plot(t, err, color="k", lw=1.2)
    ax2.axhline(0.1, color="r", ls=":", lw=1, label="0.1 m")
    ax2.set_yscale("log")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("formation error (m)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    cli.atomic_write(path, buf.getvalue())


def _video_recorder(path: str, fps: float, seed: int):
    """A recorder of episode ``seed`` into ``path`` and its writer, or None (and why) without the video extra."""
    try:
        writer = VideoWriter(path, fps)
    except ImportError as e:
        return None, None, str(e)
    return EpisodeRecorder({seed: writer}), writer, None


def reproduce(out: str, episodes: int = 20, seed: int = 0, progress: bool = True, video: bool = True) -> dict[str, Any]:
    episodes = V.integer("episodes", episodes, 1)
    seed = V.integer("seed", seed, 0)
    os.makedirs(out, exist_ok=True)
    summary: dict[str, Any] = {}
    for key, scenario, policy_name, title in RUNS:
        cfg = make_config(scenario)
        policy = make_policy(policy_name, cfg)
        recorder = writer = None
        if video and key == VIDEO_RUN:
            recorder, writer, why = _video_recorder(
                os.path.join(out, f"{key}_{scenario}_{policy_name}.mp4"), VIDEO_SPEED / cfg.agent_dt, seed
            )
            if recorder is None:
                print(f"no video of {key}: {why}")
        eps = run_episodes(policy, cfg, range(seed, seed + episodes), record=True, progress=progress, recorder=recorder)
        stats = summarize(eps)
        destination = cfg.path.duration
        reform = [reform_error(e["trajectory"], REFORM_AFTER_S, destination) for e in eps]
        outcome = {
            "scenario": scenario,
            "policy": policy_name,
            "title": title,
            "episodes": episodes,
            "agents_collided_per_episode": [e["agents_collided"] for e in eps],
            "episodes_without_collision": int(sum(e["agents_collided"] == 0 and e["crashes"] == 0 for e in eps)),
            "max_final_formation_error": float(max(e["final_formation_error"] for e in eps)),
            "max_reform_error": float(max(reform)),
            "reform_window_s": [REFORM_AFTER_S, destination],
            "summary": stats,
        }
        summary[key] = outcome
        fig_path = os.path.join(out, f"{key}_{scenario}_{policy_name}.png")
        plot_run(
            eps[0],
            f"{title} (seed {seed})",
            fig_path,
            cfg.path.position(np.linspace(0, destination, 200)),
            cfg.quad_radius,
        )
        outcome["figure"] = fig_path
        if writer is not None:
            outcome["video"] = writer.path
            if writer.fallback:
                print(writer.fallback)
            print(f"video {writer.path} ({writer.frames} frames at {writer.fps:g} fps)")
        print(format_table(stats, f"\n{title}: {scenario} with {policy_name}, {episodes} seeds"))
        print(
            f"episodes without collision: {outcome['episodes_without_collision']}/{episodes}; "
            f"max final formation error {outcome['max_final_formation_error']:.3g} m; "
            f"max formation error {REFORM_AFTER_S:g}-{destination:g} s {outcome['max_reform_error']:.3g} m; "
            f"figure {fig_path}"
        )
    cli.atomic_write(os.path.join(out, "summary.json"), json.dumps(json_safe(summary), indent=1))
    cli.atomic_write(os.path.join(out, "summary.md"), summary_markdown(summary))
    print(f"\nwrote {os.path.join(out, 'summary.json')} and summary.md")
    return summary


def summary_markdown(summary: dict[str, Any]) -> str:
    rows = [
        "| run | collided agents (mean) | episodes without collision | success | final formation error (max, m) "
        "| formation error after obstacles (max, m) | formation RMSE (m) | min obstacle clearance (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for o in summary.values():
        s = o["summary"]
        clear = s["min_obstacle_clearance"]["mean"]
        rows.append(
            f"| {o['title']} | {s['agents_collided']['mean']:.2f} | {o['episodes_without_collision']}/{o['episodes']} "
            f"| {s['success']['mean']:.2f} | {o['max_final_formation_error']:.2g} | {o['max_reform_error']:.3g} "
            f"| {s['formation_rmse']['mean']:.3f} | {'-' if not np.isfinite(clear) else f'{clear:.3f}'} |"
        )
    return "\n".join(rows) + "\n"


PROG = "python -m baselines.reproduce_paper"


def _main(argv: Sequence[str] | None = None) -> int:
    ap = cli.ArgumentParser(
        prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--out",
        default="results/paper",
        type=cli.output_dir,
        help="folder for the figures and summary (default results/paper; made if missing)",
    )
    ap.add_argument("--episodes", type=cli.positive_int, default=20, help="seeds per run (default 20)")
    ap.add_argument("--seed", type=cli.non_negative_int, default=0, help="first seed (default 0)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--no-video", action="store_true", help="no video of Fig. 10")
    args = ap.parse_args(argv)
    reproduce(args.out, args.episodes, args.seed, progress=not args.no_progress, video=not args.no_video)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (see :func:`baselines.cli.run`)."""
    return cli.run(_main, PROG, argv)


if __name__ == "__main__":
    sys.exit(main())
