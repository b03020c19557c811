"""Property-based tests of the boundary (hypothesis): configs drawn from the whole config space,
actions of every dtype and shape, reset seeds. Each draw gives either a working environment
(finite observations inside the observation space, finite rewards) or the documented error
(formation_env.ConfigError, ActionError, SeedError) whose message names the input.

Profiles (tests/conftest.py): "ci" by default; ``HYPOTHESIS_PROFILE=thorough`` for many more
examples (docs/reliability.md).
"""

import dataclasses
import re

import numpy as np
import pytest
from hypothesis import event, given, note
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import formation_env
import formation_env.airframes
import formation_env.randomisation
import formation_env.wind
from formation_env import ActionError, ActionTypeError, ConfigError, SeedError, SeedTypeError
from formation_env.config import FormationConfig
from formation_env.core import FormationCore
from formation_env.sb3 import make_vec_env
from formation_env.vector import FormationGymEnv, FormationVectorEnv

FIELDS = [f.name for f in dataclasses.fields(FormationConfig)]
BASES = ("paper_open", "paper_obstacle", "forest", "circle", "waypoints", "train_traps")
JUNK = st.sampled_from([None, True, False, "1", "", [], (), {}, 1j, np.bool_(True), object()])


def number(lo: float, hi: float) -> st.SearchStrategy:
    """Mostly plausible numbers in [lo, hi] (Python and numpy), sometimes anything at all."""
    plausible = st.floats(lo, hi)
    return st.one_of(
        plausible,
        plausible,
        plausible.map(np.float64),
        plausible.map(np.float32),
        st.integers(int(np.ceil(lo)), int(np.floor(hi))) if np.floor(hi) >= np.ceil(lo) else plausible,
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(10**12), 10**12),
        JUNK,
    )


def count(lo: int, hi: int) -> st.SearchStrategy:
    return st.one_of(
        st.integers(lo, hi), st.integers(lo, hi).map(np.int64), st.integers(-3, 10**5), st.floats(lo, hi), JUNK
    )


def pair(lo: float, hi: float) -> st.SearchStrategy:
    return st.one_of(st.tuples(number(lo, hi), number(lo, hi)), st.lists(number(lo, hi), max_size=3), JUNK)


def rows(width: int, lo: float, hi: float) -> st.SearchStrategy:
    row = st.one_of(
        st.lists(st.floats(lo, hi), min_size=width, max_size=width),
        st.lists(number(lo, hi), min_size=width - 1, max_size=width + 1),
    )
    return st.one_of(st.lists(row, max_size=5), JUNK)


def nested(cls, lo: float, hi: float) -> st.SearchStrategy:
    names = [f.name for f in dataclasses.fields(cls)]
    return st.one_of(
        st.dictionaries(st.sampled_from(names), number(lo, hi), max_size=3),
        st.dictionaries(st.sampled_from(names + ["bogus"]), number(lo, hi), max_size=2),
        JUNK,
    )


def _bounds() -> st.SearchStrategy:
    side = st.one_of(st.tuples(st.floats(-30, 0), st.floats(0.5, 30)), pair(-30, 30))
    return st.one_of(st.fixed_dictionaries({}, optional={"x": side, "y": side, "z": side}), st.none(), JUNK)


