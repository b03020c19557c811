"""Wind: the Dryden turbulence's variance and autocorrelation against the forms of MIL-F-8785C /
MIL-HDBK-1797 (the analytic autocorrelation, itself checked against the standard's power spectrum
by numerical integration with scipy), the 1-cosine gust, the compiled draws against the model's
counter streams in plain Python, and their determinism."""

import math

import numpy as np
import pytest
from scipy import integrate

from formation_env import wind as W
from formation_env.kernels.wind import wind_step


def _run(params, altitude, h, envs, steps, seed=0, every=1):
    c = W.model_coefficients(params, altitude, every * h)
    rng = np.random.default_rng(seed)
    state = np.stack([W.stationary_start(params, altitude, rng) for _ in range(envs)])
    gust = np.zeros((envs, W.GUST_ROWS))
    gust[:, 0] = np.inf
    key = rng.integers(0, 2**63, size=envs).astype(np.uint64)
    counter = np.zeros(envs, dtype=np.uint64)
    out = np.zeros((envs, steps, 3))
    wind_step(np.array(params.mean, dtype=float), c, state, gust, key, counter, h, out, every)
    return out


def _psd_lateral(omega, sigma, length, v):
    """MIL-F-8785C's Dryden lateral/vertical spectrum in the temporal frequency omega (rad/s),
    one-sided: Phi(omega) = sigma^2 (L / (pi V)) (1 + 3 (L omega / V)^2) / (1 + (L omega / V)^2)^2."""
    x = length * omega / v
    return sigma**2 * length / (math.pi * v) * (1 + 3 * x * x) / (1 + x * x) ** 2


def _psd_longitudinal(omega, sigma, length, v):
    x = length * omega / v
    return sigma**2 * 2 * length / (math.pi * v) / (1 + x * x)


def test_analytic_autocorrelations_are_the_standards_spectra():
    """R(tau) = integral_0^inf Phi(omega) cos(omega tau) d omega (Wiener-Khinchin), numerically."""
    sigma, length, v = 1.3, 20.0, 4.0
    for tau in (0.0, 1.0, 3.0, 8.0):
        r_lat = (
            integrate.quad(lambda o: _psd_lateral(o, sigma, length, v), 0, np.inf, weight="cos", wvar=tau)[0]
            if tau
            else integrate.quad(lambda o: _psd_lateral(o, sigma, length, v), 0, np.inf)[0]
        )
        r_lon = (
            integrate.quad(lambda o: _psd_longitudinal(o, sigma, length, v), 0, np.inf, weight="cos", wvar=tau)[0]
            if tau
            else integrate.quad(lambda o: _psd_longitudinal(o, sigma, length, v), 0, np.inf)[0]
        )
        a = v * tau / length
        assert r_lat == pytest.approx(sigma**2 * (1 - a / 2) * math.exp(-a), rel=1e-5, abs=1e-7)
        assert r_lon == pytest.approx(sigma**2 * math.exp(-a), rel=1e-5, abs=1e-7)


def test_low_altitude_scale_lengths_and_intensities():
    # MIL-HDBK-1797: L_w = h, L_u = h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W20,
    # sigma_u / sigma_w = 1 / (0.177 + 0.000823 h)^0.4 (h in ft); at 1 m, held at the 10 ft values.
    lu, lv, lw, su, sv, sw = W.dryden_low_altitude(100 * 0.3048, 10.0)
    assert lw == pytest.approx(100 * 0.3048) and sw == pytest.approx(1.0)
    assert lu == lv == pytest.approx(100 / 0.259300**1.2 * 0.3048, rel=1e-5)
    assert su == sv == pytest.approx(1.0 / 0.259300**0.4, rel=1e-5)
    assert W.dryden_low_altitude(1.0, 10.0) == W.dryden_low_altitude(3.048, 10.0)
    lu, _, lw, su, _, sw = W.dryden_low_altitude(1.0, 10.0)
    assert (
        lu == pytest.approx(23.0, abs=0.1) and lw == pytest.approx(3.048) and su / sw == pytest.approx(1.963, abs=1e-3)
    )


