"""Vehicle domain randomisation (formation_env.randomisation, docs/physics.md "Domain
randomisation") in the batched core, each effect against an independent computation: the draws
within their ranges, seeded, reported and drawing nothing when off; a mass and a thrust factor
against the open-loop force balance ``z'' = g (thrust / mass - 1)``; a motor time-constant factor
against an exponential fitted to the step response (scipy); an inertia factor against the
angular acceleration's ``1 / I``; a drag factor against the terminal velocity's force balance;
the wind's level against the linearity of the turbulence filters; batch == single bits with
everything on."""

import numpy as np
import pytest
from scipy.optimize import curve_fit

import formation_env
from formation_env.airframe_sim import fly
from formation_env.core import FormationCore
from formation_env.kernels.records import PHYS_DRAG_Z, PHYS_MASS, ROTOR_SPEED
from formation_env.randomisation import VEHICLE_FACTORS
from formation_env.scenarios.airframes import RANDOMISED

SCENARIO = "cf_forest_randomised"


def rotor_core(b=1, **ranges):
    """The Crazyflie's paper flight commanded by rotor speeds, with randomisation ``ranges``."""
    cfg = formation_env.make_config("cf_paper", action_type="rotor_speed", start_noise=0.0, randomisation=ranges)
    core = FormationCore(cfg, b)
    core.reset(seeds=list(range(b)))
    return core


def speed_action(core, speeds):
    """The rotor_speed action (B, N, 4) that commands ``speeds`` (rad/s)."""
    r = core.config.rotors
    mid, half = r.speed_mid_half
    a = (np.asarray(speeds, dtype=float) - mid) / half
    return np.broadcast_to(a, (core.num_envs, core.num_agents, 4)).copy()


def test_draws_are_within_the_ranges_seeded_and_reported():
    cfg = formation_env.make_config(SCENARIO)
    a, b = FormationCore(cfg, 4), FormationCore(cfg, 4)
    a.reset(seeds=[0, 1, 2, 3])
    b.reset(seeds=[0, 1, 2, 3])
    q, r = cfg.quad, cfg.rotors
    nominal = {"mass": q.mass, "ixx": q.ixx, "izz": q.izz, "motor_tau": r.motor_tau, "thrust_lin": r.thrust_lin}
    which = {"mass": "mass", "ixx": "inertia", "izz": "inertia", "motor_tau": "motor_tau", "thrust_lin": "thrust"}
    seen = []
    for e in range(4):
        d = a.randomisation(e)
        assert d == b.randomisation(e)  # same seed, same draws
        assert set(d) == {"sensing", "vehicle", "wind"}
        veh = d["vehicle"]
        for name in VEHICLE_FACTORS:
            lo, hi = getattr(RANDOMISED, name)
            s = np.array(veh[f"{name}_scale"])
            assert s.shape == (3,) and np.all((lo <= s) & (s <= hi))
        for key, value in nominal.items():
            np.testing.assert_allclose(veh[key], value * np.array(veh[f"{which[key]}_scale"]), rtol=1e-15)
        # the kernel's rows are the reported values
        rows = a.rotor_level.physics[3 * e : 3 * e + 3]
        assert rows[:, PHYS_MASS].tolist() == list(veh["mass"]) and rows[:, PHYS_DRAG_Z].tolist() == list(veh["drag_z"])
        w = d["wind"]
        assert RANDOMISED.wind_mean[0] <= w["wind_mean_scale"] <= RANDOMISED.wind_mean[1]
        assert RANDOMISED.wind_turbulence[0] <= w["wind_turbulence_scale"] <= RANDOMISED.wind_turbulence[1]
        np.testing.assert_allclose(w["mean"], np.array(cfg.wind.mean) * w["wind_mean_scale"], rtol=1e-15)
        assert w["w20"] == pytest.approx(cfg.wind.w20 * w["wind_turbulence_scale"], rel=1e-15)
        seen.append(veh["mass_scale"])
    assert len({s for s in seen}) == 4  # every environment (and quadrotor) its own draw
    # a new episode draws anew
    a.reset(mask=np.array([True, False, False, False]))
    assert a.randomisation(0)["vehicle"]["mass_scale"] != seen[0]
    assert a.randomisation(1)["vehicle"]["mass_scale"] == seen[1]


def test_nothing_is_drawn_when_off_or_fixed():
    """Default ranges draw nothing (no info entry); single-point ranges apply without a draw, so
    the generators' streams (and so the start, the layout and the wind) are those of the nominal
    vehicle."""
    plain = FormationCore(formation_env.make_config("cf_forest_strong_wind"), 2)
    fixed = FormationCore(formation_env.make_config("cf_forest_strong_wind", randomisation={"mass": (1.1, 1.1)}), 2)
    plain.reset(seeds=[3, 4])
    fixed.reset(seeds=[3, 4])
    assert plain.randomisation(0) == {}
    for e in range(2):
        assert plain.rngs[e].bit_generator.state == fixed.rngs[e].bit_generator.state
        assert fixed.randomisation(e)["vehicle"]["mass_scale"] == (1.1, 1.1, 1.1)
    np.testing.assert_array_equal(plain.state, fixed.state)