RANGES = [f.name for f in dataclasses.fields(formation_env.randomisation.VehicleRandomisation)]
VALUES = {
    "num_agents": count(1, 8),
    "formation": st.one_of(
        st.sampled_from(["triangle", "line", "column", "v", "diamond", "circle", "grid", "rings", "star"]),
        rows(2, -4, 4),
    ),
    "formation_spacing": number(0.2, 3.0),
    "altitude": number(0.2, 3.8),
    "leader_path": st.one_of(st.sampled_from(["line", "circle", "zigzag", "spiral"]), rows(2, -5, 15)),
    "leader_speed": st.one_of(st.none(), number(0.05, 3.0)),
    "start": st.one_of(st.sampled_from(["line", "slots", "grid", "rings", "behind"]), rows(2, -6, 6)),
    "start_offset": number(0.0, 3.0),
    "start_noise": number(0.0, 0.6),
    "obstacles": rows(3, -6, 14),
    "max_obstacles": st.one_of(st.none(), count(0, 20)),
    "quad_radius": number(0.02, 0.6),
    "sensing_radius": number(0.2, 12.0),
    "num_neighbors": st.one_of(st.none(), count(0, 7)),
    "num_obstacles_observed": count(0, 8),
    "action_type": st.sampled_from(["position", "thrust_torque", "apf_residual", "velocity", 3]),
    "position_range": pair(0.1, 3.0),
    "residual_range": pair(0.1, 2.0),
    "residual_safety": st.one_of(st.booleans(), JUNK),
    "residual_clearance": number(0.0, 0.5),
    "residual_neighbor_margin": number(0.0, 0.5),
    "residual_neighbor_horizon": number(0.0, 2.0),
    "residual_base": st.sampled_from(["apf", "apf_los", "los", None]),
    "residual_gate": st.sampled_from(["search", "diverted", "always"]),
    "residual_base_obstacles": st.one_of(st.none(), count(-1, 9), JUNK),
    "residual_margin": st.one_of(st.none(), number(0.0, 0.5), JUNK),
    "residual_geofence": st.one_of(st.none(), number(0.0, 8.0), JUNK),
    "sim_dt": st.one_of(st.sampled_from([0.005, 0.01, 0.02, 0.025, 0.05, 0.1]), number(0.001, 0.3)),
    "control_dt": st.one_of(st.none(), st.sampled_from([0.005, 0.01, 0.02]), number(0.001, 0.3)),
    "ctrl_dt": st.one_of(st.none(), st.sampled_from([0.02, 0.04, 0.05, 0.1, 0.2]), number(0.001, 1.0)),
    "episode_seconds": st.one_of(number(0.05, 40.0), st.sampled_from([1e5, 1e6, 1e7])),
    "success_tolerance": number(0.01, 1.0),
    "slot_assignment": st.sampled_from(["fixed", "hungarian", "auction", None]),
    "slot_reassign_every": count(0, 3),
    "bounds": _bounds(),
    "reward": nested(formation_env.config.RewardWeights, 0.0, 20.0),
    "quad": nested(formation_env.dynamics.QuadParams, 1e-4, 5.0),
    "gains": nested(formation_env.control.Gains, 0.0, 50.0),
    "limits": nested(formation_env.control.Limits, 0.05, 5.0),
    "apf": nested(formation_env.apf.APFParams, 0.0, 20.0),
    "sensing": nested(formation_env.sensing.SensingNoise, 0.0, 5.0),
    "airframe": st.sampled_from(["paper", "crazyflie", "crazyflie", "tello", 3]),
    "rotors": nested(formation_env.airframes.RotorParams, 1e-3, 5.0),
    "wind": nested(formation_env.wind.WindParams, 0.0, 20.0),
    "randomisation": st.one_of(
        st.dictionaries(st.sampled_from(RANGES), pair(0.0, 3.0), max_size=3),
        st.dictionaries(st.sampled_from(RANGES + ["bogus"]), pair(0.0, 3.0), max_size=2),
        JUNK,
    ),
}
assert set(VALUES) == set(FIELDS) - {"scenario"}  # the whole config space


@st.composite
def overrides(draw):
    keys = draw(st.lists(st.sampled_from(sorted(VALUES)), min_size=1, max_size=4, unique=True))
    return draw(st.sampled_from(BASES)), {k: draw(VALUES[k]) for k in keys}


def names_a_field(message: str, keys) -> bool:
    return any(k in message for k in keys) or any(re.search(rf"\b{f}\b", message) for f in FIELDS)


def check_flight(cfg: FormationConfig, seed: int, steps: int = 3) -> None:
    """A working env: finite observations inside the space and finite rewards over a few steps."""
    core = FormationCore(cfg, 2)
    low, high = core.layout.bounds()
    rng = np.random.default_rng(seed)
    obs = core.reset(seeds=[seed, seed + 1])
    for _ in range(min(steps, cfg.max_steps)):
        assert np.all(np.isfinite(obs)) and np.all(obs >= low) and np.all(obs <= high)
        r = core.step(rng.uniform(-1.5, 1.5, (2, cfg.num_agents, core.action_dim)))
        assert np.all(np.isfinite(r.reward)) and all(np.all(np.isfinite(t)) for t in r.terms.values())
        obs = r.obs
    assert np.all(np.isfinite(obs)) and np.all(obs >= low) and np.all(obs <= high)
    assert np.all(np.isfinite(core.state))


@given(overrides(), st.integers(0, 2**32))
def test_any_config_flies_or_raises_a_config_error_naming_the_field(drawn, seed):
    base, kw = drawn
    note(f"make_config({base!r}, **{kw!r})")
    try:
        cfg = formation_env.make_config(base, **kw)
        check_flight(cfg, seed)
        event("flew")
    except ConfigError as e:  # at construction, or a generated layout refused at reset
        event(type(e).__name__)
        assert names_a_field(str(e), kw) or "obstacle generator of scenario" in str(e), str(e)


