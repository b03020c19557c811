"""Cost of drawing one frame (formation_env.render), and of encoding it, per configuration.

    python bench/render.py            # 3 quadrotors (paper_obstacle) and 256 (a 16 x 16 grid)
    python bench/render.py --quick    # fewer repeats

Each configuration flies the APF + PD baseline for ``--steps`` agent steps (trails of that many
points), then draws the frame ``--repeats`` times (after one warm-up call); the median and the
min..max of the per-frame time are reported, for the default options (supersample 2, Lanczos) and
for the faster box filter, and the time to encode a frame into an MP4 (libx264 through
imageio-ffmpeg). The simulation step's own time is shown for scale.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import formation_env  # noqa: E402
from baselines.common import make_policy  # noqa: E402
from formation_env.render import RenderOptions, VideoWriter, ffmpeg_available  # noqa: E402

CONFIGS = {
    "3 quadrotors (paper_obstacle)": ("paper_obstacle", {}),
    "256 quadrotors (16 x 16 grid)": ("paper_obstacle", dict(
        num_agents=256, formation="grid", formation_spacing=1.0, start="slots", obstacles=((22.0, 0.0, 0.5),),
        bounds=dict(x=(-12.0, 36.0), y=(-12.0, 12.0), z=(0.0, 4.0)))),
}


def _times(fn, repeats: int) -> list[float]:
    fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def _fmt(ts: list[float]) -> str:
    return f"{statistics.median(ts) * 1e3:7.1f} ms ({min(ts) * 1e3:.1f}..{max(ts) * 1e3:.1f})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=80, help="agent steps flown before drawing (default 80)")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    repeats = 5 if args.quick else args.repeats
    print(f"# render cost, {datetime.date.today()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"{'configuration':32s} {'frame':>11s} {'lanczos (default)':>26s} {'box':>26s} {'mp4 encode':>24s} "
          f"{'env step':>24s}")
    for label, (scenario, overrides) in CONFIGS.items():
        env = formation_env.parallel_env(scenario, render_mode="rgb_array", **overrides)
        policy = make_policy("apf", env)
        obs, _ = env.reset(seed=0)
        steps = []
        for _ in range(args.steps):
            t = time.perf_counter()
            obs, *_ = env.step(policy(obs))
            steps.append(time.perf_counter() - t)
        lanczos = _times(env.render, repeats)
        env.render_options = RenderOptions(resample="box")
        box = _times(env.render, repeats)
        frame = env.render()
        enc = "ffmpeg missing"
        if ffmpeg_available():
            with tempfile.TemporaryDirectory() as tmp:
                w = VideoWriter(os.path.join(tmp, "bench.mp4"), 10)
                w.append(frame)  # starts ffmpeg
                enc = _fmt(_times(lambda: w.append(frame), repeats))
                w.close()
        h, wd, _ = frame.shape
        print(f"{label:32s} {f'{wd}x{h}':>11s} {_fmt(lanczos):>26s} {_fmt(box):>26s} {enc:>24s} "
              f"{_fmt(steps[len(steps) // 2:]):>24s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
