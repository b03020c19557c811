"""Guidance from observations: the corrected setpoint kept clear (safe_setpoint) and the line of sight (not the paper's)."""

import numpy as np
import pytest

from formation_env import apf

P = apf.APFParams()
ORIGIN = np.zeros((1, 1, 2))  # one quadrotor at the origin of the plane, well inside the volume


def _one_obstacle_obs(rows: int, obstacle=(0.6, 0.25, 0.3)):
    from formation_env.observations import ObservationLayout

    layout = ObservationLayout(num_neighbors=1, num_obstacles=1, sensing_radius=2.0)
    obs = np.zeros((rows, layout.dim), dtype=np.float32)
    ob = layout.obstacle_slice.start
    obs[:, ob : ob + 4] = [*obstacle, 1.0]
    return layout, obs


def test_safe_setpoint_keeps_corrections_clear_of_repulsors():
    from formation_env.guidance import repulsors, safe_setpoint
    from formation_env.observations import ObservationLayout

    layout = ObservationLayout(num_neighbors=1, num_obstacles=1, sensing_radius=2.0)
    obs = np.zeros((2, layout.dim), dtype=np.float32)
    ob = layout.obstacle_slice.start
    obs[:, ob : ob + 4] = [1.0, 0.0, 0.3, 1.0]  # a cylinder 1 m ahead
    proposed = np.array([[1.6, 0.0, 0.0], [0.0, 1.0, 0.0]])  # through it / sideways, clear
    fallback = np.array([[0.0, -0.7, 0.0], [0.0, -0.7, 0.0]])
    out = safe_setpoint(repulsors(obs, layout, 0.15), P, proposed, fallback)
    assert np.array_equal(out[0], fallback[0]) and np.array_equal(out[1], proposed[1])


def test_line_of_sight_keeps_clear_setpoints_and_replaces_lines_that_cut_an_edge():
    """A setpoint whose own clearance is fine but whose straight line cuts the obstacle's edge is
    replaced by the nearest candidate with a clear line; clear lines and inactive rows are kept."""
    from formation_env.guidance import line_clearance, line_of_sight, repulsors

    layout, obs = _one_obstacle_obs(3)
    reps = repulsors(obs, layout, 0.15)  # contact radius 0.45 about (0.6, 0.25)
    sp = np.array(
        [
            [1.2, 0.0, 0.1],  # beyond the edge: the line passes 0.25 m from the centre
            [0.0, -0.75, 0.1],  # away from it: clear
            [1.2, 0.0, 0.1],
        ]
    )  # the first again, but the search did not run
    assert apf.clearance(sp[:1, :2], *[r[:1] for r in reps])[0] >= P.margin  # admissible as an AP
    assert line_clearance(sp[:1, None, :2], tuple(r[:1] for r in reps))[0, 0] < 0  # but the line cuts it
    out = line_of_sight(sp, np.array([True, True, False]), reps, P)
    assert np.array_equal(out[1:], sp[1:])
    assert out[0, 2] == sp[0, 2] and line_clearance(out[:1, None, :2], tuple(r[:1] for r in reps))[0, 0] >= P.margin
    # The nearest clear one among the candidates: the setpoint shortened, rings at the step and half of it.
    ang = np.arange(24) * 2 * np.pi / 24
    ring = np.stack([np.cos(ang), np.sin(ang)], -1)
    cand = np.concatenate([sp[0, :2] * np.array([[2 / 3], [1 / 3]]), P.step * ring, 0.5 * P.step * ring])
    clear = line_clearance(cand[None], tuple(r[:1] for r in reps))[0]
    d = np.where(clear >= P.margin, np.linalg.norm(cand - sp[0, :2], axis=-1), np.inf)
    assert np.allclose(out[0, :2], cand[np.argmin(d)])


def test_line_of_sight_batched_equals_one_at_a_time():
    from formation_env.guidance import line_of_sight, repulsors

    rng = np.random.default_rng(3)
    layout, obs = _one_obstacle_obs(40)
    ob = layout.obstacle_slice.start
    obs[:, ob : ob + 2] = rng.uniform(-1.0, 1.0, (40, 2))
    reps = repulsors(obs, layout, 0.15)
    sp = np.concatenate([rng.uniform(-0.75, 0.75, (40, 2)), np.zeros((40, 1))], axis=-1)
    active = rng.uniform(size=40) < 0.8
    out = line_of_sight(
        sp.reshape(4, 10, 3), active.reshape(4, 10), tuple(r.reshape(4, 10, *r.shape[1:]) for r in reps), P
    )
    for i in range(40):
        one = line_of_sight(sp[i], active[i], tuple(r[i] for r in reps), P)
        assert np.array_equal(out.reshape(40, 3)[i], one)
    assert not np.array_equal(out.reshape(40, 3), sp)  # some lines were not clear


