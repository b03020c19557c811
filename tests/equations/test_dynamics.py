"""Eqs. 1-6 and the RK4 integrator, against the equations and an independent integrator (scipy)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formation_env import dynamics as D
from formation_env import simulate as S
from formation_env.config import FormationConfig

P = D.QuadParams()


def random_states(rng, n):
    s = rng.normal(size=(n, 12))
    s[:, 6:8] *= 0.3
    return s


def test_paper_parameters():
    assert (P.mass, P.ixx, P.iyy, P.izz, P.g) == (0.4974, 0.0086, 0.0086, 0.0172, 9.81)
    assert P.hover_thrust == pytest.approx(0.4974 * 9.81)


def test_hover_holds_exactly():
    s = np.zeros(12)
    s[:3] = (1.0, -2.0, 1.5)
    u = np.array([P.hover_thrust, 0.0, 0.0, 0.0])
    assert np.all(D.derivative(s, u, P) == 0.0)
    out = S.step(s, u, P, dt=0.02, substeps=500)  # 10 s
    assert np.array_equal(out, s)


def test_derivative_matches_equations_written_out():
    rng = np.random.default_rng(0)
    for s, u in zip(random_states(rng, 20), rng.normal(size=(20, 4)) + [5, 0, 0, 0]):
        x, y, z, vx, vy, vz, ph, th, ps, p, q, r = s
        m, ixx, iyy, izz, g = P.mass, P.ixx, P.iyy, P.izz, P.g
        c, sn = np.cos, np.sin
        expect = [
            vx,
            vy,
            vz,
            (c(ph) * sn(th) * c(ps) + sn(ph) * sn(ps)) * u[0] / m,  # eq. 1
            (c(ph) * sn(th) * sn(ps) - sn(ph) * c(ps)) * u[0] / m,  # eq. 2
            -g + c(ph) * c(th) * u[0] / m,  # eq. 3
            p,
            q,
            r,
            q * r * (iyy - izz) / ixx + u[1] / ixx,  # eq. 4
            p * r * (izz - ixx) / iyy + u[2] / iyy,  # eq. 5
            p * q * (ixx - iyy) / izz + u[3] / izz,  # eq. 6
        ]
        np.testing.assert_allclose(D.derivative(s, u, P), expect, rtol=1e-13, atol=1e-13)


def test_step_agrees_with_solve_ivp_over_2_seconds_at_the_default_step():
    dt = FormationConfig().sim_dt
    rng = np.random.default_rng(1)
    for trial in range(5):
        s0 = random_states(rng, 1)[0]
        s0[9:12] *= 0.5
        u = np.array([P.hover_thrust * rng.uniform(0.8, 1.3), *rng.normal(scale=0.01, size=3)])
        ref = solve_ivp(lambda t, x: D.derivative(x, u, P), (0.0, 2.0), s0, method="DOP853", rtol=1e-12, atol=1e-12)
        out = S.step(s0, u, P, dt=dt, substeps=int(round(2.0 / dt)))
        assert np.max(np.abs(out[:3] - ref.y[:3, -1])) < 1e-6, trial
        assert np.max(np.abs(out - ref.y[:, -1])) < 1e-5, trial


def test_sincos_agrees_with_libm():
    x = np.concatenate(
        [
            np.linspace(-20.0, 20.0, 400_001),
            np.random.default_rng(5).uniform(-1e5, 1e5, 100_000),
            np.arange(-16, 17) * np.pi / 4,
        ]
    )
    s, c = D.sincos(x)
    assert np.abs(s - np.sin(x)).max() <= 2.3e-16 and np.abs(c - np.cos(x)).max() <= 2.3e-16
    big = np.abs(np.sin(x)) > 1e-3
    assert np.all(np.abs(s - np.sin(x))[big] <= 2 * np.spacing(np.abs(np.sin(x)))[big])


def test_compiled_rk4_is_the_numpy_equations_bit_for_bit():
    """The vectorised kernel computes exactly what RK4 over the numpy eqs. 1-6 computes: same
    operations in the same order, in SIMD lanes (most agents of a block) and out (the rest)."""
    rng = np.random.default_rng(6)
    s0 = random_states(rng, 200)
    u = rng.normal(scale=0.05, size=(200, 4)) + [P.hover_thrust, 0, 0, 0]
    h = 0.02
    s = s0.copy()
    for _ in range(3):
        k1 = D.derivative(s, u, P)
        k2 = D.derivative(s + 0.5 * h * k1, u, P)
        k3 = D.derivative(s + 0.5 * h * k2, u, P)
        k4 = D.derivative(s + h * k3, u, P)
        s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    assert np.array_equal(S.step(s0, u, P, dt=h, substeps=3), s)


def test_rk4_is_fourth_order():
    s0 = np.zeros(12)
    s0[9:12] = (1.0, -0.5, 0.3)
    u = np.array([P.hover_thrust * 1.1, 0.001, -0.002, 0.0005])
    ref = solve_ivp(lambda t, x: D.derivative(x, u, P), (0.0, 1.0), s0, method="DOP853", rtol=1e-13, atol=1e-13).y[
        :, -1
    ]
    e1 = np.abs(S.step(s0, u, P, dt=0.04, substeps=25) - ref).max()
    e2 = np.abs(S.step(s0, u, P, dt=0.02, substeps=50) - ref).max()
    assert 10 < e1 / e2 < 24  # ~16 for fourth order


def test_batch_equals_loop_bit_for_bit():
    rng = np.random.default_rng(2)
    s = random_states(rng, 4 * 5 * 3).reshape(4, 5, 3, 12)
    u = rng.normal(scale=0.05, size=(4, 5, 3, 4)) + [P.hover_thrust, 0, 0, 0]
    batch = S.step(s, u, P, dt=0.02, substeps=7)
    assert batch.shape == (4, 5, 3, 12)
    for idx in np.ndindex(4, 5, 3):
        assert np.array_equal(batch[idx], S.step(s[idx], u[idx], P, dt=0.02, substeps=7))


def test_inputs_broadcast_and_are_not_modified():
    s = np.zeros((3, 12))
    s[:, 2] = 1.0
    before = s.copy()
    out = S.step(s, [P.hover_thrust, 0, 0, 0], P, dt=0.02)
    assert out.shape == (3, 12) and np.array_equal(s, before)


@pytest.mark.parametrize(
    "state,u,msg",
    [
        (np.zeros(11), np.zeros(4), "state must have shape"),
        (np.zeros(12), np.zeros(3), "u must have shape"),
        (np.zeros((2, 12)), np.zeros((3, 4)), "do not broadcast"),
    ],
)
def test_bad_shapes_raise(state, u, msg):
    with pytest.raises(ValueError, match=msg):
        D.derivative(state, u, P)
    with pytest.raises(ValueError, match=msg):
        S.step(state, u, P)


def test_bad_step_and_params_raise():
    with pytest.raises(ValueError, match="dt must be"):
        S.step(np.zeros(12), np.zeros(4), P, dt=0.0)
    with pytest.raises(ValueError, match="substeps"):
        S.step(np.zeros(12), np.zeros(4), P, dt=0.01, substeps=0)
    with pytest.raises(ValueError, match="mass"):
        D.QuadParams(mass=-1.0)
