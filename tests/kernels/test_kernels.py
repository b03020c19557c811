"""The compiled kernels: every agent advanced as if alone, serial and threaded loops alike, records in and out."""

import numpy as np
import pytest

from formation_env import dynamics as D
from formation_env import kernels
from formation_env import simulate as S
from formation_env.kernels.records import RAW, Command, Vehicle, World

P = D.QuadParams()


def random_states(rng, n):
    """States near hover: tilts within a few tenths of a radian."""
    s = rng.normal(size=(n, 12))
    s[:, 6:8] *= 0.3
    return s


def test_large_batch_threaded_equals_serial():
    rng = np.random.default_rng(3)
    n = kernels.PARALLEL_THRESHOLD * 2
    s = random_states(rng, n)
    u = rng.normal(scale=0.05, size=(n, 4)) + [P.hover_thrust, 0, 0, 0]
    batch = S.step(s, u, P, dt=0.02, substeps=3)
    small = np.concatenate([S.step(s[i : i + 10], u[i : i + 10], P, dt=0.02, substeps=3) for i in range(0, n, 10)])
    assert np.array_equal(batch, small)


def test_advance_moves_only_the_live_agents_and_each_as_alone():
    rng = np.random.default_rng(7)
    n = 150  # three blocks, the last one partial
    s0 = random_states(rng, n)
    u = rng.normal(scale=0.05, size=(n, 4)) + [P.hover_thrust, 0, 0, 0]
    alive = rng.random(n) < 0.6
    s = s0.copy()
    world = World(1, np.zeros((1, 0, 3)), np.zeros((1, 0), bool), 0.0)
    vehicle = Vehicle(P.as_array(), np.zeros(12), np.ones(5))
    clear, low = kernels.advance(s, u, Command(RAW, np.ones(4), np.zeros(4)), alive, world, vehicle, 0.02, 5)
    assert np.array_equal(s[~alive], s0[~alive]) and np.all(np.isinf(low[~alive]))
    assert np.array_equal(s[alive], S.step(s0[alive], u[alive], P, dt=0.02, substeps=5))
    assert np.all(np.isfinite(low[alive])) and np.all(np.isinf(clear))  # no obstacles: no clearance


def test_assess_threaded_equals_serial_in_every_output():
    """The serial and threaded loops of the step after the physics write the same observations,
    rewards, events, end flags and episode bookkeeping, the time to goal included (the threaded
    loop once dropped it: numba removed its writes as dead), where formations hold their slots at
    the destination and one quadrotor has crashed."""
    import importlib

    from formation_env.core import FormationCore
    from formation_env.kernels.records import (
        ENV_ROWS,
        EVENT_ROWS,
        REAL_ROWS,
        AgentOutputs,
        Episode,
        Formation,
    )
    from formation_env.scenarios import make_config

    assess = importlib.import_module("formation_env.kernels.assess")  # the module, not the function
    b, n = 8, 3
    core = FormationCore(make_config("paper_open"), b)
    core.reset(seeds=list(range(b)))
    core.steps[:] = core._rules.goal_step
    core.state[:, :, :3] = core.slots()[0]
    core.state[1, 2, 2] = -1.0  # below the ground
    state = core.state.reshape(b * n, 12)
    args = (state, core.alive.reshape(-1).copy(), np.zeros((b * n, 3)), np.full(b * n, np.inf), state[:, 2].copy())
    formation = Formation(core._leader_table[core.steps], core._offsets_xy)
    results = []
    # The threads over environments, and over agents (the loop for few large environments).
    scratch = (np.empty((5, b)), np.empty((2, b * n), np.int64))
    for variant, extra in (
        (assess._assess_serial, ()),
        (assess._assess_threaded, ()),
        (assess._assess_by_agent_threaded, scratch),
    ):
        episode = Episode(*(np.array(a, copy=True) for a in core._episode))
        out = AgentOutputs(
            np.empty((b * n, core.layout.dim), np.float32),
            np.empty((REAL_ROWS, b * n)),
            np.empty((EVENT_ROWS, b * n), bool),
        )
        env_flags = np.empty((ENV_ROWS, b), bool)
        variant(
            *args, formation, core._world, core._sensor, core._rules, episode, core._nearest, out, env_flags, *extra
        )
        results.append((*episode, *out, env_flags))
    for serial, *threaded in zip(*results):
        assert all(np.array_equal(serial, t, equal_nan=True) for t in threaded)
    goal_time = results[1][5]
    assert np.isinf(goal_time[1]) and np.all(goal_time[[0, *range(2, b)]] == core._rules.goal_step * core.dt)


