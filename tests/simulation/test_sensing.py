"""The sensing model (formation_env.sensing, kernels/perturb.py): noise, bias, latency, levels.

Independent computations: the white noise's mean and variance against the normal and
chi-square sampling laws (scipy.stats), its distribution by a Kolmogorov-Smirnov test; the
Gauss-Markov bias against its analytic stationary variance and autocorrelation
``phi^L = exp(-L dt / tau)`` (Maybeck 1979, sec. 4.11), the correlation by Fisher's z; the exact
delay in steps against a twin core without latency fed the same (shifted) inputs.
"""

import warnings

import numpy as np
import pytest
from scipy import stats

import formation_env
from formation_env.actions import ACTION_TYPES
from formation_env.config import ConfigError
from formation_env.core import FormationCore
from formation_env.guidance import residual_guidance
from formation_env.kernels.perturb import ZIG_R, normals_kernel
from formation_env.observations import ObservationLayout
from formation_env.randomisation import generator_table
from formation_env.scenarios import make_config
from formation_env.scenarios.airframes import STRONG_WIND
from formation_env.sensing import (
    COMPONENT_QUANTITY,
    QUANTITIES,
    Sensing,
    SensingNoise,
    entry_maps,
    hold_action,
    normals_reference,
    perturb_reference,
)

ALPHA = 1e-6  # per statistical check: the suite's false-alarm rate stays negligible
LAYOUT = ObservationLayout(num_neighbors=2, num_obstacles=2, sensing_radius=2.0)


def _true_obs(b, n, layout=LAYOUT):
    """Observations (B, N, D) away from every clip bound: the first neighbour and obstacle slots
    present (obstacle radius 1 m), the second empty."""
    o = np.zeros((b, n, layout.dim), dtype=np.float32)
    o[..., 15] = 1.0  # altitude
    o[..., 6] = 0.5  # slot velocity x
    nb = layout.neighbor_slice.start
    o[..., nb + 6] = 1.0
    ob = layout.obstacle_slice.start
    o[..., ob + 2] = 1.0
    o[..., ob + 3] = 1.0
    return o


def _run(noise, b, n, steps, dt=0.1, seed=0):
    """``steps`` perturbed copies of the same true observations; returns (true, (T, B, N, D), sensing)."""
    s = Sensing(noise, LAYOUT, b, n, dt, lambda dim: np.zeros(dim))
    rngs = [np.random.default_rng(seed + e) for e in range(b)]
    true = _true_obs(b, n)
    out = []
    o = true.copy()
    s.reset(o, np.arange(b), generator_table(rngs))
    out.append(o)
    for _ in range(steps - 1):
        o = true.copy()
        out.append(s.observe(o, np.ones((b, n), dtype=bool)))
    return true, np.stack(out), s


def _entries(name):
    m = entry_maps(LAYOUT)
    return np.flatnonzero(m.quantity == QUANTITIES.index(name))


WHITE = dict(
    position=0.05,
    velocity=0.1,
    attitude=0.02,
    rate=0.2,
    altitude=0.03,
    neighbor_position=0.07,
    neighbor_velocity=0.15,
    obstacle_position=0.04,
    obstacle_radius=0.01,
)


def test_white_noise_mean_variance_and_law_per_quantity():
    true, obs, _ = _run(SensingNoise(**WHITE), b=40, n=3, steps=150)
    dev = (obs - true).astype(np.float64)
    presence = entry_maps(LAYOUT).presence
    for name, sd in WHITE.items():
        cols = [c for c in _entries(name) if presence[c] < 0 or true[0, 0, presence[c]] == 1.0]  # present slots
        x = dev[..., cols].ravel()
        n = len(x)
        z = stats.norm.ppf(1 - ALPHA / 2)
        assert abs(x.mean()) < z * sd / np.sqrt(n), name  # float32 rounding: < 1e-7 relative
        lo, hi = stats.chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], n - 1)
        assert lo < (n - 1) * x.var(ddof=1) / sd**2 < hi, name
    x = dev[..., _entries("velocity")].ravel() / WHITE["velocity"]
    assert stats.kstest(x, "norm").pvalue > ALPHA


