"""The shipped APF-free policy (``baselines/models/ppo_position.zip``, docs/training.md): its
action is the ``position`` setpoint alone, it loads with its own settings and flies without NaN."""

import os

import numpy as np

from baselines.sb3_policy import SB3Policy, load_meta
from formation_env import make_config
from formation_env.core import FormationCore

MODEL = os.path.join(os.path.dirname(__file__), "..", "..", "baselines", "models", "ppo_position.zip")


def test_position_model_has_no_apf_in_the_loop():
    env = load_meta(MODEL)["env"]
    assert env["action_type"] == "position"
    cfg = make_config("paper_obstacle", **env)
    # The observation table of formation_env/observations.py: 16 own entries, 7 per neighbour
    # slot, 4 per obstacle slot, and no guidance entries (those are apf_residual's).
    assert cfg.observation_layout.dim == 16 + 7 * env["num_neighbors"] + 4 * env["num_obstacles_observed"]
    assert not cfg.observation_layout.guidance


def test_position_model_flies_without_nan():
    cfg = make_config("paper_obstacle", **load_meta(MODEL)["env"])
    policy = SB3Policy(MODEL, cfg)
    core = FormationCore(cfg, num_envs=2)
    obs = core.reset(seeds=[10_000, 10_001])
    # At reset the quadrotors are 1.7-2.8 m from their slots: the setpoint the action asks for
    # (action x position_range, formation_env/actions.py) points towards the slot.
    error = obs[..., 0:3].astype(np.float64)
    setpoint = policy.act(obs) * np.array([cfg.position_range[0], cfg.position_range[0], cfg.position_range[1]])
    cosine = (setpoint * error).sum(-1) / (np.linalg.norm(setpoint, axis=-1) * np.linalg.norm(error, axis=-1))
    assert np.all(np.linalg.norm(error, axis=-1) > 1.0) and np.all(cosine > 0.5), cosine
    for _ in range(30):  # 3 s of the 35 s episode
        actions = policy.act(obs)
        assert actions.shape == (2, cfg.num_agents, 3) and np.all(np.abs(actions) <= 1.0)
        out = core.step(actions)
        obs = out.obs
        assert np.isfinite(obs).all() and np.isfinite(out.reward).all()
    assert out.active.all()  # no quadrotor lost on the open stretch
