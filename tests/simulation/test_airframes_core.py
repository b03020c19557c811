"""The Crazyflie airframe in the batched core: config resolution and validation, determinism with
wind on (same seed same bits, a batch equals single environments, serial equals threaded), the
physics step's convergence, the global state, and the paper's airframe untouched."""

import dataclasses

import numpy as np
import pytest

import formation_env
from baselines import APFPDPolicy
from baselines.evaluate import config_for, run_episodes
from baselines.reference_scores import SHIPPED_MODEL
from baselines.sb3_policy import load_meta
from formation_env import airframes as AF
from formation_env.control import Gains
from formation_env.core import FormationCore
from formation_env.dynamics import QuadParams
from formation_env.validation import ConfigError


def test_the_paper_airframe_is_the_default_and_has_no_rotor_state():
    cfg = formation_env.make_config("paper_obstacle")
    assert cfg.airframe == "paper" and not cfg.rotor_level and not cfg.wind.enabled
    core = FormationCore(cfg, 2)
    assert core.rotor_level is None and core.state_dim == 3 * 13 + 5 + 4 * core.obstacles.shape[1]


def test_crazyflie_takes_its_own_parameters_where_the_config_leaves_the_papers():
    cfg = formation_env.make_config("cf_paper")
    assert cfg.quad == AF.CRAZYFLIE_QUAD and cfg.gains == AF.CRAZYFLIE_GAINS and cfg.limits == AF.CRAZYFLIE_LIMITS
    assert cfg.sim_dt == AF.CRAZYFLIE_SIM_DT
    own = formation_env.make_config(
        "cf_paper", sim_dt=0.0025, quad={"mass": 0.035, "ixx": 1.7e-5, "iyy": 1.7e-5, "izz": 3e-5}
    )
    assert own.sim_dt == 0.0025 and own.quad.mass == 0.035
    # The cascade keeps its period under a finer physics step, and runs every step of a coarser one.
    assert (cfg.control_dt, cfg.control_every) == (AF.CRAZYFLIE_CONTROL_DT, 1)
    assert (own.control_dt, own.control_every) == (AF.CRAZYFLIE_CONTROL_DT, 4)
    coarse = formation_env.make_config("cf_paper", sim_dt=0.02)
    assert (coarse.control_dt, coarse.control_every) == (0.02, 1)
    assert formation_env.make_config("paper_obstacle").control_dt is None
    assert own.gains == AF.crazyflie_gains(own.quad) and own.limits == AF.crazyflie_limits(own.quad)


def test_a_vehicle_field_given_is_flown_as_given_whatever_its_value():
    # Given explicitly, the paper's own step is the Crazyflie's step (it used to become 5 ms).
    assert formation_env.make_config("cf_paper", sim_dt=AF.PAPER_SIM_DT).sim_dt == AF.PAPER_SIM_DT
    # The paper's gains, given, are the paper's (stiff for the Crazyflie's inertia: refused).
    with pytest.raises(
        ConfigError,
        match=r"gains kp_phi=2.2016, kd_phi=0.24768 .* diverge with the cascade evaluated every control_dt=0.01 s",
    ):
        formation_env.make_config("cf_paper", gains=Gains())
    # A mapping replaces those fields of the airframe's own, and the rest stay the airframe's.
    heavier = formation_env.make_config("cf_paper", quad={"mass": 0.04}, gains={"kp_x": 2.0})
    assert heavier.quad == dataclasses.replace(AF.CRAZYFLIE_QUAD, mass=0.04)
    assert heavier.gains == dataclasses.replace(AF.crazyflie_gains(heavier.quad), kp_x=2.0)
    assert formation_env.make_config("paper_obstacle", quad={"mass": 0.6}).quad == QuadParams(mass=0.6)
    # The paper's quadrotor on the Crazyflie's rotors cannot hover: said, not replaced.
    with pytest.raises(
        ConfigError, match=r"limits: airframe 'crazyflie' sizes its own .*thrust_to_weight must exceed 1"
    ):
        formation_env.make_config("cf_paper", quad=QuadParams())