def test_the_streams_normal_deviates_are_standard_normal_to_the_tails():
    n = 400_000
    z = np.empty(n)
    end = normals_kernel(np.array([12345], dtype=np.uint64), z)
    assert stats.kstest(z, "norm").pvalue > ALPHA
    zc = stats.norm.ppf(1 - ALPHA / 2)
    assert abs(z.mean()) < zc / np.sqrt(n)
    lo, hi = stats.chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], n)
    assert lo < (z**2).sum() < hi
    assert abs(stats.kurtosis(z)) < zc * np.sqrt(24 / n)  # excess kurtosis 0, its sampling sd sqrt(24/n)
    assert abs(np.corrcoef(z[1:], z[:-1])[0, 1]) < zc / np.sqrt(n)  # successive deviates uncorrelated
    # The ziggurat's tail beyond its base strip (|z| > 3.44): as often as the normal law says.
    p = 2 * stats.norm.sf(ZIG_R)
    k = int((np.abs(z) > ZIG_R).sum())
    assert stats.binomtest(k, n, p).pvalue > ALPHA
    tail = np.abs(z[np.abs(z) > ZIG_R])  # and shaped as the normal's tail (a truncated normal)
    assert stats.kstest(tail, stats.truncnorm(ZIG_R, np.inf).cdf).pvalue > ALPHA
    m = n // 100
    ref, ref_end = normals_reference(12345, m)  # the plain-Python ziggurat
    np.testing.assert_allclose(z[:m], ref, rtol=1e-13, atol=1e-15)
    assert int(normals_kernel(np.array([12345], dtype=np.uint64), np.empty(m))) == ref_end
    assert int(end) != ref_end


def test_exact_entries_stay_exact_and_empty_slots_zero():
    true, obs, _ = _run(SensingNoise(**WHITE, position_bias=0.1, neighbor_position_bias=0.1), b=4, n=3, steps=20)
    m = entry_maps(LAYOUT)
    exact = np.flatnonzero(m.quantity < 0)  # slot velocity, presence flags
    assert np.array_equal(obs[..., exact], np.broadcast_to(true[..., exact], obs[..., exact].shape))
    nb2 = LAYOUT.neighbor_slice.start + 7
    ob2 = LAYOUT.obstacle_slice.start + 4
    assert not obs[..., nb2 : nb2 + 7].any() and not obs[..., ob2 : ob2 + 4].any()  # empty: zeros
    low, high = LAYOUT.limits
    assert np.all(obs >= low) and np.all(obs <= high)


def test_values_are_clipped_to_the_observation_space():
    true, obs, _ = _run(SensingNoise(obstacle_radius=5.0, position=500.0), b=4, n=3, steps=10)
    low, high = LAYOUT.limits
    assert np.all(obs >= low) and np.all(obs <= high)
    assert (obs[..., 0] == high[0]).any() and (obs[..., 0] == low[0]).any()
    assert (obs[..., LAYOUT.obstacle_slice.start + 2] == 0.0).any()  # a radius is never negative


