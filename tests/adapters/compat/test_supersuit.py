import math

import numpy as np
from compat_helpers import load_example, require

import formation_env
from formation_env.core import METRICS


def test_supersuit_vector_env_and_sb3_ppo_on_the_fixed_agent_set():
    require("supersuit")
    require("stable_baselines3")
    out = load_example("supersuit_sb3").train(steps=3072, envs=4, episode_seconds=10.0)
    assert out["steps"] >= 3072
    assert out["losses"] and all(math.isfinite(v) for v in out["losses"].values())
    assert len(out["episodes"]) >= 4 and all(set(m) == set(METRICS) for m in out["episodes"])
    assert all(1 <= m["length"] <= 100 for m in out["episodes"])
    # Random-ish early policies crash quadrotors: their slots went on as placeholders.
    assert out["placeholders"] > 0


def test_markov_vector_env_ends_the_slots_together_with_the_formation():
    ss = require("supersuit")
    env = formation_env.parallel_env("paper_open", action_type="thrust_torque", agent_set="fixed", episode_seconds=1.0)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv.reset(seed=0)
    drop = np.zeros((3, 4), np.float32)
    drop[1, 0] = -1.0  # quad_1 cuts its thrust and hits the ground (in about 0.45 s); the others hover
    crashed_at = None
    for k in range(50):  # 1 s of 20 ms steps
        _, rew, term, trunc, infos = venv.step(drop)
        if crashed_at is None and infos[1]["crashed"]:
            crashed_at = k
        if k < 49:
            assert not term.any() and not trunc.any()
            if crashed_at is not None and k > crashed_at:
                assert rew[1] == 0.0 and infos[1]["active"] is False
    assert crashed_at is not None and 10 < crashed_at < 40
    assert term.tolist() == [0, 1, 0] and trunc.tolist() == [1, 0, 1]  # the crashed one, at the end
    assert all(i["formation_episode"]["crashes"] == 1.0 for i in infos)
    # At that step SuperSuit merges the new episode's reset infos over the step's: the per-step
    # keys are the fresh episode's, formation_episode (not a reset key) the finished one's.
    assert infos[1]["active"] is True and infos[1]["reward_terms"]["crash"] == 0.0
