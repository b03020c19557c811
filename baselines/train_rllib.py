"""Train one PPO policy shared by every quadrotor with Ray RLlib (new API stack), on one machine or a Ray cluster.

    python -m baselines.train_rllib --scenario train_traps --num-env-runners 2 --timesteps 3000000 --out runs/rllib
    python -m baselines.train_rllib ... --address HEAD_IP:6379      # the same run on a Ray cluster

The env is ``formation_env.rllib.FormationMultiAgentEnv`` with the settings every trained policy
is flown with (``baselines.train_sb3.ENV_DEFAULTS``: the APF residual action, two neighbour
slots), ``--env`` over them. Writes to ``--out``: ``progress.jsonl`` (one line of metrics per
iteration, also printed), TensorBoard logs in ``tb/`` (``tensorboard --logdir OUT/tb``: every
scalar of RLlib's results, the env's episode metrics under ``env_runners/formation/``),
checkpoints in ``checkpoints/`` (``Algorithm.from_checkpoint`` restores them), and the trained
policy as ``policy.pt2`` (``torch.export``: observations (B, D) -> deterministic actions (B, A))
with ``policy.json`` (the env settings its spaces depend on, the spaces, the run), which
``python -m baselines.evaluate --policy OUT/policy.pt2`` scores like any other policy.

``--timesteps`` counts agent transitions, as ``baselines.train_sb3`` does (one env step of ``N``
quadrotors is ``N`` of them); the train batch is counted in env steps, as RLlib counts it. Without
``--address`` Ray starts locally with the dashboard off, a 200 MB object store and its temp dir
from ``RAY_TMPDIR``; it probes the network when it starts, so where none may be reached run it
through ``bench/ray_netns.sh`` (docs/scale_out.md).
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

from baselines.atomic import atomic_write, atomic_write_json
from baselines.evaluate import json_safe
from baselines.sb3_policy import SPACE_KEYS, meta_path
from baselines.train_sb3 import ENV_DEFAULTS, git_commit
from formation_env.config import to_dict
from formation_env.core import FormationCore
from formation_env.scenarios import make_config, scenario_names

# PPO settings (RLlib names; --hyper overrides any of them). Train batch in env steps.
DEFAULTS = dict(
    lr=3e-4,
    gamma=0.99,
    lambda_=0.95,
    clip_param=0.2,
    train_batch_size_per_learner=2000,
    minibatch_size=500,
    num_epochs=5,
    entropy_coeff=0.0,
    vf_clip_param=100.0,
)
MODEL = dict(fcnet_hiddens=[128, 128], fcnet_activation="tanh")
EXPORT_NAME = "policy.pt2"


def _json_object(ap: argparse.ArgumentParser, flag: str, text: str) -> dict:
    try:
        value = json.loads(text) if text else {}
    except json.JSONDecodeError as e:
        ap.error(f"{flag} must be a JSON object: {e}")
    if not isinstance(value, dict):
        ap.error(f"{flag} must be a JSON object, got {text!r}")
    return value


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def env_settings(overrides: dict | None = None) -> dict[str, Any]:
    """The env settings of a training run: the shared training defaults, ``overrides`` over them."""
    return {**ENV_DEFAULTS, **(overrides or {})}


def build_config(
    scenario: str,
    env_overrides: dict | None = None,
    num_env_runners: int = 1,
    envs_per_runner: int = 1,
    seed: int = 0,
    hyper: dict | None = None,
    num_learners: int = 0,
):
    """The ``PPOConfig`` of a run (not built): one shared policy, the env's metrics logged."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from formation_env.rllib import FormationMetricsCallback, FormationMultiAgentEnv, shared_policy

    settings = env_settings(env_overrides)
    make_config(scenario, **settings)  # validate here, not in every env runner
    params = {**DEFAULTS, **(hyper or {})}
    model = {**MODEL, **params.pop("model", {})}
    return (
        PPOConfig()
        .environment(FormationMultiAgentEnv, env_config={"scenario": scenario, **settings})
        .multi_agent(**shared_policy())
        .rl_module(rl_module_spec=_multi_spec(RLModuleSpec(model_config=model)))
        .callbacks(FormationMetricsCallback)
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=envs_per_runner)
        .learners(num_learners=num_learners)
        .training(**params)
        .debugging(seed=seed)
    )


