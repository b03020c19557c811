"""Compile every kernel ahead of use: ``python -m formation_env.warmup``.

numba compiles a kernel at its first call and keeps it in its on-disk cache (``__pycache__``
beside the kernel's source, or ``NUMBA_CACHE_DIR``). On a fresh install that first call takes
tens of seconds (the serial variants at the first step, the threaded ones at the first step of
a batch of PARALLEL_THRESHOLD agents or more). ``make install`` runs this module once, so a
user's first environment starts from the cache; run it yourself after ``pip install``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from formation_env.core import FormationCore
from formation_env.kernels import PARALLEL_THRESHOLD
from formation_env.scenarios import make_config
from formation_env.simulate import step


def warm_up() -> float:
    """Run one reset and step of a small and of a threaded batch (the paper's airframe, with the
    sensing model, and the Crazyflie in wind), of one large swarm, and the open-loop integrator;
    returns the seconds it took."""
    t0 = time.perf_counter()
    batches = []
    for name in ("paper_obstacle", "paper_obstacle_noisy", "cf_forest_strong_wind"):
        cfg = make_config(name)
        batches += [(cfg, 1), (cfg, PARALLEL_THRESHOLD // cfg.num_agents + 1)]
    # One swarm of PARALLEL_THRESHOLD quadrotors: the threads over agents (kernels.assess).
    batches.append((make_config("paper_open", num_agents=PARALLEL_THRESHOLD, formation="grid", start="slots"), 1))
    for cfg, envs in batches:
        core = FormationCore(cfg, envs)
        core.reset(seeds=list(range(envs)))
        core.step(np.zeros((envs, cfg.num_agents, core.action_dim)))
    step(np.zeros(12), np.zeros(4))
    return time.perf_counter() - t0


def main() -> int:
    print(f"formation_env kernels compiled and cached in {warm_up():.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
