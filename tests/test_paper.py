"""The paper's three outcomes (Figs. 8-10), measured on every one of 20 seeds."""

import numpy as np
import pytest

from baselines import APFPDPolicy, PDPolicy
from baselines.evaluate import run_episodes
from baselines.reproduce_paper import REFORM_AFTER_S, formation_error, reform_error
from formation_env import make_config

SEEDS = range(20)


@pytest.fixture(scope="module")
def runs():
    out = {}
    for key, scenario, cls in (("fig8", "paper_open", PDPolicy), ("fig9", "paper_obstacle", PDPolicy),
                               ("fig10", "paper_obstacle", APFPDPolicy)):
        cfg = make_config(scenario)
        out[key] = (cfg, run_episodes(cls(cfg), cfg, SEEDS, record=True))
    return out


def test_fig8_open_field_pd_forms_the_triangle(runs):
    cfg, eps = runs["fig8"]
    assert len(eps) == 20
    for e in eps:
        assert e["agents_collided"] == 0 and e["crashes"] == 0 and e["inter_agent_collisions"] == 0
        assert e["final_formation_error"] < 0.05
        assert e["success"] == 1.0


def test_fig9_obstacles_pd_only_two_of_three_collide(runs):
    cfg, eps = runs["fig9"]
    for e in eps:
        assert e["obstacle_collisions"] >= 2
        assert e["success"] == 0.0


def test_fig10_apf_pd_avoids_and_reforms(runs):
    cfg, eps = runs["fig10"]
    for e in eps:
        assert e["agents_collided"] == 0 and e["crashes"] == 0 and e["inter_agent_collisions"] == 0
        assert e["min_obstacle_clearance"] > 0.1
        # Re-formed once the obstacles are behind (leader 2 m past the second) and at the destination.
        assert reform_error(e["trajectory"], REFORM_AFTER_S, cfg.path.duration) < 0.1
        assert e["final_formation_error"] < 0.1
        assert e["success"] == 1.0
        # It really had to avoid: the rear quadrotors left their lanes by more than the obstacle radius.
        traj = e["trajectory"]
        lane_dev = np.abs(traj["positions"][..., 1] - traj["slots"][..., 1]).max(axis=0)
        assert lane_dev[1] > 0.3 and lane_dev[2] > 0.3


def test_fig10_formation_error_is_measured_over_time(runs):
    cfg, eps = runs["fig10"]
    err = formation_error(eps[0]["trajectory"])
    t = eps[0]["trajectory"]["time"]
    assert err[0] > 1.0  # starts abreast, not in formation
    assert err[(t > 8) & (t < 12)].max() > 0.2  # disturbed while avoiding
    assert err[-1] < 0.01


def test_halving_the_physics_step_changes_apf_trajectories_by_under_1_cm():
    """The default step is converged: speed does not come from a coarse simulation."""
    base = make_config("paper_obstacle")
    fine = make_config("paper_obstacle", sim_dt=base.sim_dt / 2)
    seeds = range(5)
    a = run_episodes(APFPDPolicy(base), base, seeds, record=True)
    b = run_episodes(APFPDPolicy(fine), fine, seeds, record=True)
    for ea, eb in zip(a, b):
        pa, pb = ea["trajectory"]["positions"], eb["trajectory"]["positions"]
        assert pa.shape == pb.shape
        assert np.abs(pa - pb).max() < 0.01


def test_apf_residual_with_zero_correction_is_the_paper_policy():
    """The env's APF base of ``apf_residual`` and the APFPDPolicy baseline are one function."""
    pos = make_config("paper_obstacle")
    res = make_config("paper_obstacle", action_type="apf_residual")
    a = run_episodes(APFPDPolicy(pos), pos, range(3), record=True)

    class Zero:
        def act(self, obs):
            return np.zeros(obs.shape[:-1] + (3,), dtype=np.float32)

    b = run_episodes(Zero(), res, range(3), record=True)
    for ea, eb in zip(a, b):
        # Equal but for the float32 rounding of the baseline's position action.
        assert np.abs(ea["trajectory"]["positions"] - eb["trajectory"]["positions"]).max() < 1e-4
    from formation_env.core import FormationCore

    core = FormationCore(res, 2)
    o = core.reset(seeds=[0, 1])
    assert np.all(APFPDPolicy(res).act(o) == 0)


def test_apf_residual_observes_the_setpoint_it_corrects():
    """Its last four entries are the APF + PD setpoint the env adds the correction to (relative to
    the quadrotor) and whether the correction acts; dead agents see zeros."""
    from formation_env.core import FormationCore
    from formation_env.guidance import apf_setpoint, lead_time

    cfg = make_config("forest", action_type="apf_residual")
    layout = cfg.observation_layout
    assert layout.guidance and layout.dim == make_config("forest").observation_layout.dim + 4
    core = FormationCore(cfg, 8)
    obs = core.reset(seeds=range(8))
    g = layout.guidance_slice
    saw_near = False
    for _ in range(120):
        base, near = apf_setpoint(obs, layout, cfg.quad_radius, cfg.apf, lead_time(cfg.gains), True)
        assert np.array_equal(obs[..., g][..., :3], base.astype(np.float32)) and np.array_equal(obs[..., g][..., 3], near)
        saw_near |= bool(near[core.alive].any())
        r = core.step(np.zeros(core.alive.shape + (3,)))
        obs = r.obs
        assert np.all(obs[~r.active] == 0)
        if r.done.any():
            obs = core.reset(mask=r.done)
    assert saw_near
