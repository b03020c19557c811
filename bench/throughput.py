"""Throughput of formation_env: the ParallelEnv, the batched core and the SB3 VecEnv.

    python bench/throughput.py                   # the full table (about 5 minutes)
    python bench/throughput.py --quick           # fewer configurations, shorter runs
    python bench/throughput.py --peers DIR       # add the peers' results (bench-peers JSON) side by side
    python bench/throughput.py --ppo             # also: the share of SB3 PPO's wall time spent in the env
    python bench/throughput.py --start-only      # only the cold and warm start rows
    python bench/throughput.py --sensing-only    # only the sensing rows (noise, latency, both) and its draws
    python bench/throughput.py --swarm           # cost per agent-step from 3 to 4096 quadrotors per env
    python bench/throughput.py --airframes       # the Crazyflie and wind: each feature alone, then all

Protocol, the same as ``shared/bench-peers/_timing.py``: random actions sampled from the action
space (per agent from ``env.action_space(agent).sample()`` for the ParallelEnv, one uniform draw
for the whole batch for the batched entry points), reset whenever an episode ends (reset time
included), 1 s of warm-up, then 3 timed runs of at least 3 s; the median is reported with
min..max. Figures: env-steps/s, agent-steps/s, and agent-simulated-seconds per wall second (=
agent-steps/s x the length of one env step), the figure comparable across simulators. Peak
memory is each configuration's own (run in a fresh subprocess, ``ru_maxrss``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


# ----------------------------------------------------------------------------- timing protocol
def _one_run(step, min_time_s):
    env_steps = agent_steps = 0
    reset_s = 0.0
    t0 = time.perf_counter()
    while True:
        e, a, r = step()
        env_steps += e
        agent_steps += a
        reset_s += r
        t = time.perf_counter() - t0
        if t >= min_time_s:
            break
    return {
        "wall_s": t,
        "env_steps_per_s": env_steps / t,
        "agent_steps_per_s": agent_steps / t,
        "reset_frac": reset_s / t,
    }


def measure(step, min_time_s=3.0, repeats=3, warmup_s=1.0):
    _one_run(step, warmup_s)
    runs = [_one_run(step, min_time_s) for _ in range(repeats)]
    out = {}
    for k in ("env_steps_per_s", "agent_steps_per_s", "reset_frac"):
        vals = [r[k] for r in runs]
        out[k] = statistics.median(vals)
        out[k + "_min"] = min(vals)
        out[k + "_max"] = max(vals)
    return out


# ----------------------------------------------------------------------------- the steppers
def parallel_env_stepper(num_agents):
    import formation_env

    kw = _overrides(num_agents)
    env = formation_env.parallel_env(kw.pop("scenario"), **kw)
    st = {"seed": 0}
    env.reset(seed=0)
    for a in env.possible_agents:
        env.action_space(a).seed(0)

    def step():
        agents = list(env.agents)
        env.step({a: env.action_space(a).sample() for a in agents})
        r = 0.0
        if not env.agents:
            t0 = time.perf_counter()
            st["seed"] += 1
            env.reset(seed=st["seed"])
            r = time.perf_counter() - t0
        return 1, len(agents), r

    return step, env.config.agent_dt, env.config


def core_stepper(num_envs, num_agents, sensing=None):
    from formation_env.core import FormationCore

    cfg = _config(num_agents) if sensing is None else _config(num_agents, sensing=sensing)
    core = FormationCore(cfg, num_envs)
    core.reset(seeds=list(range(num_envs)))
    rng = np.random.default_rng(0)
    shape = (num_envs, num_agents, core.action_dim)

    def step():
        active = int(core.alive.sum())
        r = core.step(rng.uniform(-1.0, 1.0, size=shape).astype(np.float32))
        t = 0.0
        if r.done.any():
            t0 = time.perf_counter()
            core.reset(mask=r.done, in_place=True)
            t = time.perf_counter() - t0
        return num_envs, active, t

    return step, cfg.agent_dt, cfg


def sb3_stepper(num_envs, num_agents):
    from formation_env.sb3 import make_vec_env

    venv = make_vec_env(num_envs, **_overrides(num_agents))
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    shape = (venv.num_envs,) + venv.action_space.shape

    def step():
        active = int(venv.core.alive.sum())
        venv.step(rng.uniform(-1.0, 1.0, size=shape).astype(np.float32))
        return num_envs, active, 0.0  # resets happen inside step (same-step autoreset)

    return step, venv.config.agent_dt, venv.config


def _overrides(num_agents):
    if num_agents == 3:
        return {"scenario": "paper_obstacle"}
    # More agents: a grid formation in the same arena, the paper's obstacles removed (they sit on
    # the lanes of the triangle); bounds widened to hold 32 quadrotors.
    return {
        "scenario": "paper_obstacle",
        "num_agents": num_agents,
        "formation": "grid",
        "obstacles": (),
        "formation_spacing": 1.0,
        "start": "slots",
        "bounds": {"x": (-12.0, 24.0), "y": (-12.0, 12.0), "z": (0.0, 4.0)},
    }


def _config(num_agents, **extra):
    import formation_env

    kw = {**_overrides(num_agents), **extra}
    return formation_env.make_config(kw.pop("scenario"), **kw)


def _sensing(part):
    """The sensing settings of the ``core+...`` rows: the realistic scenarios' (noise, bias, one
    step of observation latency) plus one step of action latency, or a part of them alone."""
    import dataclasses

    from formation_env.scenarios.sensing import REALISTIC

    full = dataclasses.replace(REALISTIC, action_latency=1)
    if part == "noise":
        return dataclasses.replace(full, observation_latency=0, action_latency=0)
    if part == "latency":
        return dataclasses.replace(
            type(full)(), observation_latency=full.observation_latency, action_latency=full.action_latency
        )
    return full


# --swarm: about SWARM_BATCH quadrotors per batch (B = SWARM_BATCH // N environments of N), a grid
# of 1 m on its slots, zero actions (each quadrotor holds its position), no obstacle; "swarm" with
# the neighbour search the core picks (a cell list from 64 per environment), "swarm_pairs" with
# every pair compared.
SWARM_BATCH = 3072
SWARM_SIZES = (3, 32, 128, 512, 1024, 4096)


def swarm_stepper(num_envs, num_agents, cells=None):
    from formation_env.core import FormationCore
    from formation_env.kernels.records import nearest_scratch

    cfg = _swarm_config(num_agents)
    core = FormationCore(cfg, num_envs)
    if cells is not None:
        core._nearest = nearest_scratch(
            num_envs * num_agents, core.layout.num_neighbors, core.layout.num_obstacles, num_agents, cells=cells
        )
    core.reset(seeds=list(range(num_envs)))
    zeros = np.zeros((num_envs, num_agents, core.action_dim))

    def step():
        active = int(core.alive.sum())
        r = core.step(zeros)
        t = 0.0
        if r.done.any():
            t0 = time.perf_counter()
            core.reset(mask=r.done, in_place=True)
            t = time.perf_counter() - t0
        return num_envs, active, t

    return step, cfg.agent_dt, cfg


def _swarm_config(num_agents):
    import formation_env

    return formation_env.make_config(
        "paper_open", num_agents=num_agents, formation="grid", formation_spacing=1.0, start="slots"
    )


STEPPERS = {
    "parallel_env": lambda b, n: parallel_env_stepper(n),
    "core": core_stepper,
    "sb3": sb3_stepper,
    "core+noise": lambda b, n: core_stepper(b, n, _sensing("noise")),
    "core+latency": lambda b, n: core_stepper(b, n, _sensing("latency")),
    "core+sensing": lambda b, n: core_stepper(b, n, _sensing("all")),
    "swarm": swarm_stepper,
    "swarm_pairs": lambda b, n: swarm_stepper(b, n, cells=False),
}
SENSING_KINDS = ("core", "core+noise", "core+latency", "core+sensing")


def sensing_rows(batches=(1, 1024, 4096), min_time=1.0, repeats=5):
    """The core with the sensing model's parts on, beside the plain core: the four steppers of a
    batch size built in one process and timed in turns (``repeats`` rounds of one run each), so
    that a load that drifts during the measurement weighs on all four alike. Returns one row per
    stepper with the median agent-steps/s and its ratio to the plain core's."""
    rows = []
    for b in batches:
        steppers = {k: STEPPERS[k](b, 3) for k in SENSING_KINDS}
        for step, _, _ in steppers.values():
            _one_run(step, 0.5)
        runs: dict[str, list[float]] = {k: [] for k in SENSING_KINDS}
        for _ in range(repeats):
            for k, (step, _, _) in steppers.items():
                runs[k].append(_one_run(step, min_time)["agent_steps_per_s"])
        base = statistics.median(runs["core"])
        for k in SENSING_KINDS:
            dt = steppers[k][1]
            med = statistics.median(runs[k])
            rows.append(
                {
                    "kind": k,
                    "num_envs": b,
                    "num_agents": 3,
                    "dt": dt,
                    "agent_steps_per_s": med,
                    "agent_steps_per_s_min": min(runs[k]),
                    "agent_steps_per_s_max": max(runs[k]),
                    "agent_sim_s_per_s": med * dt,
                    "ratio_to_core": med / base,
                }
            )
            print(
                f"{k:14s} {b:5d} {3:6d} {fmt(med):>14s} {fmt(med * dt):>14s} "
                f"{fmt(min(runs[k]) * dt) + '..' + fmt(max(runs[k]) * dt):>24s} {med / base:6.2f}",
                flush=True,
            )
    return rows