def _multi_spec(spec):
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec

    from formation_env.rllib import POLICY_ID

    return MultiRLModuleSpec(rl_module_specs={POLICY_ID: spec})


def _scalars(tree: Any, prefix: str = "") -> dict[str, float]:
    """Every finite numeric leaf of RLlib's nested result dict as ``a/b/c -> value``."""
    out: dict[str, float] = {}
    if isinstance(tree, dict):
        for k, v in tree.items():
            if k in ("config",):
                continue
            out.update(_scalars(v, f"{prefix}{k}/"))
    elif (
        isinstance(tree, (int, float))
        and not isinstance(tree, bool)
        or hasattr(tree, "dtype")
        and getattr(tree, "ndim", 1) == 0
    ):
        try:
            v = float(tree)
        except (TypeError, ValueError):
            return out
        if math.isfinite(v):
            out[prefix.rstrip("/")] = v
    return out


def _agent_steps(result: dict) -> int:
    v = result.get("env_runners", {}).get("num_agent_steps_sampled_lifetime", 0)
    return int(sum(v.values())) if isinstance(v, dict) else int(v)


def progress_row(result: dict, module_id: str) -> dict[str, Any]:
    """The per-iteration line of ``progress.jsonl``: counts, episode return and length, the env's
    success and collision metrics, PPO's losses."""
    er = result.get("env_runners", {})
    learn = result.get("learners", {}).get(module_id, {})
    form = er.get("formation", {})
    row = {
        "iteration": int(result["training_iteration"]),
        "env_steps": int(result.get("num_env_steps_sampled_lifetime", 0)),
        "agent_steps": _agent_steps(result),
        "episodes": int(er.get("num_episodes_lifetime", 0)),
        "episode_return_mean": er.get("episode_return_mean"),
        "episode_len_mean": er.get("episode_len_mean"),
        "success": form.get("success"),
        "agents_collided": form.get("agents_collided"),
        "formation_rmse": form.get("formation_rmse"),
        "total_loss": learn.get("total_loss"),
        "policy_loss": learn.get("policy_loss"),
        "vf_loss": learn.get("vf_loss"),
        "entropy": learn.get("entropy"),
        "seconds": float(result.get("time_total_s", 0.0)),
        # This iteration's wall time sampling (all runners together) and in the learner's update.
        "sample_seconds": result.get("timers", {}).get("env_runner_sampling_timer"),
        "learn_seconds": result.get("timers", {}).get("learner_update_timer"),
    }
    return json_safe({k: (float(v) if hasattr(v, "dtype") else v) for k, v in row.items()})


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def progress_line(row: dict[str, Any]) -> str:
    return (
        f"iter {row['iteration']:4d}  agent steps {row['agent_steps']:>10,}  episodes {row['episodes']:6d}  "
        f"return {_fmt(row['episode_return_mean'], '8.2f')}  success {_fmt(row['success'], '5.2f')}  "
        f"collided {_fmt(row['agents_collided'], '5.2f')}  loss {_fmt(row['total_loss'], '8.4f')}  "
        f"{row['seconds']:7.1f} s"
    )


def export_policy(algo, config, path: str, meta: dict[str, Any]) -> str:
    """The shared module's deterministic policy as a ``torch.export`` program at ``path`` (observations (B, D) ->
    the Gaussian's mean clipped to [-1, 1], (B, A)) and ``meta`` with its spaces beside it as JSON."""
    import torch

    from formation_env.rllib import POLICY_ID

    module = algo.get_module(POLICY_ID)
    dim = config.observation_layout.dim
    action_dim = FormationCore(config).action_dim

    class Deterministic(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, obs):
            logits = self.m.forward_inference({"obs": obs})["action_dist_inputs"]
            return torch.clamp(logits[..., :action_dim], -1.0, 1.0)  # a diagonal Gaussian: mean, then log std

    wrapper = Deterministic(module).eval()
    batch = torch.export.Dim("batch", min=1, max=1 << 24)
    with torch.no_grad():
        program = torch.export.export(wrapper, (torch.zeros(4, dim),), dynamic_shapes=({0: batch},))
    atomic_write(path, lambda f: torch.export.save(program, f))
    full = {
        **meta,
        "format": "torch.export",
        "observation_shape": [dim],
        "action_shape": [action_dim],
        "action_low": -1.0,
        "action_high": 1.0,
    }
    atomic_write_json(meta_path(path), json_safe(full))  # after the program: a JSON names a whole export
    return path