@pytest.mark.parametrize("every", [1, 10])
def test_dryden_variance_and_autocorrelation_within_statistical_bounds(every):
    """An ensemble of 4000 environments, each started from the stationary distribution: the
    sample variance and the lagged products of each component against R(tau) of the standard.
    The estimator of E[x(0) x(tau)] over N independent environments has a standard deviation of at
    most sigma^2 sqrt(2 / N); the bound is 5 of them. Drawn every physics step, and every tenth as
    the environments do (the lags then fall on draws, the first step between two)."""
    params = W.WindParams(mean=(5.0, 0.0, 0.0), w20=8.0)
    h, envs, steps = 0.01, 4000, 300
    out = _run(params, 1.0, h, envs, steps, every=every)
    lu, lv, lw, su, sv, sw = W.dryden_low_altitude(1.0, params.w20)
    v = params.convection_speed
    turb = out - np.array(params.mean)
    comps = ((0, su, lu, "u"), (1, sv, lv, "v"), (2, sw, lw, "w"))
    bound = 5 * math.sqrt(2 / envs)
    for k, sigma, length, name in comps:
        x = turb[:, :, k]
        for lag in (0, 30, 100, 250):  # 0, 0.3, 1, 2.5 s
            est = np.mean(x[:, 0] * x[:, lag])
            a = v * lag * h / length
            r = sigma**2 * (math.exp(-a) if name == "u" else (1 - a / 2) * math.exp(-a))
            assert abs(est - r) < bound * sigma**2, (name, lag, est, r)
    # The correlation time of w (lag of the first zero crossing of R_w: V tau / L_w = 2).
    x = turb[:, :, 2]
    corr = np.array([np.mean(x[:, 0] * x[:, j]) for j in range(0, steps, 5)]) / sw**2
    zero = 5 * h * np.argmax(corr < 0)
    assert zero == pytest.approx(2 * lw / v, abs=0.15)


@pytest.mark.parametrize("every", [1, 10])
def test_one_cosine_gust_shape_and_duration(every):
    params = W.WindParams(mean=(2.0, 0.0, 0.0), gust_amplitude=1.5, gust_length=4.0, gust_rate=1e3)
    h = 0.001  # with every = 10 the gust starts at a draw of the turbulence, the first step's here
    out = _run(params, 1.0, h, 1, 6000, every=every)[0] - np.array(params.mean)
    speed = np.linalg.norm(out[:, :2], axis=1)
    duration = 2 * params.gust_length / params.convection_speed  # 4 s
    t = h * np.arange(1, len(speed) + 1)
    first = t <= duration - h
    np.testing.assert_allclose(speed[first], 0.75 * (1 - np.cos(np.pi * 2.0 * t[first] / 4.0)), atol=1e-9)
    assert speed.max() == pytest.approx(1.5, abs=1e-6)
    assert np.all(out[:, 2] == 0.0)


def test_still_air_when_off_and_the_draws_are_per_environment():
    assert not W.WindParams().enabled
    params = W.WindParams(mean=(1.0, 2.0, 0.0), w20=5.0, gust_amplitude=1.0)
    a = _run(params, 1.0, 0.005, 70, 40, seed=3)  # >= 64 environments: the threaded loop
    b = _run(params, 1.0, 0.005, 70, 40, seed=3)
    assert np.array_equal(a, b)
    # Environment 5 alone, with its key and start, gives the bits it gets in the batch.
    c = W.model_coefficients(params, 1.0, 0.005)
    rng = np.random.default_rng(3)
    starts = np.stack([W.stationary_start(params, 1.0, rng) for _ in range(70)])
    keys = rng.integers(0, 2**63, size=70).astype(np.uint64)
    gust = np.array([[np.inf, 0.0, 0.0]])
    out = np.zeros((1, 40, 3))
    wind_step(np.array(params.mean), c, starts[5:6].copy(), gust, keys[5:6].copy(), np.zeros(1, np.uint64), 0.005, out)
    assert np.array_equal(out[0], a[5])


