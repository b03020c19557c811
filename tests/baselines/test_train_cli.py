"""train_sb3's command line: every argument checked before any training, one line on stderr."""

import pytest

from baselines.train_sb3 import DEFAULTS, check_hyper, main


def bad_cases(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("not a directory")
    return [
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