def test_gauss_markov_bias_variance_and_autocorrelation():
    sd, tau, dt = 0.3, 1.0, 0.1
    noise = SensingNoise(**{f"{q}_bias": sd for q in QUANTITIES}, bias_time=tau)
    steps = 61
    true, obs, s = _run(noise, b=200, n=4, steps=steps, dt=dt)
    presence = entry_maps(LAYOUT).presence
    cols = [c for c in np.flatnonzero(entry_maps(LAYOUT).quantity >= 0) if presence[c] < 0 or true[0, 0, presence[c]]]
    assert len(cols) == len(COMPONENT_QUANTITY)  # the present slots show every bias component once
    chains = (obs - true)[..., cols].astype(np.float64).reshape(steps, -1)  # the bias alone: 17600 chains
    m = chains.shape[1]
    lo, hi = stats.chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], m)
    for t in (0, steps - 1):  # stationary from the reset on: Var b_t = sd^2
        assert lo < (chains[t] ** 2).sum() / sd**2 < hi
    phi = np.exp(-dt / tau)
    z = stats.norm.ppf(1 - ALPHA / 2)
    for lag in (1, 5, 20):
        r = np.corrcoef(chains[0], chains[lag])[0, 1]
        assert abs(np.arctanh(r) - np.arctanh(phi**lag)) < z / np.sqrt(m - 3), lag
    # The innovations b_{t+1} - phi b_t: white, of variance sd^2 (1 - phi^2), over every step.
    e = (chains[1:] - phi * chains[:-1]).ravel()
    k = len(e)
    lo, hi = stats.chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], k)
    assert lo < (e**2).sum() / (sd**2 * (1 - phi**2)) < hi
    # One bias per sensor: every neighbour (and obstacle) slot shows the same one.
    nb = LAYOUT.neighbor_slice.start
    assert np.allclose(s.bias[:, 13:16].reshape(-1), (obs - true)[-1][..., nb : nb + 3].reshape(-1), atol=1e-6)


