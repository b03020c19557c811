"""The batched core behind the Gymnasium and SB3 entry points: same physics, SB3 semantics, checkers."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor, VecNormalize
from test_env_api import MODEL_SCENARIOS, MODEL_SETTINGS  # the shipped model's settings, from its JSON

import formation_env
from formation_env.config import ACTION_TYPES
from formation_env.core import FormationCore
from formation_env.kernels import PARALLEL_THRESHOLD
from formation_env.kernels import records as R
from formation_env.sb3 import make_vec_env
from formation_env.vector import FormationGymEnv, FormationVectorEnv

CONFIGS = [(s, a) for s in formation_env.scenario_names() for a in ACTION_TYPES]


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_env_i_of_a_batch_equals_a_single_env_over_a_whole_episode(action_type):
    cfg = formation_env.make_config("paper_obstacle", action_type=action_type)
    b = PARALLEL_THRESHOLD // cfg.num_agents + 7  # large enough for the threaded kernels
    core = FormationCore(cfg, b)
    seeds = [100 + i for i in range(b)]
    core.reset(seeds=seeds)
    rng = np.random.default_rng(0)
    # Gentle random actions so that most agents fly the whole episode.
    actions = np.clip(rng.normal(scale=0.3, size=(cfg.max_steps, b, cfg.num_agents, core.action_dim)), -1, 1)
    if action_type == "thrust_torque":
        actions *= 0.05
    checked = [0, b // 2, b - 1]
    singles = {i: formation_env.parallel_env("paper_obstacle", action_type=action_type) for i in checked}
    for i, env in singles.items():
        env.reset(seed=seeds[i])
    batch_obs = core.observe()
    for i, env in singles.items():
        assert np.array_equal(np.stack([env.core.observe()[0]]), batch_obs[i : i + 1])
    steps = 0
    for t in range(cfg.max_steps):
        r = core.step(actions[t])
        steps += 1
        for i, env in singles.items():
            if not env.agents:
                continue
            obs, rew, term, trunc, _ = env.step(
                {a: actions[t, i, k] for k, a in enumerate(env.possible_agents) if a in env.agents}
            )
            for a in obs:
                k = env.possible_agents.index(a)
                assert np.array_equal(obs[a], r.obs[i, k]), (t, i, a)
                assert rew[a] == r.reward[i, k] and term[a] == r.terminated[i, k]
            assert np.array_equal(env.core.state[0], core.state[i])
        if r.done.all():
            break
    # A whole episode: to the time limit, or until every agent of the checked envs has crashed.
    assert all(r.done[i] for i in checked) and not any(env.agents for env in singles.values())
    if action_type == "position":
        assert steps == cfg.max_steps and core.alive.sum() > 0.5 * core.alive.size


def test_step_bookkeeping_matches_a_numpy_recount():
    """The compiled step's bookkeeping (who flies, done, end flags, last errors, time to goal) equals
    the same quantities recounted here from the step's per-agent results."""
    cfg = formation_env.make_config("paper_open", episode_seconds=30.0)
    b = 24
    core = FormationCore(cfg, b)
    core.reset(seeds=list(range(b)))
    rng = np.random.default_rng(1)
    alive = core.alive.copy()
    flags = np.zeros(alive.shape, dtype=np.int64)
    goal = np.full(b, np.inf)
    goal_step = int(np.ceil((cfg.path.duration - 1e-9) / cfg.agent_dt))
    obs = core.observe()
    for t in range(1, cfg.max_steps + 1):
        # Half the envs fly to their slots (a setpoint at the slot error), half act at random.
        act = np.clip(rng.normal(scale=0.7, size=(b, cfg.num_agents, 3)), -1, 1)
        act[: b // 2] = np.clip(obs[: b // 2, :, 0:3] / np.array([2.0, 2.0, 1.0]), -1, 1)
        r = core.step(act)
        obs = r.obs
        assert np.array_equal(r.active, alive)
        step_flags = (
            r.obstacle_collision * R.FLAG_OBSTACLE
            | r.agent_collision * R.FLAG_AGENT
            | r.crashed * R.FLAG_CRASH
            | r.out_of_bounds * R.FLAG_OUT_OF_BOUNDS
        )
        assert np.array_equal(r.terminated, step_flags != 0) and not np.any(r.terminated & ~alive)
        flags |= step_flags
        alive &= ~r.terminated
        assert np.array_equal(core.alive, alive)
        assert np.array_equal(r.truncated, np.full(b, t >= cfg.max_steps))
        assert np.array_equal(r.done, r.truncated | ~alive.any(axis=1))
        err = np.where(alive, r.slot_error, np.nan)
        assert np.array_equal(core._last_err, err, equal_nan=True)
        rms = np.sqrt(np.nansum(err**2, axis=1) / np.maximum((~np.isnan(err)).sum(axis=1), 1))
        newly = (t >= goal_step) & np.isinf(goal) & alive.all(axis=1) & (rms < cfg.success_tolerance)
        goal[newly] = t * cfg.agent_dt
        assert np.array_equal(r.reward, r.real[2]) and np.array_equal(sum(r.terms.values()), r.reward)
        if r.done.all():
            break
    assert np.array_equal(core._flags, flags) and np.array_equal(core._goal_time, goal)
    assert np.isfinite(goal[: b // 2]).sum() >= 3 and (~alive[b // 2 :]).sum() >= 3  # both paths exercised


def test_masked_reset_in_place_keeps_the_other_rows():
    core = FormationCore(formation_env.make_config("paper_obstacle"), 4)
    core.reset(seeds=[0, 1, 2, 3])
    r = core.step(np.zeros((4, 3, 3)))
    before = r.obs.copy()
    mask = np.array([False, True, False, True])
    copied = core.reset(mask=mask, seeds=[7, 8])
    assert copied is not r.obs and np.array_equal(r.obs, before)  # the step's array untouched
    r = core.step(np.zeros((4, 3, 3)))
    before = r.obs.copy()
    same = core.reset(mask=mask, seeds=[7, 8], in_place=True)
    assert same is r.obs and np.array_equal(same[~mask], before[~mask])
    fresh = FormationCore(formation_env.make_config("paper_obstacle"), 4)
    assert np.array_equal(same[mask], fresh.reset(seeds=[0, 7, 0, 8])[mask])


@pytest.mark.parametrize("scenario,action_type", CONFIGS)
def test_gymnasium_and_sb3_check_env(scenario, action_type):
    gym_check_env(FormationGymEnv(scenario, action_type=action_type), skip_render_check=True)
    sb3_check_env(FormationGymEnv(scenario, action_type=action_type), warn=True)


@pytest.mark.parametrize("scenario", MODEL_SCENARIOS)
def test_gymnasium_and_sb3_check_env_with_the_shipped_model_settings(scenario):
    gym_check_env(FormationGymEnv(scenario, **MODEL_SETTINGS), skip_render_check=True)
    sb3_check_env(FormationGymEnv(scenario, **MODEL_SETTINGS), warn=True)


def test_gymnasium_make_and_make_vec():
    env = gymnasium.make("formation_env/Formation-v0", scenario="paper_open", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    assert obs.shape == (3 * 46,) and env.action_space.shape == (9,)
    obs, rew, term, trunc, info = env.step(env.action_space.sample())
    assert set(info["reward_terms"]) >= {"formation", "collision"} and env.render().ndim == 3
    envs = gymnasium.make_vec(
        "formation_env/Formation-v0", num_envs=5, vectorization_mode="vector_entry_point", scenario="paper_open"
    )
    assert isinstance(envs, FormationVectorEnv)
    obs, _ = envs.reset(seed=3)
    assert obs.shape == (5, 138)
    single = FormationGymEnv("paper_open")
    o1, _ = single.reset(seed=5)
    assert np.array_equal(o1, obs[2])  # env i is seeded seed + i


def test_gymnasium_vector_env_resets_in_the_same_step():
    envs = FormationVectorEnv(3, "paper_open", episode_seconds=1.0)
    obs0, _ = envs.reset(seed=0)
    for _t in range(10):
        obs, rew, term, trunc, info = envs.step(np.zeros((3, 9)))
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all() and info["formation_episode"]["length"].tolist() == [10.0] * 3
    assert not np.array_equal(info["final_obs"][0], obs[0])
    # The returned observation is the next episode's first (the slot error back at its start value).
    np.testing.assert_allclose(np.abs(obs[:, 0]).max(), np.abs(obs0[:, 0]).max(), rtol=0.2)
    with pytest.raises(ValueError, match="NaN or infinite"):
        envs.step(np.full((3, 9), np.nan))
    with pytest.raises(ValueError, match=r"shape \(3, 9\)"):
        envs.step(np.zeros((3, 8)))


def test_joint_env_terminates_when_any_quadrotor_is_lost():
    env = FormationGymEnv("paper_open", action_type="thrust_torque")
    env.reset(seed=0)
    a = np.zeros(12, dtype=np.float32)
    a[0] = -1.0  # quad_0 cuts its thrust
    for _ in range(100):
        obs, rew, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert term and not trunc and info["formation_episode"]["crashes"] == 1.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(a)


def hover_then_drop(venv, steps, drop_agent=0):
    """thrust_torque actions: everyone hovers (a = 0), one agent cuts its thrust."""
    a = np.zeros((venv.num_envs, 4), dtype=np.float32)
    a[drop_agent :: venv.agents_per_env, 0] = -1.0
    out = []
    for _ in range(steps):
        out.append(venv.step(a))
    return out


def test_sb3_absorb_mode_crashed_slot_waits_while_teammates_fly_on():
    venv = make_vec_env(2, "paper_open", action_type="thrust_torque", episode_seconds=2.0)
    venv.seed(0)
    venv.reset()
    hist = hover_then_drop(venv, 100)  # 2 s at 50 Hz: the episode's length
    crash_step = next(t for t, (_, _, d, _) in enumerate(hist) if d[0])
    obs, rew, dones, infos = hist[crash_step]
    assert dones.tolist() == [True, False, False, True, False, False]  # quad_0 of both envs
    assert infos[0]["TimeLimit.truncated"] is False and np.any(infos[0]["terminal_observation"] != 0)
    assert np.all(obs[0] == 0) and infos[0]["active"] is False
    for obs, rew, dones, infos in hist[crash_step + 1 : -1]:
        assert not dones.any()
        assert np.all(obs[0] == 0) and rew[0] == 0 and infos[0]["active"] is False
        assert np.any(obs[1] != 0) and infos[1] == {}
    obs, rew, dones, infos = hist[-1]  # the time limit
    assert dones.all()
    assert infos[0]["TimeLimit.truncated"] is False and np.all(infos[0]["terminal_observation"] == 0)
    assert infos[1]["TimeLimit.truncated"] is True and infos[2]["TimeLimit.truncated"] is True
    assert infos[1]["formation_episode"]["crashes"] == 1.0
    assert np.any(obs[0] != 0)  # all slots start afresh
    with pytest.raises(TypeError, match="read-only"):
        hist[crash_step + 1][3][1]["x"] = 1


def test_sb3_reset_mode_ends_the_environment_with_the_crash():
    venv = make_vec_env(1, "paper_open", dead_agent="reset", action_type="thrust_torque")
    venv.seed(0)
    first = venv.reset()
    hist = hover_then_drop(venv, 200)
    t = next(t for t, (_, _, d, _) in enumerate(hist) if d.any())
    obs, rew, dones, infos = hist[t]
    assert dones.all()
    assert [i["TimeLimit.truncated"] for i in infos] == [False, True, True]
    np.testing.assert_allclose(np.abs(obs).max(axis=1), np.abs(first).max(axis=1), rtol=0.3)


def test_sb3_seed_get_attr_env_method():
    venv = make_vec_env(3, "paper_obstacle")
    assert venv.num_envs == 9
    assert venv.seed(5)[:4] == [5, 5, 5, 6]
    obs = venv.reset()
    core = FormationCore(venv.config, 3)
    assert np.array_equal(core.reset(seeds=[5, 6, 7]).reshape(9, -1), obs)
    assert venv.get_attr("agent", [0, 1, 2, 3]) == ["quad_0", "quad_1", "quad_2", "quad_0"]
    assert venv.get_attr("env_index", [4])[0] == 1
    assert venv.env_method("episode_metrics", indices=[0])[0]["length"] == 0.0
    assert venv.env_is_wrapped(VecMonitor) == [False] * 9
    venv.step(np.zeros((9, 3)))
    assert venv.get_attr("active") == [True] * 9
    with pytest.raises(ValueError, match="NaN"):
        venv.step(np.full((9, 3), np.inf))
    with pytest.raises(ValueError, match="unknown dead_agent"):
        make_vec_env(1, dead_agent="zombie")


def test_vec_check_nan_is_silent_over_100k_random_steps():
    for action_type in ACTION_TYPES:
        venv = VecCheckNan(make_vec_env(16, "paper_obstacle", action_type=action_type), raise_exception=True)
        venv.seed(0)
        venv.reset()
        rng = np.random.default_rng(0)
        for _ in range(100_000 // venv.num_envs + 1):
            venv.step(rng.uniform(-1, 1, (venv.num_envs,) + venv.action_space.shape).astype(np.float32))


def test_ppo_and_sac_train_through_the_wrappers():
    venv = VecNormalize(VecMonitor(make_vec_env(4, "paper_obstacle")))
    venv.seed(0)
    ppo = PPO(
        "MlpPolicy",
        VecCheckNan(venv, raise_exception=True),
        n_steps=64,
        batch_size=256,
        n_epochs=2,
        seed=0,
        device="cpu",
    )
    ppo.learn(3000)
    assert ppo.num_timesteps >= 3000 and ppo._n_updates > 0
    sac_env = VecMonitor(make_vec_env(2, "paper_open"))
    sac = SAC("MlpPolicy", sac_env, learning_starts=200, batch_size=64, train_freq=4, seed=0, device="cpu")
    sac.learn(1500)
    assert sac.num_timesteps >= 1500 and sac.replay_buffer.size() * sac_env.num_envs >= 1500 and sac._n_updates > 0
    obs = sac_env.reset()
    act, _ = sac.predict(obs, deterministic=True)
    assert act.shape == (6, 3) and np.all(np.abs(act) <= 1)
