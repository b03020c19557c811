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
    for key, scenario, cls in (
        ("fig8", "paper_open", PDPolicy),
        ("fig9", "paper_obstacle", PDPolicy),
        ("fig10", "paper_obstacle", APFPDPolicy),
    ):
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


class ZeroCorrection:
    """An ``apf_residual`` policy that never corrects: the base setpoint flown as it is."""

    def act(self, obs):
        return np.zeros(obs.shape[:-1] + (3,), dtype=np.float32)


@pytest.mark.parametrize("base,scenario", [("apf", "paper_obstacle"), ("apf_los", "forest_dense")])
def test_apf_residual_with_zero_correction_is_the_paper_policy(base, scenario):
    """The env's base of ``apf_residual`` and the baseline of the same name are one function:
    the paper's APFPDPolicy, or with ``residual_base="apf_los"`` the APFLOSPolicy."""
    from baselines import APFLOSPolicy

    pos = make_config(scenario)
    res = make_config(scenario, action_type="apf_residual", residual_base=base)
    cls = APFPDPolicy if base == "apf" else APFLOSPolicy
    a = run_episodes(cls(pos), pos, range(3), record=True)

    b = run_episodes(ZeroCorrection(), res, range(3), record=True)
    for ea, eb in zip(a, b):
        # Equal but for the float32 rounding of the baseline's position action.
        assert np.abs(ea["trajectory"]["positions"] - eb["trajectory"]["positions"]).max() < 1e-4
    from formation_env.core import FormationCore

    core = FormationCore(res, 2)
    o = core.reset(seeds=[0, 1])
    assert np.all(cls(res).act(o) == 0)


def test_a_base_that_senses_fewer_obstacles_is_the_line_of_sight_with_that_many():
    """``residual_base_obstacles=4`` on eight sensed obstacles: with no correction it flies the
    APFLOSPolicy that senses four (in the funnel, where the two differ most), and ``8`` is the
    whole observation, the same bits as ``None``."""
    from baselines import APFLOSPolicy
    from formation_env.core import FormationCore

    los4 = make_config("funnel", num_obstacles_observed=4)
    kw = dict(action_type="apf_residual", residual_base="apf_los", num_obstacles_observed=8)
    res = make_config("funnel", residual_base_obstacles=4, **kw)

    seeds = range(5000, 5004)
    a = run_episodes(APFLOSPolicy(los4), los4, seeds, record=True)
    b = run_episodes(ZeroCorrection(), res, seeds, record=True)
    los8 = make_config("funnel", num_obstacles_observed=8)
    c = run_episodes(APFLOSPolicy(los8), los8, seeds, record=True)
    far = 0.0
    for ea, eb, ec in zip(a, b, c):
        pa, pb, pc = (e["trajectory"]["positions"] for e in (ea, eb, ec))
        assert pa.shape == pb.shape and np.abs(pa - pb).max() < 1e-4
        n = min(len(pa), len(pc))
        far = max(far, np.abs(pa[:n] - pc[:n]).max())
    assert far > 0.5  # sensing eight moves the line of sight's flight in the funnel,
    assert all(e["success"] for e in a) and not all(e["success"] for e in c)  # and stalls it there
    guidance = []
    for k in (None, 8):
        core = FormationCore(make_config("funnel", residual_base_obstacles=k, **kw), 4)
        obs = core.reset(seeds=range(4))
        for _ in range(40):
            obs = core.step(np.zeros((4, 3, 3))).obs
        guidance.append(obs[..., core.layout.guidance_slice])
    assert np.array_equal(*guidance)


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
        assert np.array_equal(obs[..., g][..., :3], base.astype(np.float32)) and np.array_equal(
            obs[..., g][..., 3], near
        )
        saw_near |= bool(near[core.alive].any())
        r = core.step(np.zeros(core.alive.shape + (3,)))
        obs = r.obs
        assert np.all(obs[~r.active] == 0)
        if r.done.any():
            obs = core.reset(mask=r.done)
    assert saw_near


def test_diverted_gate_acts_where_the_search_leaves_the_course_to_the_slot():
    """``residual_gate="diverted"``: the correction acts where the search runs and its setpoint is
    not the slot target; a formation at rest between near neighbours (the search runs, the
    target is kept) is not corrected, so an action there changes nothing."""
    from formation_env.core import FormationCore
    from formation_env.guidance import lead_time, led_target

    cfgs = {
        gate: make_config("waypoints", action_type="apf_residual", residual_gate=gate, num_neighbors=2)
        for gate in ("search", "diverted")
    }
    cores = {gate: FormationCore(cfg, 4) for gate, cfg in cfgs.items()}
    obs = {gate: core.reset(seeds=range(4)) for gate, core in cores.items()}
    g = cfgs["search"].observation_layout.guidance_slice
    lead = lead_time(cfgs["search"].gains)
    rest_on = []
    for t in range(cores["search"].max_steps):
        o_s, o_d = obs["search"], obs["diverted"]
        assert np.array_equal(o_s[..., : g.start + 3], o_d[..., : g.start + 3])  # the same flight so far
        kept = np.all(o_s[..., g.start : g.start + 2] == led_target(o_s, lead)[..., :2].astype(np.float32), axis=-1)
        assert np.array_equal(o_d[..., g.start + 3], o_s[..., g.start + 3] * ~kept)
        if t > cores["search"].max_steps - 50:
            rest_on.append(o_s[..., g.start + 3].mean())
        for gate in cores:  # zero corrections: both fly the base, whatever the gate
            obs[gate] = cores[gate].step(np.zeros((4, 4, 3))).obs
    assert np.mean(rest_on) > 0.2  # the search runs at rest (near neighbours); the diverted gate is off there

    def to_last_step():  # the diverted-gate formations at rest, one step before the end
        core = FormationCore(cfgs["diverted"], 4)
        o = core.reset(seeds=range(4))
        for _ in range(core.max_steps - 1):
            o = core.step(np.zeros((4, 4, 3))).obs
        return core, o

    core, o = to_last_step()
    off = o[..., g.start + 3] == 0
    state = core.state.copy()
    core.step(np.repeat(off[..., None], 3, axis=-1).astype(float))  # full corrections where the gate is off
    ref, _ = to_last_step()
    assert np.array_equal(ref.state, state)
    ref.step(np.zeros((4, 4, 3)))
    assert off.any() and np.array_equal(ref.state, core.state)