@pytest.mark.parametrize(
    "noise",
    [
        SensingNoise(**WHITE, **{f"{q}_bias": 0.05 * (k + 1) for k, q in enumerate(QUANTITIES)}, bias_time=3.0),
        SensingNoise(position=0.01, neighbor_velocity=0.2, position_bias=0.1, obstacle_radius_bias=0.05),  # some off
    ],
)
def test_kernel_matches_the_numpy_reference(noise):
    b, n = 3, 4
    s = Sensing(noise, LAYOUT, b, n, 0.1, lambda dim: np.zeros(dim))
    rngs = [np.random.default_rng(e) for e in range(b)]
    true = _true_obs(b, n)
    o = true.copy()
    s.reset(o, np.arange(b), generator_table(rngs))
    low, high = LAYOUT.limits
    sensed = np.ones((b, n), dtype=bool)
    sensed[1, 2] = False
    for _ in range(4):
        states, biases = s.rng.copy(), s.bias.copy().reshape(b, n, -1)
        o = true.copy()
        o[1, 2] = 0.0
        got = s.observe(o, sensed)
        for e in range(b):
            ref, ref_bias, end = perturb_reference(
                true[e] * sensed[e][:, None],
                sensed[e],
                False,
                biases[e],
                int(states[e]),
                s.white[e],
                s.bias_sd[e],
                s.phi,
                s.drive,
                s.maps,
                s.white_on,
                s.bias_on,
                low,
                high,
            )
            assert end == int(s.rng[e])
            np.testing.assert_allclose(s.bias.reshape(b, n, -1)[e], ref_bias, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(got[e], ref, rtol=1e-6, atol=1e-7)
    assert not got[1, 2].any()  # not sensed: untouched zeros


def test_the_default_draws_nothing_and_changes_nothing():
    cfg = make_config("paper_obstacle")
    assert not cfg.sensing.active and not cfg.sensing.noisy
    core = FormationCore(cfg, 2)
    assert core._sensing is None
    core.reset(seeds=[1, 2])
    before = [r.bit_generator.state for r in core.rngs]
    for _ in range(5):
        core.step(np.zeros((2, 3, 3)))
    assert [r.bit_generator.state for r in core.rngs] == before
    lat = FormationCore(make_config("paper_obstacle", sensing=dict(observation_latency=2)), 2)
    lat.reset(seeds=[1, 2])
    before = [r.bit_generator.state for r in lat.rngs]
    lat.step(np.zeros((2, 3, 3)))
    assert [r.bit_generator.state for r in lat.rngs] == before  # latency alone draws nothing
    noisy = FormationCore(make_config("paper_obstacle_noisy"), 2)
    noisy.reset(seeds=[1, 2])
    plain = FormationCore(cfg, 2)
    plain.reset(seeds=[1, 2])
    assert np.array_equal(noisy.state, plain.state)  # the sensing draws come after the starts'


def _twins(over_a, over_b, action_type="position", b=2, seeds=(3, 4), scenario="paper_obstacle"):
    cores = [FormationCore(make_config(scenario, action_type=action_type, **o), b) for o in (over_a, over_b)]
    first = [c.reset(seeds=list(seeds)) for c in cores]
    return cores, first


@pytest.mark.parametrize("noise", [{}, dict(position=0.05, neighbor_position=0.1, position_bias=0.05)])
def test_observation_latency_is_exactly_k_agent_steps(noise):
    k = 3
    (lat, ref), (o_lat, o_ref) = _twins(dict(sensing=dict(noise, observation_latency=k)), dict(sensing=noise))
    ref_obs = [o_ref]
    hold = np.zeros((2, 3, 3))  # the flight does not depend on what is observed
    for t in range(12):
        r_lat, r_ref = lat.step(hold), ref.step(hold)
        ref_obs.append(r_ref.obs)
        assert np.array_equal(r_lat.obs, ref_obs[max(t + 1 - k, 0)]), t
        assert np.array_equal(lat.state, ref.state)


@pytest.mark.parametrize("scenario", ["paper_obstacle", "cf_paper"])
@pytest.mark.parametrize("agent_steps,substeps", [(0, 2), (1, 3), (2, 1)])
def test_observation_delay_within_an_agent_step_is_exactly_d_physics_steps(scenario, agent_steps, substeps):
    # The twin's agent step is one physics step, so it observes the truth at every physics step;
    # under thrust_torque's zero-order hold, five of its steps fly one of the delayed core's.
    sensing = dict(observation_latency=agent_steps, observation_substeps=substeps)
    base = make_config(scenario, action_type="thrust_torque")
    s = 5
    delayed = FormationCore(
        make_config(scenario, action_type="thrust_torque", ctrl_dt=s * base.sim_dt, sensing=sensing), 2
    )
    twin = FormationCore(make_config(scenario, action_type="thrust_torque", ctrl_dt=base.sim_dt), 2)
    assert delayed.config.substeps == s and twin.config.substeps == 1
    first = delayed.reset(seeds=[3, 4])
    truth = [twin.reset(seeds=[3, 4])]  # truth[j]: the observation of physics step j
    c = delayed.config
    hold = hold_action(
        delayed._command, c.quad.mass, c.quad.g, 4, hover_speed=c.rotors.hover_speed(c.quad) if c.rotor_level else 0.0
    )
    rng = np.random.default_rng(5)
    d = agent_steps * s + substeps
    for t in range(1, 9):
        a = hold + rng.uniform(-0.02, 0.02, (2, 3, 4))
        got = delayed.step(a).obs
        for _ in range(s):
            truth.append(twin.step(a).obs)
        assert np.array_equal(delayed.state, twin.state), t
        want = truth[t * s - d] if t * s >= d else first
        assert np.array_equal(got, want), (t, d)
        assert not np.array_equal(got, truth[t * s])  # the delay shows


@pytest.mark.parametrize("scenario", ["paper_obstacle", "cf_paper", "cf_paper_strong_wind"])
@pytest.mark.parametrize("agent_steps,substeps,observed", [(0, 2, 0), (1, 3, 0), (0, 2, 1), (0, 3, 4), (1, 1, 2)])
def test_action_delay_within_an_agent_step_is_exactly_d_physics_steps(scenario, agent_steps, substeps, observed):
    # As above: the twin's agent step is one physics step and it takes each action without delay.
    # The delayed core flies the action given agent_steps agent steps earlier from physics step
    # ``substeps`` of each agent step on, the one given a step before that until then (the hold
    # before an episode has given them); with observation_substeps its observed state lies before
    # or after the switch.
    wind = {"wind": dict(STRONG_WIND)} if scenario.endswith("strong_wind") else {}
    name = scenario.removesuffix("_strong_wind")
    sensing = dict(action_latency=agent_steps, action_substeps=substeps, observation_substeps=observed)
    base = make_config(name, action_type="thrust_torque")
    s = 5
    delayed = FormationCore(
        make_config(name, action_type="thrust_torque", ctrl_dt=s * base.sim_dt, sensing=sensing, **wind), 2
    )
    twin = FormationCore(make_config(name, action_type="thrust_torque", ctrl_dt=base.sim_dt, **wind), 2)
    delayed.reset(seeds=[3, 4])
    truth = [twin.reset(seeds=[3, 4])]
    c = delayed.config
    hold = hold_action(
        delayed._command, c.quad.mass, c.quad.g, 4, hover_speed=c.rotors.hover_speed(c.quad) if c.rotor_level else 0.0
    )
    rng = np.random.default_rng(5)
    given = [hold + rng.uniform(-0.02, 0.02, (2, 3, 4)) for _ in range(8)]

    def applied(t):
        return given[t] if t >= 0 else np.broadcast_to(hold, (2, 3, 4))

    for t in range(8):
        got = delayed.step(given[t]).obs
        for i in range(s):
            truth.append(twin.step(applied(t - agent_steps - (i < substeps))).obs)
        assert np.array_equal(delayed.state, twin.state), t
        assert np.array_equal(got, truth[(t + 1) * s - observed] if observed else truth[(t + 1) * s]), t


@pytest.mark.parametrize("scenario", ["paper_obstacle", "cf_paper"])
@pytest.mark.parametrize("agent_steps,substeps", [(0, 2), (1, 3)])
def test_a_delayed_position_setpoint_keeps_its_target_past_the_agent_step(scenario, agent_steps, substeps):
    # ``position`` is relative to the quadrotor where the action takes over (physics step
    # ``substeps`` of the agent step); until the next one takes over, the quadrotor flies to that
    # same point. The twin (one physics step an agent step) is given that absolute target, as a
    # setpoint relative to where it is at each physics step: the same flight up to rounding.
    sensing = dict(action_latency=agent_steps, action_substeps=substeps)
    base = make_config(scenario, action_type="position")
    s = 5
    delayed = FormationCore(make_config(scenario, ctrl_dt=s * base.sim_dt, sensing=sensing), 2)
    twin = FormationCore(make_config(scenario, ctrl_dt=base.sim_dt), 2)
    delayed.reset(seeds=[3, 4])
    twin.reset(seeds=[3, 4])
    scale = np.array(delayed.config.position_range)[[0, 0, 1]]
    rng = np.random.default_rng(6)
    given = [rng.uniform(-0.3, 0.3, (2, 3, 3)) for _ in range(8)]
    target = twin.state[..., :3].copy()  # the hold: a setpoint at the quadrotor from the start
    for t in range(8):
        delayed.step(given[t])
        for i in range(s):
            if i == substeps:
                a = given[t - agent_steps] if t >= agent_steps else np.zeros((2, 3, 3))
                target = twin.state[..., :3] + a * scale
            twin.step((target - twin.state[..., :3]) / scale)
        np.testing.assert_allclose(delayed.state, twin.state, rtol=0, atol=1e-9, err_msg=str(t))
    assert np.abs(delayed.state[..., :2] - twin.state[..., :2]).max() < 1e-9 < np.abs(twin.state[..., 3:6]).max()


@pytest.mark.parametrize(
    "action_type,scenario",
    [("position", "paper_obstacle"), ("thrust_torque", "paper_obstacle"), ("rotor_speed", "cf_paper")],
)
def test_action_latency_is_exactly_k_agent_steps(action_type, scenario):
    k = 2
    (lat, ref), _ = _twins(dict(sensing=dict(action_latency=k)), {}, action_type, scenario=scenario)
    dim = ACTION_TYPES[action_type].dim
    c = lat.config
    hover = c.rotors.hover_speed(c.quad) if c.rotor_level else 0.0
    hold = hold_action(lat._command, c.quad.mass, c.quad.g, dim, hover_speed=hover)
    rng = np.random.default_rng(0)
    given = [rng.uniform(-0.3, 0.3, (2, 3, dim)) for _ in range(10)]
    for t, a in enumerate(given):
        lat.step(a)
        ref.step(np.broadcast_to(hold, a.shape) if t < k else given[t - k])
        assert np.array_equal(lat.state, ref.state), t
    if action_type == "thrust_torque":  # the hold is the hover thrust: u1 = m g
        half = 0.5 * c.limits.max_thrust(c.quad)
        assert (hold[0] + 1.0) * half == pytest.approx(c.quad.mass * c.quad.g)
    if action_type == "rotor_speed":  # the hold is every rotor at the speed whose four thrusts are m g
        r = c.rotors
        w = 0.5 * (r.speed_max + r.speed_min) + hold * 0.5 * (r.speed_max - r.speed_min)
        assert 4 * (r.thrust_lin * w + r.thrust_quad * w * w) == pytest.approx(np.full(4, c.quad.mass * c.quad.g))


def _rollout(core, seeds, steps=25):
    rng = np.random.default_rng(11)
    out = [core.reset(seeds=seeds).copy()]
    for _ in range(steps):
        r = core.step(rng.uniform(-1, 1, (core.num_envs, core.num_agents, core.action_dim)))
        out += [r.obs.copy(), core.state.copy(), r.real.copy()]
        if r.done.any():
            core.reset(mask=r.done)
    return out


@pytest.mark.parametrize("action_type", ["position", "apf_residual"])
def test_same_seed_same_bits_and_batch_equals_single_with_noise_on(action_type):
    sensing = dict(
        make_config("forest_noisy").sensing.as_dict(), action_latency=1, observation_substeps=2, action_substeps=3
    )
    over = dict(action_type=action_type, sensing=sensing)
    cfg = make_config("forest_noisy", **over)
    seeds = [5, 6, 7]
    a = _rollout(FormationCore(cfg, 3), seeds)
    b = _rollout(FormationCore(cfg, 3), seeds)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    batch = FormationCore(cfg, 3)
    ones = [FormationCore(cfg, 1) for _ in seeds]
    ob = batch.reset(seeds=seeds)
    os_ = [c.reset(seeds=[s]) for c, s in zip(ones, seeds)]
    assert all(np.array_equal(ob[e], os_[e][0]) for e in range(3))
    rng = np.random.default_rng(2)
    for _ in range(20):
        act = rng.uniform(-1, 1, (3, 3, batch.action_dim))
        rb = batch.step(act)
        for e, c in enumerate(ones):
            r1 = c.step(act[e : e + 1])
            assert np.array_equal(rb.obs[e], r1.obs[0]) and np.array_equal(batch.state[e], c.state[0])
        if rb.done.any():
            break
    assert not np.array_equal(
        a[1], _rollout(FormationCore(make_config("forest", action_type=action_type), 3), seeds)[1]
    )


def test_residual_guidance_reads_the_perturbed_observation():
    cfg = make_config("forest_noisy", action_type="apf_residual")
    core = FormationCore(cfg, 4)
    core.reset(seeds=[0, 1, 2, 3])
    for _ in range(15):
        r = core.step(np.zeros((4, 3, 3)))
    layout = cfg.observation_layout
    base, acts = residual_guidance(r.obs, layout, cfg)
    g = layout.guidance_slice
    low, high = layout.limits
    live = r.active & ~r.terminated
    np.testing.assert_allclose(
        r.obs[..., g.start : g.start + 3][live], np.clip(base, low[g][:3], high[g][:3])[live], atol=1e-6
    )
    np.testing.assert_array_equal(core._action_cache.base[live], base[live])
    true = core.observe()  # the true look differs: the guidance is not computed from the truth
    assert not np.array_equal(true[..., : g.start][live], r.obs[..., : g.start][live])


def test_levels_drawn_per_episode_within_range_and_reported():
    cfg = make_config("paper_obstacle_noisy")
    lo, hi = cfg.sensing.level_range
    env = formation_env.parallel_env("paper_obstacle_noisy")
    _, infos = env.reset(seed=3)
    first = infos["quad_0"]["formation_randomisation"]["sensing"]
    scales = np.array([first[f"{q}_scale"] for q in QUANTITIES])
    assert np.all((scales >= lo) & (scales <= hi)) and len(set(scales.tolist())) == len(QUANTITIES)
    assert first["position"] == pytest.approx(cfg.sensing.position * first["position_scale"])
    _, again = env.reset(seed=3)
    assert again["quad_0"]["formation_randomisation"] == infos["quad_0"]["formation_randomisation"]
    _, other = env.reset(seed=4)
    assert other["quad_0"]["formation_randomisation"] != infos["quad_0"]["formation_randomisation"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while env.agents:
            _, _, _, _, step_infos = env.step({a: np.zeros(3, dtype=np.float32) for a in env.agents})
    assert step_infos["quad_0"]["formation_randomisation"] == other["quad_0"]["formation_randomisation"]
    plain = formation_env.parallel_env("paper_obstacle")
    assert "formation_randomisation" not in plain.reset(seed=0)[1]["quad_0"]


@pytest.mark.parametrize(
    "sensing,match",
    [
        (dict(position=-0.1), r"sensing: SensingNoise.position must be a finite number in \[0, 1e\+06\], got -0.1"),
        (dict(rate_bias=np.inf), "SensingNoise.rate_bias"),
        (dict(bias_time=0.0), r"SensingNoise.bias_time must be a finite number in \(0, 1e\+06\], got 0.0"),
        (dict(observation_latency=1.5), "SensingNoise.observation_latency must be agent steps"),
        (dict(action_latency=-1), "SensingNoise.action_latency must be agent steps in"),
        (dict(observation_substeps=-1), "SensingNoise.observation_substeps must be physics steps"),
        (
            dict(observation_substeps=5),
            r"observation_substeps=5 physics steps must be fewer than .* = 5\); valid: 0 to 4",
        ),
        (dict(action_substeps=2.5), "SensingNoise.action_substeps must be physics steps"),
        (
            dict(action_substeps=5),
            r"action_substeps=5 physics steps must be fewer than .* = 5\); valid: 0 to 4, .* as action_latency",
        ),
        (dict(level_range=(2.0, 1.0)), "level_range must have low <= high"),
        (dict(level_range=(-1.0, 1.0)), "level_range"),
        (dict(colour=1.0), "unknown sensing key"),
    ],
)
def test_invalid_sensing_settings_name_the_field_and_value(sensing, match):
    with pytest.raises((ConfigError, TypeError), match=match):
        make_config("paper_obstacle", sensing=sensing)


def test_components_cover_each_quantity():
    assert sorted(set(COMPONENT_QUANTITY.tolist())) == list(range(len(QUANTITIES)))


def test_a_large_batch_threaded_equals_single_envs_with_noise_on():
    from formation_env.kernels import PARALLEL_THRESHOLD

    cfg = make_config(
        "paper_obstacle_noisy", sensing=dict(make_config("paper_obstacle_noisy").sensing.as_dict(), action_latency=2)
    )
    b = PARALLEL_THRESHOLD // cfg.num_agents + 7  # the threaded kernels
    seeds = [200 + e for e in range(b)]
    batch = FormationCore(cfg, b)
    batch.reset(seeds=seeds)
    checked = [0, b // 2, b - 1]
    ones = {e: FormationCore(cfg, 1) for e in checked}
    for e, c in ones.items():
        c.reset(seeds=[seeds[e]])
    rng = np.random.default_rng(1)
    for _ in range(30):
        act = rng.uniform(-0.5, 0.5, (b, 3, 3))
        r = batch.step(act)
        for e, c in ones.items():
            r1 = c.step(act[e : e + 1])
            assert np.array_equal(r.obs[e], r1.obs[0]) and np.array_equal(batch.state[e], c.state[0])
