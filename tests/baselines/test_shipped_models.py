"""The shipped policies beside ``ppo_apf_residual`` (docs/training.md): the APF-free one
(``baselines/models/ppo_position.zip``), whose action is the ``position`` setpoint alone, and the
one trained under disturbance (``ppo_apf_residual_randomised.zip``, on ``train_traps_randomised``).
Each loads with its own settings and flies without NaN."""

import os

import numpy as np
import pytest

from baselines.reference_scores import RANDOMISED_MODEL, SHIPPED_MODEL
from baselines.sb3_policy import NOT_CARRIED, SB3Policy, load_meta
from formation_env import make_config
from formation_env.core import FormationCore

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MODEL = os.path.join(ROOT, "baselines", "models", "ppo_position.zip")


def fly_without_nan(policy, core, obs, steps=30):
    """``steps`` agent steps of ``policy`` (3 s of the 35 s episode): actions within [-1, 1],
    observations and rewards finite. Returns the last step's result."""
    for _ in range(steps):
        actions = policy.act(obs)
        assert actions.shape == (core.num_envs, core.num_agents, 3) and np.all(np.abs(actions) <= 1.0)
        out = core.step(actions)
        obs = out.obs
        assert np.isfinite(obs).all() and np.isfinite(out.reward).all()
    return out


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
    assert fly_without_nan(policy, core, obs).active.all()  # no quadrotor lost on the open stretch


def test_randomised_model_is_the_shipped_recipe_on_the_randomised_scenario_with_a_larger_correction_cost():
    meta, shipped = load_meta(os.path.join(ROOT, RANDOMISED_MODEL)), load_meta(os.path.join(ROOT, SHIPPED_MODEL))
    assert meta["scenario"] == "train_traps_randomised" and meta["algo"] == "ppo"

    # The same action, observation and residual settings as the recipe's run (25.8M transitions,
    # docs/training.md), which the randomised one took; the shipped model is its fourth fine-tune
    # (from the third's 7.4M, which started from the second's 12.6M; V formations, twelve
    # quadrotors and funnels beside the traps). Its base senses four obstacles, and it trains with
    # the wider clearance shield, the neighbour margin, the hold and the wider margin of its base's
    # search, which the randomised model does not (its clearance shield of 0.1 m is a run-time setting).
    def as_trained(m):
        return {k: v for k, v in m["env"].items() if k not in NOT_CARRIED and k not in m.get("run_time_settings", {})}

    fine_tune = {
        "residual_base_obstacles": 4,
        "residual_clearance": 0.15,
        "residual_neighbor_margin": 0.2,
        "residual_neighbor_horizon": 0.45,
        "residual_margin": 0.12,
    }
    assert shipped["init_from"]["timesteps"] == 7_371_000
    assert shipped["mix"] == [["v_forest", 8], ["forest_n12", 4], ["funnel", 4]]
    assert {k: shipped["env"][k] for k in fine_tune} == fine_tune == {k: shipped["config"][k] for k in fine_tune}
    # Every setting it flies it trained with but the geofence of its correction, set after training.
    assert set(shipped["run_time_settings"]) == {"residual_geofence"}
    assert "residual_geofence" not in shipped["config"]
    assert as_trained(meta) == {k: v for k, v in as_trained(shipped).items() if k not in fine_tune}
    # The fine-tune's learning rate, 1e-4, is a third of the recipe's.
    assert shipped["hyperparameters"]["learning_rate"] == 1e-4
    assert meta["hyperparameters"] == {**shipped["hyperparameters"], "learning_rate": 3e-4}
    # The one change of the recipe (docs/training.md): the effort weight 1.0 instead of 0.3.
    assert shipped["training_reward"] == {"effort": 0.3} and meta["training_reward"] == {"effort": 1.0}


def test_the_randomised_model_flies_the_clearance_shield_set_after_training():
    # Its clearance shield (0.1 m) was chosen on validation seeds after training
    # (docs/training.md): its env flies the value, its training config kept the one it trained with.
    meta = load_meta(os.path.join(ROOT, RANDOMISED_MODEL))
    later = meta["run_time_settings"]["residual_clearance"]
    assert meta["env"]["residual_clearance"] == later["value"] > later["trained_with"] == 0.0
    assert meta["config"].get("residual_clearance", 0.0) == later["trained_with"]  # its training config
    assert set(later) == {"value", "trained_with", "set_on", "why"} and "validation" in later["why"]


@pytest.mark.parametrize("model", [SHIPPED_MODEL, RANDOMISED_MODEL])
def test_the_shipped_models_carry_the_clearance_shield_to_every_evaluation(model):
    from baselines.evaluate import config_for

    shipped = os.path.join(ROOT, model)
    meta = load_meta(shipped)
    clearance = 0.15 if model == SHIPPED_MODEL else 0.1
    assert model != SHIPPED_MODEL or meta["config"]["residual_clearance"] == clearance  # trained with it
    assert config_for(shipped, "forest").residual_clearance == clearance
    assert config_for(shipped, "forest", residual_clearance=0.0).residual_clearance == 0.0
    assert config_for(shipped, "funnel").residual_base_obstacles == meta["env"].get("residual_base_obstacles")
    margin = meta["env"].get("residual_neighbor_margin", 0.0)
    assert (
        config_for(shipped, "forest_6").residual_neighbor_margin == margin == (0.2 if model == SHIPPED_MODEL else 0.0)
    )
    flown = config_for(shipped, "forest_packed")
    assert flown.residual_margin == (0.12 if model == SHIPPED_MODEL else None) and flown.apf.margin == 0.1
    assert config_for(shipped, "forest_packed", residual_margin=None).residual_margin is None
    horizon = meta["env"].get("residual_neighbor_horizon", 0.0)
    assert (
        config_for(shipped, "l_shapes").residual_neighbor_horizon
        == horizon
        == (0.45 if model == SHIPPED_MODEL else 0.0)
    )


def test_the_shipped_model_flies_its_geofence_and_stays_in_the_volume_round_an_l():
    """Validation seed 5084 of ``l_shapes``: an arm ends at the -y face, and without the geofence
    of its correction the shipped policy takes a quadrotor round it and out of the volume."""
    from baselines.evaluate import evaluate

    shipped = os.path.join(ROOT, SHIPPED_MODEL)
    later = load_meta(shipped)["run_time_settings"]["residual_geofence"]
    assert later["value"] == 0.3 and later["trained_with"] is None and "validation" in later["why"]
    flown = evaluate(shipped, "l_shapes", 1, seed=5084)["episodes"][0]
    unfenced = evaluate(shipped, "l_shapes", 1, seed=5084, residual_geofence=None)["episodes"][0]
    assert unfenced["crashes"] == 1 and unfenced["success"] == 0
    assert flown["crashes"] == 0 and flown["agents_collided"] == 0


def test_randomised_model_flies_the_randomised_crazyflie_without_nan():
    path = os.path.join(ROOT, RANDOMISED_MODEL)
    cfg = make_config("cf_forest_randomised", **load_meta(path)["env"])
    assert cfg.airframe == "crazyflie" and cfg.randomisation.active and cfg.sensing is not None
    core = FormationCore(cfg, num_envs=2)
    fly_without_nan(SB3Policy(path, cfg), core, core.reset(seeds=[10_000, 10_001]))
