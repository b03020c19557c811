"""The compiled draws of a reset (formation_env.kernels.draws) against numpy's own methods on
the same generators, and a reset's draws, environment by environment, against the same draws
made in numpy in the documented order; a copied core draws from its own generators."""

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from formation_env.core import FormationCore
from formation_env.dynamics import X, Y
from formation_env.kernels import draws
from formation_env.randomisation import VEHICLE_FACTORS, WIND_FACTORS, generator_table
from formation_env.rotorcore import scaled_wind
from formation_env.scenarios import make_config
from formation_env.scenarios.sensing import REALISTIC
from formation_env.sensing import QUANTITIES
from formation_env.wind import stationary_start

BIT_GENERATORS = (np.random.PCG64, np.random.Philox, np.random.MT19937, np.random.SFC64)


@pytest.mark.parametrize("bit_generator", BIT_GENERATORS, ids=lambda g: g.__name__)
def test_draws_are_numpys_own(bit_generator):
    """Normals (numpy's ziggurat, its tail included), uniforms and full-range integers: the same
    bits as the generator's methods, and each generator left where its methods leave it."""
    b = 16
    ours = [np.random.Generator(bit_generator(s)) for s in range(b)]
    ref = [np.random.Generator(bit_generator(s)) for s in range(b)]
    table, envs = generator_table(ours), np.arange(b)
    normals = np.empty((b, 50_000))
    draws.normals(table, envs, normals)
    expected = np.array([r.standard_normal(50_000) for r in ref])
    np.testing.assert_array_equal(normals, expected)
    assert (np.abs(expected) > 3.442619855899).sum() > 100  # the tail was drawn too
    low, span = np.array([-0.3, 0.0, 2.0]), np.array([0.6, 1.0, 0.5])
    uniforms = np.empty((b, 3))
    draws.uniforms(table, envs, low, span, uniforms)
    expected = np.array([[r.uniform(-0.3, 0.3), r.random(), r.uniform(2.0, 2.5)] for r in ref])
    np.testing.assert_array_equal(uniforms, expected)
    keys = np.zeros(b, dtype=np.uint64)
    draws.raw(table, envs, keys)
    np.testing.assert_array_equal(keys, [r.integers(0, 2**64, dtype=np.uint64) for r in ref])
    assert [r.random() for r in ours] == [r.random() for r in ref]


def test_draws_only_for_the_environments_given():
    ours = [np.random.default_rng(s) for s in range(4)]
    table = generator_table(ours)
    out = np.empty((2, 3))
    draws.normals(table, np.array([3, 1]), out)
    ref = [np.random.default_rng(s) for s in range(4)]
    np.testing.assert_array_equal(out, [ref[3].standard_normal(3), ref[1].standard_normal(3)])
    assert [r.random() for r in ours] == [
        np.random.default_rng(s).random() if s in (0, 2) else ref[s].random() for s in range(4)
    ]


def _reference_reset(cfg, seed):
    """What a reset of ``cfg`` draws from ``default_rng(seed)``, in numpy, in the documented order:
    the start perturbation, the layout, the wind's key, its level, its stationary start, the
    quadrotors' factors, the sensing's levels and key; returns the draws and the generator."""
    rng = np.random.default_rng(seed)
    n, r, s = cfg.num_agents, cfg.randomisation, cfg.sensing
    out = {"noise": rng.uniform(-cfg.start_noise, cfg.start_noise, size=(n, 2))}
    out["layout"] = cfg.obstacles(rng)
    out["wind_key"] = rng.integers(0, 2**64, dtype=np.uint64)
    out["wind_factors"] = np.array([rng.uniform(*getattr(r, f)) for f in WIND_FACTORS])
    wind = scaled_wind(cfg.wind, *out["wind_factors"])
    out["turbulence"] = stationary_start(wind, cfg.altitude, rng)
    out["vehicle_factors"] = np.array([rng.uniform(*getattr(r, f), size=n) for f in VEHICLE_FACTORS])
    out["levels"] = rng.uniform(*s.level_range, size=len(QUANTITIES))
    rng.integers(0, 2**64, dtype=np.uint64)  # the sensing's key
    return out, rng


