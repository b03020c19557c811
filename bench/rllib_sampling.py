"""RLlib sampling throughput: env runners x adapters, PPO's default module acting (explore=True).

    bench/ray_netns.sh .venv-rllib/bin/python bench/rllib_sampling.py --json bench/rllib_sampling.json

PPO as ``python -m baselines.train_rllib`` builds it. Adapters: ``formation_env.rllib.FormationMultiAgentEnv`` ("core") and RLlib's
``ParallelPettingZooEnv`` over ``formation_env.parallel_env`` ("pettingzoo"). For each
configuration: build PPO (one shared policy) with ``--runners`` env runners and ``--envs`` sub-envs
per runner, sample once to warm up, then time ``--repeats`` rounds in which every runner samples
``--steps`` env steps at once (``EnvRunnerGroup.foreach_env_runner``; with 0 runners the local
one). Reports the median round's env-steps/s (one step of one formation) and agent-steps/s (one
quadrotor's transition), summed over the runners, and the same per CPU-second of the runners'
processes: what a runner gives on a core of its own, whatever else loads the machine. Runs only in a loopback-only network
namespace (bench/ray_netns.sh): Ray probes the network when it starts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time


def loopback_only() -> bool:
    """Whether this process's network namespace has no interface but ``lo`` (read from /proc/net/dev)."""
    try:
        with open("/proc/net/dev") as f:
            names = [line.split(":")[0].strip() for line in f.readlines()[2:]]
    except OSError:
        return False
    return names == ["lo"]


