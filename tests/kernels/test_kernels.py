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
