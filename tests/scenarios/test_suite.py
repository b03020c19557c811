"""The benchmark suite: seeded layouts, separated seeds, and APF's local minima."""

import numpy as np
import pytest

import formation_env
from baselines import APFPDPolicy
from baselines.evaluate import run_episodes, summarize
from formation_env.core import FormationCore
from formation_env.scenarios import EVAL_SEED_BASE, SUITE, VALIDATION_SEED_BASE, scenario_names
from formation_env.scenarios.suite import ObstacleField


def test_suite_scenarios_are_registered():
    assert set(SUITE) <= set(scenario_names())
    for name in SUITE:
        cfg = formation_env.make_config(name)
        assert cfg.scenario == name and cfg.num_agents in (3, 4, 5, 6)
    assert {formation_env.make_config(s).num_agents for s in SUITE} >= {3, 6}


@pytest.mark.parametrize(
    "name", ["forest", "forest_dense", "forest_6", "v_forest", "train_mix", "train_traps", "train_woods"]
)
def test_generated_layouts_follow_the_seed_and_keep_starts_clear(name):
    cfg = formation_env.make_config(name)
    core = FormationCore(cfg, 6)
    core.reset(seeds=[1, 2, 3, 1, 2, 3])
    a = [core.obstacles[e][core.obstacle_mask[e]] for e in range(6)]
    assert all(np.array_equal(a[i], a[i + 3]) for i in range(3))  # same seed, same layout
    assert not np.array_equal(a[0], a[1])
    starts = cfg.start_positions()[:, :2]
    for obs in a:
        assert len(obs) >= 1
        d = np.linalg.norm(starts[:, None] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
        assert d.min() > cfg.quad_radius + cfg.start_noise


def test_obstacle_field_respects_counts_radii_and_gaps():
    f = ObstacleField(count=(5, 9), radius=(0.2, 0.4), gap=0.5)
    rng = np.random.default_rng(0)
    for _ in range(50):
        o = f(rng)
        assert 5 <= len(o) <= 9 and np.all((o[:, 2] >= 0.2) & (o[:, 2] <= 0.4))
        d = np.linalg.norm(o[:, None, :2] - o[None, :, :2], axis=-1) - o[:, None, 2] - o[None, :, 2]
        assert (d + np.eye(len(o)) * 9).min() >= 0.5


@pytest.mark.parametrize("kind", ["wall", "u"])
def test_trap_fields_are_closed_walls_and_cups_of_their_size(kind):
    from formation_env.scenarios.suite import TrapField

    f = TrapField(kind)
    rng = np.random.default_rng(0)
    for _ in range(50):
        o = f(rng)
        assert 0 < len(o) <= f.max_count and np.all(o[:, 2] == 0.3)
        gaps = np.linalg.norm(np.diff(o[:, :2], axis=0), axis=-1)
        assert gaps.max() <= 0.45 + 1e-9  # in order along the wall or the U, cylinders overlap: no way through
        back = o[np.isclose(o[:, 0], o[:, 0].max())]
        assert f.width[0] - 1e-9 <= np.ptp(back[:, 1]) <= f.width[1] + 1e-9
        if kind == "u":
            assert f.depth[0] - 1e-9 <= np.ptp(o[:, 0]) <= f.depth[1] + 1e-9
            assert np.all(o[:, 0] <= o[:, 0].max() + 1e-9)  # open toward the formation (-x)
    with pytest.raises(ValueError, match="'wall' or 'u'"):
        TrapField("v")


def test_mixture_draws_layouts_by_weight():
    from formation_env.scenarios.suite import Mixture

    a, b, c = ((1.0, 0.0, 0.1),), ((2.0, 0.0, 0.1),), ((3.0, 0.0, 0.1),)
    rng = np.random.default_rng(0)
    m = Mixture((a, b, c), weights=(1, 3, 0))
    picks = np.array([m(rng)[0, 0] for _ in range(4000)])
    assert not np.any(picks == 3.0)  # weight 0: never
    assert abs(np.mean(picks == 2.0) - 0.75) < 0.03
    woods = formation_env.make_config("train_woods").obstacles
    assert sum(woods.weights[1:3]) / sum(woods.weights) == pytest.approx(0.4)  # the two forests
    for bad in ((1, 2), (1, -1, 1), (0, 0, 0), (1, float("nan"), 1)):
        with pytest.raises(ValueError, match="Mixture.weights must be 3"):
            Mixture((a, b, c), weights=bad)


def test_apf_is_stuck_in_its_local_minima():
    """The wall and the U trap stop the paper's policy: no success on any evaluation seed."""
    for name in ("wall", "u_trap"):
        cfg = formation_env.make_config(name)
        eps = run_episodes(APFPDPolicy(cfg), cfg, range(EVAL_SEED_BASE, EVAL_SEED_BASE + 10))
        assert all(e["success"] == 0.0 and e["final_formation_error"] > 1.0 for e in eps), name


def test_line_of_sight_removes_most_of_apfs_collisions_in_the_dense_forest():
    """APF + PD grazes obstacle edges on its way to points beyond them; with the line of sight
    (not the paper's method) far fewer quadrotors collide, on the same 60 validation layouts."""
    from baselines import APFLOSPolicy

    cfg = formation_env.make_config("forest_dense")
    seeds = range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + 60)
    apf, los = (summarize(run_episodes(cls(cfg), cfg, seeds)) for cls in (APFPDPolicy, APFLOSPolicy))
    assert (
        apf["agents_collided"]["mean"] > 0.2 and los["agents_collided"]["mean"] < 0.5 * apf["agents_collided"]["mean"]
    )
    assert los["success"]["mean"] > apf["success"]["mean"] + 0.1
