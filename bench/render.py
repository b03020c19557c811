"""Cost of drawing one frame (formation_env.render), and of encoding it, per configuration.

    python bench/render.py            # 3 quadrotors (paper_obstacle) and 256 (a 16 x 16 grid)
    python bench/render.py --quick    # fewer repeats

Each configuration flies the APF + PD baseline for ``--steps`` agent steps (trails of that many
points), then draws the frame ``--repeats`` times (after one warm-up call); the median and the
min..max of the per-frame time are reported, for the default options (supersample 2, Lanczos) and
for the faster box filter, and the time to hand a frame to the MP4 encoder (libx264 in imageio-ffmpeg's
ffmpeg, a separate process whose own time is not counted). The simulation step's own time is
shown for scale. Medians of the CPU time of this process (what the drawing costs) and of the wall
time (which grows when the machine is shared).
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

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import formation_env  # noqa: E402
from baselines.registry import make_policy  # noqa: E402
from formation_env.render import RenderOptions, VideoWriter, ffmpeg_available  # noqa: E402

CONFIGS = {
    "3 quadrotors (paper_obstacle)": ("paper_obstacle", {}),
    "256 quadrotors (16 x 16 grid)": (
        "paper_obstacle",
        dict(
            num_agents=256,
            formation="grid",
            formation_spacing=1.0,
            start="slots",
            obstacles=((22.0, 0.0, 0.5),),
            bounds=dict(x=(-12.0, 36.0), y=(-12.0, 12.0), z=(0.0, 4.0)),
        ),
    ),
}


def _times(fn, repeats: int) -> tuple[list[float], list[float]]:
    """Per-call CPU time of this process and wall time (s)."""
    fn()
    cpu, wall = [], []
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - t)
    return cpu, wall


def _fmt(ts: tuple[list[float], list[float]]) -> str:
    cpu, wall = ts
    return f"{statistics.median(cpu) * 1e3:6.1f} ms cpu, {statistics.median(wall) * 1e3:6.1f} ms wall"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=80, help="agent steps flown before drawing (default 80)")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    repeats = 5 if args.quick else args.repeats
    print(
        f"# render cost, {datetime.date.today()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(
        f"{'configuration':32s} {'frame':>11s} {'lanczos (default)':>30s} {'box':>30s} {'mp4 append':>30s} "
        f"{'env step (apf policy)':>30s}"
    )
    for label, (scenario, overrides) in CONFIGS.items():
        env = formation_env.parallel_env(scenario, render_mode="rgb_array", **overrides)
        policy = make_policy("apf", env)
        obs, _ = env.reset(seed=0)
        cpu, wall = [], []
        for _ in range(args.steps):
            c, t = time.process_time(), time.perf_counter()
            obs, *_ = env.step(policy(obs))
            cpu.append(time.process_time() - c)
            wall.append(time.perf_counter() - t)
        steps = (cpu[len(cpu) // 2 :], wall[len(wall) // 2 :])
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
        print(f"{label:32s} {f'{wd}x{h}':>11s} {_fmt(lanczos):>30s} {_fmt(box):>30s} {enc:>30s} {_fmt(steps):>24s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