def _ahead(x):
    """Setpoints (k, 3) x m straight ahead, toward a cylinder at (1, 0) of contact radius 0.45:
    each line's least clearance is its end's, 0.55 - x (the samples lie on the axis)."""
    return np.array([[v, 0.0, 0.0] for v in x])


def test_residual_clearance_keeps_a_correction_no_closer_than_it_or_the_base():
    from formation_env.guidance import line_clearance, safe_setpoint

    reps = (np.array([[[1.0, 0.0]]] * 4), np.full((4, 1), 0.45), np.ones((4, 1), bool))
    # Bases 0.35 m and 0.12 m clear; corrections 0.11, 0.20, 0.11 and 0.13 m clear.
    base = _ahead([0.2, 0.2, 0.43, 0.43])
    proposed = _ahead([0.44, 0.35, 0.44, 0.42])
    expected_clear = 0.55 - proposed[:, 0]
    np.testing.assert_allclose(line_clearance(proposed[:, None, :2], reps)[:, 0], expected_clear, rtol=1e-12)
    assert np.array_equal(safe_setpoint(reps, P, proposed, base), proposed)  # all admissible (>= 0.1 m)
    out = safe_setpoint(reps, P, proposed, base, clearance=0.15)
    # 0.11 < min(0.15, 0.35): base; 0.20 >= 0.15: kept; 0.11 < the base's 0.12: base; 0.13 >= 0.12: kept.
    assert [np.array_equal(o, p) for o, p in zip(out, proposed)] == [False, True, False, True]
    assert np.array_equal(out[[0, 2]], base[[0, 2]])


def _corrected_to_044(**settings):
    """The setpoint the residual action flies for a correction from a base 0.2 m ahead (0.35 m
    clear of the cylinder of :func:`_ahead`) to 0.44 m ahead (0.11 m clear), with ``settings``."""
    from formation_env.actions import APFResidualAction, ResidualCache
    from formation_env.scenarios import make_config

    cache = ResidualCache(
        _ahead([0.2])[None], np.ones((1, 1), bool), np.array([[[[1.0, 0.0]]]]), np.full((1, 1, 1), 0.45),
        np.ones((1, 1, 1), bool), np.zeros((1, 1, 0, 2)),
    )  # fmt: skip
    cfg = make_config("paper_obstacle", action_type="apf_residual", **settings)
    push = np.array([[[0.24 / cfg.residual_range[0], 0.0, 0.0]]])
    scale = np.array([*cfg.position_range[:1] * 2, cfg.position_range[1]])
    return APFResidualAction().kernel_actions(push, cache, cfg, ORIGIN)[0] * scale


def test_the_residual_action_applies_the_configured_clearance():
    out = {c: _corrected_to_044(residual_clearance=c) for c in (0.0, 0.15)}
    np.testing.assert_allclose(out[0.0], [0.44, 0.0, 0.0], atol=1e-12)  # 0.11 m clear: enough without it
    np.testing.assert_allclose(out[0.15], [0.2, 0.0, 0.0], atol=1e-12)  # the base, 0.35 m clear, kept


def test_the_neighbour_margin_widens_the_neighbours_alone_in_the_residual_check():
    from formation_env.actions import APFResidualAction, ResidualCache
    from formation_env.scenarios import make_config

    action = APFResidualAction()
    # One neighbour slot and one obstacle slot, as the observation orders them: the same repulsor
    # (contact radius 0.45 at 1 m ahead) first as a neighbour, then as an obstacle.
    for as_neighbor in (True, False):
        present = np.array([[[as_neighbor, not as_neighbor]]])
        cache = ResidualCache(
            _ahead([0.2])[None], np.ones((1, 1), bool), np.array([[[[1.0, 0.0], [1.0, 0.0]]]]),
            np.full((1, 1, 2), 0.45), present, np.zeros((1, 1, 1, 2)),
        )  # fmt: skip
        out = {}
        for m in (0.0, 0.05):
            cfg = make_config(
                "paper_obstacle", action_type="apf_residual", num_neighbors=1, num_obstacles_observed=1,
                residual_neighbor_margin=m,
            )  # fmt: skip
            push = np.array([[[0.24 / cfg.residual_range[0], 0.0, 0.0]]])  # the correction to 0.44 m ahead
            scale = np.array([*cfg.position_range[:1] * 2, cfg.position_range[1]])
            out[m] = action.kernel_actions(push, cache, cfg, ORIGIN)[0] * scale
        np.testing.assert_allclose(out[0.0], [0.44, 0.0, 0.0], atol=1e-12)  # 0.11 m clear: admissible
        # With the margin a neighbour's surface is 0.06 m from the corrected setpoint, under the
        # APF's 0.1 m: the base is flown. An obstacle's is not widened.
        np.testing.assert_allclose(out[0.05], [0.2 if as_neighbor else 0.44, 0.0, 0.0], atol=1e-12)


