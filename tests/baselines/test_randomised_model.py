"""The policy trained under disturbance (``baselines/models/ppo_apf_residual_randomised.zip``,
docs/training.md): trained on ``train_traps_randomised``, it loads with its own settings and flies
the randomised Crazyflie in strong wind with realistic sensing without NaN, its corrections
within the residual's range."""

import os

import numpy as np

from baselines.reference_scores import RANDOMISED_MODEL, SHIPPED_MODEL
from baselines.sb3_policy import NOT_CARRIED, SB3Policy, load_meta
from formation_env import make_config
from formation_env.core import FormationCore

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MODEL = os.path.join(ROOT, RANDOMISED_MODEL)


def test_randomised_model_is_the_shipped_recipe_on_the_randomised_scenario():
    meta, shipped = load_meta(MODEL), load_meta(os.path.join(ROOT, SHIPPED_MODEL))
    assert meta["scenario"] == "train_traps_randomised" and meta["algo"] == "ppo"
    # The same action, observation and residual settings (the shipped model's JSON predates NOT_CARRIED).
    assert meta["env"] == {k: v for k, v in shipped["env"].items() if k not in NOT_CARRIED}
    assert meta["training_reward"] == shipped["training_reward"]
    assert meta["hyperparameters"] == shipped["hyperparameters"]


def test_randomised_model_flies_the_randomised_crazyflie_without_nan():
    cfg = make_config("cf_forest_randomised", **load_meta(MODEL)["env"])
    assert cfg.airframe == "crazyflie" and cfg.randomisation.active and cfg.sensing is not None
    policy = SB3Policy(MODEL, cfg)
    core = FormationCore(cfg, num_envs=2)
    obs = core.reset(seeds=[10_000, 10_001])
    for _ in range(30):  # 3 s of the 35 s episode
        actions = policy.act(obs)
        assert actions.shape == (2, cfg.num_agents, 3) and np.all(np.abs(actions) <= 1.0)
        out = core.step(actions)
        obs = out.obs
        assert np.isfinite(obs).all() and np.isfinite(out.reward).all()
