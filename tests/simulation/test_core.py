"""The batched core: env i of a batch is a single env to the bit, the compiled bookkeeping against a numpy recount, masked resets."""

import numpy as np
import pytest

import formation_env
from formation_env.actions import ACTION_TYPES
from formation_env.core import FormationCore
from formation_env.kernels import PARALLEL_THRESHOLD
from formation_env.kernels import records as R
from formation_env.scenarios.sensing import REALISTIC


@pytest.mark.parametrize("action_type", list(ACTION_TYPES))
def test_env_i_of_a_batch_equals_a_single_env_over_a_whole_episode(action_type):
    scenario = "cf_paper" if ACTION_TYPES[action_type].rotor_level else "paper_obstacle"
    cfg = formation_env.make_config(scenario, action_type=action_type)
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
    singles = {i: formation_env.parallel_env(scenario, action_type=action_type) for i in checked}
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
        assert np.array_equal(core.last_slot_error, err, equal_nan=True)
        rms = np.sqrt(np.nansum(err**2, axis=1) / np.maximum((~np.isnan(err)).sum(axis=1), 1))
        newly = (t >= goal_step) & np.isinf(goal) & alive.all(axis=1) & (rms < cfg.success_tolerance)
        goal[newly] = t * cfg.agent_dt
        assert np.array_equal(r.reward, r.real[2]) and np.array_equal(sum(r.terms.values()), r.reward)
        if r.done.all():
            break
    assert np.array_equal(core.end_flags, flags) and np.array_equal(core.goal_time, goal)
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


@pytest.mark.parametrize("scenario", ["paper_obstacle", "cf_forest_strong_wind"])
def test_a_reset_of_no_environment_changes_nothing(scenario):
    core = FormationCore(formation_env.make_config(scenario, sensing=REALISTIC), 3)
    core.reset(seeds=[0, 1, 2])
    r = core.step(np.zeros((3, 3, core.action_dim)))
    state, obs = core.state.copy(), r.obs.copy()
    for kwargs in ({}, {"seeds": [4, 5, 6]}, {"in_place": True}):
        out = core.reset(mask=np.zeros(3, dtype=bool), **kwargs)
        assert np.array_equal(out, obs) and np.array_equal(core.state, state)
        assert (out is r.obs) == bool(kwargs.get("in_place"))
    assert np.array_equal(core.step(np.zeros((3, 3, core.action_dim))).obs.shape, obs.shape)


def test_a_deep_copy_steps_on_its_own_arrays():
    """copy.deepcopy (as SuperSuit's vector env copies an env) gives a core whose compiled step
    updates the copy's own episode and reads the copy's own obstacles, as the original does."""
    import copy

    core = FormationCore(formation_env.make_config("forest"), 2)
    core.reset(seeds=[3, 4])
    twin = copy.deepcopy(core)
    twin.reset(seeds=[5, 6])  # a new layout, filled into the copy's obstacle arrays
    fresh = FormationCore(formation_env.make_config("forest"), 2)
    fresh.reset(seeds=[5, 6])
    rng = np.random.default_rng(0)
    for _ in range(60):
        a = rng.uniform(-1, 1, (2, core.num_agents, core.action_dim))
        r, r_fresh = twin.step(a), fresh.step(a)
        assert np.array_equal(r.real, r_fresh.real) and np.array_equal(twin.alive, fresh.alive)
        if r.done.any():
            break
    assert not twin.alive.all()  # random setpoints end some agents: the copy's alive was updated
    assert np.array_equal(twin.end_flags, fresh.end_flags)