@pytest.mark.parametrize("scenario", ["forest", "cf_forest"])
def test_the_clearance_is_every_obstacle_at_every_substep(scenario):
    """The integrator's least surface clearance over an agent step, which tests only the obstacles
    that can hold it, against numpy over every obstacle at the end of every substep (the positions
    from one-substep calls), in a packed field of 60 cylinders, the quadrotors at up to 6 m/s."""
    from formation_env.core import FormationCore
    from formation_env.kernels.records import ROTOR_SPEED, Rotors, physics_rows
    from formation_env.scenarios import make_config

    b, substeps = 4, 5
    core = FormationCore(make_config(scenario, num_agents=8, formation="grid", start="slots"), b)
    core.reset(seeds=list(range(b)))
    rng = np.random.default_rng(1)
    obstacles = np.zeros((b, 60, 3))
    obstacles[..., 0] = rng.uniform(-2.0, 4.0, (b, 60))
    obstacles[..., 1] = rng.uniform(-3.0, 3.0, (b, 60))
    obstacles[..., 2] = rng.uniform(0.05, 0.4, (b, 60))
    mask = rng.random((b, 60)) < 0.9
    world = World(8, obstacles, mask, core.config.quad_radius)
    state0 = core.state.reshape(b * 8, 12).copy()
    state0[:, 3:5] = rng.uniform(-6.0, 6.0, (b * 8, 2))
    alive = rng.random(b * 8) < 0.9
    rl = core.rotor_level
    dt = core.config.sim_dt
    if rl is None:
        command = Command(RAW, np.ones(4), np.zeros(4))
        actions = np.tile([P.hover_thrust, 0.0, 0.0, 0.0], (b * 8, 1)) + rng.normal(scale=0.02, size=(b * 8, 4))

        def advance(state, speeds, steps):
            return kernels.advance(state, actions, command, alive, world, core._vehicle, dt, steps)
    else:
        command = Command(ROTOR_SPEED, np.ones(4), np.full(4, rl.hover_speed))
        actions = rng.normal(scale=30.0, size=(b * 8, 4))
        physics = physics_rows(core.config.quad.as_array(), rl.params, b * 8)

        def advance(state, speeds, steps):
            rotors = Rotors(rl.params, speeds, np.zeros((1, 1, 3)), physics, np.empty_like(speeds))
            return kernels.advance_rotors(state, rotors, actions, command, alive, world, core._vehicle, dt, steps)

    speeds0 = np.full((b * 8, 4), 0.0 if rl is None else rl.hover_speed)
    state, speeds = state0.copy(), speeds0.copy()
    clear, _ = advance(state, speeds, substeps)
    one, one_speeds, xy = state0.copy(), speeds0.copy(), []
    for _ in range(substeps):
        advance(one, one_speeds, 1)
        xy.append(one[:, :2].copy())
    assert np.array_equal(one, state)  # the same flight, one substep at a time
    pos = np.stack(xy)  # (substeps, n, 2)
    env = np.arange(b * 8) // 8
    dx = pos[:, :, None, 0] - obstacles[env][None, :, :, 0]
    dy = pos[:, :, None, 1] - obstacles[env][None, :, :, 1]
    d = np.sqrt(dx * dx + dy * dy) - obstacles[env][None, :, :, 2] - core.config.quad_radius
    want = np.where(mask[env][None], d, np.inf).min(axis=(0, 2))
    assert np.array_equal(clear[alive], want[alive]) and np.all(np.isinf(clear[~alive]))
    assert np.any(want[alive] < 0) and np.any(want[alive] > 0.2)  # inside and clear of cylinders
