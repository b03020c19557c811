"""Every boundary case of issue 11 as a regression test: configs, steps, seeds, command lines."""

import json
import os

import numpy as np
import pytest

import formation_env
from baselines import evaluate as ev
from baselines import reference_scores, reproduce_paper, step_response
from formation_env import (
    ActionError,
    ActionTypeError,
    ConfigError,
    ConfigTypeError,
    FormationConfig,
    ResetNeeded,
    SeedError,
    SeedTypeError,
)
from formation_env.core import FormationCore
from formation_env.sb3 import make_vec_env
from formation_env.validation import MAX_EPISODE_STEPS, check_dynamics, rk3_amplification, rk4_amplification
from formation_env.vector import FormationGymEnv, FormationVectorEnv


def _obs_after_steps(cfg, steps=5, seed=3):
    core = FormationCore(cfg, 1)
    out = [core.reset(seeds=[seed])]
    for _ in range(steps):
        out.append(core.step(np.full((1, cfg.num_agents, core.action_dim), 0.3)).obs)
    return np.stack(out)


# ----------------------------------------------------------------- configs
def test_start_noise_that_leaves_the_bounds_is_refused():
    start = [(-4.95, -1.5), (-4.95, 0.0), (-4.95, 1.5)]  # given bounds x from -5 m
    with pytest.raises(ConfigError, match="start_noise=0.1 m is not inside the bounds"):
        formation_env.make_config("paper_open", start=start, start_noise=0.1, bounds={})
    assert formation_env.make_config("paper_open", start=start, start_noise=0.04, bounds={}).start_noise == 0.04
    # Without bounds, the volume is derived from the layout: it moves out to hold the starts.
    assert formation_env.make_config("paper_open", start=start, start_noise=0.1).bounds.x[0] < -5.05


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("start_noise", float("nan"), r"start_noise must be a finite number in \[0, 1e\+06\], got nan"),
        ("num_agents", 3.0, "num_agents must be a positive integer .*got 3.0 of type float"),
        ("num_agents", True, "num_agents must be a positive integer .*got True of type bool"),
        ("reward", [], r"reward must be a RewardWeights or a mapping of its fields \['formation'"),
        ("bounds", 0, r"bounds must be a Bounds or a mapping of its fields \['x', 'y', 'z'\], got 0"),
        ("gains", True, "gains must be a Gains or a mapping of its fields .*got True"),
        ("sim_dt", 1e100, r"sim_dt must be a finite number in \(0, 1\], got 1e\+100"),
        ("episode_seconds", "35", "episode_seconds must be a finite number .*got '35' of type str"),
        ("residual_safety", 1, "residual_safety must be True or False, got 1"),
        ("residual_clearance", -0.1, r"residual_clearance must be a finite number in \[0, 2\], got -0.1"),
        ("residual_clearance", 2.5, r"residual_clearance must be a finite number in \[0, 2\], got 2.5"),
        ("residual_neighbor_margin", -0.1, r"residual_neighbor_margin must be a finite number in \[0, 2\], got -0.1"),
        (
            "residual_neighbor_margin",
            "0.2",
            r"residual_neighbor_margin must be a finite number .*got '0.2' of type str",
        ),
        (
            "residual_neighbor_horizon",
            -0.5,
            r"residual_neighbor_horizon must be a finite number in \[0, 35\], got -0.5",
        ),
        ("residual_neighbor_horizon", None, "residual_neighbor_horizon must be a finite number .*got None"),
        ("residual_base_obstacles", 5, r"residual_base_obstacles must be in \[0, 4\] \(at most num_obstacles_observed"),
        ("residual_base_obstacles", 2.0, "residual_base_obstacles must be in .*got 2.0 of type float"),
        ("residual_margin", -0.01, r"residual_margin must be a finite number in \[0, 2\], got -0.01"),
        ("residual_margin", 3.0, r"residual_margin must be a finite number in \[0, 2\], got 3.0"),
        ("residual_margin", "0.12", "residual_margin must be a finite number .*got '0.12' of type str"),
        ("residual_margin", float("nan"), r"residual_margin must be a finite number in \[0, 2\], got nan"),
        ("residual_geofence", -0.3, r"residual_geofence must be a finite number in \[0, 1e\+06\], got -0.3"),
        ("residual_geofence", "0.3", "residual_geofence must be a finite number .*got '0.3' of type str"),
        (
            "residual_geofence",
            6.0,
            r"residual_geofence=6.0 m leaves no room inside the bounds .*valid: a margin in \[0, 6\) m",
        ),
        ("position_range", (2.0,), r"position_range must be two positive finite numbers \(xy, z\) in m"),
        ("obstacles", [(6, 3), (1, 9), (-3, 1)], r"obstacles must be an \(M, 3\) array .*got shape \(3, 2\)"),
        ("obstacles", [(6.0, 3.0, 0.3), (1.0, 9.0)], "obstacles must be .*rows of different lengths"),
        ("obstacles", [(6.0, 3.0, -0.3)], r"obstacles\[0\] = \(6.0, 3.0, -0.3\) has a radius <= 0"),
        ("obstacles", [(6.0, 3.0, 1j)], "obstacles must be .* of real numbers"),
        ("formation", [(0.0, 0.0), (1.0, 1.0)], r"formation must be a name or a finite \(3, 2\) array"),
        ("leader_speed", -0.5, r"leader_speed must be a finite number in \(0, 1e\+06\], got -0.5"),
        ("max_obstacles", 2.5, "max_obstacles must be an integer"),
        ("num_obstacles_observed", -1, "num_obstacles_observed must be an integer in"),
        ("scenario", 5, "scenario must be a str"),
    ],
)
def test_bad_fields_name_the_field_the_value_and_what_is_valid(field, value, match):
    if field != "scenario":  # make_config's own argument
        with pytest.raises(ConfigError, match=match):
            formation_env.make_config("paper_obstacle", **{field: value})
    base = dict(formation_env.scenarios.get_scenario("paper_obstacle"))
    with pytest.raises(ConfigError, match=match):  # the same when the dataclass is built directly
        FormationConfig(**{**base, field: value})


