"""The command-line tools: evaluate and reproduce_paper."""

import json
import math

import numpy as np
import pytest

import formation_env
from baselines import APFPDPolicy, PDPolicy, RandomPolicy, make_policy, reproduce_paper
from baselines import evaluate as ev


def test_evaluate_cli_prints_the_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "apf.json"
    assert (
        ev.main(
            [
                "--policy",
                "apf",
                "--scenario",
                "paper_obstacle",
                "--episodes",
                "4",
                "--seed",
                "3",
                "--json",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    for label in (
        "success rate",
        "obstacle collisions",
        "agents collided",
        "inter-agent collisions",
        "formation RMSE",
        "final formation error",
        "min obstacle clearance",
        "time to goal",
        "return",
    ):
        assert label in text
    res = json.loads(out.read_text())
    assert res["summary"]["success"]["mean"] == 1.0
    assert [e["seed"] for e in res["episodes"]] == [3, 4, 5, 6]
    assert res["config"]["scenario"] == "paper_obstacle"
    assert res["summary"]["agents_collided"]["mean"] == 0.0


def test_evaluate_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        ev.main(["--policy", "magic", "--episodes", "1", "--no-progress"])
    assert "unknown policy 'magic'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ev.main(["--scenario", "nowhere", "--episodes", "1", "--no-progress"])
    assert "unknown scenario" in capsys.readouterr().err


def test_summary_intervals():
    eps = [{m: 0.0 for m in ev.METRICS} for _ in range(10)]
    for i, e in enumerate(eps):
        e["success"] = float(i < 8)
        e["formation_rmse"] = 1.0 + 0.1 * i
        e["time_to_goal"] = math.inf if i == 0 else 24.0
    s = ev.summarize(eps)
    assert s["success"]["mean"] == 0.8 and 0.44 < s["success"]["low"] < 0.5 and 0.94 < s["success"]["high"] < 0.97
    rmse = np.array([1.0 + 0.1 * i for i in range(10)])
    half = 2.2621571628 * rmse.std(ddof=1) / np.sqrt(10)
    assert s["formation_rmse"]["low"] == pytest.approx(rmse.mean() - half, rel=1e-6)
    assert s["time_to_goal"]["n"] == 9 and s["time_to_goal"]["mean"] == 24.0


def test_policies_act_on_dicts_and_batches_alike():
    env = formation_env.parallel_env()
    obs, _ = env.reset(seed=0)
    for pol in (APFPDPolicy(env), PDPolicy(env)):
        acts = pol(obs)
        batch = pol.act(np.stack([obs[a] for a in env.agents])[None, None])
        assert batch.shape == (1, 1, 3, 3)
        for i, a in enumerate(env.agents):
            assert np.array_equal(acts[a], batch[0, 0, i]) and env.action_space(a).contains(acts[a])
    r = RandomPolicy(env, seed=1)
    assert r.act(np.zeros((5, 3, 46))).shape == (5, 3, 3)
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("nope", env)


def test_baselines_fly_thrust_torque_too():
    cfg = formation_env.make_config("paper_obstacle", action_type="thrust_torque")
    eps = ev.run_episodes(APFPDPolicy(cfg), cfg, range(3))
    assert all(e["agents_collided"] == 0 and e["crashes"] == 0 for e in eps)
    assert all(e["final_formation_error"] < 0.1 for e in eps)


def test_reproduce_paper_writes_figures_and_summary(tmp_path):
    summary = reproduce_paper.reproduce(str(tmp_path), episodes=3, progress=False)
    assert set(summary) == {"fig8", "fig9", "fig10"}
    for o in summary.values():
        assert (tmp_path / o["figure"].split("/")[-1]).stat().st_size > 20_000
    assert summary["fig9"]["episodes_without_collision"] == 0
    assert summary["fig10"]["episodes_without_collision"] == 3
    assert json.loads((tmp_path / "summary.json").read_text())["fig10"]["max_reform_error"] < 0.1
    assert "Fig. 10" in (tmp_path / "summary.md").read_text()
    import imageio.v2 as imageio  # the video of Fig. 10's first seed (make demo), at twice real time

    with imageio.get_reader(summary["fig10"]["video"]) as r:
        assert summary["fig10"]["video"].endswith("fig10_paper_obstacle_apf.mp4")
        assert r.count_frames() == 351 and r.get_meta_data()["fps"] == 20.0