DTYPES = [
    np.int8,
    np.int16,
    np.int64,
    np.uint8,
    np.uint32,
    np.float16,
    np.float32,
    np.float64,
    np.complex64,
    np.complex128,
    np.bool_,
    np.dtype("U3"),
    np.dtype(object),
]


@st.composite
def action_arrays(draw, shape):
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    shp = draw(st.one_of(st.just(shape), hnp.array_shapes(min_dims=0, max_dims=4, max_side=4)))
    if dtype.kind == "O":
        return np.full(shp, 0.5, dtype=object)
    return draw(hnp.arrays(dtype, shp))


_CORE = FormationCore(formation_env.make_config("paper_obstacle", action_type="apf_residual"), 2)


@given(action_arrays((2, 3, 3)))
def test_actions_of_every_dtype_and_shape_fly_or_raise_an_action_error(actions):
    core = _CORE
    core.reset(seeds=[0, 1])
    before = core.state.copy()
    real = actions.dtype.kind in "iuf"
    ok = real and actions.shape == (2, 3, 3) and np.all(np.isfinite(actions.astype(np.float64)))
    if ok:
        r = core.step(actions)
        assert np.all(np.isfinite(r.obs)) and np.all(np.isfinite(r.reward))
        return
    with pytest.raises(ActionError) as info:
        core.step(actions)
    assert isinstance(info.value, ActionTypeError) == (not real)
    if real and actions.shape == (2, 3, 3):  # a NaN or inf: named by environment and agent
        e, i = info.value.env_index, info.value.agent
        assert f"quad_{i} in environment {e}" in str(info.value) and not np.all(np.isfinite(actions[e, i]))
    assert np.array_equal(core.state, before)


_PZ = formation_env.parallel_env("paper_obstacle")


@given(st.lists(action_arrays((3,)), min_size=3, max_size=3))
def test_parallel_env_actions_fly_or_raise_an_action_error_naming_the_agent(per_agent):
    env = _PZ
    env.reset(seed=0)
    actions = dict(zip(env.agents, per_agent))
    # Types and shapes are checked for every agent first, then values: the first bad one is named.
    typed = [a.dtype.kind in "iuf" and a.shape == (3,) for a in per_agent]
    good = [t and bool(np.all(np.isfinite(a.astype(np.float64)))) for t, a in zip(typed, per_agent)]
    if all(good):
        obs, rew, *_ = env.step(actions)
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
        assert all(np.isfinite(r) for r in rew.values())
        return
    first = typed.index(False) if not all(typed) else good.index(False)
    with pytest.raises(ActionError, match=f"action for quad_{first}"):
        env.step(actions)


SEEDS = st.one_of(
    st.none(),
    st.integers(-(2**70), 2**70),
    st.integers(0, 2**63 - 1).map(np.int64),
    st.integers(0, 255).map(np.uint8),
    st.floats(),
    st.booleans(),
    st.text(max_size=3),
)
_GYM, _VEC, _SB3 = FormationGymEnv("paper_open"), FormationVectorEnv(2, "paper_open"), make_vec_env(2, "paper_open")


@given(SEEDS)
def test_seeds_are_taken_or_refused_alike_by_every_entry_point(seed):
    integer = isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
    valid = seed is None or (integer and seed >= 0)
    resets = {
        "parallel": lambda: np.concatenate(list(_PZ.reset(seed=seed)[0].values())),
        "gymnasium": lambda: _GYM.reset(seed=seed)[0],
        "vector": lambda: _VEC.reset(seed=seed)[0][0],
        "sb3": lambda: (_SB3.seed(seed), _SB3.reset())[1][:3].reshape(-1),
        "core": lambda: FormationCore(_GYM.config, 1).reset(seeds=[seed])[0].reshape(-1),
    }
    if not valid:
        for name, reset in resets.items():
            with pytest.raises(SeedError, match="must be None or a non-negative integer") as info:
                reset()
            assert isinstance(info.value, SeedTypeError) == (not integer), name
        return
    first = {name: reset() for name, reset in resets.items()}
    for name, obs in first.items():
        assert np.all(np.isfinite(obs)), name
    if seed is not None:  # one seed, one start, whatever the entry point
        for obs in first.values():
            assert np.array_equal(obs, first["gymnasium"])