def test_wrong_types_are_type_errors_and_config_errors():
    for kw in (dict(reward=[]), dict(bounds=0), dict(gains=True), dict(num_agents=3.0), dict(quad="heavy")):
        with pytest.raises(ConfigTypeError) as info:
            formation_env.make_config(**kw)
        assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)
        assert next(iter(kw)) in str(info.value)
    with pytest.raises(ConfigError, match="num_agents must be a positive integer"):
        FormationConfig(num_agents=0)


def test_nested_fields_are_checked_and_named():
    with pytest.raises(
        ConfigError, match=r"reward: RewardWeights.collision must be a finite number in \[0, 1e\+06\], got -1"
    ):
        formation_env.make_config(reward=dict(collision=-1))
    with pytest.raises(ConfigTypeError, match="quad: QuadParams.mass must be .*got True of type bool"):
        formation_env.make_config(quad=dict(mass=True))
    with pytest.raises(ConfigError, match=r"bounds: Bounds.x must be a finite \(low, high\) pair"):
        formation_env.make_config(bounds=dict(x=5.0))
    with pytest.raises(ConfigError, match="limits: Limits.thrust_to_weight must exceed 1"):
        formation_env.make_config(limits=dict(thrust_to_weight=500.0))
    with pytest.raises(ConfigError, match="apf: APFParams.num_points must be an integer"):
        formation_env.make_config(apf=dict(num_points=16.0))
    with pytest.raises(ConfigTypeError, match=r"unknown gains key\(s\) \['kp_w'\]"):
        formation_env.make_config(gains=dict(kp_w=1.0))


def test_numpy_scalars_are_numbers_and_fly_the_same_trajectory():
    plain = formation_env.make_config("paper_obstacle", episode_seconds=35, sim_dt=0.02, num_agents=3, start_noise=0.1)
    numpy = formation_env.make_config(
        "paper_obstacle",
        episode_seconds=np.int64(35),
        sim_dt=np.float32(0.02),
        num_agents=np.int32(3),
        start_noise=np.float64(0.1),
    )
    assert numpy == plain and type(numpy.sim_dt) is float and type(numpy.num_agents) is int
    assert np.array_equal(_obs_after_steps(numpy), _obs_after_steps(plain))