# The Crazyflie and wind (--airframes): the batched core on the paper's obstacle flight, one
# feature switched on at a time, then all of them (random position or rotor_speed actions).
STRONG = {"mean": (0.0, 3.0, 0.0), "w20": 7.7, "gust_amplitude": 2.0, "gust_length": 5.0, "gust_rate": 0.1}
FEATURES = {
    "paper airframe (0.02 s step)": {},
    "paper airframe at the crazyflie's step": {"sim_dt": 0.01},
    "crazyflie, still air": {"airframe": "crazyflie"},
    "crazyflie + mean wind": {"airframe": "crazyflie", "wind": {"mean": (0.0, 3.0, 0.0)}},
    "crazyflie + turbulence": {"airframe": "crazyflie", "wind": {"w20": 7.7}},
    "crazyflie + gusts": {"airframe": "crazyflie", "wind": {"gust_amplitude": 2.0, "gust_rate": 0.1}},
    "crazyflie + all wind": {"airframe": "crazyflie", "wind": STRONG},
    "crazyflie + all wind, rotor_speed": {"airframe": "crazyflie", "wind": STRONG, "action_type": "rotor_speed"},
    # 50 ms of observation delay within the 0.1 s agent step: the states of 5 physics steps ago sensed
    "crazyflie + observation delay within the step": {"airframe": "crazyflie", "sensing": {"observation_substeps": 5}},
    # cf_forest_randomised's vehicle ranges, still air (formation_env.randomisation)
    "crazyflie + vehicle randomisation": {
        "airframe": "crazyflie",
        "randomisation": {
            "mass": (0.9, 1.1),
            "inertia": (0.8, 1.2),
            "motor_tau": (0.8, 1.2),
            "thrust": (0.9, 1.1),
            "drag": (0.8, 1.2),
        },
    },  # fmt: skip
}


