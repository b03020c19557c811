"""CPU time of a reset, per environment reset: of generated obstacle layouts, and of the full
Crazyflie model on the paper's flight (no layout drawn).

    NUMBA_NUM_THREADS=1 python bench/resets.py              # the five scenarios below, 7 rounds each
    NUMBA_NUM_THREADS=1 python bench/resets.py --profile    # and cProfile's top functions of one round

For each scenario: a batch core of ``--num-envs`` environments, reset once from seeds 0.. (its
compilation untimed), then ``--rounds`` rounds of ``FormationCore.reset(mask=...)`` of every
environment (each generator's stream going on), timed with the process's CPU time. Printed: the
median (min..max) microseconds per environment reset, and the load average (1 min) before and
after each scenario. ``cf_forest_strong_wind`` also with the realistic sensing of
``bench/peers.py``'s full model (its draws at a reset included), and that model's paper flight
(``cf_paper+wind+sensing``: the strong wind and the same sensing, fixed obstacles).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import time

import numpy as np

SCENARIOS = (
    "forest",
    "forest_dense",
    "cf_forest_strong_wind",
    "cf_forest_strong_wind+sensing",
    "cf_paper+wind+sensing",
    "train_traps",
    "swarm_64_forest",
)


def config(name: str):
    from formation_env.scenarios import make_config

    if name == "cf_paper+wind+sensing":
        import peers  # bench/peers.py, beside this script

        return peers.full_config("cf_paper")
    if name.endswith("+sensing"):
        import throughput  # bench/throughput.py, beside this script

        return make_config(name.removesuffix("+sensing"), sensing=throughput._sensing("all"))
    return make_config(name)


def measure(name: str, num_envs: int, rounds: int, profile: bool) -> tuple[float, float, float]:
    from formation_env.core import FormationCore

    core = FormationCore(config(name), num_envs)
    core.reset(seeds=list(range(num_envs)))
    mask = np.ones(num_envs, dtype=bool)
    per = []
    for _ in range(rounds):
        t0 = time.process_time()
        core.reset(mask=mask)
        per.append((time.process_time() - t0) / num_envs * 1e6)
    if profile:
        pr = cProfile.Profile()
        pr.enable()
        core.reset(mask=mask)
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(10)
    return statistics.median(per), min(per), max(per)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--num-envs", type=int, default=1000, help="environments per batch (a tenth for swarms)")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--scenarios", nargs="*", default=list(SCENARIOS))
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    for name in args.scenarios:
        b = max(args.num_envs // 10, 1) if name.startswith("swarm") else args.num_envs
        l0 = os.getloadavg()[0]
        med, lo, hi = measure(name, b, args.rounds, args.profile)
        l1 = os.getloadavg()[0]
        print(
            f"{name:32s} {b:5d} envs  {med:8.1f} us/env reset ({lo:.1f}..{hi:.1f})  load {l0:.2f} -> {l1:.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