def test_a_huge_episode_is_refused_before_its_tables_are_built():
    with pytest.raises(ConfigError, match=f"at most {MAX_EPISODE_STEPS} .*fit in memory"):
        formation_env.make_config(episode_seconds=1e6)  # 10^7 agent steps of 0.1 s


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(gains=dict(kp_x=1e-50)), "lags by kd/kp"),
        (dict(quad=dict(ixx=1e-300)), "not those of a rigid body"),
        (dict(quad=dict(ixx=1e-300, iyy=1e-300, izz=1e-300)), "make the phi loop diverge"),
        (dict(gains=dict(kp_phi=300.0)), r"make the phi loop diverge at sim_dt=0.02 s .*amplification 4.867"),
        (dict(gains=dict(kp_z=1e5)), "make the z loop diverge"),
        (dict(sim_dt=0.2, ctrl_dt=0.2), "make the phi loop diverge at sim_dt=0.2"),
        (
            dict(
                action_type="thrust_torque",
                quad=dict(ixx=1e-6, iyy=1e-6, izz=2e-6),
                gains={k: 0.0 for k in ("kp_phi", "kd_phi", "kp_theta", "kd_theta", "kp_psi", "kd_psi")},
            ),
            r"quad.ixx=1e-06 kg m\^2 is too small for the torque limit",
        ),
    ],
)
def test_gains_and_parameters_that_break_the_physics_step_are_refused(kw, match):
    with pytest.raises(ConfigError, match=match):
        formation_env.make_config("paper_obstacle", **kw)


def test_the_dynamics_criterion_is_rk4_stability():
    assert rk4_amplification(-2.785) == pytest.approx(1.0, abs=2e-3)  # RK4's real stability limit
    assert rk4_amplification(2.8j) < 1.0 < rk4_amplification(2.9j)
    assert rk3_amplification(-2.5127) == pytest.approx(1.0, abs=1e-4)  # the rotor loop's RK3
    assert rk3_amplification(-2.50) < 1.0 < rk3_amplification(-2.53)
    # The defaults pass at the shipped step and at 0.1 s; gains are accepted exactly up to the limit.
    gains = {k: getattr(FormationConfig().gains, k) for k in FormationConfig().gains.__dataclass_fields__}
    for dt in (0.02, 0.1):
        check_dynamics(0.4974, (0.0086, 0.0086, 0.0172), 9.81, gains, 0.5, 0.1, dt)
    ok = formation_env.make_config("paper_obstacle", gains=dict(kp_phi=100.0, kp_theta=100.0))
    assert np.all(np.isfinite(_obs_after_steps(ok, steps=50)))


def test_obstacles_on_a_destination_slot_are_refused():
    cfg = formation_env.make_config("paper_open")
    dest = cfg.path.position(cfg.path.duration) + cfg.offsets()[:, :2]
    with pytest.raises(ConfigError, match=r"obstacles\[0\] = .* covers the destination slot of quad_1"):
        formation_env.make_config("paper_open", obstacles=[(*dest[1], 0.3)])


class _Layout:
    """A generator of one fixed layout (callable obstacles)."""

    def __init__(self, rows):
        self.rows = rows

    def __call__(self, rng):
        rng.uniform()
        return self.rows


@pytest.mark.parametrize(
    "rows,match",
    [
        ([(5.0, 0.0, np.nan)], "made an invalid layout: obstacles must be .* finite values"),
        ([(5.0, 0.0, -0.2)], "made obstacle 0 .* with a radius <= 0"),
        ([(5.0, 0.0)], r"made an invalid layout: obstacles must be an \(M, 3\) array"),
        ([(5.0, 0.0, 0.3)] * 4, "made 4 obstacles, more than max_obstacles=3"),
        ("wall", "made an invalid layout"),
    ],
)
def test_generated_layouts_are_checked_at_every_reset(rows, match):
    env = formation_env.parallel_env("paper_obstacle", obstacles=_Layout(rows), max_obstacles=3)
    with pytest.raises(ConfigError, match=match) as info:
        env.reset(seed=7)
    assert "scenario 'paper_obstacle' (environment 0, seed 7)" in str(info.value)


