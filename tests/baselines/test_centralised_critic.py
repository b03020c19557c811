"""A centralised critic for PPO: the VecEnv's slots followed by their formation's global state,
an actor that reads only its agent's entries, and the run that trains, saves, resumes and flies it."""

import json
import os
import shutil

import numpy as np
import pytest
import torch

from baselines.evaluate import evaluate
from baselines.sb3_critic import ActorSliceMlpExtractor, CentralisedCriticPolicy
from baselines.sb3_policy import SB3Policy, load_model
from baselines.train_sb3 import list_checkpoints, main, read_checkpoint, train
from formation_env.sb3 import make_vec_env
from formation_env.scenarios import make_config

TINY = {"n_steps": 8, "batch_size": 24, "n_epochs": 1, "policy_kwargs": {"net_arch": [16, 16]}}


def frac_index(n_agents):
    """Where ``global_state`` keeps the episode's time fraction: after 12 + 1 entries an agent and the leader's 4."""
    return 12 * n_agents + n_agents + 4


def test_the_slots_are_the_plain_ones_followed_by_their_formations_state():
    # Random position setpoints in the forest: quadrotors crash (absorbing slots) and episodes end.
    plain = make_vec_env(4, "forest", action_type="position", episode_seconds=6)
    wide = make_vec_env(4, "forest", action_type="position", episode_seconds=6, critic_state=True)
    n, d = 3, plain.observation_space.shape[0]
    assert wide.actor_dim == d and wide.observation_space.shape == (d + wide.core.state_dim,)
    plain.seed(7)
    wide.seed(7)
    a, b = plain.reset(), wide.reset()
    np.testing.assert_array_equal(b[:, :d], a)
    np.testing.assert_array_equal(b[:, d:], np.repeat(wide.core.global_state(), n, axis=0))
    rng = np.random.default_rng(0)
    seen_dormant = seen_end = False
    for _ in range(120):
        act = rng.uniform(-1, 1, (plain.num_envs, 3)).astype(np.float32)
        oa, ra, da, ia = plain.step(act)
        ob, rb, db, ib = wide.step(act)
        np.testing.assert_array_equal(ob[:, :d], oa)
        np.testing.assert_array_equal(rb, ra)
        np.testing.assert_array_equal(db, da)
        dormant = np.array([info.get("active", True) is False for info in ib])  # absorbing slots
        state = np.repeat(wide.core.global_state(), n, axis=0)
        np.testing.assert_array_equal(ob[~dormant, d:], state[~dormant])
        assert not ob[dormant].any()  # an absorbing slot observes zeros, the state included
        assert all(wide.observation_space.contains(row) for row in ob)
        seen_dormant |= dormant.any()
        for k in np.flatnonzero(db):
            np.testing.assert_array_equal(ib[k]["terminal_observation"][:d], ia[k]["terminal_observation"])
            if "formation_episode" in ib[k]:  # the episode's end: its state, then the next one's start
                seen_end = True
                assert ib[k]["terminal_observation"][d + frac_index(n)] > 0.0
                assert ob[k, d + frac_index(n)] == 0.0
    assert seen_dormant and seen_end
    with pytest.raises(TypeError, match="critic_state must be True or False, got 'yes'"):
        make_vec_env(1, "paper_obstacle", critic_state="yes")


def test_the_actor_reads_only_its_agents_entries_and_the_critic_all():
    from stable_baselines3 import PPO

    venv = make_vec_env(2, "paper_obstacle", critic_state=True)
    model = PPO(
        CentralisedCriticPolicy,
        venv,
        device="cpu",
        n_steps=8,
        batch_size=24,
        policy_kwargs={"actor_obs_dim": venv.actor_dim, "net_arch": [16, 16]},
    )
    obs = torch.as_tensor(venv.reset())
    other = obs.clone()
    other[:, venv.actor_dim :] = torch.randn_like(other[:, venv.actor_dim :]) * 3.0
    pi = model.policy
    assert pi.mlp_extractor.policy_net[0].in_features == venv.actor_dim
    assert pi.mlp_extractor.value_net[0].in_features == obs.shape[1]
    torch.testing.assert_close(pi.get_distribution(obs).distribution.mean, pi.get_distribution(other).distribution.mean)
    assert not torch.equal(pi.predict_values(obs), pi.predict_values(other))
    with pytest.raises(ValueError, match=r"actor_obs_dim must be in \[1, 10\]"):
        ActorSliceMlpExtractor(10, [8], torch.nn.Tanh, 11)


def test_a_run_with_the_critic_state_saves_resumes_and_flies_on_its_own_observation(tmp_path):
    run = [
        "--algo", "ppo", "--scenario", "paper_obstacle", "--timesteps", "600", "--num-envs", "2",
        "--seed", "1", "--eval-every", "0", "--checkpoint-every", "200", "--action-type", "position",
        "--env", '{"episode_seconds": 6}', "--hyper", json.dumps(TINY), "--critic-state", "--no-progress",
    ]  # fmt: skip
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main([*run, "--out", str(whole)]) == 0
    meta = json.loads((whole / "model.json").read_text())
    assert meta["critic_state"] is True
    model, _, _ = load_model(str(whole / "model.zip"))
    assert isinstance(model.policy, CentralisedCriticPolicy)
    # Resumed from its first checkpoint, the run ends where the uninterrupted one did.
    shutil.copytree(whole, cut)
    states = {path: read_checkpoint(path) for path in list_checkpoints(str(cut))}
    first = min(states, key=lambda p: states[p]["num_timesteps"])
    assert len(states) > 1 and states[first]["settings"]["critic_state"] is True
    for path in states:
        if path != first:
            os.remove(path)
    for name in ("model.zip", "model.json", "model.obs_norm.npz"):
        os.remove(cut / name)
    assert main(["--resume", str(cut), "--no-progress"]) == 0
    pw, pc = (load_model(str(d / "model.zip"))[0].policy.state_dict() for d in (whole, cut))
    assert all(torch.equal(pw[k], pc[k]) for k in pw)
    # At run time it observes what any policy does, here on a scenario of another state size.
    policy = SB3Policy(str(whole / "model.zip"), make_config("forest", action_type="position"))
    obs = np.zeros((2, 3, policy.layout.dim), np.float32)
    assert policy.act(obs).shape == (2, 3, 3)
    res = evaluate(str(whole / "model.zip"), "forest", 2, seed=5000)
    assert res["episodes_run"] == 2 and np.isfinite(res["summary"]["return"]["mean"])


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--algo", "sac"], ["--critic-state with --algo sac", "use --algo ppo"]),
        (["--mix", "families_mix_n6:1"], ["--critic-state with --mix", "train one size"]),
    ],
)
def test_the_critic_state_is_refused_where_it_cannot_work(tmp_path, capsys, extra, words):
    with pytest.raises(SystemExit) as err:
        main(["--critic-state", *extra, "--out", str(tmp_path / "x"), "--no-progress"])
    assert err.value.code == 2
    message = capsys.readouterr().err.strip().splitlines()[-1]
    assert all(w in message for w in words), message
    assert not (tmp_path / "x").exists()


def test_a_run_without_the_flag_trains_the_plain_policy(tmp_path):
    meta = train("ppo", "paper_obstacle", 96, str(tmp_path / "plain"), num_envs=2, progress=False, hyper=TINY)
    assert "critic_state" not in meta
    model, _, _ = load_model(str(tmp_path / "plain" / "model.zip"))
    assert type(model.policy).__name__ == "ActorCriticPolicy"
