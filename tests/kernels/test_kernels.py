"""The compiled kernels: every agent advanced as if alone, serial and threaded loops alike, records in and out."""

import numpy as np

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