_M64 = (1 << 64) - 1


def _uniform_reference(key: int, counter: int) -> float:
    """SplitMix64's output function of ``key + counter * golden`` as a uniform in (0, 1), in Python integers."""
    z = (key + counter * 0x9E3779B97F4A7C15) & _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    z ^= z >> 31
    return ((z >> 11) + 0.5) * (1.0 / 9007199254740992.0)


def _wind_reference(mean, c, state, gust, key, steps, h):
    """One environment's wind, in plain Python: nine counters a physics step (the ninth unused),
    Box-Muller pairs from the first six, the gust's start and direction from the seventh and eighth;
    returns the wind (steps, 3) and how many gusts started."""
    u, v1, v2, w1, w2 = state
    tg, gx, gy = gust
    out, ctr, two_pi, gusts = [], 0, 2.0 * math.pi, 0
    for _ in range(steps):
        r = [_uniform_reference(key, ctr + j) for j in range(9)]
        ctr += 9
        m = [math.sqrt(-2.0 * math.log(r[j])) for j in (0, 2, 4)]
        n = (m[0] * math.cos(two_pi * r[1]), m[0] * math.sin(two_pi * r[1]), m[1] * math.cos(two_pi * r[3]))
        n += (m[1] * math.sin(two_pi * r[3]), m[2] * math.cos(two_pi * r[5]))
        u = c[W.C_U_A] * u + c[W.C_U_S] * n[0]
        cv, cw = c[W.C_V : W.C_V + 9], c[W.C_W : W.C_W + 9]
        v1, v2 = cv[0] * v1 + cv[1] * v2 + cv[4] * n[1], cv[2] * v1 + cv[3] * v2 + cv[5] * n[1] + cv[6] * n[2]
        w1, w2 = cw[0] * w1 + cw[1] * w2 + cw[4] * n[3], cw[2] * w1 + cw[3] * w2 + cw[5] * n[3] + cw[6] * n[4]
        tv, tw = cv[7] * v1 + cv[8] * v2, cw[7] * w1 + cw[8] * w2
        if tg == math.inf and r[6] < c[W.C_GUST_P]:
            tg, gx, gy = 0.0, math.cos(two_pi * r[7]), math.sin(two_pi * r[7])
            gusts += 1
        g = 0.0
        if tg != math.inf:
            tg += h
            if c[W.C_GUST_RATE] * tg >= two_pi:
                tg = math.inf
            else:
                g = 0.5 * c[W.C_GUST_AMP] * (1.0 - math.cos(c[W.C_GUST_RATE] * tg))
        ex, ey = c[W.C_DIR], c[W.C_DIR + 1]
        out.append((mean[0] + ex * u - ey * tv + g * gx, mean[1] + ey * u + ex * tv + g * gy, mean[2] + tw))
    return np.array(out), gusts