def test_a_saved_model_does_not_bring_its_physics_step(tmp_path, copy_model):
    # Older models' JSONs record the paper's 0.02 s; the Crazyflie scenario keeps its 10 ms.
    env = {**load_meta(SHIPPED_MODEL)["env"], "sim_dt": AF.PAPER_SIM_DT}
    model = copy_model(SHIPPED_MODEL, tmp_path / "older.zip", env=env)
    cfg = config_for(model, "cf_forest_strong_wind")
    assert cfg.sim_dt == AF.CRAZYFLIE_SIM_DT and cfg.action_type == "apf_residual" and cfg.num_neighbors == 2
    assert config_for(model, "cf_paper", sim_dt=0.01).sim_dt == 0.01


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(airframe="tello"), r"unknown airframe 'tello'; valid: \['paper', 'crazyflie'\]"),
        (dict(wind={"mean": (1.0, 0.0, 0.0)}), "airframe 'paper' has no drag model"),
        (dict(action_type="rotor_speed"), "action_type 'rotor_speed' commands rotors"),
        (dict(airframe="crazyflie", wind={"gusts": 1.0}), r"unknown wind key\(s\) \['gusts'\]"),
        (dict(airframe="crazyflie", rotors={"motor_tau": 0.0}), "rotors: rotors.motor_tau must be"),
        (dict(airframe="crazyflie", sim_dt=0.1), "control_dt=0.1 s is too long for rotors.speed_loop_tau"),
        (dict(control_dt=0.01), "control_dt=0.01: airframe 'paper' evaluates its cascade at every RK4 stage"),
        (dict(airframe="crazyflie", control_dt=0.015), r"control_dt \(0.015 s\) must be a whole multiple of sim_dt"),
        (dict(airframe="crazyflie", sim_dt=0.004), r"control_dt \(0.01 s\) must be a whole multiple of sim_dt \(0.004"),
        (dict(airframe="crazyflie", control_dt=0.03), r"ctrl_dt \(0.1 s\) must be a whole multiple of control_dt"),
        (dict(airframe="crazyflie", control_dt=0.0), "control_dt must be"),
    ],
)
def test_new_fields_are_validated(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        formation_env.make_config("paper_obstacle", **kwargs)


def _rollout(scenario, seeds, steps=60, action_type="position", b=None):
    cfg = formation_env.make_config(scenario, action_type=action_type)
    core = FormationCore(cfg, len(seeds))
    core.reset(seeds=list(seeds))
    rng = np.random.default_rng(0)
    out = []
    for _ in range(steps):
        a = np.clip(rng.normal(scale=0.3, size=(1, cfg.num_agents, core.action_dim)), -1, 1)
        core.step(np.broadcast_to(a, (len(seeds), cfg.num_agents, core.action_dim)))
        out.append((core.state.copy(), core.rotor_level.speeds.copy(), core.rotor_level.current_wind()))
    return out


@pytest.mark.parametrize("action_type", ["position", "rotor_speed"])
def test_wind_on_same_seed_same_bits_and_batch_equals_single(action_type):
    b = 180  # 540 agents: the threaded loops
    batch = _rollout("cf_forest_strong_wind", range(b), 40, action_type)
    again = _rollout("cf_forest_strong_wind", range(b), 40, action_type)
    for (s1, w1, v1), (s2, w2, v2) in zip(batch, again):
        assert np.array_equal(s1, s2) and np.array_equal(w1, w2) and np.array_equal(v1, v2)
    for i in (0, 97, b - 1):
        single = _rollout("cf_forest_strong_wind", [i], 40, action_type)
        for (s1, w1, v1), (s2, w2, v2) in zip(batch, single):
            assert np.array_equal(s1[i], s2[0]) and np.array_equal(w1[i], w2[0]) and np.array_equal(v1[i], v2[0])
    winds = np.array([v for _, _, v in batch])
    assert np.abs(winds[:, :, 1] - 3.0).max() > 0.5  # turbulence and gusts do move the wind


@pytest.mark.parametrize("scenario,kwargs", [("cf_paper", {}), ("cf_forest", {"wind": {"mean": (0.0, 3.0, 0.0)}})])
def test_halving_the_crazyflie_physics_step_changes_apf_trajectories_by_under_1_cm(scenario, kwargs):
    """The Crazyflie's step (airframes.CRAZYFLIE_SIM_DT) is converged, in a steady cross wind too
    (turbulence is sampled at the physics step, so halving it draws another realisation)."""
    base = formation_env.make_config(scenario, **kwargs)
    fine = formation_env.make_config(scenario, sim_dt=base.sim_dt / 2, **kwargs)
    a = run_episodes(APFPDPolicy(base), base, range(3), record=True)
    b = run_episodes(APFPDPolicy(fine), fine, range(3), record=True)
    for ea, eb in zip(a, b):
        pa, pb = ea["trajectory"]["positions"], eb["trajectory"]["positions"]
        assert pa.shape == pb.shape and np.abs(pa - pb).max() < 0.01


def test_global_state_holds_the_rotor_speeds():
    cfg = formation_env.make_config("cf_paper")
    core = FormationCore(cfg, 2)
    core.reset(seeds=[0, 1])
    g = core.global_state()
    assert g.shape == (2, core.state_dim) and core.state_dim == 3 * 17 + 5 + 4 * core.obstacles.shape[1]
    hover = cfg.rotors.hover_speed(cfg.quad) / cfg.rotors.speed_max
    np.testing.assert_allclose(g[0, 12:16], hover, rtol=1e-6)
    env = formation_env.parallel_env("cf_paper")
    env.reset(seed=0)
    assert env.state().shape == (core.state_dim,)


def test_apf_pd_flies_the_crazyflie_in_still_air():
    cfg = formation_env.make_config("cf_paper")
    eps = run_episodes(APFPDPolicy(cfg), cfg, range(3))
    assert all(e["success"] == 1.0 for e in eps)


def test_actions_below_the_cascade_observe_the_rotor_speeds():
    """``rotor_speed`` and ``thrust_torque`` on the Crazyflie observe its four rotor speeds, scaled
    to [-1, 1] over the rotors' range, at the end of the observation; the other actions and the
    paper's airframe observe as before."""
    base = formation_env.make_config("cf_paper").observation_layout.dim
    assert formation_env.make_config("paper_obstacle", action_type="thrust_torque").observation_layout.dim == base
    for action_type in ("rotor_speed", "thrust_torque"):
        cfg = formation_env.make_config("cf_paper", action_type=action_type)
        layout = cfg.observation_layout
        assert layout.dim == base + 4 and layout.rotor_slice == slice(base, base + 4)
        assert np.array_equal(layout.limits[:, layout.rotor_slice], [[-1.0] * 4, [1.0] * 4])
        core = FormationCore(cfg, 2)
        obs = core.reset(seeds=[0, 1])
        r = cfg.rotors
        mid, half = r.speed_mid_half
        np.testing.assert_allclose(obs[..., layout.rotor_slice], (r.hover_speed(cfg.quad) - mid) / half, rtol=1e-6)
        rng = np.random.default_rng(0)
        for _ in range(5):
            obs = core.step(rng.uniform(-0.2, 0.2, (2, 3, 4))).obs
            want = np.clip((core.rotor_level.speeds - mid) / half, -1.0, 1.0).astype(np.float32)
            assert np.array_equal(obs[..., layout.rotor_slice], want)
        assert np.unique(obs[..., layout.rotor_slice]).size > 8  # the rotors moved, each its own way
        np.testing.assert_array_equal(core.observe()[..., layout.rotor_slice], want)


@pytest.mark.parametrize("action_type", ["rotor_speed", "thrust_torque"])
def test_the_baselines_fly_the_crazyflie_through_rotor_commands(action_type):
    """Led by the observed rotor speeds (the cascade's rotor-speed loop, once per agent step),
    APF + PD through the actions below the cascade flies as through ``position``."""
    through = {a: formation_env.make_config("cf_paper", action_type=a) for a in ("position", action_type)}
    eps = {a: run_episodes(APFPDPolicy(cfg), cfg, range(3)) for a, cfg in through.items()}
    assert all(e["success"] == 1.0 and e["agents_collided"] == 0 for e in eps[action_type])
    rmse = {a: np.mean([e["formation_rmse"] for e in ep]) for a, ep in eps.items()}
    assert rmse[action_type] < 1.1 * rmse["position"]