def test_mass_and_thrust_factors_against_the_open_loop_force_balance():
    """Rotors held at the nominal hover speed, level, no drag: z'' = g (thrust / mass - 1), so
    z(t) = z0 + a t^2 / 2 (constant acceleration: RK4 is exact), g (1 / s - 1) for a mass
    factor s alone."""
    core = rotor_core(2, mass=(0.8, 1.25), thrust=(0.9, 1.1), drag=(0.0, 0.0))
    c = core.config
    hover = c.rotors.hover_speed(c.quad)
    z0 = core.state[..., 2].copy()
    action = speed_action(core, [hover] * 4)
    steps = 10
    for _ in range(steps):
        core.step(action)
    t = steps * c.agent_dt
    for e in range(2):
        veh = core.randomisation(e)["vehicle"]
        acc = c.quad.g * (np.array(veh["thrust_scale"]) / np.array(veh["mass_scale"]) - 1.0)
        np.testing.assert_allclose(core.state[e, :, 5], acc * t, atol=1e-9)
        np.testing.assert_allclose(core.state[e, :, 2] - z0[e], 0.5 * acc * t * t, atol=1e-10)
    # a mass factor alone: g (1 / s - 1)
    s = 1.2
    core = rotor_core(1, mass=(s, s), drag=(0.0, 0.0))
    for _ in range(steps):
        core.step(action[:1])
    np.testing.assert_allclose(core.state[0, :, 5], c.quad.g * (1 / s - 1) * t, atol=1e-9)


def test_motor_time_constant_factor_is_the_step_responses_time_constant():
    """A rotor-speed step, fitted with w(t) = w1 + (w0 - w1) exp(-t / tau) (scipy's curve_fit):
    tau is the nominal time constant times the quadrotor's factor, as the rotor loop's RK3 step
    h flies it: each step multiplies the error by R(-h / tau) = 1 - x + x^2/2 - x^3/6 (x = h / tau),
    the time constant -h / ln R, about tau (1 - x^3 / 24) (1.4e-5 short of the nominal tau at the Crazyflie's
    10 ms)."""
    core = rotor_core(1, motor_tau=(0.6, 1.5))
    c = core.config
    w0 = c.rotors.hover_speed(c.quad)
    w1 = w0 + 200.0
    action = speed_action(core, [w1] * 4)
    times, speeds = [0.0], [core.rotor_level.speeds[0, :, 0].copy()]
    for k in range(60):
        core.step(action)
        times.append((k + 1) * c.agent_dt)
        speeds.append(core.rotor_level.speeds[0, :, 0].copy())
    times, speeds = np.array(times), np.array(speeds)
    factors = np.array(core.randomisation(0)["vehicle"]["motor_tau_scale"])
    for i in range(3):
        (tau,), _ = curve_fit(lambda t, tau: w1 + (w0 - w1) * np.exp(-t / tau), times, speeds[:, i], p0=[0.1])
        x = c.sim_dt / (c.rotors.motor_tau * factors[i])
        assert tau == pytest.approx(-c.sim_dt / np.log(1 - x + x * x / 2 - x**3 / 6), rel=1e-9)
        assert tau == pytest.approx(c.rotors.motor_tau * factors[i], rel=x**3 / 20)  # RK3's x^3/24, leading
    assert np.ptp(factors) > 0.05  # the three differ


def test_inertia_factor_scales_the_angular_acceleration_by_its_inverse():
    """A roll torque from the rotor speeds (1, 2 slower, 3, 4 faster: u2 only, no pitch or yaw
    torque): with no rates about the other axes, p' = u2 / I_xx (eq. 4), so the roll rate of
    each quadrotor is the nominal one divided by its inertia factor."""
    nominal, drawn = rotor_core(1), rotor_core(1, inertia=(0.5, 2.0))
    c = nominal.config
    w = c.rotors.hover_speed(c.quad)
    action = speed_action(nominal, [w - 30.0, w - 30.0, w + 30.0, w + 30.0])
    for _ in range(5):
        nominal.step(action)
        drawn.step(action)
    p0 = nominal.state[0, :, 9]
    assert np.all(p0 > 0.1)
    factor = np.array(drawn.randomisation(0)["vehicle"]["inertia_scale"])
    np.testing.assert_allclose(drawn.state[0, :, 9], p0 / factor, rtol=1e-9)
    # the torque itself, from the thrust curve by hand: u2 = L (f3 + f4 - f1 - f2), p(t) = u2 t / I
    # for rotors that start at the commanded speeds (fly, the same compiled loop, with the drawn rows)
    r, q = c.rotors, c.quad
    speeds = np.array([[w - 30.0, w - 30.0, w + 30.0, w + 30.0]] * 3)
    f = r.thrust_lin * speeds[0] + r.thrust_quad * speeds[0] ** 2
    u2 = r.arm_offset * (f[2] + f[3] - f[0] - f[1])
    s = np.zeros((3, 12))
    s[:, 2] = 100.0
    fly(s, speeds, speeds.copy(), ROTOR_SPEED, dt=0.001, substeps=50, physics=drawn.rotor_level.physics)
    np.testing.assert_allclose(s[:, 9], u2 * 0.05 / (q.ixx * factor), rtol=1e-9)


