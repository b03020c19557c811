"""formation_env.sb3.MixedVecEnv: formations of several sizes as one SB3 VecEnv. Its slots are
its parts' side by side, bit for bit; every formation its own seed; one space or a clear error;
and SB3's PPO trains on it."""

import numpy as np
import pytest

from formation_env.sb3 import MixedVecEnv, make_mixed_vec_env, make_vec_env

SETTINGS = dict(num_neighbors=2, num_obstacles_observed=4)
PARTS = [("forest", 2), ("families_mix_n6", 1), ("forest_n12", 1)]


def _flight(venv, steps, seed):
    venv.seed(seed)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (steps, venv.num_envs, venv.action_space.shape[0])).astype(np.float32)
    out = [venv.reset()]
    for a in actions:
        obs, rew, done, _ = venv.step(a)
        out += [obs, rew, done]
    return out, actions


def test_the_slots_are_the_parts_side_by_side_to_the_bit():
    mixed = make_mixed_vec_env(PARTS, **SETTINGS)
    assert mixed.num_envs == 2 * 3 + 6 + 12
    got, actions = _flight(mixed, 40, seed=7)
    start = 0
    formations = 0
    for scenario, n in PARTS:
        alone = make_vec_env(n, scenario, **SETTINGS)
        alone.seed(7 + formations)  # the formations of the parts before it come first
        slots = slice(start, start + alone.num_envs)
        want = [alone.reset()]
        for a in actions:
            want += list(alone.step(a[slots])[:3])
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g[slots], w)
        start += alone.num_envs
        formations += n


def test_each_formation_gets_its_own_seed():
    mixed = make_mixed_vec_env(PARTS, **SETTINGS)
    seeds = mixed.seed(100)
    # Part 0: 2 formations of 3 (seeds 100, 101); part 1: one of 6 (102); part 2: one of 12 (103).
    assert seeds == [100] * 3 + [101] * 3 + [102] * 6 + [103] * 12


def test_attributes_reach_the_slots_of_every_part():
    mixed = make_mixed_vec_env(PARTS, **SETTINGS)
    assert mixed.get_attr("agent_index", [4, 6, 12, 23]) == [1, 0, 0, 11]
    assert [c.num_agents for c in mixed.get_attr("config", [0, 6, 12])] == [3, 6, 12]
    assert not any(mixed.get_attr("active"))  # before the first reset nobody flies
    mixed.seed(0)
    mixed.reset()
    assert mixed.get_attr("active") == [True] * mixed.num_envs
    assert len(mixed.env_method("episode_metrics", indices=[0, 6, 12])) == 3


def test_parts_with_different_spaces_are_refused_by_name():
    with pytest.raises(ValueError, match=r"part 1 \(6 agents\) has observation_space"):
        make_mixed_vec_env([("forest", 1), ("families_mix_n6", 1)], num_obstacles_observed=4)  # 2 and 5 neighbours
    with pytest.raises(ValueError, match=r"parts\[0\] must be a \(scenario, formations\) pair"):
        make_mixed_vec_env(["forest"])
    with pytest.raises(ValueError, match="formations must be a positive integer"):
        make_mixed_vec_env([("forest", 0)])
    with pytest.raises(ValueError, match="at least one part"):
        MixedVecEnv([])


def test_ppo_trains_on_mixed_agent_counts():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = VecNormalize(VecMonitor(make_mixed_vec_env(PARTS, **SETTINGS)))
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(2 * 16 * venv.num_envs)
    assert model.num_timesteps == 2 * 16 * venv.num_envs
    assert all(np.isfinite(p.detach().numpy()).all() for p in model.policy.parameters())