def train(
    scenario: str,
    timesteps: int,
    out: str,
    num_env_runners: int = 1,
    envs_per_runner: int = 1,
    seed: int = 0,
    max_minutes: float = 0.0,
    address: str | None = None,
    env_overrides: dict | None = None,
    hyper: dict | None = None,
    checkpoint_every: int = 10,
    max_iterations: int = 0,
    command: str = "",
    num_learners: int = 0,
    log=print,
) -> dict[str, Any]:
    """Train, checkpoint, export; returns the export's metadata (see the module docstring)."""
    import ray

    from formation_env.rllib import POLICY_ID

    if timesteps < 1:
        raise ValueError(f"timesteps must be at least 1, got {timesteps}")
    if envs_per_runner < 1:
        raise ValueError(f"envs_per_runner must be at least 1, got {envs_per_runner}")
    cores = available_cores()
    if num_learners < 0:
        raise ValueError(f"num_learners must not be negative, got {num_learners}")
    if address is None and not 0 <= num_env_runners <= cores - num_learners:
        # More runners (and learners, a CPU each) than the CPUs Ray was given wait for a CPU forever, silently.
        raise ValueError(
            f"num_env_runners must be within 0..{cores - num_learners} (the {cores} cores here, less "
            f"{num_learners} learner(s)), got {num_env_runners}"
        )
    settings = env_settings(env_overrides)
    cfg = make_config(scenario, **settings)
    os.makedirs(os.path.join(out, "checkpoints"), exist_ok=True)
    if address is None:
        ray.init(
            num_cpus=cores,
            include_dashboard=False,
            object_store_memory=200 * 1024**2,
            _temp_dir=os.environ.get("RAY_TMPDIR"),
            log_to_driver=False,
        )
    else:
        ray.init(address=address, log_to_driver=False)
        cluster = int(ray.cluster_resources().get("CPU", 0))
        if not 0 <= num_env_runners <= cluster - num_learners:
            ray.shutdown()
            raise ValueError(
                f"num_env_runners must be within 0..{cluster - num_learners} (the cluster's {cluster} CPUs, "
                f"less {num_learners} learner(s)), got {num_env_runners}"
            )
    from tensorboardX import SummaryWriter

    algo = None
    try:
        config = build_config(scenario, env_overrides, num_env_runners, envs_per_runner, seed, hyper, num_learners)
        algo = config.build_algo()
        writer = SummaryWriter(os.path.join(out, "tb"))
        commit = git_commit()
        t0 = time.perf_counter()
        row: dict[str, Any] = {}
        stop = ""
        with open(os.path.join(out, "progress.jsonl"), "w") as prog:
            while not stop:
                cpu0 = time.process_time()
                result = algo.train()
                row = progress_row(result, POLICY_ID)
                # The driver's CPU time this iteration (its learner's update, and the sampling with 0 runners).
                row["driver_cpu_seconds"] = time.process_time() - cpu0
                for k, v in _scalars(result).items():
                    writer.add_scalar(k, v, row["agent_steps"])
                writer.flush()
                prog.write(json.dumps(row) + "\n")
                prog.flush()
                log(progress_line(row))
                it = row["iteration"]
                if row["agent_steps"] >= timesteps:
                    stop = "timesteps"
                elif max_minutes and time.perf_counter() - t0 >= 60.0 * max_minutes:
                    stop = "max_minutes"
                elif max_iterations and it >= max_iterations:
                    stop = "max_iterations"
                if stop or (checkpoint_every and it % checkpoint_every == 0):
                    algo.save_to_path(os.path.abspath(os.path.join(out, "checkpoints", f"iter_{it:05d}")))
        writer.close()
        wall = time.perf_counter() - t0
        meta = {
            "algo": "ppo",
            "library": "rllib",
            "ray": ray.__version__,
            "scenario": scenario,
            "seed": seed,
            "timesteps": row["agent_steps"],
            "env_steps": row["env_steps"],
            "iterations": row["iteration"],
            "stopped_by": stop,
            "num_env_runners": num_env_runners,
            "envs_per_runner": envs_per_runner,
            "num_learners": num_learners,
            "training_seconds": wall,
            "max_minutes": max_minutes,
            "address": address,
            "env": {k: v for k, v in to_dict(cfg).items() if k in settings or k in SPACE_KEYS},
            "hyperparameters": {**DEFAULTS, **(hyper or {})},
            "config": to_dict(cfg),
            "command": command,
            "commit": commit,
            "last_iteration": row,
        }
        path = export_policy(algo, cfg, os.path.join(out, EXPORT_NAME), meta)
        log(
            f"saved {path} and {os.path.splitext(os.path.basename(path))[0]}.json after {row['agent_steps']:,} agent steps "
            f"({row['iteration']} iterations, stopped by {stop}) in {wall / 60:.1f} min"
        )
        return meta
    finally:
        if algo is not None:
            algo.stop()
        ray.shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m baselines.train_rllib",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cores = available_cores()
    ap.add_argument("--scenario", default="train_traps", help="scenario to train on (default train_traps)")
    ap.add_argument("--timesteps", type=int, default=3_000_000, help="agent transitions in all")
    ap.add_argument(
        "--num-env-runners",
        type=int,
        default=min(2, cores),
        help=f"sampling actors, 0 (sample in the driver) .. the cores ({cores} here) or the cluster's CPUs",
    )
    ap.add_argument(
        "--num-learners",
        type=int,
        default=0,
        help="learner actors, a CPU each, data-parallel (0: one learner in the driver)",
    )
    ap.add_argument("--envs-per-runner", type=int, default=1, help="formations each env runner steps in turn")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/rllib", help="output folder")
    ap.add_argument(
        "--max-minutes",
        type=float,
        default=0.0,
        help="stop (and export) after the iteration that passes this much wall time (0: no limit)",
    )
    ap.add_argument("--max-iterations", type=int, default=0, help="stop after this many iterations (0: no limit)")
    ap.add_argument(
        "--checkpoint-every", type=int, default=10, help="iterations between checkpoints (0: only the last)"
    )
    ap.add_argument("--address", default=None, help="a running Ray cluster to join (HEAD_IP:6379, or 'auto')")
    ap.add_argument(
        "--env",
        default="",
        metavar="JSON",
        help="env settings over the training defaults, e.g. '{\"episode_seconds\": 10}'",
    )
    ap.add_argument(
        "--hyper",
        default="",
        metavar="JSON",
        help='PPO settings over the defaults (RLlib names), e.g. \'{"lr": 1e-4, "train_batch_size_per_learner": 4000}\'',
    )
    args = ap.parse_args(argv)
    if args.scenario not in scenario_names():
        ap.error(f"unknown scenario {args.scenario!r}; valid: {scenario_names()}")
    if args.num_learners < 0:
        ap.error(f"--num-learners must not be negative, got {args.num_learners}")
    if args.address is None and not 0 <= args.num_env_runners <= cores - args.num_learners:
        ap.error(
            f"--num-env-runners must be within 0..{cores - args.num_learners} (the {cores} cores here, less "
            f"--num-learners {args.num_learners}), got {args.num_env_runners}"
        )
    for flag, v in (("--timesteps", args.timesteps), ("--envs-per-runner", args.envs_per_runner)):
        if v < 1:
            ap.error(f"{flag} must be at least 1, got {v}")
    if args.max_minutes < 0 or args.max_iterations < 0 or args.checkpoint_every < 0:
        ap.error("--max-minutes, --max-iterations and --checkpoint-every must not be negative")
    hyper, env = (_json_object(ap, flag, text) for flag, text in (("--hyper", args.hyper), ("--env", args.env)))
    unknown = sorted(set(hyper) - set(DEFAULTS) - {"model"})
    if unknown:
        ap.error(f"unknown --hyper key(s) {unknown}; valid: {sorted(DEFAULTS) + ['model']}")
    try:
        import ray  # noqa: F401
    except ImportError:
        ap.error("Ray RLlib is not installed: pip install 'formation_env[rllib]'")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    command = "python -m baselines.train_rllib " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        make_config(args.scenario, **env_settings(env))
    except (TypeError, ValueError) as e:
        ap.error(f"--env: {e}")
    try:
        train(
            args.scenario,
            args.timesteps,
            args.out,
            args.num_env_runners,
            args.envs_per_runner,
            args.seed,
            args.max_minutes,
            args.address,
            env,
            hyper,
            args.checkpoint_every,
            args.max_iterations,
            command,
            args.num_learners,
        )
    except ValueError as e:  # the cluster's CPU count, checked once joined
        ap.error(str(e))
    return 0


if __name__ == "__main__":
    sys.exit(main())