def feature_stepper(num_envs, feature):
    from formation_env.scenarios import make_config

    return config_stepper(make_config("paper_obstacle", **FEATURES[feature]), num_envs)


def config_stepper(cfg, num_envs):
    """The batched core of ``cfg`` (``num_envs`` environments) on random actions, reset when done:
    the stepper of the --airframes rows, and of bench/peers.py's."""
    from formation_env.core import FormationCore

    core = FormationCore(cfg, num_envs)
    core.reset(seeds=list(range(num_envs)))
    rng = np.random.default_rng(0)
    shape = (num_envs, cfg.num_agents, core.action_dim)
    scale = 0.3 if cfg.action.rotor_level else 1.0  # random rotor commands flip a quadrotor at once

    def step():
        active = int(core.alive.sum())
        r = core.step(scale * rng.uniform(-1.0, 1.0, size=shape).astype(np.float32))
        t = 0.0
        if r.done.any():
            t0 = time.perf_counter()
            core.reset(mask=r.done, in_place=True)  # as the VecEnvs reset: no copy of the batch's observations
            t = time.perf_counter() - t0
        return num_envs, active, t

    return step, cfg.agent_dt, cfg


def run_feature(feature, num_envs, min_time, repeats):
    step, dt, cfg = feature_stepper(num_envs, feature)
    res = measure(step, min_time_s=min_time, repeats=repeats)
    res.update(
        feature=feature,
        num_envs=num_envs,
        num_agents=cfg.num_agents,
        dt=dt,
        sim_dt=cfg.sim_dt,
        agent_sim_s_per_s=res["agent_steps_per_s"] * dt,
    )
    return res


