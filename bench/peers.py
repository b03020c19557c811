"""Side by side with the peer simulators, in one run: the full Crazyflie model against Crazyflow.

    python bench/peers.py                  # Crazyflow against the full Crazyflie model, alternating (bench/peers.json)
    python bench/peers.py --others         # and the other peers once each, beside our matching rows
    python bench/peers.py --also-paper     # and the same model on the paper's flight (fixed obstacles)
    NUMBA_NUM_THREADS=1 python bench/peers.py --profile [--also-paper]   # only: where a step of the full model goes

The peers run in the virtual environments that ``shared/bench-peers/setup.sh`` makes (``--peers``,
default ``$PEERS`` or /tmp/formation-peers) with that folder's own scripts (``--bench-peers``,
default ../shared/bench-peers beside the repository); neither is part of ``make test``.

Crazyflow: ``bench_crazyflow.py`` on its ``Sim`` (0.4, first_principles, 500 Hz explicit Euler,
attitude commands through its Mellinger controller), ``--num-envs`` worlds x ``--agents`` drones.
Ours: the batched core (``throughput.config_stepper``, random actions, resets included) on
:data:`FULL`: ``cf_forest_strong_wind`` (the Crazyflie at rotor level, its converged 10 ms physics
step, 3 m/s cross wind, Dryden turbulence, gusts) with the realistic sensing
(``scenarios.sensing.REALISTIC``: noise and drifting bias on every observed entry, one agent step
of observation latency) and one agent step of action latency, ``--num-envs`` x 3 quadrotors.
Each of ``--rounds`` rounds runs Crazyflow (a fresh process: its import and JIT compilation
untimed, then 1 s of warm-up and one timed run of ``--min-time`` s, its own protocol) and then
ours (1 s of warm-up, one timed run), so a load that drifts weighs on both; the median of the
rounds is given with min..max, and the load average (1 min) before and after every run.
The figure: agent-simulated-seconds per wall second (agent-steps/s x one step's length).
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
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import throughput  # noqa: E402

DEFAULT_PEERS = os.environ.get("PEERS", "/tmp/formation-peers")
DEFAULT_BENCH_PEERS = os.path.normpath(os.path.join(HERE, "..", "..", "shared", "bench-peers"))


def full_config(scenario="cf_forest_strong_wind"):
    """The full Crazyflie model: ``cf_forest_strong_wind`` with every sensing part on; or the
    paper's flight (``cf_paper``, fixed obstacles: no layout drawn at a reset) in the same wind."""
    from formation_env.scenarios import make_config
    from formation_env.scenarios.airframes import STRONG_WIND

    wind = {} if scenario == "cf_forest_strong_wind" else {"wind": dict(STRONG_WIND)}
    return make_config(scenario, sensing=throughput._sensing("all"), **wind)


# Our rows of the side-by-side run: name -> scenario of full_config.
OURS = {
    "cf_forest_strong_wind + realistic sensing + action latency": "cf_forest_strong_wind",
    "cf_paper + strong wind + realistic sensing + action latency": "cf_paper",
}
FULL = next(iter(OURS))


def load() -> float:
    return os.getloadavg()[0]


def peer_python(args, name: str) -> str:
    """The interpreter of peer ``name``'s environment; exits with what to do when it is missing."""
    py = os.path.join(args.peers, name, "bin", "python")
    if not os.access(py, os.X_OK):
        setup = os.path.join(args.bench_peers, "setup.sh")
        sys.exit(
            f"bench/peers.py: the peer {name!r} is not installed: {py} does not exist. Make the peers' "
            f"environments with `PEERS={args.peers} bash {setup}` (about 5 minutes, needs the package "
            "registries), or point --peers at the folder that holds them."
        )
    return py


def peer_script(bench_peers: str, name: str) -> str:
    path = os.path.join(bench_peers, f"bench_{name}.py")
    if not os.path.exists(path):
        sys.exit(f"bench/peers.py: {path} not found: point --bench-peers at shared/bench-peers")
    return path