def _closing_cache(position, velocity):
    """A cache of one quadrotor whose base setpoint is 0.5 m ahead (+x), with one neighbour at
    ``position`` (2,) moving at ``velocity`` (2,) relative to it, and the correction acting."""
    from formation_env.actions import ResidualCache

    return ResidualCache(
        np.array([[[0.5, 0.0, 0.0]]]), np.ones((1, 1), bool), np.array([[[position]]], float),
        np.full((1, 1, 1), 0.3), np.ones((1, 1, 1), bool), np.array([[[velocity]]], float),
    )  # fmt: skip


def test_the_closing_check_matches_the_sampled_closest_approach():
    """Against a brute-force closest approach over 20,001 instants of the horizon, for the
    neighbours closing in (those moving away never count)."""
    rng = np.random.default_rng(3)
    p, v = rng.uniform(-2, 2, (400, 2)), rng.uniform(-3, 3, (400, 2))
    for horizon in (0.2, 0.5, 1.5):
        t = np.linspace(0.0, horizon, 20_001)
        sampled = np.linalg.norm(p[:, None] + t[None, :, None] * v[:, None], axis=-1).min(axis=1)
        closing = (p * v).sum(axis=1) < 0
        for radius in (0.3, 0.5):
            got = [_closing_cache(pi, vi).closing(np.full((1, 1, 1), radius), horizon)[0, 0] for pi, vi in zip(p, v)]
            clear_of_edge = np.abs(sampled - radius) > 1e-3  # the sampling's own error is below 1e-3 m
            want = closing & (sampled < radius)
            assert np.array_equal(np.array(got)[clear_of_edge], want[clear_of_edge])
            assert 0 < np.sum(got) < len(got)  # both outcomes drawn


