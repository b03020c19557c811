"""Ray RLlib: the MultiAgentEnv adapter, and PPO trained, exported and evaluated (1 and 2 env runners).

Ray probes external and cloud-metadata addresses when it starts, so every process here that
starts Ray runs through ``bench/ray_netns.sh``: a loopback-only network namespace of its own,
HOME and Ray's temp dir in a scratch folder. The tests in this process only import RLlib.
Skipped when Ray RLlib is not installed in the running venv (``make test`` runs this file in
``.venv-rllib``, which has it).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

if os.environ.get("FORMATION_REQUIRE_RAY"):  # make test-rllib: a missing Ray fails, never skips
    import ray.rllib  # noqa: F401
pytest.importorskip(
    "ray.rllib",
    reason="Ray RLlib is not installed in this venv (make test runs this file in "
    ".venv-rllib; pip install 'formation_env[rllib]')",
)

import formation_env  # noqa: E402
from formation_env.rllib import INFO_KEY, FormationMultiAgentEnv  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # tests/<layer>/ is two below
NETNS = os.path.join(ROOT, "bench", "ray_netns.sh")
# Five-second episodes (50 agent steps) so that episodes end within two small iterations.
SMOKE_ENV = {"episode_seconds": 5.0}
SMOKE_HYPER = {
    "train_batch_size_per_learner": 300,
    "minibatch_size": 150,
    "num_epochs": 2,
    "model": {"fcnet_hiddens": [32, 32]},
}


def run_in_netns(*cmd: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    """Run ``cmd`` (this venv's Python by default) in a loopback-only network namespace; fail with its output."""
    proc = subprocess.run(
        [NETNS, *cmd], cwd=ROOT, capture_output=True, text=True, timeout=timeout, env={**os.environ, "PYTHONPATH": ROOT}
    )
    assert proc.returncode == 0, f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    return proc


# ------------------------------------------------------------------ adapter


def test_adapter_matches_parallel_env_step_for_step():
    """Same seed, same actions: the adapter's observations, rewards and end flags are the
    ParallelEnv's, agents leave as they do there, and the last step carries the episode metrics."""
    kw = dict(action_type="thrust_torque", episode_seconds=2.0)  # random thrust: crashes and time limit
    ma = FormationMultiAgentEnv({"scenario": "paper_obstacle", **kw})
    pz = formation_env.parallel_env("paper_obstacle", **kw)
    rng = np.random.default_rng(3)
    for seed in (0, 1):
        obs_a, info_a = ma.reset(seed=seed)
        obs_b, _ = pz.reset(seed=seed)
        assert info_a == {} and sorted(obs_a) == sorted(obs_b)
        for a in obs_a:
            np.testing.assert_array_equal(obs_a[a], obs_b[a])
        ended_terminated = 0
        for _ in range(ma.core.max_steps):
            acts = {a: rng.uniform(-1, 1, 4).astype(np.float32) for a in ma.agents}
            oa, ra, ta, tra, ia = ma.step(acts)
            ob, rb, tb, trb, ib = pz.step(acts)
            assert sorted(oa) == sorted(ob)
            for a in ob:
                np.testing.assert_array_equal(oa[a], ob[a])
                assert ra[a] == rb[a] and ta[a] == tb[a] and tra[a] == trb[a]
            ended_terminated += sum(tb.values())
            assert ma.agents == pz.agents
            if not pz.agents:
                assert ta["__all__"] or tra["__all__"]
                assert ta["__all__"] == (not any(trb.values()))
                assert sorted(ia) == sorted(ob)
                for a in ia:  # the ParallelEnv's metrics key (formation_episode; episode before 0.2)
                    assert ia[a][INFO_KEY] == ib[a].get(INFO_KEY, ib[a].get("episode"))
                break
            assert not ta["__all__"] and not tra["__all__"] and ia == {}
        else:
            pytest.fail("episode did not end within max_steps")
    assert ended_terminated > 0  # random thrust crashes some quadrotor: the per-agent path ran


def test_adapter_passes_rllib_checker_and_rejects_bad_input():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    env = FormationMultiAgentEnv({"scenario": "paper_open"}, render_mode="rgb_array")
    check_multiagent_environments(env)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    with pytest.raises(ValueError, match="no action for live agent 'quad_2'"):
        env.step({"quad_0": np.zeros(3), "quad_1": np.zeros(3)})
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step({a: np.full(3, np.nan) for a in env.agents})
    with pytest.raises(ValueError, match="render_mode"):
        FormationMultiAgentEnv({"render_mode": "human"})
    with pytest.raises(TypeError, match="num_agnts"):
        FormationMultiAgentEnv({"num_agnts": 3})


def test_cli_rejects_more_env_runners_than_cores():
    from baselines.train_rllib import available_cores, main

    with pytest.raises(SystemExit):
        main(["--num-env-runners", str(available_cores() + 1), "--out", "unused"])
    with pytest.raises(SystemExit):
        main(["--num-env-runners", "-1", "--out", "unused"])
    with pytest.raises(SystemExit):  # a learner actor takes a CPU too
        main(["--num-env-runners", str(available_cores()), "--num-learners", "1", "--out", "unused"])
    with pytest.raises(SystemExit):
        main(["--hyper", '{"learning_rate": 1}', "--out", "unused"])


# ------------------------------------------------------- train, export, evaluate


_RUNS: dict[int, tuple[int, str, str]] = {}


def _train(runners: int, tmp_path_factory) -> tuple[int, str, str]:
    """Two PPO iterations with ``runners`` env runners, through the CLI, in the namespace (once per module)."""
    if runners not in _RUNS:
        out = str(tmp_path_factory.mktemp(f"rllib{runners}"))
        proc = run_in_netns(
            sys.executable,
            "-m",
            "baselines.train_rllib",
            "--scenario",
            "paper_obstacle",
            "--num-env-runners",
            str(runners),
            "--timesteps",
            "1000000",
            "--max-iterations",
            "2",
            "--seed",
            "0",
            "--env",
            json.dumps(SMOKE_ENV),
            "--hyper",
            json.dumps(SMOKE_HYPER),
            "--out",
            out,
        )
        _RUNS[runners] = (runners, out, proc.stdout)
    return _RUNS[runners]


@pytest.fixture(scope="module", params=[1, 2], ids=["1-runner", "2-runners"])
def trained(request, tmp_path_factory):
    return _train(request.param, tmp_path_factory)


@pytest.fixture(scope="module")
def trained_one(tmp_path_factory):
    return _train(1, tmp_path_factory)


def test_training_iterations_finite_with_episodes_and_metrics(trained):
    runners, out, stdout = trained
    rows = [json.loads(line) for line in open(os.path.join(out, "progress.jsonl"))]
    assert [r["iteration"] for r in rows] == [1, 2]
    assert stdout.count("iter ") == 2  # a progress line per iteration
    for r in rows:
        for k in ("total_loss", "policy_loss", "vf_loss", "entropy", "episode_return_mean"):
            assert r[k] is not None and math.isfinite(r[k]), (k, r)
        assert 0.0 <= r["success"] <= 1.0 and r["formation_rmse"] > 0.0
    # 300 env steps per iteration, 3 agents: ~900 agent steps each, and 50-step episodes completed.
    assert rows[-1]["env_steps"] >= 600 and 3 * rows[-1]["env_steps"] >= rows[-1]["agent_steps"] >= 600
    assert rows[-1]["episodes"] >= 600 // 50 - 2 * runners
    assert rows[-1]["episode_len_mean"] == pytest.approx(50.0)
    assert os.path.exists(os.path.join(out, "checkpoints", "iter_00002", "rllib_checkpoint.json"))
    assert any(f.startswith("events.out.tfevents") for f in os.listdir(os.path.join(out, "tb")))
    meta = json.load(open(os.path.join(out, "policy.json")))
    assert meta["num_env_runners"] == runners and meta["iterations"] == 2 and meta["stopped_by"] == "max_iterations"
    assert meta["env"]["action_type"] == "apf_residual" and meta["env"]["episode_seconds"] == 5.0


def test_export_evaluates_beside_the_baselines(trained):
    from baselines.evaluate import evaluate

    _, out, _ = trained
    path = os.path.join(out, "policy.pt2")
    res = evaluate(path, "paper_obstacle", episodes=3, seed=10)
    assert res["config"]["action_type"] == "apf_residual" and res["config"]["num_neighbors"] == 2
    assert res["config"]["episode_seconds"] == 5.0  # the export's own settings applied
    assert [e["seed"] for e in res["episodes"]] == [10, 11, 12]
    assert all(e["length"] == 50 for e in res["episodes"])
    assert math.isfinite(res["summary"]["formation_rmse"]["mean"])
    apf = evaluate(
        "apf",
        "paper_obstacle",
        episodes=3,
        seed=10,
        **{k: res["config"][k] for k in ("action_type", "num_neighbors", "episode_seconds")},
    )
    assert set(apf["summary"]) == set(res["summary"])


def test_export_is_the_checkpointed_module(trained_one):
    """The export gives the restored RLModule's Gaussian mean (clipped), and the
    policy rejects a config whose observation it was not trained on."""
    _, out, _ = trained_one
    from baselines.rllib_policy import RLlibPolicy
    from formation_env.scenarios import make_config

    meta = json.load(open(os.path.join(out, "policy.json")))
    cfg = make_config("paper_obstacle", **meta["env"])
    obs = np.random.default_rng(0).uniform(-2, 2, (16, cfg.observation_layout.dim)).astype(np.float32)
    np.save(os.path.join(out, "obs.npy"), obs)
    script = (
        "import sys, numpy as np, torch\n"
        "from ray.rllib.core.rl_module.rl_module import RLModule\n"
        "m = RLModule.from_checkpoint(sys.argv[1] + '/checkpoints/iter_00002/learner_group/learner/rl_module/shared')\n"
        "obs = torch.from_numpy(np.load(sys.argv[1] + '/obs.npy'))\n"
        "with torch.no_grad():\n"
        "    logits = m.forward_inference({'obs': obs})['action_dist_inputs']\n"
        "np.save(sys.argv[1] + '/mean.npy', logits[:, :3].clamp(-1, 1).numpy())\n"
    )
    run_in_netns(sys.executable, "-c", script, out)
    expected = np.load(os.path.join(out, "mean.npy"))
    policy = RLlibPolicy(os.path.join(out, "policy.pt2"), cfg)
    np.testing.assert_allclose(policy.act(obs), expected, rtol=1e-6, atol=1e-6)
    assert policy.act(obs.reshape(4, 4, -1)).shape == (4, 4, 3)
    with pytest.raises(ValueError, match="observes"):
        RLlibPolicy(
            os.path.join(out, "policy.pt2"),
            make_config("paper_obstacle", **{**meta["env"], "num_obstacles_observed": 3}),
        )
