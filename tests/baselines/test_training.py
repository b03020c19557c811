"""Training: the CLI's outputs, reproducibility, saved models in evaluate, the shipped model."""

import json
import os
import shutil

import numpy as np
import pytest
import torch

from baselines import evaluate as ev
from baselines import reference_scores as refs
from baselines.sb3_policy import SB3Policy, load_meta
from baselines.train_sb3 import main as train_main
from baselines.train_sb3 import train
from formation_env import make_config
from formation_env.scenarios import EVAL_SEED_BASE

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # tests/<layer>/ is two below

TINY = dict(n_steps=16, batch_size=96, n_epochs=2)


def params_of(path):
    return SB3Policy(path, make_config("paper_obstacle", **load_meta(path)["env"])).model.policy.state_dict()


def test_same_seed_same_training(tmp_path):
    runs = []
    for k in range(2):
        out = str(tmp_path / f"run{k}")
        meta = train(
            "ppo",
            "train_mix",
            2000,
            out,
            num_envs=2,
            seed=3,
            eval_every=1000,
            eval_episodes=2,
            eval_scenarios=("wall",),
            progress=False,
            hyper=TINY,
        )
        runs.append((out, meta))
    (a, ma), (b, mb) = runs
    assert ma["eval_history"] == mb["eval_history"] and len(ma["eval_history"]) >= 2
    pa, pb = params_of(os.path.join(a, "model.zip")), params_of(os.path.join(b, "model.zip"))
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    other = train("ppo", "train_mix", 2000, str(tmp_path / "other"), num_envs=2, seed=4, progress=False, hyper=TINY)
    pc = params_of(os.path.join(str(tmp_path / "other"), "model.zip"))
    assert not all(torch.equal(pa[k], pc[k]) for k in pa)
    assert other["seed"] == 4


def test_cli_writes_model_config_checkpoints_and_logs(tmp_path):
    out = tmp_path / "cli"
    assert (
        train_main(
            [
                "--algo",
                "sac",
                "--scenario",
                "paper_obstacle",
                "--timesteps",
                "1200",
                "--num-envs",
                "2",
                "--out",
                str(out),
                "--eval-every",
                "600",
                "--eval-episodes",
                "2",
                "--eval-scenarios",
                "paper_obstacle",
                "--checkpoint-every",
                "600",
                "--no-progress",
            ]
        )
        == 0
    )
    meta = json.loads((out / "model.json").read_text())
    assert meta["algo"] == "sac" and meta["config"]["scenario"] == "paper_obstacle"
    assert meta["env"]["action_type"] == "apf_residual" and meta["command"].startswith("python -m baselines.train_sb3")
    assert len(meta["commit"]) >= 7 and meta["eval_history"]
    assert list((out / "checkpoints").glob("step_*.ckpt"))
    best = json.loads((out / "best_model.json").read_text())
    assert (out / "best_model.zip").exists() and (out / "best_model.obs_norm.npz").exists()
    assert best["selected_score"] == max(r["score"] for r in meta["eval_history"])
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    res = ev.evaluate(str(out / "model.zip"), "wall", 2, EVAL_SEED_BASE)
    assert res["summary"]["success"]["n"] == 2


def test_a_missing_model_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="no model"):
        load_meta(str(tmp_path / "nothing.zip"))


def test_a_model_without_its_json_is_refused(tmp_path, shipped_model):
    lone = tmp_path / "lone.zip"
    shutil.copyfile(shipped_model, lone)
    with pytest.raises(FileNotFoundError, match=r"has no .*lone\.json"):
        load_meta(str(lone))


def test_shipped_model_beats_random_and_meets_its_recorded_scores(shipped_model):
    meta = load_meta(shipped_model)
    assert meta["training_seconds"] <= 30 * 60
    with open(os.path.join(ROOT, "docs", "reference_scores.json")) as f:
        ref = json.load(f)
    n = 50  # the first quarter of the recorded episodes
    widen = np.sqrt(ref["episodes"] / n)  # an interval of n episodes is this much wider
    for scen in ("paper_obstacle", "forest", "wall", "u_trap"):
        model = ev.evaluate(shipped_model, scen, n, EVAL_SEED_BASE)["summary"]
        rand = ev.evaluate("random", scen, n, EVAL_SEED_BASE)["summary"]
        assert model["return"]["mean"] > rand["return"]["mean"]
        rec = ref["results"][scen][refs.SHIPPED_MODEL]
        for m in ("success", "agents_collided", "formation_rmse"):
            mean, low, high = rec[m]["mean"], rec[m]["low"], rec[m]["high"]
            lo, hi = mean - widen * (mean - low), mean + widen * (high - mean)
            assert lo - 1e-9 <= model[m]["mean"] <= hi + 1e-9, (scen, m, model[m]["mean"], (lo, hi))


@pytest.mark.skipif(not os.path.exists(os.path.join(ROOT, "docs", "reference_scores.json")), reason="no scores yet")
def test_reference_score_command_reproduces_the_published_numbers(assert_cell_reproduces):
    with open(os.path.join(ROOT, "docs", "reference_scores.json")) as f:
        ref = json.load(f)
    episodes = ref["episodes"]
    cells = [("wall", "apf"), ("forest", "pd"), ("forest", "apf_los"), ("paper_obstacle", refs.SHIPPED_MODEL)]
    for scen, pol in cells:
        if pol not in ref["policies"]:
            continue
        got = refs.compute([pol if not pol.endswith(".zip") else os.path.join(ROOT, pol)], [scen], episodes)
        mine = next(iter(got[scen].values()))
        assert_cell_reproduces(ref["results"][scen][pol], mine, pol.endswith(".zip"), (scen, pol))