def test_a_generated_obstacle_on_a_start_position_is_refused_naming_scenario_and_seed():
    cfg = formation_env.make_config("paper_obstacle")
    on_start = [tuple(cfg.start_positions()[2, :2]) + (0.3,)]
    core = FormationCore(formation_env.make_config("forest", obstacles=_Layout(on_start), max_obstacles=1), 2)
    with pytest.raises(
        ConfigError,
        match=r"scenario 'forest' \(environment 0, seed 11\) made obstacle 0 .* on the "
        "start position of quad_2",
    ):
        core.reset(seeds=[11, 12])


# ------------------------------------------------------------------- steps
def test_core_refuses_steps_before_reset_and_past_the_end():
    core = FormationCore(formation_env.make_config("paper_open", episode_seconds=0.5), 2)
    zeros = np.zeros((2, 3, 3))
    with pytest.raises(ResetNeeded, match=r"environment\(s\) \[0, 1\] stepped before reset"):
        core.step(zeros)
    core.reset(seeds=[0, 1])
    for _ in range(5):
        core.step(zeros)
    with pytest.raises(ResetNeeded, match=r"environment\(s\) \[0, 1\] reached the end of their episode \(5 steps\)"):
        core.step(zeros)
    core.reset(mask=np.array([True, False]))
    with pytest.raises(ResetNeeded, match=r"\[1\] reached the end"):
        core.step(zeros)
    core.reset(mask=np.array([False, True]))
    assert core.step(zeros).obs.shape == (2, 3, 46)


def test_core_refuses_nan_complex_and_non_numeric_actions_naming_environment_and_agent():
    core = FormationCore(formation_env.make_config("paper_obstacle"), 3)
    core.reset(seeds=[0, 1, 2])
    before = core.state.copy()
    bad = np.zeros((3, 3, 3))
    bad[2, 1, 0] = np.nan
    with pytest.raises(
        ActionError, match=r"quad_1 in environment 2 contains NaN or infinite values: \[nan, 0.0, 0.0\]"
    ) as info:
        core.step(bad)
    assert (info.value.env_index, info.value.agent) == (2, 1)
    for actions in (
        np.zeros((3, 3, 3), complex),
        np.zeros((3, 3, 3), bool),
        np.full((3, 3, 3), "a"),
        np.zeros((3, 3, 3), object),
    ):
        with pytest.raises(ActionTypeError, match="real numbers"):
            core.step(actions)
    with pytest.raises(ActionError, match=r"shape \(3, 3, 3\), got \(3, 3\)"):
        core.step(np.zeros((3, 3)))
    assert np.array_equal(core.state, before) and core.steps.tolist() == [0, 0, 0]
    for dtype in (np.int64, np.int8, np.float16, np.float32, np.float64):  # real numbers of any width fly
        core.step(np.zeros((3, 3, 3), dtype))
    assert core.steps.tolist() == [5, 5, 5]


def test_every_entry_point_refuses_steps_before_reset():
    with pytest.raises(ResetNeeded, match="before the first reset"):
        formation_env.parallel_env().step({})
    with pytest.raises(ResetNeeded, match=r"step\(\) before reset\(\)"):
        FormationGymEnv("paper_open").step(np.zeros(9))
    with pytest.raises(ResetNeeded, match="stepped before reset"):
        FormationVectorEnv(2, "paper_open").step(np.zeros((2, 9)))
    venv = make_vec_env(2, "paper_open")
    with pytest.raises(ResetNeeded, match="stepped before reset"):
        venv.step(np.zeros((6, 3)))


