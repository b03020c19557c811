"""The official checkers on the randomised Crazyflie scenario (PettingZoo, Gymnasium, SB3), and
the vehicle draws in every entry point's infos."""

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import formation_env
from formation_env.infos import RANDOMISATION_KEY
from formation_env.sb3 import make_vec_env
from formation_env.vector import FormationGymEnv, FormationVectorEnv

SCENARIO = "cf_forest_randomised"
SHORT = dict(episode_seconds=0.5)


@pytest.mark.parametrize("action_type", ["position", "rotor_speed"])
def test_parallel_api(action_type):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(formation_env.parallel_env(SCENARIO, action_type=action_type), num_cycles=200)


def test_gymnasium_and_sb3_check_env():
    gym_check_env(FormationGymEnv(SCENARIO), skip_render_check=True)
    sb3_check_env(FormationGymEnv(SCENARIO), warn=True)


def test_every_entry_point_reports_the_vehicle_draws():
    env = formation_env.parallel_env(SCENARIO, **SHORT)
    _, infos = env.reset(seed=3)
    drawn = infos["quad_0"][RANDOMISATION_KEY]
    assert set(drawn) == {"sensing", "vehicle", "wind"} and len(drawn["vehicle"]["mass"]) == 3
    assert all(info[RANDOMISATION_KEY] == drawn for info in infos.values())
    while env.agents:
        _, _, _, _, infos = env.step({a: np.zeros(3, dtype=np.float32) for a in env.agents})
    assert infos["quad_1"][RANDOMISATION_KEY]["vehicle"] == drawn["vehicle"]
    venv = FormationVectorEnv(2, SCENARIO, **SHORT)
    venv.reset(seed=[4, 5])
    expect = [venv.core.randomisation(e) for e in range(2)]
    for _ in range(5):
        _, _, _, _, infos = venv.step(np.zeros((2,) + venv.single_action_space.shape, dtype=np.float32))
    got = infos[RANDOMISATION_KEY]
    assert got["vehicle"]["mass"].shape == (2, 3) and got["wind"]["mean"].shape == (2, 3)
    for e in range(2):
        assert tuple(got["vehicle"]["mass_scale"][e]) == expect[e]["vehicle"]["mass_scale"]
        assert got["wind"]["w20"][e] == expect[e]["wind"]["w20"]
    sb3 = make_vec_env(1, SCENARIO, **SHORT)
    sb3.seed(7)
    sb3.reset()
    expect = sb3.core.randomisation(0)
    for _ in range(5):
        _, _, dones, infos = sb3.step(np.zeros((sb3.num_envs,) + sb3.action_space.shape, dtype=np.float32))
    assert dones.all() and all(info[RANDOMISATION_KEY] == expect for info in infos)