def test_the_neighbour_horizon_holds_a_quadrotor_closing_on_a_neighbour():
    """1 m apart, closing at 2 m/s: they touch (0.3 m) after 0.35 s. A horizon of 0.5 s holds the
    quadrotor where it is (its setpoint in the plane its own position); 0.2 s, or a neighbour
    moving away, leaves the base setpoint as it was."""
    from formation_env.actions import APFResidualAction
    from formation_env.scenarios import make_config

    action = APFResidualAction()
    out = {}
    for horizon, velocity in ((0.0, -2.0), (0.2, -2.0), (0.5, -2.0), (0.5, 2.0)):
        cfg = make_config(
            "paper_obstacle", action_type="apf_residual", num_neighbors=1, residual_neighbor_horizon=horizon
        )
        scale = np.array([*cfg.position_range[:1] * 2, cfg.position_range[1]])
        cache = _closing_cache([1.0, 0.0], [velocity, 0.0])
        out[horizon, velocity] = action.kernel_actions(np.zeros((1, 1, 3)), cache, cfg, ORIGIN)[0] * scale
    np.testing.assert_allclose(out[0.0, -2.0], [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[0.2, -2.0], [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[0.5, -2.0], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[0.5, 2.0], [0.5, 0.0, 0.0], atol=1e-12)


def test_the_residual_margin_is_the_shields_least_end_clearance():
    out = {m: _corrected_to_044(residual_margin=m) for m in (None, 0.1, 0.12)}
    # It ends 0.11 m clear: admissible at the APF's 0.1 m (the default, None) and at 0.1; at 0.12
    # the base (0.35 m clear) is kept.
    np.testing.assert_allclose(out[None], [0.44, 0.0, 0.0], atol=1e-12)
    assert np.array_equal(out[0.1], out[None])
    np.testing.assert_allclose(out[0.12], [0.2, 0.0, 0.0], atol=1e-12)


def test_the_residual_margin_is_the_base_searchs_margin_and_no_other():
    from formation_env import observations as O
    from formation_env.guidance import residual_guidance
    from formation_env.scenarios import make_config

    kw = dict(action_type="apf_residual", residual_base="apf_los", num_neighbors=1, num_obstacles_observed=1)
    default = make_config("paper_obstacle", **kw)
    assert default.residual_apf is default.apf  # unset: the APF's own, the same object
    layout = default.observation_layout
    rng = np.random.default_rng(11)
    obs = np.zeros((200, layout.dim), dtype=np.float32)
    obs[:, O.SLOT_ERROR] = [1.5, 0.0, 0.0]  # the slot ahead, a tree somewhere between
    ob = layout.obstacle_slice.start
    obs[:, ob : ob + 2] = rng.uniform([0.2, -0.8], [1.4, 0.8], (200, 2))
    obs[:, ob + 2 : ob + 4] = [0.3, 1.0]
    bases = {}
    for m in (0.1, 0.3):
        cfg = make_config("paper_obstacle", residual_margin=m, **kw)
        assert cfg.residual_apf.margin == m and cfg.apf.margin == 0.1  # the baselines' APF is unchanged
        bases[m], _ = residual_guidance(obs, layout, cfg)
        same = residual_guidance(obs, layout, make_config("paper_obstacle", apf={"margin": m}, **kw))[0]
        assert np.array_equal(bases[m], same)  # exactly the search with that margin
    assert np.array_equal(bases[0.1], residual_guidance(obs, layout, default)[0])
    moved = np.any(bases[0.3] != bases[0.1], axis=-1)
    assert 10 < moved.sum() < 200  # the wider margin moves the setpoints near the tree only
    centre = obs[moved, ob : ob + 2].astype(np.float64)
    clear = {m: np.linalg.norm(sp[moved, :2] - centre, axis=-1) - 0.45 for m, sp in bases.items()}
    assert clear[0.3].mean() > clear[0.1].mean() + 0.1, (clear[0.3].mean(), clear[0.1].mean())


def test_the_geofence_keeps_a_correction_inside_the_volume_and_never_the_base():
    """Against a coordinate-by-coordinate reading of its rule on 4,000 random draws: a corrected
    setpoint inside the shrunk volume is kept; one beyond it is brought back to its face, or to
    the base setpoint where that lies further out still."""
    from formation_env.actions import geofenced
    from formation_env.world import Bounds

    bounds, margin = Bounds(), 0.3
    rng = np.random.default_rng(11)
    position = rng.uniform([-5.5, -6.5], [17.5, 6.5], (4000, 2))
    setpoint, base = rng.uniform(-2.0, 2.0, (2, 4000, 2))
    got = geofenced(setpoint, base, position, bounds, margin)
    faces = bounds.as_array()[:2]
    for k in range(4000):
        for axis in range(2):
            lo, hi = faces[axis, 0] + margin, faces[axis, 1] - margin
            p, want, b = position[k, axis], position[k, axis] + setpoint[k, axis], position[k, axis] + base[k, axis]
            if want < lo:
                want = min(lo, max(want, b))  # up to the face, or as far out as the base goes
            elif want > hi:
                want = max(hi, min(want, b))
            assert got[k, axis] == pytest.approx(want - p, abs=1e-12)
    inside = bounds.contains(np.c_[position + got, np.full(4000, 1.0)], margin)
    base_inside = bounds.contains(np.c_[position + base, np.full(4000, 1.0)], margin)
    assert np.all(inside | ~base_inside) and 0 < inside.sum() < 4000  # both cases drawn


def test_the_residual_action_applies_the_geofence_from_where_the_quadrotor_is():
    """0.2 m inside the -y face, a correction of 0.4 m towards it with a base of 0.1 m along
    it: with a 0.3 m geofence the setpoint stops at the base (which is already beyond 0.3 m);
    with none, or at the volume's centre, the correction is flown."""
    from formation_env.actions import APFResidualAction, ResidualCache
    from formation_env.scenarios import make_config

    cache = ResidualCache(
        np.array([[[0.0, -0.1, 0.0]]]), np.ones((1, 1), bool), np.zeros((1, 1, 1, 2)), np.zeros((1, 1, 1)),
        np.zeros((1, 1, 1), bool), np.zeros((1, 1, 0, 2)),
    )  # fmt: skip
    near_face, centre = np.array([[[0.0, -5.8]]]), np.array([[[6.0, 0.0]]])
    out = {}
    for fence, where in ((None, near_face), (0.3, centre), (0.3, near_face), (0.05, near_face)):
        cfg = make_config("paper_obstacle", action_type="apf_residual", residual_geofence=fence)
        push = np.array([[[0.0, -0.4 / cfg.residual_range[0], 0.0]]])
        scale = np.array([*cfg.position_range[:1] * 2, cfg.position_range[1]])
        out[fence, where[0, 0, 1]] = APFResidualAction().kernel_actions(push, cache, cfg, where)[0] * scale
    np.testing.assert_allclose(out[None, -5.8], [0.0, -0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[0.3, 0.0], [0.0, -0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[0.3, -5.8], [0.0, -0.1, 0.0], atol=1e-12)  # the base, already beyond
    np.testing.assert_allclose(out[0.05, -5.8], [0.0, -0.15, 0.0], atol=1e-12)  # to 0.05 m from the face
    with pytest.raises(ValueError, match=r"residual_geofence needs the quadrotors' positions"):
        APFResidualAction().kernel_actions(push, cache, cfg)  # a fence with nothing to measure from
