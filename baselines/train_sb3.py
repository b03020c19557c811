"""Train a shared-parameter SB3 policy (PPO or SAC) on formation_env.

    python -m baselines.train_sb3 --algo ppo --scenario train_traps --timesteps 3000000 --out runs/ppo

One policy drives every quadrotor (``formation_env.sb3.make_vec_env``: a slot per environment and
agent), on observations and rewards normalised by SB3's ``VecNormalize``. Writes to ``--out``:
``model.zip``, ``model.obs_norm.npz`` (the observation statistics) and ``model.json`` (algorithm, env settings, the full
config, hyperparameters, command, commit, wall time, evaluation history), ``checkpoints/``, and
TensorBoard logs in ``tb/`` (``tensorboard --logdir OUT/tb``). Every ``--eval-every`` steps the
policy flies ``--eval-episodes`` episodes of each ``--eval-scenarios`` on validation seeds (from
5,000 on; the reference scores use evaluation seeds from 10,000 on) and logs the metrics of
``baselines.evaluate``; the best model by validation score (mean success minus a tenth of the
mean number of collided agents) is kept as ``best_model.zip``. Same seed, same machine, same
thread count: the same curve.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from typing import Any, Sequence

import numpy as np

from baselines.evaluate import json_safe, run_episodes, summarize
from baselines.sb3_policy import norm_path
from formation_env.config import to_dict
from formation_env.scenarios import make_config
from formation_env.scenarios import VALIDATION_SEED_BASE, scenario_names

# Hyperparameters per algorithm (CLI flags override the common ones).
DEFAULTS = {
    "ppo": dict(n_steps=64, batch_size=1024, n_epochs=5, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95,
                clip_range=0.2, ent_coef=0.0, policy_kwargs=dict(net_arch=[128, 128], log_std_init=-1.5)),
    "sac": dict(learning_rate=3e-4, buffer_size=300_000, batch_size=256, gamma=0.99, train_freq=1,
                gradient_steps=1, learning_starts=5000, policy_kwargs=dict(net_arch=[128, 128])),
}
# Settings every trained policy is flown with, whatever the scenario, so that one model runs on
# all of them (two neighbour slots: the 3-agent layout; the larger formations see their nearest two).
ENV_DEFAULTS = dict(action_type="apf_residual", num_neighbors=2, residual_safety=True)


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def save_model(model, venv, path: str) -> None:
    """The model and, beside it, the observation statistics of its VecNormalize."""
    model.save(path)
    np.savez(norm_path(path), mean=venv.obs_rms.mean, var=venv.obs_rms.var)


def make_callbacks(out: str, eval_every: int, eval_episodes: int, eval_scenarios: Sequence[str],
                   env_settings: dict[str, Any], checkpoint_every: int, num_slots: int, history: list, venv,
                   max_seconds: float = 0.0):
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

    from baselines.sb3_policy import SB3Policy

    class EvalMetrics(BaseCallback):
        """The metrics of baselines.evaluate on evaluation seeds, into TensorBoard and the history."""

        def __init__(self):
            super().__init__()
            self.next_eval = eval_every
            self.best = -np.inf

        def _on_step(self) -> bool:
            if eval_every and self.num_timesteps >= self.next_eval:
                self.next_eval += eval_every
                self.evaluate()
            return True

        def evaluate(self):
            row: dict[str, Any] = {"timesteps": int(self.num_timesteps)}
            for scen in eval_scenarios:
                cfg = make_config(scen, **env_settings)
                policy = SB3Policy(self.model, cfg, obs_norm=(venv.obs_rms.mean, venv.obs_rms.var))
                eps = run_episodes(policy, cfg, range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + eval_episodes))
                s = summarize(eps)
                row[scen] = {k: s[k]["mean"] for k in ("success", "agents_collided", "formation_rmse",
                                                      "final_formation_error", "return")}
                for k, v in row[scen].items():
                    if np.isfinite(v):
                        self.logger.record(f"eval_{scen}/{k}", v)
            row["score"] = float(np.mean([row[s]["success"] - 0.1 * row[s]["agents_collided"] for s in eval_scenarios]))
            history.append(row)
            if row["score"] > self.best:
                self.best = row["score"]
                save_model(self.model, venv, os.path.join(out, "best_model.zip"))
            print("eval @ {:,}: ".format(row["timesteps"]) + "; ".join(
                f"{s} success {row[s]['success']:.2f} collided {row[s]['agents_collided']:.2f}" for s in eval_scenarios),
                file=sys.stderr, flush=True)

    class WallClock(BaseCallback):
        """Stops training once ``max_seconds`` of wall time have passed (the model is still saved)."""

        def __init__(self, max_seconds: float):
            super().__init__()
            self.max_seconds = max_seconds
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            return time.perf_counter() - self.t0 < self.max_seconds

    cbs = [EvalMetrics()]
    if max_seconds:
        cbs.append(WallClock(max_seconds))
    if checkpoint_every:
        cbs.append(CheckpointCallback(save_freq=max(checkpoint_every // num_slots, 1),
                                      save_path=os.path.join(out, "checkpoints"), name_prefix="model"))
    return cbs


def train(algo: str, scenario: str, timesteps: int, out: str, num_envs: int = 32, seed: int = 0,
          eval_every: int = 0, eval_episodes: int = 20, eval_scenarios: Sequence[str] = (),
          checkpoint_every: int = 0, threads: int = 1, progress: bool = True, env_overrides: dict | None = None,
          hyper: dict | None = None, command: str = "", reward: dict | None = None,
          max_minutes: float = 0.0) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from formation_env.sb3 import make_vec_env

    if algo not in DEFAULTS:
        raise ValueError(f"unknown algo {algo!r}; valid: {sorted(DEFAULTS)}")
    torch.set_num_threads(threads)
    os.makedirs(out, exist_ok=True)
    env_settings = {**ENV_DEFAULTS, **(env_overrides or {})}
    cfg = make_config(scenario, **env_settings)
    # Training may shape the reward; evaluation always scores with the env's default reward.
    train_settings = {**env_settings, **({"reward": reward} if reward else {})}
    params = {**DEFAULTS[algo], **(hyper or {})}
    if hyper and "policy_kwargs" in hyper:  # merged into the defaults' policy_kwargs, not replacing them
        params["policy_kwargs"] = {**DEFAULTS[algo].get("policy_kwargs", {}), **hyper["policy_kwargs"]}
    venv = VecNormalize(VecMonitor(make_vec_env(num_envs, scenario, **train_settings)), gamma=params["gamma"])
    venv.seed(seed)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    model = cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, tensorboard_log=os.path.join(out, "tb"), **params)
    history: list = []
    cbs = make_callbacks(out, eval_every, eval_episodes, eval_scenarios, env_settings, checkpoint_every,
                         venv.num_envs, history, venv, 60.0 * max_minutes)
    commit = git_commit()  # the code this run starts from
    t0 = time.perf_counter()
    model.learn(timesteps, callback=cbs, progress_bar=progress, tb_log_name=algo)
    wall = time.perf_counter() - t0
    if eval_scenarios:
        cbs[0].evaluate()
    path = os.path.join(out, "model.zip")
    save_model(model, venv, path)
    meta = {
        "algo": algo, "scenario": scenario, "timesteps": int(model.num_timesteps), "seed": seed, "num_envs": num_envs,
        "slots": venv.num_envs, "threads": threads, "training_seconds": wall, "max_minutes": max_minutes,
        "env": {k: v for k, v in to_dict(cfg).items() if k in env_settings or k in ("ctrl_dt", "sim_dt")},
        "hyperparameters": params, "training_reward": reward or {}, "config": to_dict(cfg), "command": command,
        "commit": commit,
        "eval_history": history,
    }
    with open(os.path.join(out, "model.json"), "w") as f:
        json.dump(json_safe(meta), f, indent=1)
    if history:  # the best model by validation score, with its own JSON
        best = max(history, key=lambda r: r["score"])
        with open(os.path.join(out, "best_model.json"), "w") as f:
            json.dump(json_safe({**meta, "selected_at": best["timesteps"], "selected_score": best["score"]}), f, indent=1)
    print(f"saved {path} and model.json after {model.num_timesteps:,} steps in {wall / 60:.1f} min", file=sys.stderr)
    return meta


def _json_object(ap: argparse.ArgumentParser, flag: str, text: str) -> dict:
    try:
        value = json.loads(text) if text else {}
    except json.JSONDecodeError as e:
        ap.error(f"{flag} must be a JSON object: {e}")
    if not isinstance(value, dict):
        ap.error(f"{flag} must be a JSON object, got {text!r}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m baselines.train_sb3", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", choices=sorted(DEFAULTS), default="ppo")
    ap.add_argument("--scenario", default="train_traps", help="scenario to train on (default train_traps)")
    ap.add_argument("--timesteps", type=int, default=3_000_000, help="agent transitions in all")
    ap.add_argument("--num-envs", type=int, default=32, help="formations stepped together (slots = envs x agents)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/train", help="output folder")
    ap.add_argument("--action-type", default=ENV_DEFAULTS["action_type"],
                    help="apf_residual (default) | position | thrust_torque")
    ap.add_argument("--eval-every", type=int, default=500_000, help="steps between evaluations (0: none)")
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--eval-scenarios", default="paper_obstacle,forest,wall,u_trap",
                    help="comma-separated scenarios to evaluate on")
    ap.add_argument("--checkpoint-every", type=int, default=1_000_000, help="steps between checkpoints (0: none)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (fixed for reproducibility)")
    ap.add_argument("--max-minutes", type=float, default=0.0,
                    help="stop (and save) after this much wall time, whatever --timesteps says (0: no limit)")
    ap.add_argument("--reward", default="", metavar="K=V,...",
                    help="reward weights for training only, e.g. formation_scale=0.3,collision=30")
    ap.add_argument("--env", default="", metavar="JSON",
                    help='env settings over the training defaults, e.g. \'{"num_obstacles_observed": 8}\'')
    ap.add_argument("--hyper", default="", metavar="JSON",
                    help='hyperparameters over the defaults, e.g. \'{"n_epochs": 10, "policy_kwargs": {"log_std_init": -1.0}}\'')
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    scen = [s for s in args.eval_scenarios.split(",") if s]
    for s in [args.scenario, *scen]:
        if s not in scenario_names():
            ap.error(f"unknown scenario {s!r}; valid: {scenario_names()}")
    try:
        reward = {k: float(v) for k, v in (kv.split("=") for kv in args.reward.split(",") if kv)}
    except ValueError:
        ap.error(f"--reward must be KEY=VALUE pairs separated by commas, got {args.reward!r}")
    hyper, env = (_json_object(ap, flag, text) for flag, text in (("--hyper", args.hyper), ("--env", args.env)))
    command = "python -m baselines.train_sb3 " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        train(args.algo, args.scenario, args.timesteps, args.out, args.num_envs, args.seed, args.eval_every,
              args.eval_episodes, scen, args.checkpoint_every, args.threads, not args.no_progress,
              {"action_type": args.action_type, **env}, hyper=hyper, command=command, reward=reward,
              max_minutes=args.max_minutes)
    except (TypeError, ValueError) as e:
        ap.error(str(e))
    return 0


if __name__ == "__main__":
    sys.exit(main())
