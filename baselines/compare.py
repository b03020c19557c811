"""Two or more policies on the same seed, side by side in one video (GIF or MP4).

    python -m baselines.compare --policies apf,baselines/models/ppo_apf_residual.zip --scenario wall \\
        --seed 10000 --out results/compare_wall.gif

Each policy flies one episode of the scenario from the same seed (the same start), with its own
settings (a saved model brings those of its JSON); the frames are taken at the same episode times
(every ``--speed / --fps`` s), so the panels stay in step, and a panel whose episode ended early
holds its last frame. Each panel is labelled with the policy and its outcome. A GIF is written
with one palette of ``--colors`` colours, small enough for a repository at the defaults.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from baselines.evaluate import config_for, run_episodes
from baselines.registry import make_policy
from formation_env.render import (
    EpisodeRecorder,
    FrameList,
    RenderOptions,
    VideoWriter,
    check_video_path,
    save_gif,
    side_by_side,
)

NAMES = {"apf": "APF + PD", "apf_los": "APF + line of sight", "pd": "PD only", "random": "random actions"}
POLICIES = tuple(NAMES)


def policy_label(name: str) -> str:
    """A readable name for a policy given as on the command line."""
    if name.endswith(".zip"):
        return f"saved model {os.path.basename(name)}"
    return NAMES.get(name, name)


def outcome(ep: dict[str, Any]) -> str:
    """One line: success, or what went wrong, and the formation error's RMS over the episode."""
    if ep["success"]:
        head = "success"
    else:
        bad = [f"{int(ep[k])} {w}" for k, w in (("agents_collided", "collided"), ("crashes", "crashed")) if ep[k]]
        head = ", ".join(bad) if bad else "not formed at the end"
    return f"{head}; episode formation RMSE {ep['formation_rmse']:.2f} m"


def compare(
    policies: Sequence[str],
    scenario: str,
    seed: int,
    out: str,
    width: int = 360,
    fps: float = 10.0,
    speed: float = 2.0,
    colors: int = 96,
    labels: Sequence[str] | None = None,
    options: RenderOptions | None = None,
    **overrides: Any,
) -> dict[str, Any]:
    """Fly each policy on ``scenario`` (with config ``overrides``) from ``seed`` and write the
    side-by-side video ``out``; returns ``{"path", "frames", "bytes", "episodes": [metrics per
    policy], "note"}``."""
    check_video_path(out)
    if len(policies) < 2:
        raise ValueError(f"compare needs at least two policies, got {list(policies)}")
    if labels is not None and len(labels) != len(policies):
        raise ValueError(f"{len(policies)} policies need {len(policies)} labels, got {len(labels)}")
    if not (fps > 0 and speed > 0):
        raise ValueError(f"fps and speed must be positive, got fps={fps}, speed={speed}")
    opts = options or RenderOptions(width=width, side_height=70, font_size=10, show_legend=False)
    recorded, episodes = [], []
    for name in policies:
        cfg = config_for(name, scenario, **overrides)
        sink = FrameList()
        recorder = EpisodeRecorder({seed: sink}, opts, frame_dt=speed / fps)
        ep = run_episodes(make_policy(name, cfg, seed=seed), cfg, [seed], recorder=recorder)[0]
        recorded.append(sink)
        episodes.append(ep)
    hold = int(round(fps))  # a second on the last frame before the loop starts again
    panels = [list(p) + [p[-1]] * hold for p in recorded]
    frames = side_by_side(
        panels, [policy_label(p) for p in policies] if labels is None else list(labels), [outcome(e) for e in episodes]
    )
    note = None
    if out.lower().endswith(".gif"):
        save_gif(frames, out, fps, colors)
        path = out
    else:
        with VideoWriter(out, fps) as w:
            for f in frames:
                w.append(f)
        path, note = w.path, w.fallback
    return {"path": path, "frames": len(frames), "bytes": os.path.getsize(path), "episodes": episodes, "note": note}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m baselines.compare",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--policies",
        required=True,
        help=f"comma-separated, at least two: {' | '.join(POLICIES)} | path of a saved SB3 model (.zip)",
    )
    ap.add_argument("--scenario", default="wall", help="a name of formation_env.scenario_names()")
    ap.add_argument("--seed", type=int, default=0, help="the episode's seed (the same for every policy)")
    ap.add_argument("--out", required=True, help="the video to write: .gif or .mp4")
    ap.add_argument("--labels", help="comma-separated panel titles (default: the policies' names)")
    ap.add_argument("--width", type=int, default=360, help="width of one panel in pixels (even; default 360)")
    ap.add_argument("--fps", type=float, default=10.0, help="frames per second of the video (default 10)")
    ap.add_argument("--speed", type=float, default=2.0, help="episode seconds per video second (default 2)")
    ap.add_argument("--colors", type=int, default=96, help="GIF palette size, 2-255 (default 96)")
    args = ap.parse_args(argv)
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    if len(policies) < 2:
        ap.error(f"--policies needs at least two, comma-separated; got {policies}")
    for p in policies:
        if p.endswith(".zip"):
            if not os.path.isfile(p):
                ap.error(f"--policies: saved model {p!r} not found")
        elif p not in POLICIES:
            ap.error(f"--policies: unknown policy {p!r}; valid: {list(POLICIES)} or the path of a saved model (.zip)")
    labels = None if args.labels is None else [s.strip() for s in args.labels.split(",")]
    if labels is not None and len(labels) != len(policies):
        ap.error(f"--labels: {len(policies)} policies need {len(policies)} labels, got {len(labels)}")
    if os.path.splitext(args.out)[1].lower() not in (".gif", ".mp4"):
        ap.error(f"--out {args.out!r} must end in .gif or .mp4")
    if args.width < 64 or args.width % 2:
        ap.error(f"--width must be an even number of pixels, at least 64; got {args.width}")
    if not (args.fps > 0 and args.speed > 0):
        ap.error(f"--fps and --speed must be positive; got {args.fps} and {args.speed}")
    if not 2 <= args.colors <= 255:
        ap.error(f"--colors must be from 2 to 255; got {args.colors}")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    try:
        res = compare(
            policies, args.scenario, args.seed, args.out, args.width, args.fps, args.speed, args.colors, labels
        )
    except (ValueError, TypeError, FileNotFoundError, ImportError) as e:
        ap.error(str(e))
    for name, ep in zip(labels or [policy_label(p) for p in policies], res["episodes"]):
        print(f"{name}: {outcome(ep)}")
    if res["note"]:
        print(res["note"])
    print(f"wrote {res['path']} ({res['frames']} frames, {res['bytes'] / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