def airframe_rows(min_time, repeats, envs=(1, 8192)):
    """Each FEATURES entry at each batch size, each in a fresh subprocess; prints a table."""
    rows = []
    print(f"{'configuration':36s} {'envs':>5s} {'sim_dt':>7s} {'agent-sim-s/s':>14s} {'spread':>20s} {'x paper':>8s}")
    base = {}
    for b in envs:
        for feature in FEATURES:
            cmd = [sys.executable, os.path.abspath(__file__), "--one-feature", feature, str(b)]
            cmd += ["--min-time", str(min_time), "--repeats", str(repeats)]
            r = json.loads(
                subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
            )
            rows.append(r)
            base.setdefault(b, r["agent_sim_s_per_s"])
            spread = f"{fmt(r['agent_steps_per_s_min'] * r['dt'])}..{fmt(r['agent_steps_per_s_max'] * r['dt'])}"
            print(
                f"{feature:36s} {b:5d} {r['sim_dt']:7.4f} {fmt(r['agent_sim_s_per_s']):>14s} {spread:>20s} "
                f"{r['agent_sim_s_per_s'] / base[b]:8.3f}",
                flush=True,
            )
    return rows


def run_one(kind, num_envs, num_agents, min_time, repeats):
    import resource

    step, dt, cfg = STEPPERS[kind](num_envs, num_agents)
    res = measure(step, min_time_s=min_time, repeats=repeats)
    res.update(
        kind=kind,
        num_envs=num_envs,
        num_agents=num_agents,
        dt=dt,
        sim_dt=cfg.sim_dt,
        agent_sim_s_per_s=res["agent_steps_per_s"] * dt,
        peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )
    return res


# ----------------------------------------------------------------------------- does numba pay?
def physics_only(num_agents=12288, repeats=5):
    """One agent step of closed-loop physics (5 RK4 substeps, PD at every stage) for ``num_agents``:
    the compiled kernel against the same equations evaluated with numpy (dynamics.derivative and
    control.pd_control, the public vectorised API)."""
    from formation_env.control import pd_control
    from formation_env.dynamics import derivative
    from formation_env.kernels.records import Vehicle
    from formation_env.scenarios import make_config
    from formation_env.simulate import fly_setpoints

    cfg = make_config("paper_obstacle")
    vehicle = Vehicle(cfg.quad.as_array(), cfg.gains.as_array(), cfg.limits.as_array(cfg.quad))
    rng = np.random.default_rng(0)
    s0 = np.zeros((num_agents, 12))
    s0[:, 2] = 1.0
    s0[:, 6:12] = rng.normal(scale=0.05, size=(num_agents, 6))
    sp = np.zeros((num_agents, 7))
    sp[:, :3] = rng.normal(scale=1.0, size=(num_agents, 3))
    h, k = cfg.sim_dt, cfg.substeps

    def numpy_step(s):
        f = lambda x: derivative(x, pd_control(x, sp, cfg.gains, cfg.limits, cfg.quad), cfg.quad)
        for _ in range(k):
            k1 = f(s)
            k2 = f(s + 0.5 * h * k1)
            k3 = f(s + 0.5 * h * k2)
            k4 = f(s + h * k3)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return s

    def kernel_step(s):
        s = s.copy()
        fly_setpoints(s, sp, vehicle, h, k)
        return s

    out = {}
    for name, fn in (("numpy", numpy_step), ("numba", kernel_step)):
        fn(s0)
        t0 = time.perf_counter()
        for _ in range(repeats):
            res = fn(s0)
        out[name] = (time.perf_counter() - t0) / repeats
        out[name + "_state"] = res
    diff = float(np.abs(out["numpy_state"] - out["numba_state"]).max())
    return {
        "num_agents": num_agents,
        "numpy_s": out["numpy"],
        "numba_s": out["numba"],
        "speedup": out["numpy"] / out["numba"],
        "max_state_difference": diff,
    }


