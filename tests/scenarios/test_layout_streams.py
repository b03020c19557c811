"""The faster layout generators and layout check against the plain code they replace: the same
random numbers drawn in the same order, the same layouts and the same verdicts, bit for bit.

The generators' references below are the straightforward versions (one candidate drawn and
tested at a time with scalar ``Generator.uniform`` and ``np.hypot``), kept here as they were
before the generators drew and tested candidates in batches; the layout check's is its own
check (``validation.check_layout``, one check after another), which names what fails.
"""

import numpy as np
import pytest

import formation_env
from formation_env import validation as V
from formation_env.core import FormationCore
from formation_env.kernels.layouts import layout_clear, place_cylinders
from formation_env.randomisation import generator_table
from formation_env.scenarios import get_scenario
from formation_env.scenarios.families import generators
from formation_env.scenarios.suite import Mixture, ObstacleField, _uniform, _uniform_is_affine
from formation_env.validation import ConfigError


def reference_field(f: ObstacleField, rng: np.random.Generator) -> np.ndarray:
    x0, x1, y0, y1 = f.region
    n = int(rng.integers(f.count[0], f.count[1] + 1))
    pts = np.asarray(f.clear_points, dtype=np.float64).reshape(-1, 2)
    out: list[tuple[float, float, float]] = []
    for _ in range(f.tries):
        if len(out) == n:
            break
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        r = rng.uniform(*f.radius)
        if len(pts) and np.min(np.hypot(pts[:, 0] - x, pts[:, 1] - y)) < r + f.keep_clear:
            continue
        if any(np.hypot(ox - x, oy - y) < r + orad + f.gap for ox, oy, orad in out):
            continue
        out.append((x, y, r))
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def reference_mixture(m: Mixture, rng: np.random.Generator, draw) -> np.ndarray:
    if m.weights is None:
        pick = m.layouts[int(rng.integers(len(m.layouts)))]
    else:
        w = np.asarray(m.weights, dtype=np.float64)
        pick = m.layouts[int(rng.choice(len(m.layouts), p=w / w.sum()))]
    if not callable(pick):
        return np.asarray(pick, dtype=np.float64).reshape(-1, 3)
    return draw(pick, rng)


def _fields() -> dict[str, ObstacleField]:
    out = {s: get_scenario(s)["obstacles"] for s in ("forest", "forest_dense", "forest_6", "v_forest", "forest_n24")}
    out["swarm_64_forest"] = get_scenario("swarm_64_forest")["obstacles"]  # 128 clear points: tested as arrays
    out.update({k: g for k, g in generators().items() if isinstance(g, ObstacleField)})
    out["no clear points"] = ObstacleField(count=(5, 9), radius=(0.2, 0.4), gap=0.5)
    out["too few tries"] = ObstacleField(count=(10, 30), tries=40, keep_clear=2, gap=1)  # ints; often short
    out["none"] = ObstacleField(count=(0, 2))
    return out


def _same_stream(a: np.random.Generator, b: np.random.Generator) -> bool:
    return a.bit_generator.state == b.bit_generator.state and a.random() == b.random()


@pytest.mark.parametrize("name", list(_fields()))
def test_obstacle_field_draws_the_plain_loops_numbers_and_layouts(name):
    f = _fields()[name]
    seeds = range(150) if name.startswith("swarm") else range(1000)
    lengths = set()
    for s in seeds:
        a, b = np.random.default_rng(s), np.random.default_rng(s)
        b.integers(7)  # a generator with a buffered 32-bit half (as after other draws of a reset)
        a.integers(7)
        got, want = f(a), reference_field(f, b)
        assert got.dtype == want.dtype and got.shape == want.shape and got.tobytes() == want.tobytes(), s
        assert _same_stream(a, b), s
        lengths.add(len(got))
    assert len(lengths) > 1 or name == "none"