def test_the_compiled_draws_are_the_counter_streams_of_the_model():
    # Gusts every few seconds, so that the gust's draws are taken and skipped both.
    params = W.WindParams(mean=(1.0, 2.0, 0.0), w20=5.0, gust_amplitude=1.5, gust_length=1.0, gust_rate=2.0)
    h, envs, steps = 0.005, 3, 400
    c = W.model_coefficients(params, 1.0, h)
    rng = np.random.default_rng(11)
    state = np.stack([W.stationary_start(params, 1.0, rng) for _ in range(envs)])
    keys = rng.integers(0, 2**63, size=envs).astype(np.uint64)
    gust = np.tile([np.inf, 0.0, 0.0], (envs, 1))
    out = np.zeros((envs, steps, 3))
    counter = np.zeros(envs, np.uint64)
    wind_step(np.array(params.mean), c, state.copy(), gust, keys.copy(), counter, h, out)
    assert np.all(counter == 9 * steps)
    gusts = 0
    for e in range(envs):
        want, started = _wind_reference(params.mean, c, state[e], (math.inf, 0.0, 0.0), int(keys[e]), steps, h)
        assert np.array_equal(out[e], want), e
        gusts += started
    assert gusts > 0  # gusts started: the streams with and without the gust draws are both compared


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(mean=(1.0, 2.0)), "wind.mean must be three"),
        (dict(mean=(1.0, float("nan"), 0.0)), r"wind.mean\[1\]"),
        (dict(w20=-1.0), "wind.w20"),
        (dict(gust_length=0.0), "wind.gust_length"),
        (dict(gust_rate=-0.5), "wind.gust_rate"),
        (dict(sample_dt=0.0), "wind.sample_dt"),
        (dict(sample_dt=float("inf")), "wind.sample_dt"),
    ],
)
def test_wind_fields_are_validated(kwargs, match):
    from formation_env.validation import ConfigError

    with pytest.raises(ConfigError, match=match):
        W.WindParams(**kwargs)


def _turbulence_at_start(params, c, start):
    """The turbulence (earth frame, m/s) of the filters' state ``start`` (STATE_ROWS,): the model's
    outputs u, C_v x_v, C_w x_w, turned from the wind frame."""
    u = start[0]
    tv = c[W.C_V + 7] * start[1] + c[W.C_V + 8] * start[2]
    tw = c[W.C_W + 7] * start[3] + c[W.C_W + 8] * start[4]
    ex, ey = c[W.C_DIR], c[W.C_DIR + 1]
    return np.array([ex * u - ey * tv, ey * u + ex * tv, tw])


def test_turbulence_on_its_own_clock_is_the_process_at_its_period_and_linear_between():
    """Drawn every 10 physics steps of 10 ms, in calls that cut the sample intervals anywhere: at
    every tenth step the bits of the process stepped at 0.1 s, in between the straight line from
    the last sample (from the stationary start at the first) to the next."""
    params = W.WindParams(mean=(3.0, -1.0, 0.0), w20=8.0)
    h, every, envs, ticks = 0.01, 10, 5, 30
    c = W.model_coefficients(params, 1.0, every * h)
    rng = np.random.default_rng(4)
    starts = np.stack([W.stationary_start(params, 1.0, rng) for _ in range(envs)])
    keys = rng.integers(0, 2**63, size=envs).astype(np.uint64)

    def fresh():
        gust = np.tile([np.inf, 0.0, 0.0], (envs, 1))
        return starts.copy(), gust, keys.copy(), np.zeros(envs, np.uint64)

    coarse = np.zeros((envs, ticks, 3))
    wind_step(np.array(params.mean), c, *fresh(), every * h, coarse)
    state, gust, key, counter = fresh()
    samples = np.zeros((envs, W.SAMPLE_ROWS))
    pieces = []
    for n in (7, 13, 10, 1, 269):  # 300 physics steps in calls of any length
        out = np.zeros((envs, n, 3))
        wind_step(np.array(params.mean), c, state, gust, key, counter, h, out, every, samples)
        pieces.append(out)
    fine = np.concatenate(pieces, axis=1)
    assert np.array_equal(fine[:, every - 1 :: every], coarse)
    assert np.all(counter == 9 * ticks)
    t = h * np.arange(1, ticks * every + 1)
    for e in range(envs):
        knots = np.vstack([np.array(params.mean) + _turbulence_at_start(params, c, starts[e]), coarse[e]])
        for k in range(3):
            line = np.interp(t, every * h * np.arange(ticks + 1), knots[:, k])
            np.testing.assert_allclose(fine[e, :, k], line, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [8, 9, 10])