def sensing_step_cost(batches=(1, 1024, 4096), rounds=40):
    """The least time of one core step (over ``rounds`` steps taken in turns) of the plain core
    and of the core with the sensing model's parts on, per batch size: on a loaded machine the
    least is the figure a load inflates least. Returns rows with the step's ms and the extra
    ns per agent-step over the plain core."""
    from formation_env.core import FormationCore

    rows = []
    for b in batches:
        cores = {}
        for k in SENSING_KINDS:
            part = k.partition("+")[2]
            cfg = _config(3) if not part else _config(3, sensing=_sensing("all" if part == "sensing" else part))
            cores[k] = FormationCore(cfg, b)
            cores[k].reset(seeds=list(range(b)))
        rng = np.random.default_rng(0)
        best = dict.fromkeys(SENSING_KINDS, np.inf)
        for _ in range(rounds):
            a = rng.uniform(-1.0, 1.0, size=(b, 3, 3))
            for k, core in cores.items():
                t0 = time.perf_counter()
                r = core.step(a)
                best[k] = min(best[k], time.perf_counter() - t0)
                if r.done.any():
                    core.reset(mask=r.done, in_place=True)
        for k in SENSING_KINDS:
            extra = (best[k] - best["core"]) / (3 * b) * 1e9
            rows.append({"kind": k, "num_envs": b, "step_ms": 1e3 * best[k], "extra_ns_per_agent_step": extra})
            print(
                f"{k:14s} {b:5d} least step {1e3 * best[k]:8.3f} ms, extra {extra:7.0f} ns per agent-step", flush=True
            )
    return rows


# ----------------------------------------------------------------------------- sensing draws
def sensing_draws(num_envs=4096, num_agents=3, repeats=20):
    """One agent step's perturbation of ``num_envs`` x ``num_agents`` observations: the compiled
    kernel (per-environment SplitMix64 streams) against drawing the same count of normals from
    each environment's numpy generator in a Python loop (the alternative that needs no stream
    of its own; it only draws, the kernel also adds, clips and writes)."""
    from formation_env.core import FormationCore

    sensing = _sensing("noise")
    cfg = _config(num_agents, sensing=sensing)
    core = FormationCore(cfg, num_envs)
    obs = core.reset(seeds=list(range(num_envs)))
    s = core._sensing
    active = np.ones((num_envs, num_agents), dtype=bool)
    q = s.maps.quantity
    per_agent = int(s.bias_on.sum() + s.white_on[q[q >= 0]].sum())  # the deviates the kernel draws
    rngs = [np.random.default_rng(e) for e in range(num_envs)]

    def kernel():
        s._perturb(obs.reshape(num_envs * num_agents, -1), np.arange(num_envs), active.reshape(-1), False)

    def numpy_loop():
        for e in range(num_envs):
            rngs[e].standard_normal((num_agents, per_agent))

    out = {"num_envs": num_envs, "num_agents": num_agents, "draws_per_agent": per_agent}
    times: dict[str, list[float]] = {"kernel": [], "numpy_generators": []}
    kernel(), numpy_loop()
    for _ in range(repeats):  # in turns, the median of each
        for name, fn in (("kernel", kernel), ("numpy_generators", numpy_loop)):
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    for name, ts in times.items():
        out[name + "_ms"] = 1e3 * statistics.median(ts)
    return out