def test_every_entry_point_refuses_complex_actions():
    env = formation_env.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ActionTypeError, match="action for quad_0 must be a numeric array"):
        env.step({a: np.array([0.0, 0.0, 1j]) for a in env.agents})
    gym_env = FormationGymEnv("paper_open")
    gym_env.reset(seed=0)
    with pytest.raises(ActionTypeError):
        gym_env.step(np.zeros(9, complex))
    vec = FormationVectorEnv(2, "paper_open")
    vec.reset(seed=0)
    with pytest.raises(ActionTypeError):
        vec.step(np.zeros((2, 9), np.complex64))
    venv = make_vec_env(1, "paper_open")
    venv.reset()
    with pytest.raises(ActionTypeError):
        venv.step(np.zeros((3, 3), complex))
    with pytest.raises(ActionError, match="quad_2 in environment 0"):  # slot 2 = quad_2 of environment 0
        venv.step(np.array([[0, 0, 0], [0, 0, 0], [np.inf, 0, 0]]))


def test_seeds_are_taken_as_gymnasium_takes_them_everywhere():
    gym_env = FormationGymEnv("paper_open")
    o_np, _ = gym_env.reset(seed=np.int64(3))
    o_int, _ = gym_env.reset(seed=3)
    assert np.array_equal(o_np, o_int)
    vec = FormationVectorEnv(2, "paper_open")
    assert np.array_equal(vec.reset(seed=np.int64(3))[0][0], o_int)
    assert np.array_equal(vec.reset(seed=[np.int32(3), 4])[0][0], o_int)
    env = formation_env.parallel_env("paper_open")
    assert np.array_equal(np.concatenate(list(env.reset(seed=np.uint8(3))[0].values())), o_int)
    venv = make_vec_env(1, "paper_open")
    venv.seed(np.int64(3))
    assert np.array_equal(venv.reset().reshape(-1), o_int)
    for bad, error in ((-1, SeedError), (1.5, SeedTypeError), (True, SeedTypeError), ("3", SeedTypeError)):
        for reset in (
            lambda s: gym_env.reset(seed=s),
            lambda s: vec.reset(seed=s),
            lambda s: env.reset(seed=s),
            venv.seed,
            lambda s: FormationCore(env.config, 1).reset(seeds=[s]),
        ):
            with pytest.raises(error, match="must be None or a non-negative integer"):
                reset(bad)
    with pytest.raises(SeedError, match="expected 2 seeds"):
        vec.reset(seed=[1, 2, 3])


# ------------------------------------------------------------ command lines
class _NaNPolicy:
    name = "nan"

    def act(self, obs):
        a = np.zeros(obs.shape[:-1] + (3,))
        a[1, 2] = np.nan
        return a


