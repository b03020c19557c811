"""Formations, start layouts and derived bounds for any number of quadrotors (docs/swarms.md)."""

import numpy as np
import pytest
from scipy.spatial.distance import pdist

import formation_env
from formation_env import config as C
from formation_env import formation as F
from formation_env.config import FormationConfig
from formation_env.scenarios import SWARMS
from formation_env.validation import ConfigError
from formation_env.world import Bounds

SIZES = (1, 2, 3, 7, 64, 256, 1000)


@pytest.mark.parametrize("shape", ["grid", "circle", "rings", "v", "line", "column", "triangle"])
@pytest.mark.parametrize("n", SIZES)
def test_named_formations_keep_their_spacing_at_any_size(shape, n):
    off = F.formation_offsets(shape, n, 1.5)
    assert off.shape == (n, 2) and np.all(np.isfinite(off))
    np.testing.assert_allclose(off.mean(axis=0), 0.0, atol=1e-9)  # centred on the leader
    if n > 1:  # scipy's pairwise distances: no two slots closer than the spacing
        assert pdist(off).min() >= 1.5 * (1 - 1e-9)


def test_rings_hold_floor_2_pi_k_slots_on_ring_k():
    n = 1 + 6 + 12 + 18 + 25 + 10  # four full rings and part of the fifth
    off = F.formation_offsets("rings", n, 2.0)
    r = np.linalg.norm(off - off[0], axis=1) / 2.0  # the centre slot is the first
    counts = np.bincount(np.round(r).astype(int))
    np.testing.assert_array_equal(counts, [1, 6, 12, 18, 25, 10])
    np.testing.assert_allclose(r, np.round(r), atol=1e-9)  # on the rings, radius k spacing


@pytest.mark.parametrize("start", ["grid", "rings", "circle", "v"])
@pytest.mark.parametrize("n", [3, 64, 256])
def test_start_blocks_lie_behind_the_formation_inside_the_derived_bounds(start, n):
    cfg = FormationConfig(num_agents=n, formation="grid", start=start, start_offset=1.5)
    s = cfg.start_positions()
    slots = cfg.path.position(0.0) + cfg.offsets()[:, :2]
    assert s[:, 0].max() <= slots[:, 0].min() - 1.5 + 1e-9
    assert s[:, 1].mean() == pytest.approx(slots[:, 1].mean(), abs=1e-9)
    if n > 1:
        assert pdist(s[:, :2]).min() >= cfg.formation_spacing * (1 - 1e-9)
    assert np.all(cfg.bounds.contains(s, margin=cfg.start_noise))


def test_scenarios_of_a_few_quadrotors_keep_the_default_bounds():
    for name in formation_env.scenario_names():
        if name not in SWARMS:
            assert formation_env.make_config(name).bounds == Bounds(), name


def test_given_bounds_are_kept():
    b = Bounds(x=(-40.0, 40.0), y=(-30.0, 30.0), z=(0.0, 5.0))
    assert FormationConfig(num_agents=64, formation="grid", start="grid", bounds=b).bounds == b


@pytest.mark.parametrize(
    "kw",
    [
        dict(num_agents=256, formation="grid", start="grid"),
        dict(num_agents=100, formation="rings", start="slots", leader_path="circle"),
        dict(num_agents=32, formation="grid", start="line"),  # the case that did not fit before
        dict(num_agents=41, formation="v", start="rings", leader_path="zigzag", altitude=3.5),
    ],
)
def test_derived_bounds_hold_the_starts_and_every_slot_along_the_path(kw):
    cfg = FormationConfig(**kw)
    t = np.arange(cfg.max_steps + 1) * cfg.agent_dt  # every agent step, independently of the sampling
    slots = cfg.path.position(t)[:, None, :] + cfg.offsets()[None, :, :2]
    s = cfg.start_positions()[:, :2]  # and the starts' perturbation, up to start_noise in x and y
    pts = np.concatenate([slots.reshape(-1, 2), s - cfg.start_noise, s + cfg.start_noise])
    b = cfg.bounds.as_array()
    # Each face is either the default's, with the layout at least BOUNDS_KEEP inside, or
    # BOUNDS_MARGIN beyond the layout (the config also takes the path's corners, which fall
    # between agent steps: up to one step of the leader's flight further out).
    tol = 0.5 * cfg.agent_dt + 1e-9
    default = Bounds().as_array()
    for axis in range(2):
        lo, hi = pts[:, axis].min(), pts[:, axis].max()
        assert (
            b[axis, 0] == default[axis, 0]
            and lo >= default[axis, 0] + C.BOUNDS_KEEP
            or b[axis, 0] == pytest.approx(lo - C.BOUNDS_MARGIN, abs=tol)
        )
        assert (
            b[axis, 1] == default[axis, 1]
            and hi <= default[axis, 1] - C.BOUNDS_KEEP
            or b[axis, 1] == pytest.approx(hi + C.BOUNDS_MARGIN, abs=tol)
        )
    assert tuple(b[2]) == Bounds().z  # the ground and the ceiling are the default's


def test_default_neighbour_count_at_any_size():
    for n, k in ((1, 0), (3, 2), (7, 6), (256, 6)):
        assert FormationConfig(num_agents=n, formation="grid", start="grid").neighbors_observed == k


def test_new_options_are_validated():
    with pytest.raises(ConfigError, match=r"slot_assignment 'auction'.*'fixed', 'hungarian'"):
        FormationConfig(slot_assignment="auction")
    with pytest.raises(ConfigError, match=r"start 'spiral'.*'rings'"):
        FormationConfig(start="spiral")
    with pytest.raises(ConfigError, match=r"formation 'hexagon'.*'rings'"):
        FormationConfig(formation="hexagon")
    with pytest.raises(ConfigError, match="slot_assignment"):
        FormationConfig(slot_assignment=1)
    with pytest.raises(ConfigError, match=r"slot_reassign_every=2 .*needs slot_assignment='hungarian', got 'fixed'"):
        FormationConfig(slot_reassign_every=2)
    for bad in (-1, 1.5, True, None):
        with pytest.raises(ConfigError, match=r"slot_reassign_every must be a non-negative integer"):
            FormationConfig(slot_assignment="hungarian", slot_reassign_every=bad)
    assert FormationConfig(slot_assignment="hungarian", slot_reassign_every=np.int64(3)).slot_reassign_every == 3


def test_nearest_distances_of_thousands_without_an_n_by_n_matrix():
    from scipy.spatial.distance import squareform

    xy = np.random.default_rng(5).uniform(0.0, 60.0, (C.PAIRWISE_POINTS + 200, 2))
    full = squareform(pdist(xy)) + np.eye(len(xy)) * 1e9  # every pair, independently
    np.testing.assert_allclose(C._closest_pair(xy), full.min(axis=1), rtol=1e-12)
    with pytest.raises(ConfigError, match="closer than two quadrotor radii"):
        FormationConfig(num_agents=1100, formation="grid", formation_spacing=0.2, start="grid")
    assert FormationConfig(num_agents=4096, formation="grid", formation_spacing=1.0, start="slots").num_agents == 4096
