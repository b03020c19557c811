"""The conventions other libraries rely on: the env's metrics under ``info["formation_episode"]``
(``info["episode"]`` left to Gymnasium's and SB3's wrappers), reset infos with the step's keys,
``step()`` on a finished episode, and the fixed agent set."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.wrappers import RecordEpisodeStatistics
from gymnasium.wrappers.vector import RecordEpisodeStatistics as VecRecordEpisodeStatistics
from pettingzoo.test import parallel_api_test, parallel_seed_test

import formation_env
from baselines import PDPolicy
from formation_env.core import METRICS
from formation_env.rewards import TERMS
from formation_env.vector import ENV_ID

STEP_KEYS = {
    "reward_terms",
    "slot_error",
    "clearance",
    "obstacle_collision",
    "agent_collision",
    "crashed",
    "out_of_bounds",
    "active",
}


# ------------------------------------------------------------------ reset infos
@pytest.mark.parametrize("agent_set", ["dynamic", "fixed"])
def test_reset_infos_have_the_step_keys_with_a_fresh_episodes_values(agent_set):
    env = formation_env.parallel_env("paper_obstacle", agent_set=agent_set)
    obs, infos = env.reset(seed=4)
    _, _, _, _, step_infos = env.step({a: np.zeros(3) for a in env.agents})
    for a in env.possible_agents:
        info = infos[a]
        assert set(info) == set(step_infos[a]) == STEP_KEYS
        assert info["reward_terms"] == dict.fromkeys(TERMS, 0.0)
        assert not any(info[k] for k in ("obstacle_collision", "agent_collision", "crashed", "out_of_bounds"))
        assert info["active"] is True
        # The start's measures: the slot error is the observed one (float32), and one step of
        # holding position moves the quadrotor by centimetres.
        assert info["slot_error"] == pytest.approx(float(np.linalg.norm(obs[a][:3])), abs=1e-5)
        assert info["slot_error"] == pytest.approx(step_infos[a]["slot_error"], abs=0.05)
        assert info["clearance"] == pytest.approx(step_infos[a]["clearance"], abs=0.05)
    assert infos["quad_0"] is not infos["quad_1"]  # not shared: clients may write to them


def test_reset_clearance_is_inf_with_nothing_to_clear_and_counts_obstacles():
    env = formation_env.parallel_env("paper_open", num_agents=1, formation="line")
    _, infos = env.reset(seed=0)
    assert infos["quad_0"]["clearance"] == np.inf
    env = formation_env.parallel_env("paper_open", num_agents=1, formation="line", obstacles=[(5.0, 0.0, 0.5)])
    _, infos = env.reset(seed=0)
    x, y = env.core.state[0, 0, :2]
    assert infos["quad_0"]["clearance"] == pytest.approx(np.hypot(5.0 - x, y) - 0.5 - env.config.quad_radius)


def test_gymnasium_reset_info_has_the_step_keys():
    env = gymnasium.make(ENV_ID, scenario="paper_obstacle")
    _, info = env.reset(seed=0)
    _, _, _, _, step_info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert set(info) == set(step_info) == {"reward_terms", "slot_error", "clearance"}
    assert info["reward_terms"] == dict.fromkeys(TERMS, 0.0)
    assert info["slot_error"].shape == info["clearance"].shape == (3,)
    np.testing.assert_allclose(info["slot_error"], step_info["slot_error"], atol=0.05)


# ----------------------------------------------------- metrics key and wrappers
def _short(**kw):
    return dict(scenario="paper_open", episode_seconds=1.0, **kw)  # 10 steps, truncated


def test_parallel_env_metrics_under_formation_episode_for_every_agent_in_the_last_step():
    env = formation_env.parallel_env(**_short())
    env.reset(seed=0)
    for k in range(10):
        _, _, _, trunc, infos = env.step({a: np.zeros(3) for a in env.agents})
        assert ("formation_episode" in infos["quad_0"]) == (k == 9)
        assert all("episode" not in i for i in infos.values())
    assert all(trunc.values()) and env.agents == []
    for a in env.possible_agents:
        assert set(infos[a]["formation_episode"]) == set(METRICS)
        assert infos[a]["formation_episode"]["length"] == 10.0


def test_record_episode_statistics_and_the_envs_metrics_side_by_side():
    env = RecordEpisodeStatistics(gymnasium.make(ENV_ID, **_short()))
    env.reset(seed=0)
    total = 0.0
    for _k in range(10):
        _, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        total += r
    assert trunc and not term
    assert info["episode"]["l"] == 10 and info["episode"]["r"] == pytest.approx(total)
    assert info["formation_episode"]["length"] == 10.0
    assert info["formation_episode"]["return"] == pytest.approx(total, rel=1e-6)  # both: the mean agent's return


def test_vector_record_episode_statistics_accepts_the_vector_env():
    envs = gymnasium.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", **_short())
    envs = VecRecordEpisodeStatistics(envs)
    envs.reset(seed=0)
    total = np.zeros(3)
    for _ in range(10):
        _, r, term, trunc, info = envs.step(np.zeros(envs.action_space.shape, np.float32))
        total += r
    assert trunc.all() and not term.any()
    assert info["_episode"].all() and info["episode"]["l"].tolist() == [10, 10, 10]
    np.testing.assert_allclose(info["episode"]["r"], total, rtol=1e-6)
    assert info["_formation_episode"].all() and info["formation_episode"]["length"].tolist() == [10.0] * 3


def test_sb3_monitor_and_vecmonitor_keep_the_envs_metrics():
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    env = Monitor(gymnasium.make(ENV_ID, **_short()))
    env.reset(seed=0)
    for _ in range(10):
        _, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert info["episode"]["l"] == 10 and set(info["episode"]) == {"r", "l", "t"}
    assert info["formation_episode"]["length"] == 10.0
    venv = VecMonitor(DummyVecEnv([lambda: gymnasium.make(ENV_ID, **_short())] * 2))
    venv.reset()
    for _ in range(10):
        _, _, dones, infos = venv.step(np.zeros((2,) + venv.action_space.shape, np.float32))
    assert dones.all()
    for info in infos:
        assert info["episode"]["l"] == 10 and info["formation_episode"]["length"] == 10.0


# ------------------------------------------------------------- fixed agent set
def test_unknown_agent_set_raises_naming_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown agent_set 'black_death'; valid: \['dynamic', 'fixed'\]"):
        formation_env.parallel_env(agent_set="black_death")


@pytest.mark.parametrize("scenario", ["paper_obstacle", "forest", "u_trap"])
def test_fixed_agent_set_passes_the_parallel_api_and_seed_tests(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(formation_env.parallel_env(scenario, agent_set="fixed"), num_cycles=400)
    parallel_seed_test(lambda: formation_env.parallel_env(scenario, agent_set="fixed"), num_cycles=200)


def test_fixed_agent_set_flies_the_same_episode_with_placeholders_for_the_ended_agents():
    # PD only into the paper's obstacles: quad_1 and quad_2 collide, the apex flies on.
    dyn = formation_env.parallel_env("paper_obstacle")
    fix = formation_env.parallel_env("paper_obstacle", agent_set="fixed")
    pol = PDPolicy(dyn)
    obs_d, _ = dyn.reset(seed=0)
    obs_f, _ = fix.reset(seed=0)
    ended: dict[str, int] = {}
    k = 0
    while dyn.agents:
        acts_f = pol(obs_f)
        for a in ended:
            acts_f[a] = np.full(3, np.nan)  # ignored, not even checked
        obs_d, rew_d, term_d, trunc_d, info_d = dyn.step(pol(obs_d))
        obs_f, rew_f, term_f, trunc_f, info_f = fix.step(acts_f)
        assert set(obs_f) == set(rew_f) == set(term_f) == set(trunc_f) == set(info_f) == set(fix.possible_agents)
        last = not dyn.agents
        for a in fix.possible_agents:
            if a in ended:  # a placeholder: terminated is reported with the whole episode's end
                assert not obs_f[a].any() and rew_f[a] == 0.0 and term_f[a] == last and not trunc_f[a]
                assert info_f[a]["active"] is False and set(info_f[a]) >= STEP_KEYS
                assert info_f[a]["reward_terms"] == dict.fromkeys(TERMS, 0.0)
            else:  # flying, or ending in this step: the dynamic env's values
                np.testing.assert_array_equal(obs_f[a], obs_d[a])
                assert rew_f[a] == rew_d[a] and trunc_f[a] == trunc_d[a]
                assert term_f[a] == (term_d[a] and last)
                assert info_f[a]["active"] is True and info_f[a]["slot_error"] == info_d[a]["slot_error"]
                if term_d[a]:
                    assert info_f[a]["obstacle_collision"]
                    ended[a] = k
        assert fix.agents == ([] if last else fix.possible_agents)
        k += 1
        assert k <= dyn.core.max_steps
    assert set(ended) == {"quad_1", "quad_2"}
    assert trunc_f["quad_0"] and term_f["quad_1"] and term_f["quad_2"] and k == dyn.core.max_steps
    for a in fix.possible_agents:  # every agent gets the metrics, the same as the dynamic env's
        assert info_f[a]["formation_episode"] == info_d["quad_0"]["formation_episode"]
    assert info_f["quad_0"]["formation_episode"]["agents_collided"] == 2.0
    np.testing.assert_array_equal(fix.state(), dyn.state())
    assert fix.step({}) == ({}, {}, {}, {}, {})


def test_fixed_agent_set_ends_when_every_agent_has_ended():
    env = formation_env.parallel_env("paper_open", action_type="thrust_torque", agent_set="fixed")
    env.reset(seed=0)
    for _k in range(200):  # zero thrust: every quadrotor hits the ground in the same step
        _, rew, term, trunc, infos = env.step({a: np.array([-1.0, 0, 0, 0]) for a in env.agents})
        if not env.agents:
            break
    assert all(term.values()) and not any(trunc.values()) and all(i["crashed"] for i in infos.values())
    assert all(i["formation_episode"]["crashes"] == 3.0 for i in infos.values())


def test_fixed_agent_set_still_requires_the_actions_of_flying_agents():
    env = formation_env.parallel_env(agent_set="fixed")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"no action for live agent\(s\) \['quad_2'\]"):
        env.step({"quad_0": np.zeros(3), "quad_1": np.zeros(3)})


# ------------------------------------------------------------------- FlatInfo
def test_flat_info_has_numbers_only_and_every_step_key_from_the_reset():
    from formation_env.wrappers import FlatInfo

    env = FlatInfo(formation_env.parallel_env(**_short(agent_set="fixed")))
    _, infos = env.reset(seed=0)
    keys = set(infos["quad_0"])
    assert {f"reward_terms/{t}" for t in TERMS} | {f"formation_episode/{m}" for m in METRICS} <= keys
    assert all(isinstance(v, (bool, float)) for i in infos.values() for v in i.values())
    assert all(v == 0.0 for k, v in infos["quad_0"].items() if k.startswith(("reward_terms/", "formation_episode/")))
    while env.agents:
        _, _, _, _, infos = env.step({a: np.zeros(3) for a in env.agents})
        for i in infos.values():
            assert set(i) <= keys and all(isinstance(v, (bool, float)) for v in i.values())
    assert infos["quad_0"]["formation_episode/length"] == 10.0
    assert env.agents == [] and env.possible_agents == ["quad_0", "quad_1", "quad_2"]
    with pytest.raises(TypeError, match="FlatInfo wraps a FormationParallelEnv"):
        FlatInfo(object())
