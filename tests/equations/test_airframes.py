"""The rotor-level Crazyflie airframe against independent computations: hover, the mixer against
the X-configuration's forces and moments, the motor's time constant, the drag force balance and
the drag's rotation, the integrator's order against scipy, the step's convergence (docs/physics.md,
"Crazyflie")."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formation_env import airframes as AF
from formation_env import dynamics as D
from formation_env.airframe_sim import fly, step_response_metrics
from formation_env.kernels.records import ROTOR_SPEED

CF, Q = AF.CRAZYFLIE, AF.CRAZYFLIE_QUAD
ARGS = (CF.arm_offset, CF.thrust_lin, CF.thrust_quad, CF.torque_ratio)


def test_parameters_are_drone_models_cf2x_l250_in_si_units():
    # drone-models params.toml [cf2x_L250]: rpm2thrust in N/rpm and N/rpm^2; rpm = w 60 / (2 pi).
    rpm = 60 / (2 * np.pi)
    assert CF.thrust_quad == pytest.approx(2.4582929831265485e-10 * rpm**2, rel=1e-12)
    assert CF.thrust_lin == pytest.approx(-5.382196214637237e-7 * rpm, rel=1e-12)
    assert CF.motor_tau == pytest.approx(1 / 6.886705423469015)
    assert (Q.mass, Q.ixx, Q.izz) == (0.0319, 16.8e-6, 29.8e-6)
    assert CF.thrust(CF.speed_max) == pytest.approx(0.12) and CF.thrust(CF.speed_min) == pytest.approx(
        0.0128176, rel=1e-5
    )
    assert np.hypot(CF.arm_offset, CF.arm_offset) == pytest.approx(0.046, abs=1e-4)  # 92 mm motor to motor


def test_hover_speeds_hold_m_g_with_zero_torque():
    w = CF.hover_speed(Q)
    # The quadratic's root, solved independently: kq w^2 + kl w - m g / 4 = 0.
    roots = np.roots([CF.thrust_quad, CF.thrust_lin, -Q.mass * Q.g / 4])
    assert w == pytest.approx(roots.max(), rel=1e-12)
    u = AF.mixer(w, w, w, w, *ARGS)
    assert u[0] == pytest.approx(Q.mass * Q.g, rel=1e-12) and u[1:] == (0.0, 0.0, 0.0)
    s = np.zeros((1, 12))
    s[0, 2] = 1.0
    speeds = np.full((1, 4), w)
    fly(s, speeds, speeds.copy(), ROTOR_SPEED, dt=0.005, substeps=400)  # 2 s at the hover speeds
    assert np.abs(s[0, 3:]).max() < 1e-9 and abs(s[0, 2] - 1.0) < 1e-9


def test_mixer_is_the_x_configurations_forces_and_moments():
    """Torques as r x F of four rotors at (+-L, +-L, 0) (1 front-right, 2 back-right, 3 back-left,
    4 front-left, body x forward, y left), thrust along body z, yaw the drag torques."""
    L = CF.arm_offset
    pos = np.array([[L, -L, 0], [-L, -L, 0], [-L, L, 0], [L, L, 0]])
    spin = np.array([-1.0, 1.0, -1.0, 1.0])  # the reaction torque's sign of each rotor about +z
    rng = np.random.default_rng(0)
    for w in rng.uniform(CF.speed_min, CF.speed_max, size=(20, 4)):
        f = CF.thrust_lin * w + CF.thrust_quad * w**2
        moment = sum(np.cross(p, [0.0, 0.0, fi]) for p, fi in zip(pos, f))
        expect = (f.sum(), moment[0], moment[1], CF.torque_ratio * (spin * f).sum())
        np.testing.assert_allclose(AF.mixer(*w, *ARGS), expect, rtol=1e-12, atol=1e-15)
        # the inverse mixer gives the speeds back
        back = AF.rotor_command(*AF.mixer(*w, *ARGS), *ARGS, CF.speed_min, CF.speed_max)
        np.testing.assert_allclose(back, w, rtol=1e-9)


def test_inverse_mixer_clips_to_the_rotor_range():
    w = AF.rotor_command(10.0, 0.0, 0.0, 0.0, *ARGS, CF.speed_min, CF.speed_max)
    assert w == (CF.speed_max,) * 4
    w = AF.rotor_command(0.0, 0.0, 0.0, 0.0, *ARGS, CF.speed_min, CF.speed_max)
    assert w == (CF.speed_min,) * 4


def test_motor_step_response_has_the_time_constant():
    """w(t) = w_c + (w_0 - w_c) exp(-t / tau): 63.2% of a step after tau (first-order lag)."""
    w0, w1 = CF.hover_speed(Q), CF.hover_speed(Q) + 200.0
    s = np.zeros((1, 12))
    s[0, 2] = 50.0
    speeds = np.full((1, 4), w0)
    dt, t = 0.0005, []
    cmd = np.full((1, 4), w1)
    for _ in range(int(0.5 / dt)):
        fly(s, speeds, cmd, ROTOR_SPEED, dt=dt)
        t.append(speeds[0, 0])
    t = np.array(t)
    times = dt * np.arange(1, len(t) + 1)
    np.testing.assert_allclose(t, w1 + (w0 - w1) * np.exp(-times / CF.motor_tau), rtol=1e-9)
    crossed = times[np.argmax(t >= w0 + (1 - np.exp(-1)) * (w1 - w0))]
    assert abs(crossed - CF.motor_tau) <= dt


def test_terminal_velocity_in_wind_is_the_drag_force_balance():
    """Level, rotors held at speed w (thrust T = 4 f(w) < m g), a steady wind W: the quadrotor
    settles where drag balances weight and thrust, v = W + (T - m g) / drag_z (vertical) and v = W
    (horizontal), starting from rest with time constants m / drag."""
    w = CF.hover_speed(Q) * 0.98
    thrust = 4 * CF.thrust(w)
    wind = np.array([1.5, -0.8, 0.3])
    s = np.zeros((1, 12))
    s[0, 2] = 1000.0
    speeds = np.full((1, 4), w)
    fly(s, speeds, speeds.copy(), ROTOR_SPEED, dt=0.01, substeps=3000, wind=wind)  # 30 s: > 12 m/drag
    expect = wind + np.array([0.0, 0.0, (thrust - Q.mass * Q.g) / CF.drag_z])
    np.testing.assert_allclose(s[0, 3:6], expect, atol=1e-4)


def _body_to_earth(phi, th, psi):
    """The rotation of the Euler angles (ZYX), built from its three elementary rotations."""
    rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    ry = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    return rz @ ry @ rx


def test_drag_is_the_body_frame_matrix_rotated():
    """-R diag(dxy, dxy, dz) R^T (v - w) / m, with R built from the Euler angles (ZYX)."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        phi, th, psi = rng.uniform(-1, 1, 3)
        v, w = rng.normal(size=3), rng.normal(size=3)
        R = _body_to_earth(phi, th, psi)
        expect = -R @ np.diag([CF.drag_xy, CF.drag_xy, CF.drag_z]) @ R.T @ (v - w) / Q.mass
        got = AF.drag_acceleration(*v, *w, np.sin(phi), np.cos(phi), np.sin(th), np.cos(th), np.sin(psi), np.cos(psi),
                                   CF.drag_xy, CF.drag_z, Q.mass)  # fmt: skip
        np.testing.assert_allclose(got, expect, rtol=1e-10, atol=1e-14)


