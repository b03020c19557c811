"""The cascaded PD of eqs. 7-16 with the notes' four corrections: signs, convergence, saturation."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formation_env import control as C
from formation_env import dynamics as D
from formation_env import simulate as S
from formation_env.kernels.records import Vehicle

P, G, L = D.QuadParams(), C.Gains(), C.Limits()


def closed_loop(s0, setpoint, t_end, dt=0.02, gains=G, limits=L):
    """Our integrator with the controller at every RK4 stage."""
    s = np.array(s0, dtype=float)[None].copy()
    sp = np.zeros((1, 7))
    sp[0, : len(setpoint)] = setpoint
    k = int(round(t_end / dt))
    S.fly_setpoints(s, sp, Vehicle(P.as_array(), gains.as_array(), limits.as_array(P)), dt, k)
    return s[0]


def scipy_closed_loop(s0, setpoint, t_end, law=None):
    law = law or (lambda x: C.pd_control(x, setpoint, G, L, P))
    return solve_ivp(lambda t, x: D.derivative(x, law(x), P), (0, t_end), s0, rtol=1e-10, atol=1e-10, dense_output=True)


def hover_at(z=1.0):
    s = np.zeros(12)
    s[2] = z
    return s


def test_default_gains_are_the_documented_pole_placement():
    a, b = C.Gains().as_array(), C.pole_placement_gains(P).as_array()
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_hover_at_setpoint_commands_hover_thrust_and_no_torque():
    u = C.pd_control(hover_at(1.0), [0, 0, 1.0], G, L, P)
    np.testing.assert_allclose(u, [P.hover_thrust, 0, 0, 0], atol=1e-15)


def test_correction_1_thrust_pushes_toward_target_height():
    # Eq. 7 as printed would command less thrust below the target; corrected: more.
    u_below = C.pd_control(hover_at(1.0), [0, 0, 2.0], G, L, P)[0]
    u_above = C.pd_control(hover_at(3.0), [0, 0, 2.0], G, L, P)[0]
    assert u_below > P.hover_thrust > u_above
    assert u_below == pytest.approx(P.mass * (P.g + G.kp_z * 1.0))


def test_correction_2_roll_sign_moves_toward_positive_y():
    # Target at +y: the desired roll is negative (ydd ~ -g phi), so the roll torque is negative.
    u = C.pd_control(hover_at(), [0, 0.5, 1.0], G, L, P)
    assert u[1] < 0 and u[2] == pytest.approx(0.0, abs=1e-15)
    s = closed_loop(hover_at(), [0, 1.0, 1.0], 1.0)
    assert s[1] > 0.2  # went toward +y
    # Target at +x: pitch positive (eq. 12 as printed), moves toward +x.
    assert C.pd_control(hover_at(), [0.5, 0, 1.0], G, L, P)[2] > 0


def test_correction_3_yaw_frame_rotation():
    # Yawed by 90 degrees, a target at +x in the earth frame lies at -y in the yaw frame: with
    # the corrected eq. 14 the quadrotor must still fly to +x in the earth frame.
    s0 = hover_at()
    s0[8] = np.pi / 2
    s = closed_loop(s0, [1.0, 0.0, 1.0, 0, 0, 0, np.pi / 2], 8.0)
    np.testing.assert_allclose(s[:3], [1.0, 0.0, 1.0], atol=1e-3)
    s0[8] = 2.0
    s = closed_loop(s0, [-1.0, 0.5, 1.5, 0, 0, 0, 2.0], 10.0)
    np.testing.assert_allclose(s[:3], [-1.0, 0.5, 1.5], atol=1e-3)


def printed_law(x, setpoint):
    """Eqs. 7, 11 and 14/16 exactly as printed (for the divergence check)."""
    x_, y_, z_, vx, vy, vz, ph, th, ps, p, q, r = x
    xd, yd, zd = setpoint
    xb, yb = x_ * np.cos(ps) + y_ * np.sin(ps), x_ * np.sin(ps) + y_ * np.cos(ps)
    xbd, ybd = xd * np.cos(ps) + yd * np.sin(ps), xd * np.sin(ps) + yd * np.cos(ps)
    vxb, vyb = vx * np.cos(ps) + vy * np.sin(ps), vx * np.sin(ps) + vy * np.cos(ps)
    phd = G.kp_y * (ybd - yb) - G.kd_y * vyb
    thd = G.kp_x * (xbd - xb) - G.kd_x * vxb
    u1 = -P.mass / (np.cos(ph) * np.cos(th)) * (-P.g + G.kp_z * (zd - z_) - G.kd_z * vz)
    return np.array(
        [
            u1,
            G.kp_phi * (phd - ph) - G.kd_phi * p,
            G.kp_theta * (thd - th) - G.kd_theta * q,
            -G.kp_psi * ps - G.kd_psi * r,
        ]
    )


def test_printed_laws_diverge_and_corrected_laws_settle():
    s0 = hover_at(1.0)
    bad = solve_ivp(lambda t, x: D.derivative(x, printed_law(x, (1, 1, 2)), P), (0, 6), s0, rtol=1e-8, atol=1e-8)
    # Commanded up to 2 m, the printed laws drive it into the ground within half a second and
    # flip it (the solver then stops on the singular tilt compensation).
    assert bad.y[2].min() < 0.0 and (bad.status == -1 or abs(bad.y[2, -1] - 2.0) > 20.0)
    good = closed_loop(s0, [1, 1, 2], 10.0)
    np.testing.assert_allclose(good[:3], [1, 1, 2], atol=1e-3)


def test_closed_loop_matches_scipy():
    s0 = hover_at(1.0)
    ref = scipy_closed_loop(s0, np.array([1.0, 1.0, 2.0]), 10.0)
    for t_end in (0.5, 2.0, 5.0, 10.0):
        ours = closed_loop(s0, [1, 1, 2], t_end)
        assert np.abs(ours[:3] - ref.sol(t_end)[:3]).max() < 1e-3


def test_step_responses_meet_the_documented_figures():
    r = S.step_response_metrics()
    assert 0.8 < r["z"]["rise_time"] < 1.2 and r["z"]["overshoot"] < 0.01 and r["z"]["settling_time"] < 2.0
    assert 0.9 < r["xy"]["rise_time"] < 1.6 and r["xy"]["overshoot"] < 0.01 and r["xy"]["settling_time"] < 3.0


def test_saturation_of_tilt_thrust_and_torques():
    rng = np.random.default_rng(0)
    s = np.zeros((500, 12))
    s[:, 6:12] = rng.normal(scale=[0.5, 0.5, 1.0, 5, 5, 5], size=(500, 6))
    sp = rng.normal(scale=20.0, size=(500, 3))
    u = C.pd_control(s, sp, G, L, P)
    assert np.all(u[:, 0] >= 0) and np.all(u[:, 0] <= L.max_thrust(P) + 1e-12)
    assert np.all(np.abs(u[:, 1:3]) <= L.max_torque_xy + 1e-12)
    assert np.all(np.abs(u[:, 3]) <= L.max_torque_z + 1e-12)
    # A far setpoint: the tilt stays within max_tilt (plus the attitude loop's small overshoot).
    far = solve_ivp(
        lambda t, x: D.derivative(x, C.pd_control(x, [50, -50, 1], G, L, P), P), (0, 6), hover_at(), max_step=0.01
    )
    assert np.abs(far.y[6:8]).max() < L.max_tilt * 1.1


def test_bad_gains_and_limits_raise():
    with pytest.raises(ValueError, match="kp_z"):
        C.Gains(kp_z=-1.0)
    with pytest.raises(ValueError, match="thrust_to_weight"):
        C.Limits(thrust_to_weight=0.9)
    with pytest.raises(ValueError, match="max_tilt"):
        C.Limits(max_tilt=2.0)
    with pytest.raises(ValueError, match="setpoint"):
        C.pd_control(np.zeros(12), np.zeros(4))