def test_sampling_the_turbulence_every_tenth_step_moves_a_crazyflie_by_millimetres(seed):
    """The strong-wind scenarios' turbulence (3 m/s mean, W20 = 7.7 m/s), drawn every 10 ms physics
    step, and the same realisation sampled every 0.1 s and made linear in between (what the
    environment flies): a Crazyflie holding its position under the two for 20 s stays within 1 cm
    of itself (the physics step's own criterion, docs/physics.md), while the wind moves it by
    decimetres. What the line leaves out, the bridge between two samples, is 0.1-0.2 m/s."""
    from formation_env.airframe_sim import fly
    from formation_env.airframes import CRAZYFLIE, CRAZYFLIE_QUAD, CRAZYFLIE_SIM_DT
    from formation_env.control import SETPOINT_DIM
    from formation_env.dynamics import STATE_DIM

    params = W.WindParams(mean=(0.0, 3.0, 0.0), w20=7.7)
    h, every, steps = CRAZYFLIE_SIM_DT, 10, 2000
    c = W.model_coefficients(params, 1.0, h)
    rng = np.random.default_rng(seed)
    start = W.stationary_start(params, 1.0, rng)[None]
    key = rng.integers(0, 2**63, size=1).astype(np.uint64)
    # The physics steps' wind; its every tenth value is the process at 0.1 s (the filters are
    # Markov and sampled exactly), so the line through those is the sampled flight's wind.
    fine = np.zeros((1, steps, 3))
    wind_step(
        np.array(params.mean), c, start.copy(), np.array([[np.inf, 0.0, 0.0]]), key, np.zeros(1, np.uint64), h, fine
    )
    knots = np.vstack([np.array(params.mean) + _turbulence_at_start(params, c, start[0]), fine[0, every - 1 :: every]])
    t = h * np.arange(1, steps + 1)
    sampled = np.stack([np.interp(t, every * h * np.arange(len(knots)), knots[:, k]) for k in range(3)], axis=1)
    left_out = np.sqrt(np.mean((sampled - fine[0]) ** 2, axis=0))
    assert np.all((0.05 < left_out) & (left_out < 0.3)), left_out
    paths = []
    for wind in (fine[0], sampled):
        s = np.zeros((1, STATE_DIM))
        s[0, 2] = 1.0
        speeds = np.full((1, 4), CRAZYFLIE.hover_speed(CRAZYFLIE_QUAD))
        sp = np.zeros((1, SETPOINT_DIM))
        sp[0, :3] = s[0, :3]
        path = []
        for i in range(0, steps, every):
            fly(s, speeds, sp, dt=h, substeps=every, wind=wind[i : i + every])
            path.append(s[0, :3].copy())
        paths.append(np.array(path))
    assert np.abs(paths[0] - paths[0][0]).max() > 0.1  # the wind moves it by decimetres
    assert np.abs(paths[0] - paths[1]).max() < 0.01


def test_the_sample_period_is_whole_physics_steps_and_defaults_to_a_tenth_of_a_second():
    from formation_env.scenarios import make_config
    from formation_env.validation import ConfigError

    strong = {"mean": (0.0, 3.0, 0.0), "w20": 7.7}
    assert make_config("cf_paper", wind=strong).wind_every == 10  # 0.1 s of 10 ms steps
    fine_step = dict(sim_dt=0.03, control_dt=0.03, ctrl_dt=0.12)
    assert make_config("cf_paper", wind=strong, **fine_step).wind_every == 3  # the most within 0.1 s
    assert make_config("cf_paper", wind=strong, sim_dt=0.06, control_dt=0.06, ctrl_dt=0.12).wind_every == 1
    assert make_config("cf_paper", wind={**strong, "sample_dt": 0.01}).wind_every == 1
    assert make_config("cf_paper", wind={**strong, "sample_dt": 0.25}).wind_every == 25  # across agent steps
    with pytest.raises(ConfigError, match=r"wind.sample_dt \(0.015 s\) must be a whole multiple of sim_dt \(0.01 s\)"):
        make_config("cf_paper", wind={**strong, "sample_dt": 0.015})