def run_peer(py, script, args, out):
    """Run one peer benchmark (in its folder's copy of the protocol); returns its JSON rows."""
    with tempfile.TemporaryDirectory() as work:  # MuJoCo and friends write logs into the working directory
        proc = subprocess.run([py, script, *args, "--out", out], cwd=work, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"bench/peers.py: {os.path.basename(script)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    with open(out) as f:
        return json.load(f)["rows"]


# ----------------------------------------------------------------------------- Crazyflow, alternating
def crazyflow_rounds(args):
    py = peer_python(args, "crazyflow")
    script = peer_script(args.bench_peers, "crazyflow")
    cf_args = ["--num-envs", str(args.num_envs), "--n-drones", str(args.agents), "--dynamics", "first_principles"]
    cf_args += ["--scan-steps", "0", "--contacts-num-envs", "--env-num-envs"]
    cf_args += ["--min-time", str(args.min_time), "--repeats", "1"]
    ours = {}
    for name, scenario in OURS.items() if args.also_paper else [(FULL, OURS[FULL])]:
        t0 = time.perf_counter()
        step, dt, cfg = throughput.config_stepper(full_config(scenario), args.num_envs)
        ours[name] = (step, dt, cfg, time.perf_counter() - t0)
    rows = []
    print(
        f"{'round':>5s} {'simulator':24s} {'agent-steps/s':>14s} {'agent-sim-s/s':>14s} {'reset%':>6s} "
        f"{'load before..after':>18s}",
        flush=True,
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "crazyflow.json")
        for k in range(args.rounds):
            before = load()
            r = run_peer(py, script, cf_args, out)[0]
            row = {
                "round": k,
                "simulator": "crazyflow",
                "config": r["config"],
                "dt": r["dt"],
                "agent_steps_per_s": r["agent_steps_per_s"],
                "agent_sim_s_per_s": r["agent_steps_per_s"] * r["dt"],
                "reset_frac": r["reset_frac"],
                "compile_s": r.get("compile_s"),
                "versions": r.get("versions"),
                "load_before": before,
                "load_after": load(),
            }
            rows.append(row)
            _print_round(row)
            for name, (step, dt, cfg, _) in ours.items():
                before = load()
                res = throughput.measure(step, min_time_s=args.min_time, repeats=1)
                row = {
                    "round": k,
                    "simulator": "formation_env",
                    "config": name,
                    "dt": dt,
                    "sim_dt": cfg.sim_dt,
                    "agent_steps_per_s": res["agent_steps_per_s"],
                    "agent_sim_s_per_s": res["agent_steps_per_s"] * dt,
                    "reset_frac": res["reset_frac"],
                    "load_before": before,
                    "load_after": load(),
                }
                rows.append(row)
                _print_round(row)
    cf = {r["round"]: r["agent_sim_s_per_s"] for r in rows if r["simulator"] == "crazyflow"}
    summary = {"crazyflow": _spread(list(cf.values()))}
    for name in ours:
        mine = [r for r in rows if r["config"] == name]
        per_round = [r["agent_sim_s_per_s"] / cf[r["round"]] for r in mine]
        summary[name] = _spread([r["agent_sim_s_per_s"] for r in mine])
        summary[name]["ratio"] = summary[name]["median"] / summary["crazyflow"]["median"]
        summary[name]["ratio_per_round"] = _spread(per_round)
        summary[name]["reset_frac_median"] = statistics.median(r["reset_frac"] for r in mine)
    loads = [x for r in rows for x in (r["load_before"], r["load_after"])]
    summary["load_min"], summary["load_max"] = min(loads), max(loads)
    c = summary["crazyflow"]
    print(f"\nCrazyflow {_fmt_spread(c)} agent-sim-s/s; load {summary['load_min']:.1f}..{summary['load_max']:.1f}")
    for name in ours:
        f = summary[name]
        print(
            f"{name}: {_fmt_spread(f)}, {f['ratio']:.2f}x Crazyflow "
            f"(per round {f['ratio_per_round']['min']:.2f}..{f['ratio_per_round']['max']:.2f})",
            flush=True,
        )
    return {
        "num_envs": args.num_envs,
        "agents": args.agents,
        "crazyflow_args": cf_args,
        "ours": {name: {"sim_dt": v[2].sim_dt, "substeps": v[2].substeps, "build_s": v[3]} for name, v in ours.items()},
        "rounds": rows,
        "summary": summary,
    }


def _spread(v):
    return {"median": statistics.median(v), "min": min(v), "max": max(v)}


def _fmt_spread(d):
    return f"{throughput.fmt(d['median'])} ({throughput.fmt(d['min'])}..{throughput.fmt(d['max'])})"


def _print_round(r):
    print(
        f"{r['round']:5d} {r['config'][:24]:24s} {throughput.fmt(r['agent_steps_per_s']):>14s} "
        f"{throughput.fmt(r['agent_sim_s_per_s']):>14s} {100 * r['reset_frac']:6.1f} "
        f"{r['load_before']:8.2f}..{r['load_after']:<8.2f}",
        flush=True,
    )


# ----------------------------------------------------------------------------- the other peers, once
# (peer, its arguments: the configurations throughput.PEER_ROWS compares, our matching rows: kind, B, N)
OTHERS = (
    ("pyflyt", [], [("parallel_env", 1, 3)]),
    ("mpe2", [], [("parallel_env", 1, 3)]),
    ("rotorpy", ["--num-envs", "8192", "--modes", "cmd_ctbr", "--skip-numpy"], [("core", 4096, 3), ("sb3", 4096, 3)]),
    ("vmas", ["--num-envs", "8192", "--scenarios", "navigation"], [("core", 4096, 3)]),
)


def other_rows(args, results):
    """Each other peer once (its own protocol), then our rows it is compared with (each in a fresh
    process, ``throughput.py --one``); the peers' JSON goes to ``results``."""
    os.makedirs(results, exist_ok=True)
    ours = []
    for name, peer_args, matching in OTHERS:
        py = peer_python(args, name)
        before = load()
        args_ = [*peer_args, "--min-time", str(args.min_time), "--repeats", "3"]
        for r in run_peer(py, peer_script(args.bench_peers, name), args_, os.path.join(results, f"{name}.json")):
            print(
                f"{name:8s} {r['config']:48.48s} {throughput.fmt(r['agent_steps_per_s'] * r['dt']):>10s} agent-sim-s/s "
                f"(load {before:.2f}..{load():.2f})",
                flush=True,
            )
        for kind, b, n in matching:
            before = load()
            cmd = [sys.executable, os.path.join(HERE, "throughput.py"), "--one", kind, str(b), str(n)]
            cmd += ["--min-time", str(args.min_time), "--repeats", "3"]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
            row = json.loads(out)
            row.update(load_before=before, load_after=load(), beside=name)
            ours.append(row)
            compare(row, results)
            print(
                f"  ours {kind:12s} {b:5d} x {n}: {throughput.fmt(row['agent_sim_s_per_s']):>10s} agent-sim-s/s "
                f"(load {before:.2f}..{row['load_after']:.2f}), {row['ratio_to_peer']:.1f}x {name}",
                flush=True,
            )
    return {"rows": ours, "table": throughput.peers_table(results, first_of_each(ours))}


def first_of_each(rows):
    """One row per (kind, envs, agents), the first: the row measured beside the first peer it is
    compared with (throughput.peers_table keys our rows so)."""
    seen: dict[tuple, dict] = {}
    for r in rows:
        seen.setdefault((r["kind"], r["num_envs"], r["num_agents"]), r)
    return list(seen.values())


def compare(row, results):
    """Our ``row`` against the figure of the peer it was measured beside (throughput.PEER_ROWS)."""
    for fname, prefix, label in throughput.PEER_ROWS:
        if fname == f"{row['beside']}.json":
            with open(os.path.join(results, fname)) as f:
                peer = next(r for r in json.load(f)["rows"] if r["config"].startswith(prefix))
            row["peer"] = label
            row["peer_agent_sim_s_per_s"] = peer["agent_steps_per_s"] * peer["dt"]
            row["ratio_to_peer"] = row["agent_sim_s_per_s"] / row["peer_agent_sim_s_per_s"]


# ----------------------------------------------------------------------------- profile
def profile(num_envs, row=FULL, steps=30):
    """Where a step of ``row`` (a row of :data:`OURS`, default :data:`FULL`) at ``num_envs`` x 3 goes: each part of ``FormationCore.step``
    timed inside real steps (wrapped in place), CPU time (``time.process_time``, which other
    processes' load inflates least) and wall time, per agent step; then the integrator's own
    parts, by calling it on the same inputs with parts taken away."""
    import formation_env.core as core_module
    import formation_env.kernels as kernels
    import formation_env.rotorcore as rotorcore
    from formation_env.core import FormationCore
    from formation_env.kernels.records import ROTOR_SPEED, Command, Rotors, World
    from formation_env.wind import SAMPLE_ROWS

    cfg = full_config(OURS[row])
    core = FormationCore(cfg, num_envs)
    core.reset(seeds=list(range(num_envs)))
    spent: dict[str, list[float]] = {}

    def timed(name, fn):
        def wrapper(*a, **k):
            c0, w0 = time.process_time(), time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                acc = spent.setdefault(name, [0.0, 0.0])
                acc[0] += time.process_time() - c0
                acc[1] += time.perf_counter() - w0

        return wrapper

    parts = {
        "wind step (kernels.wind)": (rotorcore, "wind_step"),
        "rotor-level integrator (kernels.advance_rotors)": (kernels, "advance_rotors"),
        "sense, rewards, bookkeeping (kernels.assess)": (kernels, "assess"),
        "action checks (compiled step_inputs_ok)": (core_module, "step_inputs_ok"),
    }
    saved = [(mod, attr, getattr(mod, attr)) for mod, attr in parts.values()]
    for name, (mod, attr) in parts.items():
        setattr(mod, attr, timed(name, getattr(mod, attr)))
    s = core._sensing
    s.observe = timed("sensing: noise, bias, observation latency", s.observe)
    s.act = timed("sensing: action latency", s.act)
    act = core.action
    act.kernel_actions = timed("action type: kernel_actions", act.kernel_actions)  # type: ignore[method-assign]
    act.observed = timed("action type: observed", act.observed)  # type: ignore[method-assign]
    rng = np.random.default_rng(0)
    shape = (num_envs, cfg.num_agents, core.action_dim)
    scale = 0.3 if cfg.action.rotor_level else 1.0
    step_cpu = step_wall = reset_cpu = reset_wall = 0.0
    agent_steps = env_resets = 0
    try:
        for k in range(steps + 3):
            if k == 3:  # three steps of warm-up
                spent.clear()
                step_cpu = step_wall = reset_cpu = reset_wall = 0.0
                agent_steps = env_resets = 0
            a = scale * rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)
            agent_steps += int(core.alive.sum())
            c0, w0 = time.process_time(), time.perf_counter()
            r = core.step(a)
            step_cpu += time.process_time() - c0
            step_wall += time.perf_counter() - w0
            if r.done.any():
                env_resets += int(r.done.sum())
                c0, w0 = time.process_time(), time.perf_counter()
                core.reset(mask=r.done, in_place=True)
                reset_cpu += time.process_time() - c0
                reset_wall += time.perf_counter() - w0
    finally:
        for mod, attr, fn in saved:
            setattr(mod, attr, fn)
        del act.kernel_actions, act.observed  # the action type may be shared: its methods back
    total = step_cpu + reset_cpu
    per = 1e3 / steps
    out = {"num_envs": num_envs, "agents": cfg.num_agents, "steps": steps, "substeps": cfg.substeps}
    out["agent_sim_s_per_cpu_s"] = agent_steps * cfg.agent_dt / total
    out["agent_sim_s_per_cpu_s_without_resets"] = agent_steps * cfg.agent_dt / step_cpu
    out["env_resets_per_step"] = env_resets / steps
    out["reset_us_per_env"] = 1e6 * reset_cpu / max(env_resets, 1)
    out["parts_ms_per_step"] = {}
    print(
        f"\n{row}, {num_envs} x {cfg.num_agents}, {cfg.substeps} physics steps of {cfg.sim_dt * 1e3:g} ms a step, "
        f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}, load {load():.2f}\n"
        f"  {agent_steps * cfg.agent_dt / total:,.0f} agent-sim-s per CPU s (resets included), "
        f"{out['agent_sim_s_per_cpu_s_without_resets']:,.0f} without; {env_resets / steps:.0f} environments reset "
        f"a step (random actions), {out['reset_us_per_env']:.0f} us each\n"
        f"  {'part':52s} {'CPU ms/step':>11s} {'wall ms':>8s} {'share':>6s}"
    )
    listed = 0.0
    for name, (c, w) in spent.items():
        out["parts_ms_per_step"][name] = {"cpu": c * per, "wall": w * per}
        listed += c
        print(f"  {name:52s} {c * per:11.3f} {w * per:8.3f} {100 * c / total:5.1f}%")
    rest = step_cpu - listed
    out["parts_ms_per_step"]["the rest of FormationCore.step (Python, copies)"] = {"cpu": rest * per}
    out["parts_ms_per_step"]["resets (FormationCore.reset)"] = {"cpu": reset_cpu * per, "wall": reset_wall * per}
    print(
        f"  {'the rest of FormationCore.step (Python, copies)':52s} {rest * per:11.3f} {'':8s} {100 * rest / total:5.1f}%"
    )
    print(
        f"  {'resets (FormationCore.reset)':52s} {reset_cpu * per:11.3f} {reset_wall * per:8.3f} "
        f"{100 * reset_cpu / total:5.1f}%"
    )
    print(f"  {'total':52s} {total * per:11.3f} {(step_wall + reset_wall) * per:8.3f}")

    # The integrator's parts: the same call with the obstacles' clearance taken away, open loop (the
    # rotor model without the PD cascade and inverse mixer), and at fewer physics steps.
    b, n = num_envs, cfg.num_agents
    rl = core.rotor_level
    state0 = core.state.reshape(b * n, -1).copy()
    speeds0 = rl.speeds.reshape(b * n, 4).copy()
    alive = np.ones(b * n, dtype=bool)
    setpoints = np.zeros((b * n, 3))
    hover = np.zeros((b * n, 4))  # open loop: every rotor commanded to its hover speed
    world = core._world
    no_obstacles = World(world.agents_per_env, world.obstacles, np.zeros_like(world.obstacle_mask), world.quad_radius)
    open_loop = Command(ROTOR_SPEED, np.ones(4), np.full(4, rl.hover_speed))

    def integrate(command, actions, w, dt, substeps, wind):
        state, speeds = state0.copy(), speeds0.copy()
        rotors = Rotors(rl.params, speeds, wind, rl.physics, rl.held.reshape(b * n, 4).copy())
        c0 = time.process_time()
        kernels.advance_rotors(state, rotors, actions, command, alive, w, core._vehicle, dt, substeps)
        return time.process_time() - c0

    def best(fn, reps=7):
        fn()
        return min(fn() for _ in range(reps))

    h, k = cfg.sim_dt, cfg.substeps
    wind = rl.wind
    variants = {
        "integrator as in the step (closed loop, obstacles, wind)": lambda: integrate(
            core._command, setpoints, world, h, k, wind
        ),
        "  without the clearance test against the obstacles": lambda: integrate(
            core._command, setpoints, no_obstacles, h, k, wind
        ),
        "  open loop (rotor_speed: no PD cascade, no inverse mixer)": lambda: integrate(
            open_loop, hover, world, h, k, wind
        ),
        f"  at a {2e3 * h:g} ms physics step ({k // 2} steps)": lambda: integrate(
            core._command, setpoints, world, 2 * h, k // 2, wind[:, ::2].copy()
        ),
    }
    out["integrator_ms"] = {}
    print(f"\n  {'the integrator alone, least of 7 calls':60s} {'CPU ms':>8s}")
    for name, fn in variants.items():
        t = 1e3 * best(fn)
        out["integrator_ms"][name.strip()] = t
        print(f"  {name:60s} {t:8.3f}")

    # The wind step of an agent step's k physics steps at more and fewer draws of the turbulence
    # (the same kernel; the step flies cfg.wind_every).
    wargs = (rl._mean, rl._coef, rl._state.copy(), rl._gust.copy(), rl._key.copy(), rl._counter.copy())
    out["wind_ms"] = {}
    for samples in sorted({k, max(k // 2, 1), 5, 1}, reverse=True):
        buf, clock = np.zeros((b, k, 3)), np.zeros((b, SAMPLE_ROWS))

        def wind_only():
            c0 = time.process_time()
            rotorcore.wind_step(*wargs, h, buf, max(k // samples, 1), clock)
            return time.process_time() - c0

        t = 1e3 * best(wind_only)
        out["wind_ms"][samples] = t
        print(f"  wind step, {samples:2d} samples an agent step{'':27s} {t:8.3f}")
    return out


# ----------------------------------------------------------------------------- driver
def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--peers", default=DEFAULT_PEERS, help=f"the peers' environments (default {DEFAULT_PEERS})")
    ap.add_argument(
        "--bench-peers", default=DEFAULT_BENCH_PEERS, help=f"the peers' scripts (default {DEFAULT_BENCH_PEERS})"
    )
    ap.add_argument(
        "--rounds",
        type=int,
        default=5,
        help="alternating rounds with Crazyflow (default 5; 0: none, with --others: only those)",
    )
    ap.add_argument("--min-time", type=float, default=3.0, help="seconds per timed run (default 3)")
    ap.add_argument("--num-envs", type=int, default=8192, help="worlds / environments (default 8192)")
    ap.add_argument("--agents", type=int, default=3, help="Crazyflow's drones per world (ours: 3, the scenario's)")
    ap.add_argument(
        "--also-paper",
        action="store_true",
        help="also the same model on the paper's flight (fixed obstacles: resets draw no layout)",
    )
    ap.add_argument("--others", action="store_true", help="also the other peers once each, beside our matching rows")
    ap.add_argument("--results", default=None, help="the other peers' JSON (default $PEERS/results)")
    ap.add_argument("--profile", action="store_true", help="only the profile of a step of the full model")
    ap.add_argument("--out", default=os.path.join(HERE, "peers.json"), help="JSON output (default bench/peers.json)")
    args = ap.parse_args(argv)
    result = {
        "date": str(datetime.date.today()),
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "numba_num_threads": os.environ.get("NUMBA_NUM_THREADS"),
    }
    if args.profile:
        result["profile"] = profile(args.num_envs)
        if args.also_paper:
            result["profile_paper"] = profile(args.num_envs, list(OURS)[1])
        out = args.out if args.out != os.path.join(HERE, "peers.json") else os.path.join(HERE, "peers_profile.json")
        with open(out, "w") as f:
            json.dump(result, f, indent=1)
        print(f"wrote {out}")
        return 0
    if args.rounds > 0:
        peer_python(args, "crazyflow")  # before anything is built: fail at once when it is missing
    if args.others:
        for name, _, _ in OTHERS:
            peer_python(args, name)
    print(f"formation_env beside the peers, {result['date']}, {platform.machine()}, {os.cpu_count()} cores")
    if args.rounds > 0:
        result["crazyflow"] = crazyflow_rounds(args)
    if args.others:
        result["others"] = other_rows(args, args.results or os.path.join(args.peers, "results"))
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
