"""Leader paths, formation shapes, world geometry."""

import numpy as np
import pytest

from formation_env import formation as F
from formation_env import world as W


def test_polyline_path_line_and_waypoints():
    line = F.Polyline(((0.0, 0.0), (12.0, 0.0)), speed=0.5)
    assert line.duration == pytest.approx(24.0)
    np.testing.assert_allclose(line.position([0.0, 10.0, 24.0, 99.0]), [[0, 0], [5, 0], [12, 0], [12, 0]])
    np.testing.assert_allclose(line.velocity([0.0, 23.9, 24.0]), [[0.5, 0], [0.5, 0], [0, 0]])
    wp = F.make_path([(0, 0), (3, 4), (3, 0)], speed=1.0)
    assert wp.duration == pytest.approx(9.0)
    np.testing.assert_allclose(wp.position([5.0, 7.0]), [[3, 4], [3, 2]])
    np.testing.assert_allclose(np.linalg.norm(wp.velocity([1.0, 6.0]), axis=-1), [1.0, 1.0])


def test_circle_path():
    c = F.Circle(center=(1.0, 2.0), radius=2.0, speed=1.0, start_angle=0.0)
    assert c.duration == np.inf
    t = np.linspace(0, 10, 50)
    np.testing.assert_allclose(np.linalg.norm(c.position(t) - [1, 2], axis=-1), 2.0)
    np.testing.assert_allclose(np.linalg.norm(c.velocity(t), axis=-1), 1.0)
    # velocity is the derivative of position
    h = 1e-6
    np.testing.assert_allclose((c.position(3.0 + h) - c.position(3.0 - h)) / (2 * h), c.velocity(3.0), atol=1e-6)


def test_path_errors():
    with pytest.raises(ValueError, match="valid names"):
        F.make_path("spiral")
    with pytest.raises(ValueError, match="two"):
        F.Polyline(((0.0, 0.0),))
    with pytest.raises(ValueError, match="speed"):
        F.Polyline(((0.0, 0.0), (1.0, 0.0)), speed=0.0)


@pytest.mark.parametrize("shape", F.FORMATIONS)
@pytest.mark.parametrize("n", [3, 4, 6, 9])
def test_shapes_are_centred_and_spaced(shape, n):
    off = F.formation_offsets(shape, n, spacing=1.5)
    assert off.shape == (n, 2)
    np.testing.assert_allclose(off.mean(axis=0), 0.0, atol=1e-12)
    d = np.linalg.norm(off[:, None] - off[None], axis=-1) + np.eye(n) * 1e9
    assert d.min() == pytest.approx(1.5, rel=1e-9) or d.min() > 1.5


def test_paper_triangle_is_equilateral_with_apex_ahead():
    off = F.formation_offsets("triangle", 3, spacing=1.5)
    d = np.linalg.norm(off[:, None] - off[None], axis=-1)
    np.testing.assert_allclose(d[np.triu_indices(3, 1)], 1.5)
    assert off[0, 0] > off[1, 0] and off[1, 0] == pytest.approx(off[2, 0])


def test_shape_errors():
    with pytest.raises(ValueError, match="valid names"):
        F.formation_offsets("star", 3)
    with pytest.raises(ValueError, match=r"\(3, 2\)"):
        F.formation_offsets(np.zeros((2, 2)), 3)


def test_bounds():
    b = W.Bounds()
    assert b.contains([0, 0, 1]) and not b.contains([0, 0, 5])
    with pytest.raises(ValueError, match="Bounds.x"):
        W.Bounds(x=(1.0, 0.0))


def test_collision_geometry_in_the_step():
    """Obstacle clearance (surface to surface), quadrotor contact and crashes, as the step measures them."""
    import formation_env

    env = formation_env.parallel_env("paper_open", obstacles=[(3.0, 0.0, 0.3)], start="slots", start_noise=0.0)
    env.reset(seed=0)
    obs, rew, term, trunc, info = env.step({a: np.zeros(3) for a in env.agents})
    p = env.core.state[0, :, :2]
    expect = np.linalg.norm(p - [3.0, 0.0], axis=1) - 0.3 - 0.15
    others = [
        np.min([np.linalg.norm(env.core.state[0, i, :3] - env.core.state[0, j, :3]) for j in range(3) if j != i]) - 0.3
        for i in range(3)
    ]
    for i, a in enumerate(env.possible_agents):
        assert info[a]["clearance"] == pytest.approx(min(expect[i], others[i]), abs=0.02)
        assert not (info[a]["agent_collision"] or info[a]["crashed"] or info[a]["obstacle_collision"])
    # Contact: quad_1 put 0.2 m from quad_0 (closer than two radii, 0.3 m) touches it, and both end.
    env.reset(seed=0)
    env.core.state[0, 1, :3] = env.core.state[0, 0, :3] + [0.2, 0.0, 0.0]
    env.core.state[0, 1, 3:] = env.core.state[0, 0, 3:]
    obs, rew, term, trunc, info = env.step({a: np.zeros(3) for a in env.agents})
    assert info["quad_0"]["agent_collision"] and info["quad_1"]["agent_collision"]
    assert term["quad_0"] and term["quad_1"] and not term["quad_2"]
    assert info["quad_0"]["clearance"] < 0
    # Crash: quad_2 falling at 3 m/s from 0.1 m reaches the ground within the step.
    env.reset(seed=0)
    env.core.state[0, 2, 2], env.core.state[0, 2, 5] = 0.1, -3.0
    obs, rew, term, trunc, info = env.step({a: np.zeros(3) for a in env.agents})
    assert info["quad_2"]["crashed"] and term["quad_2"] and not info["quad_2"]["agent_collision"]
    assert not term["quad_0"] and not term["quad_1"]