# ----------------------------------------------------------------------------- PPO share
def ppo_env_share(num_envs=16, timesteps=40_000):
    """Fraction of SB3 PPO's (default MLP) wall time spent inside the VecEnv's step/reset."""
    import torch
    from stable_baselines3 import PPO

    from formation_env.sb3 import make_vec_env
    from formation_env.threads import start_numba_threads

    start_numba_threads()  # before torch's threads are set (formation_env.threads)
    torch.set_num_threads(1)
    venv = make_vec_env(num_envs)
    spent = {"t": 0.0}
    inner_step, inner_reset = venv.step_wait, venv.reset

    def timed(fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent["t"] += time.perf_counter() - t0

        return wrapper

    venv.step_wait, venv.reset = timed(inner_step), timed(inner_reset)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=1024, seed=0, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(timesteps)
    wall = time.perf_counter() - t0
    return {
        "num_envs": num_envs,
        "slots": venv.num_envs,
        "timesteps": timesteps,
        "wall_s": wall,
        "env_s": spent["t"],
        "env_share": spent["t"] / wall,
    }


# ----------------------------------------------------------------------------- start-up
START_SNIPPET = """
import time
t0 = time.perf_counter()
import numpy as np
import formation_env
from formation_env.core import FormationCore
core = FormationCore(formation_env.make_config("paper_obstacle"), {envs})
core.reset(seeds=list(range({envs})))
core.step(np.zeros(({envs}, 3, core.action_dim)))
print(time.perf_counter() - t0)
"""


def start_time(envs: int, cache_dir: str | None) -> float:
    """Seconds from a fresh interpreter to the end of the first step of ``envs`` x 3 quadrotors:
    with numba's cache in ``cache_dir`` (an empty folder: a cold start that compiles), or with the
    package's own cache (None: after ``make install`` or ``python -m formation_env.warmup``)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    else:
        env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run(
        [sys.executable, "-c", START_SNIPPET.format(envs=envs)], capture_output=True, text=True, check=True, env=env
    ).stdout
    return float(out.strip().splitlines()[-1])


def start_rows() -> list[dict]:
    """Cold (empty cache: every kernel compiled) and warm (cached) start, at 1 x 3 and 1024 x 3."""
    import tempfile

    rows = []
    for envs in (1, 1024):
        with tempfile.TemporaryDirectory() as empty:
            cold = start_time(envs, empty)
        start_time(envs, None)  # fill the package's cache if the warm-up did not
        warm = statistics.median(start_time(envs, None) for _ in range(3))
        rows.append({"num_envs": envs, "num_agents": 3, "cold_s": cold, "warm_s": warm})
        print(f"start-up, {envs} x 3: cold (empty numba cache) {cold:.1f} s, warm (cached) {warm:.1f} s", flush=True)
    return rows


# ----------------------------------------------------------------------------- driver
def fmt(x):
    if not np.isfinite(x):
        return "-"
    if x >= 1e6:
        return f"{x / 1e6:.2f}M"
    if x >= 1e3:
        return f"{x / 1e3:.1f}k"
    return f"{x:.1f}"


def plan(quick, swarm=False):
    if swarm:
        sizes = SWARM_SIZES[:-1] if quick else SWARM_SIZES
        return [(k, max(SWARM_BATCH // n, 1), n) for n in sizes for k in ("swarm", "swarm_pairs")]
    if quick:
        return (
            [("parallel_env", 1, 3)]
            + [("core", b, 3) for b in (1, 1024, 4096)]
            + [("sb3", 4096, 3)]
            + [("core", 256, n) for n in (8, 32)]
        )
    return (
        [("parallel_env", 1, 3)]
        + [(k, b, 3) for k in ("core", "sb3") for b in (1, 64, 1024, 4096)]
        + [("core", 256, n) for n in (3, 8, 16, 32)]
    )


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="fewer configurations, 1 s runs")
    ap.add_argument("--min-time", type=float, default=3.0, help="seconds per timed run (default 3)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per configuration (default 3)")
    ap.add_argument("--peers", metavar="DIR", help="folder of the peers' bench-peers JSON results to show beside ours")
    ap.add_argument("--ppo", action="store_true", help="measure the env's share of SB3 PPO's wall time (16 envs)")
    ap.add_argument("--out", default=None, help="JSON output (default bench/results.json)")
    ap.add_argument("--one", nargs=3, metavar=("KIND", "B", "N"), help=argparse.SUPPRESS)
    ap.add_argument("--start-only", action="store_true", help="only the cold and warm start rows")
    ap.add_argument(
        "--sensing-only",
        action="store_true",
        help="only the sensing rows: the core with noise, latency and both, beside the plain core",
    )
    ap.add_argument(
        "--swarm",
        action="store_true",
        help="only the swarm rows: cost per agent-step from 3 to 4096 quadrotors per env, cell list and every pair"
        " (written to bench/results_swarm.json unless --out)",
    )
    ap.add_argument(
        "--swarm-rounds",
        type=int,
        default=7,
        help="with --swarm: rounds of N = 3, 1,024 and 4,096 alternating in one process, for their ratios (default 7)",
    )
    ap.add_argument(
        "--airframes", action="store_true", help="only the Crazyflie and wind rows (written to bench/airframes.json)"
    )
    ap.add_argument("--one-feature", nargs=2, metavar=("FEATURE", "B"), help=argparse.SUPPRESS)
    ap.add_argument(
        "--compare-only",
        action="store_true",
        help="do not measure: compare the rows already in --out with the --peers results",
    )
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = os.path.join(HERE, "results_swarm.json" if args.swarm else "results.json")
    if args.compare_only:
        if not args.peers:
            ap.error("--compare-only needs --peers DIR")
        with open(args.out) as f:
            result = json.load(f)
        result["peers"] = peers_table(args.peers, result["rows"])
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
        return 0
    if args.one:  # a single configuration in this process (called by the driver for clean memory figures)
        print(json.dumps(run_one(args.one[0], int(args.one[1]), int(args.one[2]), args.min_time, args.repeats)))
        return 0
    if args.start_only:
        print(json.dumps(start_rows()))
        return 0
    if args.one_feature:
        print(json.dumps(run_feature(args.one_feature[0], int(args.one_feature[1]), args.min_time, args.repeats)))
        return 0
    if args.airframes:
        print(f"formation_env, the Crazyflie and wind, {datetime.date.today()}, {os.cpu_count()} cores")
        rows = airframe_rows(1.0 if args.quick else args.min_time, args.repeats)
        with open(os.path.join(HERE, "airframes.json"), "w") as f:
            json.dump({"date": str(datetime.date.today()), "machine": platform.platform(), "rows": rows}, f, indent=1)
        return 0
    min_time = 1.0 if args.quick else args.min_time
    rows = []
    hdr = (
        f"{'entry point':14s} {'envs':>5s} {'agents':>6s} {'env-steps/s':>12s} {'agent-steps/s':>14s} "
        f"{'agent-sim-s/s':>14s} {'spread (agent-sim-s/s)':>24s} {'reset%':>6s} {'peak MiB':>9s}"
    )
    print(
        f"formation_env throughput, {datetime.date.today()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores"
    )
    if not args.sensing_only:
        print(hdr)
    else:
        print(
            f"{'entry point':14s} {'envs':>5s} {'agents':>6s} {'agent-steps/s':>14s} {'agent-sim-s/s':>14s} "
            f"{'spread (agent-sim-s/s)':>24s} {'ratio':>6s}"
        )
        result = {"date": str(datetime.date.today()), "machine": platform.platform(), "cpu_count": os.cpu_count()}
        result["sensing_rows"] = sensing_rows(min_time=min_time, repeats=max(args.repeats, 5))
        result["sensing_step_cost"] = sensing_step_cost()
        result["sensing_draws"] = sensing_draws()
        print(json.dumps(result["sensing_draws"]))
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
        print(f"wrote {args.out}")
        return 0
    for kind, b, n in plan(args.quick, args.swarm):
        cmd = [
            sys.executable,
            os.path.abspath(__file__),
            "--one",
            kind,
            str(b),
            str(n),
            "--min-time",
            str(min_time),
            "--repeats",
            str(args.repeats),
        ]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
        r = json.loads(out)
        rows.append(r)
        spread = f"{fmt(r['agent_steps_per_s_min'] * r['dt'])}..{fmt(r['agent_steps_per_s_max'] * r['dt'])}"
        print(
            f"{kind:14s} {b:5d} {n:6d} {fmt(r['env_steps_per_s']):>12s} {fmt(r['agent_steps_per_s']):>14s} "
            f"{fmt(r['agent_sim_s_per_s']):>14s} {spread:>24s} {100 * r['reset_frac']:6.1f} {r['peak_rss_mib']:9.0f}",
            flush=True,
        )
    per_agent = {
        r["num_agents"]: 1e9 / r["agent_steps_per_s"] for r in rows if r["kind"] == "core" and r["num_envs"] == 256
    }
    if per_agent:
        print(
            "cost per agent-step (ns) at 256 envs by agents per env: "
            + ", ".join(f"N={k}: {v:.0f}" for k, v in sorted(per_agent.items()))
        )
    result = {
        "date": str(datetime.date.today()),
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "rows": rows,
    }
    if args.swarm:
        result["swarm"] = swarm_summary(rows)
        result["swarm_alternating"] = swarm_alternating(args.swarm_rounds, 1.0 if args.quick else 1.5)
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
        print(f"wrote {args.out}")
        return 0
    result["start"] = start_rows()
    ph = physics_only()
    result["physics_only"] = ph
    print(
        f"physics of one agent step, {ph['num_agents']} agents: numpy {1e3 * ph['numpy_s']:.1f} ms, "
        f"numba {1e3 * ph['numba_s']:.1f} ms ({ph['speedup']:.0f}x; states agree to {ph['max_state_difference']:.1e})"
    )
    if args.ppo:
        share = ppo_env_share()
        result["ppo"] = share
        print(
            f"SB3 PPO, default MLP, {share['num_envs']} envs ({share['slots']} slots), {share['timesteps']} steps: "
            f"{100 * share['env_share']:.1f}% of {share['wall_s']:.1f} s in the env"
        )
    if args.peers:
        result["peers"] = peers_table(args.peers, rows)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")
    return 0


def swarm_summary(rows):
    """Cost per agent-step (ns) by quadrotors per env, for each search, and its ratio to N = 3."""
    cost = {(r["kind"], r["num_agents"]): 1e9 / r["agent_steps_per_s"] for r in rows}
    out = []
    print("\ncost per agent-step (ns), about 3,000 quadrotors per batch: N, cell list, every pair, ratios to N = 3")
    for n in sorted({n for _, n in cost}):
        c, p = cost.get(("swarm", n)), cost.get(("swarm_pairs", n))
        c3, p3 = cost.get(("swarm", 3)), cost.get(("swarm_pairs", 3))
        row = {"num_agents": n, "cells_ns": c, "pairs_ns": p, "cells_vs_3": c / c3, "pairs_vs_3": p / p3}
        out.append(row)
        print(f"  N={n:5d}: {c:8.0f} {p:9.0f}   {row['cells_vs_3']:.2f}x {row['pairs_vs_3']:.2f}x", flush=True)
    return out


SWARM_ALTERNATING_SIZES = (3, 1024, 4096)


def swarm_alternating(rounds, min_time):
    """Cost per agent-step (ns) of SWARM_ALTERNATING_SIZES quadrotors per env, one run of each
    per round in one process, and each round's ratio to N = 3: the sizes see the same state of
    the machine, which drifts by 20% and more between the separate rows above."""
    steppers = {n: swarm_stepper(max(SWARM_BATCH // n, 1), n)[0] for n in SWARM_ALTERNATING_SIZES}
    for step in steppers.values():
        _one_run(step, 1.0)
    cost = {n: [] for n in steppers}
    for _ in range(rounds):
        for n, step in steppers.items():
            cost[n].append(1e9 / _one_run(step, min_time)["agent_steps_per_s"])
    print(f"\nalternating, {rounds} rounds of {min_time} s: N, median cost per agent-step (ns), median ratio to N = 3")
    out = []
    for n, values in cost.items():
        ratios = [c / c3 for c, c3 in zip(values, cost[3])]
        row = {
            "num_agents": n,
            "ns": values,
            "median_ns": statistics.median(values),
            "median_vs_3": statistics.median(ratios),
        }
        row["vs_3_range"] = [min(ratios), max(ratios)]
        out.append(row)
        print(f"  N={n:5d}: {row['median_ns']:6.0f}   {row['median_vs_3']:.2f}x ({min(ratios):.2f}..{max(ratios):.2f})")
    return out


PEER_ROWS = (  # (file, config prefix, label)
    ("pyflyt.json", "MAQuadXHover 3 agents agent_hz=40", "PyFlyt MAQuadXHoverEnvV2, 3 agents (default)"),
    ("rotorpy.json", "QuadrotorEnv cmd_ctbr num_envs=8192", "RotorPy QuadrotorEnv, 8192 envs"),
    ("mpe2.json", "simple_spread_v3 N=3 continuous", "mpe2 simple_spread_v3, 3 agents"),
    ("vmas.json", "navigation 3 agents num_envs=8192", "VMAS navigation, 8192 envs"),
)


def peers_table(folder, rows):
    """The peers' agent-sim-s per wall second beside ours, and the ratios the targets name."""
    peers = {}
    for fname, prefix, label in PEER_ROWS:
        path = os.path.join(folder, fname)
        if not os.path.exists(path):
            continue
        with open(path) as f:
            data = json.load(f)
        for r in data["rows"]:
            if r["config"].startswith(prefix):
                peers[label] = r["agent_steps_per_s"] * r["dt"]
                break
    ours = {(r["kind"], r["num_envs"], r["num_agents"]): r["agent_sim_s_per_s"] for r in rows}
    print("\nside by side, agent-simulated-seconds per wall second:")
    for label, v in peers.items():
        print(f"  {label:48s} {fmt(v):>10s}")
    pz, core, sb3 = ours.get(("parallel_env", 1, 3)), ours.get(("core", 4096, 3)), ours.get(("sb3", 4096, 3))
    pyflyt = peers.get(PEER_ROWS[0][2])
    rotorpy = peers.get(PEER_ROWS[1][2])
    ratios = {}
    if pz and pyflyt:
        ratios["parallel_env_vs_pyflyt"] = pz / pyflyt
    if core and rotorpy:
        ratios["core_4096_vs_rotorpy_8192"] = core / rotorpy
    if sb3 and rotorpy:
        ratios["sb3_4096_vs_rotorpy_8192"] = sb3 / rotorpy
    for k, v in ratios.items():
        print(f"  {k:48s} {v:10.0f}x")
    return {"peers": peers, "ratios": ratios}


if __name__ == "__main__":
    sys.exit(main())
