"""Eqs. 17-20 and the artificial-point search."""

import numpy as np
import pytest

from formation_env import apf

P = apf.APFParams()


def test_potentials_are_eqs_19_and_20():
    pts = np.array([[0.0, 0.0], [0.3, -0.2], [1.0, 1.0]])
    obs = np.array([[0.5, 0.0]])
    j_obs = apf.repulsive_potential(pts, obs, np.zeros(1), np.ones(1, bool), P)
    d2 = ((pts - obs) ** 2).sum(-1)
    np.testing.assert_allclose(j_obs, 1.0 * np.exp(-4.0 * d2))  # eq. 19, point obstacle
    tgt = np.array([1.0, 0.5])
    np.testing.assert_allclose(apf.target_potential(pts, tgt, P), -np.exp(-4.0 * ((pts - tgt) ** 2).sum(-1)))  # eq. 20
    np.testing.assert_allclose(
        apf.potential(pts, obs, np.zeros(1), np.ones(1, bool), tgt, P), j_obs + apf.target_potential(pts, tgt, P)
    )  # eq. 18


def test_correction_4_target_term_uses_its_own_depth_and_width():
    p = apf.APFParams(a_obs=5.0, mu_obs=0.1, a_target=2.0, mu_target=3.0)
    j = apf.target_potential(np.array([[0.5, 0.0]]), np.zeros(2), p)
    assert j[0] == pytest.approx(-2.0 * np.exp(-3.0 * 0.25))


def test_obstacle_radius_enters_through_the_surface_distance():
    # A cylinder of contact radius 0.4: the potential is a_o on and inside the surface.
    pts = np.array([[0.0, 0.0], [0.4, 0.0], [0.9, 0.0]])
    j = apf.repulsive_potential(pts, np.zeros((1, 2)), np.array([0.4]), np.ones(1, bool), P)
    np.testing.assert_allclose(j, [1.0, 1.0, np.exp(-4.0 * 0.25)])
    masked = apf.repulsive_potential(pts, np.zeros((1, 2)), np.array([0.4]), np.zeros(1, bool), P)
    assert np.all(masked == 0)


def test_flies_straight_when_nothing_is_sensed():
    t = np.array([3.0, -1.0])
    sp, active = apf.select_setpoint(t, np.zeros((2, 2)), np.zeros(2), np.zeros(2, bool), P)
    assert not active and np.array_equal(sp, t)
    # A far obstacle (potential below the activation threshold) changes nothing either.
    sp, active = apf.select_setpoint(t, np.array([[-3.0, 3.0]]), np.array([0.45]), np.ones(1, bool), P)
    assert not active and np.array_equal(sp, t)


def test_steps_around_an_obstacle_on_the_line_to_the_target():
    t = np.array([5.0, 0.0])
    obstacle = np.array([[0.9, 0.0]])
    sp, active = apf.select_setpoint(t, obstacle, np.array([0.45]), np.ones(1, bool), P)
    assert active
    assert abs(sp[1]) > 0.2  # sideways, not straight on
    assert np.linalg.norm(sp) == pytest.approx(P.step)
    assert apf.clearance(sp[None], obstacle, np.array([0.45]), np.ones(1, bool))[0] >= P.margin


def test_chosen_point_is_admissible_and_best_by_the_criteria():
    rng = np.random.default_rng(0)
    for _ in range(200):
        t = rng.uniform(-4, 4, size=2)
        reps = rng.uniform(-1.5, 1.5, size=(3, 2))
        radii = rng.uniform(0.2, 0.5, size=3)
        mask = rng.random(3) < 0.8
        sp, active = apf.select_setpoint(t, reps, radii, mask, P)
        if not active:
            continue
        ring = apf.artificial_points(t, P)
        cand = ring if np.linalg.norm(t) > P.step else np.vstack([t, ring])
        clear = apf.clearance(cand, reps, radii, mask)
        if not np.any(clear >= P.margin):
            assert np.isclose(apf.clearance(sp[None], reps, radii, mask)[0], clear.max())
            continue
        assert apf.clearance(sp[None], reps, radii, mask)[0] >= P.margin - 1e-12
        j_now = apf.potential(np.zeros((1, 2)), reps, radii, mask, t, P)[0]
        score = lambda q: (
            (np.linalg.norm(q - t) - np.linalg.norm(t)) + apf.potential(q[None], reps, radii, mask, t, P)[0] - j_now
        )
        ok = [q for q, c in zip(cand, clear) if c >= P.margin]
        both = [
            q
            for q in ok
            if np.linalg.norm(q - t) < np.linalg.norm(t) and apf.potential(q[None], reps, radii, mask, t, P)[0] < j_now
        ]
        pool = both if both else ok
        assert score(sp) == pytest.approx(min(score(q) for q in pool), abs=1e-12)


def test_target_within_one_step_is_reached_not_circled():
    t = np.array([0.2, 0.1])
    sp, active = apf.select_setpoint(t, np.array([[0.0, 0.9]]), np.array([0.3]), np.ones(1, bool), P)
    assert active and np.allclose(sp, t)


def test_batched_search_equals_one_at_a_time():
    rng = np.random.default_rng(1)
    t = rng.uniform(-3, 3, size=(4, 3, 2))
    reps = rng.uniform(-1, 1, size=(4, 3, 5, 2))
    radii = rng.uniform(0.2, 0.5, size=(4, 3, 5))
    mask = rng.random((4, 3, 5)) < 0.7
    sp, act = apf.select_setpoint(t, reps, radii, mask, P)
    for i in np.ndindex(4, 3):
        s1, a1 = apf.select_setpoint(t[i], reps[i], radii[i], mask[i], P)
        assert np.array_equal(sp[i], s1) and act[i] == a1


def test_bad_params_raise():
    with pytest.raises(ValueError, match="num_points"):
        apf.APFParams(num_points=2)
    with pytest.raises(ValueError, match="mu_obs"):
        apf.APFParams(mu_obs=0.0)