def test_a_reset_draws_what_numpy_draws_in_order():
    """Every part of a reset with everything drawn (layout, wind level, vehicle factors, sensing
    levels), environment by environment, seeded and unseeded, in a batch and on a mask."""
    cfg = make_config("cf_forest_randomised", sensing=dataclasses.replace(REALISTIC, level_range=(0.5, 1.5)))
    assert all(
        getattr(cfg.randomisation, f)[0] < getattr(cfg.randomisation, f)[1] for f in WIND_FACTORS + VEHICLE_FACTORS
    )
    core = FormationCore(cfg, 5)
    seeds = [3, 1, 4, 1, 5]
    core.reset(seeds=seeds)
    rl = core.rotor_level
    for e, seed in enumerate(seeds):
        ref, rng = _reference_reset(cfg, seed)
        np.testing.assert_array_equal(core.state[e, :, X : Y + 1], core.start[:, :2] + ref["noise"])
        np.testing.assert_array_equal(core.obstacles[e, : len(ref["layout"])], ref["layout"])
        assert rl._key[e] == ref["wind_key"]
        np.testing.assert_array_equal(rl.wind_factors[:, e], ref["wind_factors"])
        np.testing.assert_array_equal(rl._state[e], ref["turbulence"])
        np.testing.assert_array_equal(rl.vehicle_factors[:, e], ref["vehicle_factors"])
        np.testing.assert_array_equal(core._sensing.scale[e], ref["levels"])
        assert core.rngs[e].bit_generator.state == rng.bit_generator.state  # nothing more drawn
    # an unseeded reset of some goes on from where each stream is
    after = [copy.deepcopy(r) for r in core.rngs]
    core.reset(mask=np.array([False, True, False, False, True]))
    for e in range(5):
        if e in (1, 4):
            rng = after[e]
            noise = rng.uniform(-cfg.start_noise, cfg.start_noise, (3, 2))
            np.testing.assert_array_equal(core.state[e, :, X : Y + 1], core.start[:, :2] + noise)
        else:
            assert core.rngs[e].bit_generator.state == after[e].bit_generator.state


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_core_draws_from_its_own_generators(how):
    cfg = make_config("cf_paper", sensing=REALISTIC)
    core = FormationCore(cfg, 3)
    core.reset(seeds=[7, 8, 9])
    twin = copy.deepcopy(core) if how == "deepcopy" else pickle.loads(pickle.dumps(core))
    before = [r.bit_generator.state for r in core.rngs]
    a = twin.reset()
    assert [r.bit_generator.state for r in core.rngs] == before  # the original's streams untouched
    np.testing.assert_array_equal(a, core.reset())
    np.testing.assert_array_equal(twin.state, core.state)


@pytest.mark.parametrize("bit_generator", BIT_GENERATORS, ids=lambda g: g.__name__)
def test_bounded_integers_are_numpys_own(bit_generator):
    """``rng.integers(low, high)`` over small ranges (32-bit outputs, half a 64-bit one kept for
    the next), between doubles and 64-bit draws: the same numbers and the same stream after."""
    ours = [np.random.Generator(bit_generator(s)) for s in range(8)]
    ref = [np.random.Generator(bit_generator(s)) for s in range(8)]
    table, envs = generator_table(ours), np.arange(8)
    for low, span in ((4, 4), (0, 0), (-3, 6), (0, 2**31 + 7), (10, 1)):
        got = np.zeros(8, dtype=np.int64)
        draws.integers(table, envs, low, span, got)
        np.testing.assert_array_equal(got, [r.integers(low, low + span + 1) for r in ref])
        u = np.empty((8, 1))
        draws.uniforms(table, envs, np.zeros(1), np.ones(1), u)
        np.testing.assert_array_equal(u[:, 0], [r.random() for r in ref])
    assert [r.integers(0, 5) for r in ours] == [r.integers(0, 5) for r in ref]


def test_a_generator_set_from_outside_is_the_one_drawn_from():
    """``core.rngs[e]`` replaced between resets: the next reset draws from the new generator (and
    the one it replaced may be gone)."""
    cfg = make_config("cf_forest_strong_wind", sensing=REALISTIC)
    core, twin = FormationCore(cfg, 2), FormationCore(cfg, 2)
    core.reset(seeds=[1, 2])
    twin.reset(seeds=[1, 5])
    core.rngs[1] = np.random.default_rng(5)
    twin.reset(mask=np.array([False, True]), seeds=[5])  # twin: the core's own path to that generator
    core.reset(mask=np.array([False, True]))
    np.testing.assert_array_equal(core.state[1], twin.state[1])
    np.testing.assert_array_equal(core.obstacles[1], twin.obstacles[1])
    assert core.rngs[1].bit_generator.state == twin.rngs[1].bit_generator.state