def test_a_nan_emitting_policy_fails_evaluate_with_a_clear_error(monkeypatch, capsys):
    cfg = formation_env.make_config("paper_obstacle")
    with pytest.raises(
        ActionError, match=r"policy 'nan' \(seed 6\): the action of quad_2 in environment 1 contains NaN"
    ):
        ev.run_episodes(_NaNPolicy(), cfg, [5, 6, 7])
    monkeypatch.setattr("baselines.evaluate.make_policy", lambda *a, **k: _NaNPolicy())
    assert ev.main(["--episodes", "3", "--seed", "5", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error: policy 'nan' (seed 6)" in err and "Traceback" not in err


@pytest.mark.parametrize(
    "args,match",
    [
        (["--json", "{tmp}/missing/out.json"], "argument --json: the directory of .* does not exist"),
        (["--json", "{tmp}"], "argument --json: .* is a directory, not a file"),
        (["--seed", "-1"], "argument --seed: must be a non-negative integer, got '-1'"),
        (["--seed", "1.5"], "argument --seed: must be a non-negative integer, got '1.5'"),
        (["--episodes", "0"], "argument --episodes: must be a positive integer, got '0'"),
        (["--scenario", "nowhere"], "argument --scenario: unknown scenario 'nowhere'"),
        (["--policy", "magic"], "argument --policy: unknown policy 'magic'"),
        (["--policy", "{tmp}/none.zip"], "argument --policy: no saved model at"),
    ],
)
def test_evaluate_refuses_bad_arguments_in_one_line_before_flying(args, match, tmp_path, capsys, monkeypatch):
    flown = []
    monkeypatch.setattr(ev, "run_episodes", lambda *a, **k: flown.append(1))
    with pytest.raises(SystemExit) as info:
        ev.main([a.format(tmp=tmp_path) for a in args] + ["--no-progress"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert __import__("re").search(match, err) and not flown


def test_evaluate_writes_its_json_atomically(tmp_path):
    out = tmp_path / "res.json"
    out.write_text("old")
    assert ev.main(["--episodes", "2", "--json", str(out), "--no-progress"]) == 0
    assert json.loads(out.read_text())["episodes_run"] == 2
    assert os.listdir(tmp_path) == ["res.json"]  # no temporary file left


def test_reference_scores_and_reproduce_paper_check_arguments_first(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    cases = [
        (reference_scores.main, ["--episodes", "0"], "argument --episodes: must be a positive integer"),
        (reference_scores.main, ["--policies", "apf,magic"], "argument --policies: unknown policy 'magic'"),
        (reference_scores.main, ["--scenarios", "paper_obstacle,nowhere"], "unknown scenario 'nowhere'"),
        (reference_scores.main, ["--scenarios", ","], "argument --scenarios: must name at least one"),
        (reference_scores.main, ["--out", str(tmp_path / "missing" / "ref")], "argument --out: the directory of"),
        (reproduce_paper.main, ["--out", str(tmp_path / "file" / "sub")], "argument --out: cannot make the directory"),
        (reproduce_paper.main, ["--seed", "-2"], "argument --seed: must be a non-negative integer"),
        (reproduce_paper.main, ["--episodes", "-1"], "argument --episodes: must be a positive integer"),
        (step_response.main, ["--gains", "2"], "unrecognized arguments: --gains 2"),
    ]
    for main, args, match in cases:
        with pytest.raises(SystemExit) as info:
            main(args)
        err = capsys.readouterr().err
        assert info.value.code == 2 and err.count("\n") == 1 and match in err, (args, err)


def test_reference_scores_writes_both_files_atomically(tmp_path):
    out = str(tmp_path / "ref")
    assert (
        reference_scores.main(
            ["--episodes", "2", "--policies", "pd", "--scenarios", "paper_open", "--out", out, "--no-progress"]
        )
        == 0
    )
    data = json.loads((tmp_path / "ref.json").read_text())
    assert data["results"]["paper_open"]["pd"]["success"]["n"] == 2
    assert "## paper_open" in (tmp_path / "ref.md").read_text()
    assert sorted(os.listdir(tmp_path)) == ["ref.json", "ref.md"]


def test_a_residual_clearance_without_the_residual_safety_check_is_refused():
    with pytest.raises(ConfigError, match=r"residual_clearance=0.1 is a part of residual_safety's check, which is off"):
        formation_env.make_config("forest", action_type="apf_residual", residual_clearance=0.1, residual_safety=False)
    assert formation_env.make_config("forest", residual_clearance=0.1).residual_clearance == 0.1


def test_a_neighbour_margin_without_the_residual_safety_check_is_refused():
    with pytest.raises(ConfigError, match=r"residual_neighbor_margin=0.25 is a part of residual_safety's check"):
        formation_env.make_config(
            "forest", action_type="apf_residual", residual_neighbor_margin=0.25, residual_safety=False
        )
    assert formation_env.make_config("forest", residual_neighbor_margin=0.25).residual_neighbor_margin == 0.25


def test_a_neighbour_horizon_without_the_residual_safety_check_is_refused():
    with pytest.raises(ConfigError, match=r"residual_neighbor_horizon=0.5 is a part of residual_safety's check"):
        formation_env.make_config(
            "forest", action_type="apf_residual", residual_neighbor_horizon=0.5, residual_safety=False
        )
    assert formation_env.make_config("forest", residual_neighbor_horizon=0.5).residual_neighbor_horizon == 0.5