@pytest.mark.parametrize("name", list(_fields()))
def test_obstacle_fields_drawn_together_are_the_fields_drawn_one_by_one(name):
    """``ObstacleField.draw_many`` (compiled, every environment's generator at once) against the
    generator called on each: the same layouts and the same streams after, for a batch that
    starts with a buffered 32-bit half in some of the generators."""
    f = _fields()[name]
    seeds = range(100) if name.startswith("swarm") else range(600)
    ours, ref = [np.random.default_rng(s) for s in seeds], [np.random.default_rng(s) for s in seeds]
    for k in range(0, len(seeds), 3):
        ours[k].integers(7)
        ref[k].integers(7)
    envs = np.arange(len(seeds))[::-1].copy()  # in another order than the table's
    layouts, counts = f.draw_many(generator_table(ours), envs)
    assert layouts.shape == (len(seeds), f.max_count, 3)
    for k, e in enumerate(envs):
        want = f(ref[e])
        assert counts[k] == len(want) and layouts[k, : counts[k]].tobytes() == want.tobytes(), e
        assert not layouts[k, counts[k] :].any()
    assert all(_same_stream(a, b) for a, b in zip(ours, ref))


@pytest.mark.parametrize("name", ["train_mix", "train_traps", "train_woods", "forests", "families_mix"])
def test_mixtures_draw_the_plain_mixtures_numbers_and_layouts(name):
    m = get_scenario(name)["obstacles"]

    def draw(gen, rng):
        return reference_field(gen, rng) if isinstance(gen, ObstacleField) else gen(rng)

    for s in range(300):
        a, b = np.random.default_rng(s), np.random.default_rng(s)
        got, want = m(a), reference_mixture(m, b, draw)
        assert got.shape == want.shape and got.tobytes() == want.tobytes(), s
        assert _same_stream(a, b), s
    static = m(np.random.default_rng(0))
    static[:] = 0.0  # a copy: the next draw of the same static layout is unchanged
    assert m(np.random.default_rng(0)).tobytes() == reference_mixture(m, np.random.default_rng(0), draw).tobytes()


def test_core_resets_lay_out_the_plain_generators_layouts():
    """Through FormationCore.reset: each environment's start noise, then its layout, from its own generator."""
    cfg = formation_env.make_config("forest")
    core = FormationCore(cfg, 16)
    seeds = list(range(100, 116))
    core.reset(seeds=seeds)
    for e, s in enumerate(seeds):
        rng = np.random.default_rng(s)
        rng.uniform(-cfg.start_noise, cfg.start_noise, size=(cfg.num_agents, 2))
        want = reference_field(cfg.obstacles, rng)
        assert core.obstacles[e][core.obstacle_mask[e]].tobytes() == want.tobytes()


def test_uniform_draws_are_generator_uniform():
    # The platform check itself, then the draws of the fields' bounds against Generator.uniform.
    assert isinstance(_uniform_is_affine(), bool)
    low = np.tile([2.5, -3.0, 0.2, -1e3, 7.0, 0.0], 50)
    high = np.tile([9.5, 3.0, 0.45, 1e3, 7.0, 1e-300], 50)
    for s in range(20):
        assert _uniform(np.random.default_rng(s), low, high).tobytes() == (
            np.random.default_rng(s).uniform(low, high).tobytes()
        )