def _rotor_rhs(x, commands, wind):
    """The 16-d rotor state's derivative written out here: the motors' first-order lag, the
    mixer, eqs. 1-6 (dynamics.derivative) and the drag as its rotated body-frame matrix."""
    s, w = x[:12], x[12:]
    out = np.empty(16)
    out[:12] = D.derivative(s, AF.mixer(*w, *ARGS), Q)
    R = _body_to_earth(*s[6:9])
    out[3:6] -= R @ np.diag([CF.drag_xy, CF.drag_xy, CF.drag_z]) @ R.T @ (s[3:6] - wind) / Q.mass
    out[12:] = (commands - w) / CF.motor_tau
    return out


def test_the_rotor_loop_is_kutta_third_order():
    """One step is Kutta's RK3 (k3 at s - h k1 + 2 h k2, weights 1, 4, 1 over 6) of the
    right-hand side written out independently, and over 1 s of tilted, spinning flight in wind
    under held unequal rotor commands the error against scipy's DOP853 falls 8x a halving."""
    x0 = np.zeros(16)
    x0[2], x0[3:6], x0[6:9], x0[9:12] = 5.0, (0.5, -0.3, 0.2), (0.2, -0.15, 0.3), (0.8, -0.5, 0.4)
    x0[12:] = CF.hover_speed(Q) * np.array([1.02, 0.97, 1.01, 0.99])
    commands = CF.hover_speed(Q) * np.array([1.05, 0.95, 1.03, 0.98])
    wind = np.array([2.0, -1.0, 0.5])

    def flown(dt, steps):
        s, w = x0[None, :12].copy(), x0[None, 12:].copy()
        fly(s, w, commands[None], ROTOR_SPEED, dt=dt, substeps=steps, wind=wind)
        return np.concatenate([s[0], w[0]])

    h = 0.01
    k1 = _rotor_rhs(x0, commands, wind)
    k2 = _rotor_rhs(x0 + 0.5 * h * k1, commands, wind)
    k3 = _rotor_rhs(x0 - h * k1 + 2 * h * k2, commands, wind)
    np.testing.assert_allclose(flown(h, 1), x0 + h / 6 * (k1 + 4 * k2 + k3), rtol=1e-12, atol=1e-12)
    ref = solve_ivp(lambda t, x: _rotor_rhs(x, commands, wind), (0.0, 1.0), x0, method="DOP853", rtol=1e-13,
                    atol=1e-13).y[:, -1]  # fmt: skip
    scale = np.r_[np.ones(12), np.full(4, 1e-3)]  # rotor speeds in krad/s, the rest in SI
    e1 = np.abs((flown(0.02, 50) - ref) * scale).max()
    e2 = np.abs((flown(0.01, 100) - ref) * scale).max()
    assert 6 < e1 / e2 < 10  # 8 for third order (16 for RK4, 4 for second order)


def test_retuned_cascade_step_responses():
    """The Crazyflie's measured step responses (docs/control.md): x settles within 3 s, z within
    2.5 s, neither overshoots by more than 2%, the tilt stays near its 30 deg limit."""
    m = step_response_metrics(t_end=8.0)
    assert m["xy"]["settling_time"] < 3.0 and m["xy"]["overshoot"] < 0.02
    assert m["z"]["settling_time"] < 2.5 and m["z"]["overshoot"] < 0.02
    assert m["xy"]["max_tilt_deg"] < 31.0


def test_rotor_params_are_validated():
    from formation_env.validation import ConfigError

    with pytest.raises(ConfigError, match="rotors.motor_tau"):
        AF.RotorParams(motor_tau=-1.0)
    with pytest.raises(ConfigError, match="speed_min .* must be below"):
        AF.RotorParams(speed_min=3000.0)
    with pytest.raises(ConfigError, match="speed_loop_tau"):
        AF.RotorParams(speed_loop_tau=1.0)
    with pytest.raises(ConfigError, match="drag_xy"):
        AF.RotorParams(drag_xy=-0.1)