def build(adapter: str, runners: int, envs: int, scenario: str, seed: int):
    """PPO as ``baselines.train_rllib`` builds it, with the adapter's env."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    import formation_env
    from baselines.train_rllib import build_config, env_settings

    cfg = build_config(scenario, num_env_runners=runners, envs_per_runner=envs, seed=seed)
    if adapter == "pettingzoo":

        def make(env_config):
            env_config = dict(env_config)
            return ParallelPettingZooEnv(formation_env.parallel_env(env_config.pop("scenario"), **env_config))

        register_env("formation_pz", make)
        cfg = cfg.environment("formation_pz", env_config={"scenario": scenario, **env_settings()})
    elif adapter != "core":
        raise ValueError(f"unknown adapter {adapter!r}; valid: ['core', 'pettingzoo']")
    return cfg.build_algo()


def sample_round(algo, runners: int, steps: int) -> tuple[float, int, int, float]:
    """Every runner samples ``steps`` env steps; returns the wall time, the env and agent steps
    of all runners, and the CPU time the runners' processes spent (all their threads)."""

    def work(runner):
        c0 = time.process_time()
        eps = runner.sample(num_timesteps=steps, explore=True)
        cpu = time.process_time() - c0
        return sum(e.env_steps() for e in eps), sum(e.agent_steps() for e in eps), cpu

    t0 = time.perf_counter()
    out = algo.env_runner_group.foreach_env_runner(work, local_env_runner=runners == 0)
    dt = time.perf_counter() - t0
    return dt, sum(o[0] for o in out), sum(o[1] for o in out), sum(o[2] for o in out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--adapters", default="core,pettingzoo", help="adapters compared (the first is also timed per runner count)"
    )
    ap.add_argument("--runners", default="1,2", help="numbers of env runners, comma-separated (each 0..cores)")
    ap.add_argument("--envs", default="1", help="sub-envs per env runner, comma-separated")
    ap.add_argument("--scenario", default="paper_obstacle")
    ap.add_argument("--steps", type=int, default=1000, help="env steps per runner and round")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--compare-rounds",
        type=int,
        default=6,
        help="rounds of the adapter comparison: both adapters sampling in the driver (0 runners), "
        "alternating round by round so that a changing machine load hits both alike (0: skip)",
    )
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    if not loopback_only():
        ap.error("run me inside a loopback-only network namespace: bench/ray_netns.sh python bench/rllib_sampling.py")
    cores = len(os.sched_getaffinity(0))
    runner_counts = [int(x) for x in args.runners.split(",")]
    if any(not 0 <= k <= cores for k in runner_counts):
        ap.error(f"--runners must be within 0..{cores} (the cores here), got {runner_counts}")

    import ray

    ray.init(
        num_cpus=cores,
        include_dashboard=False,
        object_store_memory=200 * 1024**2,
        _temp_dir=os.environ.get("RAY_TMPDIR"),
        log_to_driver=False,
    )
    from baselines.train_rllib import DEFAULTS, MODEL, env_settings

    env_config = {"scenario": args.scenario, **env_settings()}
    rows = []
    adapters = args.adapters.split(",")
    comparison = {}
    if args.compare_rounds and len(adapters) > 1:
        algos = {a: build(a, 0, 1, args.scenario, args.seed) for a in adapters}
        for a in adapters:
            sample_round(algos[a], 0, args.steps // 4)
        rates: dict[str, list[float]] = {a: [] for a in adapters}
        per_cpu: dict[str, list[float]] = {a: [] for a in adapters}
        for _ in range(args.compare_rounds):
            for a in adapters:
                dt, env_steps, agent_steps, cpu = sample_round(algos[a], 0, args.steps)
                rates[a].append(env_steps / dt)
                per_cpu[a].append(env_steps / cpu)
        for a in adapters:
            algos[a].stop()
            comparison[a] = {
                "env_steps_per_s_median": statistics.median(rates[a]),
                "env_steps_per_s_all": rates[a],
                "env_steps_per_cpu_s_median": statistics.median(per_cpu[a]),
                "env_steps_per_cpu_s_all": per_cpu[a],
            }
            print(
                f"{a:10s} in the driver, alternating: {comparison[a]['env_steps_per_s_median']:8.0f} env-steps/s, "
                f"{comparison[a]['env_steps_per_cpu_s_median']:8.0f} per CPU-second (medians of {args.compare_rounds})",
                flush=True,
            )
    for adapter in adapters[:1]:
        for k in runner_counts:
            for e in (int(x) for x in args.envs.split(",")):
                algo = build(adapter, k, e, args.scenario, args.seed)
                sample_round(algo, k, args.steps // 4)  # warm-up
                rounds = [sample_round(algo, k, args.steps) for _ in range(args.repeats)]
                algo.stop()
                dt, env_steps, agent_steps, cpu = sorted(rounds, key=lambda r: r[1] / r[0])[len(rounds) // 2]
                row = {
                    "adapter": adapter,
                    "env_runners": k,
                    "envs_per_runner": e,
                    "env_steps": env_steps,
                    "agent_steps": agent_steps,
                    "seconds": dt,
                    "runner_cpu_seconds": cpu,
                    "env_steps_per_s": env_steps / dt,
                    "agent_steps_per_s": agent_steps / dt,
                    "env_steps_per_runner_cpu_s": env_steps / cpu,
                    "agent_steps_per_runner_cpu_s": agent_steps / cpu,
                    "env_steps_per_s_all": [r[1] / r[0] for r in rounds],
                }
                rows.append(row)
                print(
                    f"{adapter:10s} runners {k}  envs/runner {e:2d}  {row['env_steps_per_s']:8.0f} env-steps/s  "
                    f"{row['agent_steps_per_s']:8.0f} agent-steps/s  (per runner CPU-second: "
                    f"{row['env_steps_per_runner_cpu_s']:6.0f} env-steps, {row['agent_steps_per_runner_cpu_s']:6.0f} agent-steps)",
                    flush=True,
                )
    ray.shutdown()
    meta = {
        "scenario": args.scenario,
        "env_config": env_config,
        "cores": cores,
        "python": platform.python_version(),
        "ray": ray.__version__,
        "load_average": os.getloadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "steps_per_round": args.steps,
        "repeats": args.repeats,
        "ppo": DEFAULTS,
        "model": MODEL,
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "adapter_comparison": comparison, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