def test_the_compiled_test_decides_as_numpy_hypot():
    """A candidate at (dx, dy) from a clear point is kept when ``np.hypot(dx, dy) < r + keep`` is
    false: limits right at the distance, an ulp either side, and anywhere; and so against a
    cylinder kept before it (limit ``r + r' + gap``)."""
    rng = np.random.default_rng(5)
    dx, dy = rng.normal(0, 3, 5000), rng.normal(0, 3, 5000)
    dx[:50], dy[:50] = 0.0, 0.0
    h = np.hypot(dx, dy)
    limits = np.concatenate([h, np.nextafter(h, np.inf), np.nextafter(h, -np.inf), rng.uniform(0, 10, 5000)])
    dx, dy = np.tile(dx, 4), np.tile(dy, 4)
    r = 0.25
    far = np.array([1e9])
    for a, b, limit in zip(dx.tolist(), dy.tolist(), limits.tolist()):
        keep = limit - r  # the kernel compares with r + keep, as numpy below
        cand = np.array([[a, b, r]])
        out, kx, ky, kr = np.empty((1, 3)), np.empty(1), np.empty(1), np.empty(1)
        kept = place_cylinders(cand, np.zeros(1), np.zeros(1), 1e12, keep, 0.0, 0.0, out, kx, ky, kr, 0)
        assert kept == (0 if np.hypot(0.0 - a, 0.0 - b) < r + keep else 1), (a, b, limit)
        # the same against a cylinder kept before it, its radius r' = keep, gap 0
        kx[0], ky[0], kr[0] = 0.0, 0.0, keep
        out, kx2, ky2, kr2 = np.empty((2, 3)), np.append(kx, 0.0), np.append(ky, 0.0), np.append(kr, 0.0)
        kept = place_cylinders(cand, far, far, 1.0, 0.0, 0.0, 1e12, out, kx2, ky2, kr2, 1)
        assert kept == (1 if np.hypot(0.0 - a, 0.0 - b) < r + keep + 0.0 else 2), (a, b, limit)


def _verdict(fn, *args):
    try:
        return fn(*args).tobytes()
    except ConfigError as e:
        return (type(e), str(e))


def test_the_compiled_layout_check_gives_the_plain_checks_verdicts():
    cfg = formation_env.make_config("forest")
    gen = cfg.obstacles
    starts0 = cfg.start_positions()[:, :2]
    dest = cfg.path.position(cfg.path.duration) + cfg.offsets()[:, :2]
    rng = np.random.default_rng(11)
    cases = []
    for _ in range(300):
        obs = gen(rng)
        starts = starts0 + rng.uniform(-0.5, 0.5, size=starts0.shape)
        cases.append((obs, starts, dest))
        moved = obs.copy()
        if len(moved):
            moved[0, :2] = starts[rng.integers(len(starts))] + rng.uniform(-0.6, 0.6, 2)  # at or near a start
        cases.append((moved, starts, dest))
        near = obs.copy()
        if len(near):
            near[-1, :2] = dest[rng.integers(len(dest))] + rng.uniform(-0.8, 0.8, 2)
        cases.append((near, starts, None))
        cases.append((near, starts, dest))
    bad = [
        np.array([[5.0, 0.0, np.nan]]),
        np.array([[5.0, 0.0, 0.0]]),
        np.array([[5.0, 0.0, -0.2], [6.0, 1.0, 0.3]]),
        np.array([[5.0, 0.0, 0.3]] * 9),
        np.array([[5.0, 0.0, 2e6]]),
        np.array([[5.0, 0.0]]),
        np.zeros((0, 3)),
        np.array([[5, 0, 1]]),  # integers: checked one by one, converted
        np.array([[5.0, 0.0, 0.3]], dtype=np.float32),
        [(5.0, 0.0, 0.3)],
        "wall",
    ]
    cases += [(b, starts0, dest) for b in bad]
    verdicts = set()
    for obs, starts, d in cases:
        args = (obs, 8, starts, d, cfg.quad_radius, "scenario 'forest' (environment 0, seed 1)")
        refused = isinstance(_verdict(V.check_layout, *args), tuple)
        # What is not a float64 array goes to the plain checks (which convert what they pass).
        as_is = isinstance(obs, np.ndarray) and obs.dtype == np.float64
        assert layout_clear(obs, 8, starts, d, cfg.quad_radius, V.MAX_MAGNITUDE) == (as_is and not refused), obs
        verdicts.add(refused)
    assert verdicts == {True, False}  # both passes and failures among the cases