def test_drag_factor_against_the_terminal_velocity_force_balance():
    """Level, rotors at 0.98 of hover (thrust T < m g), a steady wind W scaled by the wind-mean
    factor: v settles at W + (T - m g) / (k drag_z) vertically and W horizontally, k the drag
    factor (the rows the core drew, flown by the same compiled loop)."""
    wind = {"mean": (1.5, -0.8, 0.3)}
    core = FormationCore(
        formation_env.make_config("cf_paper", wind=wind, randomisation={"drag": (1.5, 3.0), "wind_mean": (0.5, 1.5)}),
        1,
    )
    core.reset(seeds=[5])
    core.step(np.zeros((1, 3, core.action_dim)))
    d = core.randomisation(0)
    W = np.array(d["wind"]["mean"])
    np.testing.assert_array_equal(core.rotor_level.current_wind()[0], W)  # no turbulence: the scaled mean
    np.testing.assert_allclose(W, np.array(wind["mean"]) * d["wind"]["wind_mean_scale"], rtol=1e-15)
    c = core.config
    w = 0.98 * c.rotors.hover_speed(c.quad)
    thrust = 4 * c.rotors.thrust(w)
    s = np.zeros((3, 12))
    s[:, 2] = 1000.0
    speeds = np.full((3, 4), w)
    fly(s, speeds, speeds.copy(), ROTOR_SPEED, dt=0.01, substeps=1500, wind=W, physics=core.rotor_level.physics)
    k = np.array(d["vehicle"]["drag_scale"])
    expect_z = W[2] + (thrust - c.quad.mass * c.quad.g) / (k * c.rotors.drag_z)
    np.testing.assert_allclose(s[:, 5], expect_z, atol=1e-4)
    np.testing.assert_allclose(s[:, 3:5], np.broadcast_to(W[:2], (3, 2)), atol=1e-4)


def test_turbulence_factor_scales_the_turbulence_and_gusts():
    """The Dryden filters and the gusts are linear in their intensities: with the same draws (a
    single-point range draws nothing), the wind's deviation from its mean scales by the factor."""
    cfg = dict(wind={"mean": (0.0, 2.0, 0.0), "w20": 7.7, "gust_amplitude": 2.0, "gust_rate": 2.0})
    cores = [
        FormationCore(formation_env.make_config("cf_paper", **cfg, randomisation={"wind_turbulence": (s, s)}), 2)
        for s in (1.0, 0.4)
    ]
    for core in cores:
        core.reset(seeds=[1, 2])
    mean = np.array(cfg["wind"]["mean"])
    for _ in range(30):
        winds = []
        for core in cores:
            core.step(np.zeros((2, 3, core.action_dim)))
            winds.append(core.rotor_level.wind - mean)
        np.testing.assert_allclose(winds[1], 0.4 * winds[0], rtol=1e-9, atol=1e-12)
    assert np.abs(winds[0]).max() > 0.1


def test_same_seed_same_bits_and_batch_equals_single_with_everything_on():
    cfg = formation_env.make_config(SCENARIO, action_type="apf_residual", episode_seconds=1.0)
    seeds = [11, 12, 13]
    batch = FormationCore(cfg, 3)
    singles = [FormationCore(cfg, 1) for _ in seeds]
    out_b = batch.reset(seeds=seeds)
    out_s = [core.reset(seeds=[s]) for core, s in zip(singles, seeds)]
    rng = np.random.default_rng(0)
    for _ in range(9):  # within the episode of 10 agent steps
        a = rng.uniform(-1, 1, size=(3, 3, batch.action_dim))
        out_b = batch.step(a).obs
        out_s = [core.step(a[k : k + 1]).obs for k, core in enumerate(singles)]
        for k, core in enumerate(singles):
            np.testing.assert_array_equal(out_b[k], out_s[k][0])
            np.testing.assert_array_equal(batch.state[k], core.state[0])
            np.testing.assert_array_equal(batch.rotor_level.speeds[k], core.rotor_level.speeds[0])
    for k, core in enumerate(singles):
        assert batch.randomisation(k) == core.randomisation(0)


def test_threaded_batch_equals_single_environments():
    """172 environments x 3 quadrotors take the threaded loop (from 512 agents): the same bits
    as the serial loop of one environment."""
    cfg = formation_env.make_config(SCENARIO, episode_seconds=1.0)
    batch = FormationCore(cfg, 172)
    batch.reset(seeds=list(range(172)))
    single = FormationCore(cfg, 1)
    single.reset(seeds=[171])
    a = np.zeros((172, 3, batch.action_dim))
    for _ in range(3):
        batch.step(a)
        single.step(a[:1])
    np.testing.assert_array_equal(batch.state[171], single.state[0])
    assert batch.randomisation(171) == single.randomisation(0)
