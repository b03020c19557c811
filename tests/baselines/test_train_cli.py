"""train_sb3's command line: every argument checked before any training, one line on stderr."""

import json
import os

import numpy as np
import pytest

from baselines.train_sb3 import DEFAULTS, check_hyper, main

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # tests/<layer>/ is two below


SHIPPED = os.path.join(ROOT, "baselines", "models", "ppo_apf_residual.zip")
# The settings the shipped model observes and acts with (its JSON's env).
SHIPPED_ENV = {
    "num_obstacles_observed": 8,
    "residual_base": "apf_los",
    "residual_gate": "diverted",
    "residual_base_obstacles": 4,
}


def bad_cases(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("not a directory")
    shipped_env = ["--env", json.dumps(SHIPPED_ENV)]
    return [
        (["--init-from", str(tmp_path / "none.zip")], ["--init-from", "none.zip", "no model at"]),
        (["--init-from", str(afile)], ["--init-from", "afile", "has no", "beside it"]),
        (["--algo", "sac", "--init-from", SHIPPED, *shipped_env], ["a PPO model; the run trains --algo sac"]),
        (["--init-from", SHIPPED], ["the model has num_obstacles_observed=8, the run 4", '"residual_base": "apf_los"']),
        (
            ["--init-from", SHIPPED, "--action-type", "position", *shipped_env],
            ['the model has action_type="apf_residual", the run "position"'],
        ),
        (["--eval-episodes", "0"], ["--eval-episodes 0", "integer >= 1"]),
        (["--eval-every", "-1"], ["--eval-every -1", "integer >= 0", "0: no evaluation"]),
        (["--checkpoint-every", "-1"], ["--checkpoint-every -1", "integer >= 0", "0: no checkpoints"]),
        (["--timesteps", "-5"], ["--timesteps -5", "integer >= 1"]),
        (["--timesteps", "lots"], ["--timesteps", "invalid int value: 'lots'"]),
        (["--threads", "0"], ["--threads 0", "integer >= 1"]),
        (["--num-envs", "0"], ["--num-envs 0", "integer >= 1"]),
        (["--seed", "-1"], ["--seed -1", "[0, 2**31)"]),
        (["--max-minutes", "-1"], ["--max-minutes -1.0", ">= 0"]),
        (["--max-minutes", "nan"], ["--max-minutes nan", ">= 0"]),
        (["--hyper", '{"n_step": 32}'], ["--hyper", "unknown key 'n_step' for ppo", "'n_steps'"]),
        (["--hyper", '{"n_steps": "abc"}'], ['--hyper n_steps="abc"', "an integer >= 1"]),
        (["--hyper", '{"n_epochs": 2.5}'], ["--hyper n_epochs=2.5", "an integer >= 1"]),
        (["--hyper", '{"gamma": 1.5}'], ["--hyper gamma=1.5", "a number in (0, 1]"]),
        (["--hyper", '{"learning_rate": true}'], ["--hyper learning_rate=true", "a number > 0"]),
        (["--hyper", '{"policy_kwargs": {"net_arch": [0]}}'], ["--hyper policy_kwargs.net_arch=[0]", "layer sizes"]),
        (
            ["--hyper", '{"policy_kwargs": {"activation_fn": "relu"}}'],
            ["policy_kwargs", "'activation_fn'", "not settable from JSON"],
        ),
        (["--hyper", '{"policy_kwargs": 3}'], ["--hyper policy_kwargs=3", "a JSON object"]),
        (["--algo", "sac", "--hyper", '{"n_epochs": 3}'], ["--hyper", "unknown key 'n_epochs' for sac"]),
        (["--algo", "sac", "--hyper", '{"ent_coef": "often"}'], ['--hyper ent_coef="often"', "'auto'"]),
        (["--hyper", "{n_steps: 3}"], ["--hyper '{n_steps: 3}'", "not valid JSON"]),
        (["--hyper", "[1, 2]"], ["--hyper '[1, 2]'", "must be a JSON object"]),
        (["--env", '{"num_neighbors": 2'], ["--env", "not valid JSON"]),
        (
            ["--env", '{"num_neighbors": -1}'],
            ['--env {"action_type": "apf_residual", "num_neighbors": -1}', "num_neighbors must be in"],
        ),
        (["--env", '{"no_such_key": 1}'], ["--env", "unknown config key(s) ['no_such_key']"]),
        (["--reward", "effort"], ["--reward 'effort'", "KEY=VALUE"]),
        (["--reward", "effort=lots"], ["--reward 'effort=lots'", "finite number"]),
        (["--reward", "nosuch=1"], ['--reward {"nosuch": 1.0}', "unknown reward key(s) ['nosuch']"]),
        (["--scenario", "nowhere"], ["--scenario 'nowhere'", "unknown scenario"]),
        (["--mix", "forest_n12"], ["--mix 'forest_n12'", "SCENARIO:FORMATIONS pairs", "bad pair 'forest_n12'"]),
        (["--mix", "nowhere:2"], ["--mix nowhere:2", "unknown scenario 'nowhere'"]),
        (["--mix", "forest_n12:0"], ["--mix forest_n12:0", "integer >= 1"]),
        (
            ["--mix", "forest_n12:2", "--env", '{"num_neighbors": null}'],
            ["--mix forest_n12", "12 quadrotors observe", "same neighbour and obstacle slots"],
        ),
        (["--eval-scenarios", "wall,nowhere"], ["--eval-scenarios 'nowhere'", "unknown scenario"]),
        (["--out", str(afile)], [f"--out '{afile}'", "is a file, not a directory"]),
        (["--out", str(afile / "run")], [f"--out '{afile / 'run'}'", f"is under '{afile}', which is a file"]),
        (["--resume", str(tmp_path / "nowhere")], ["--resume", "not a directory"]),
        (["--resume", str(tmp_path)], [f"--resume '{tmp_path}'", "no checkpoint that loads"]),
    ]


def test_bad_arguments_fail_before_training_in_one_line(tmp_path, capsys):
    for argv, parts in bad_cases(tmp_path):
        out = tmp_path / "out"
        if "--out" not in argv and "--resume" not in argv:
            argv = [*argv, "--out", str(out)]
        with pytest.raises(SystemExit) as e:
            main([*argv, "--no-progress"])
        err = capsys.readouterr().err
        assert e.value.code == 2, argv
        assert "Traceback" not in err, argv
        line = err.strip().splitlines()[-1]
        assert line.startswith("python -m baselines.train_sb3: error: "), (argv, line)
        for p in parts:
            assert p in line, (argv, p, line)
        assert not out.exists(), argv  # nothing written, nothing trained


def test_the_default_hyperparameters_pass_their_own_checks():
    for algo, params in DEFAULTS.items():
        check_hyper(algo, params)
    check_hyper(
        "sac",
        {
            "gradient_steps": -1,
            "ent_coef": "auto_0.1",
            "target_entropy": "auto",
            "policy_kwargs": {"net_arch": {"pi": [64], "qf": [64, 64]}, "n_critics": 3},
        },
    )
    check_hyper("ppo", {"clip_range_vf": None, "target_kl": 0.02, "policy_kwargs": {"ortho_init": False}})


def test_training_leaves_the_defaults_as_they_were(tmp_path):
    """SB3's SAC writes use_sde into the policy_kwargs it is given: not into DEFAULTS."""
    import copy

    from baselines.train_sb3 import train

    before = copy.deepcopy(DEFAULTS)
    train(
        "sac",
        "paper_obstacle",
        30,
        str(tmp_path / "sac"),
        num_envs=1,
        progress=False,
        hyper={"learning_starts": 0, "buffer_size": 100, "batch_size": 8},
    )
    assert DEFAULTS == before


def test_a_mixed_run_trains_formations_of_several_sizes(tmp_path):
    import json

    from baselines.train_sb3 import train

    meta = train(
        "ppo",
        "paper_obstacle",
        2 * 8 * (2 * 3 + 6),
        str(tmp_path / "mix"),
        num_envs=2,
        progress=False,
        hyper={"n_steps": 8, "batch_size": 24, "n_epochs": 1},
        mix=[("families_mix_n6", 1)],
    )
    assert meta["slots"] == 2 * 3 + 6 and meta["mix"] == [["families_mix_n6", 1]]
    assert json.loads((tmp_path / "mix" / "model.json").read_text())["mix"] == [["families_mix_n6", 1]]


def test_a_run_from_a_saved_model_starts_from_its_parameters_and_statistics(tmp_path):
    """``--init-from``: the new run's policy is the saved one, tensor for tensor, and so are the
    observation statistics it normalises with; what the run trains from is in its model.json."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from baselines.sb3_policy import load_model
    from baselines.train_sb3 import ENV_DEFAULTS, start_from_model, train
    from formation_env.sb3 import make_vec_env

    venv = VecNormalize(VecMonitor(make_vec_env(2, "train_traps", **ENV_DEFAULTS, **SHIPPED_ENV)))
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs=dict(net_arch=[128, 128]))
    src, meta, (mean, var) = load_model(SHIPPED)
    record = start_from_model(model, venv, SHIPPED)
    theirs, mine = src.policy.state_dict(), model.policy.state_dict()
    assert theirs.keys() == mine.keys() and all(torch.equal(theirs[k], mine[k]) for k in theirs)
    assert np.array_equal(venv.obs_rms.mean, mean) and np.array_equal(venv.obs_rms.var, var)
    assert venv.obs_rms.count == meta["timesteps"] and record["timesteps"] == meta["timesteps"]

    small = PPO("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs=dict(net_arch=[16]))
    with pytest.raises(
        ValueError,
        match=r"its network is not the run's \(action_net.weight: \(3, 128\) in the model, \(3, 16\) in the run\).*\[128, 128\]",
    ):
        start_from_model(small, venv, SHIPPED)

    run = train(
        "ppo",
        "train_traps",
        2 * 3 * 8,
        str(tmp_path / "tuned"),
        num_envs=2,
        progress=False,
        env_overrides={**ENV_DEFAULTS, **SHIPPED_ENV},
        hyper={"n_steps": 8, "batch_size": 24, "n_epochs": 1, "learning_rate": 1e-9},
        init_from=SHIPPED,
    )
    saved = json.loads((tmp_path / "tuned" / "model.json").read_text())
    assert saved["init_from"]["path"] == SHIPPED and saved["init_from"]["timesteps"] == meta["timesteps"]
    assert len(saved["init_from"]["model"]["sha256"]) == 64 and run["init_from"] == saved["init_from"]
    tuned = load_model(str(tmp_path / "tuned" / "model.zip"))[0].policy.state_dict()
    moved = max(float((tuned[k] - theirs[k]).abs().max()) for k in theirs)
    assert 0.0 < moved < 1e-6  # trained from the shipped parameters (a vanishing step size), not afresh
