"""The generalisation sections of the reference scores: the share of flight time within the APF's
margin against the trajectories and the core's own least clearance, the rule that names where a
policy loses, the shipped policy on the episodes where both classical baselines fail, and
published cells of the new sections re-run to the bit."""

import json
import os

import numpy as np
import pytest
from scipy import stats

import formation_env
from baselines import APFPDPolicy, PDPolicy
from baselines import reference_scores as refs
from baselines.evaluate import per_agent_step, run_episodes, summarize

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PUBLISHED = os.path.join(ROOT, "docs", "reference_scores.json")


def test_near_margin_share_bounds_and_the_cores_least_clearance():
    cfg = formation_env.make_config("forest_dense")
    margin = cfg.apf.margin
    for cls in (APFPDPolicy, PDPolicy):
        eps = run_episodes(cls(cfg), cfg, range(10_000, 10_006), record=True)
        for e in eps:
            share = e["near_margin"]
            assert 0.0 <= share <= 1.0
            # The core's least obstacle clearance over the episode below the margin means some step
            # was within it (within it, too, near another quadrotor: the share counts both).
            if e["min_obstacle_clearance"] < margin:
                assert share > 0
            # A lower bound from the recorded positions at the ends of the agent steps (the core
            # also takes the least over the physics steps in between, and other quadrotors).
            tr, obs = e["trajectory"], e["obstacles"]
            pos, alive = tr["positions"][1:, :, :2], tr["alive"][:-1]  # after each step, agents that flew it
            d = np.linalg.norm(pos[:, :, None, :] - obs[None, None, :, :2], axis=-1) - obs[:, 2] - cfg.quad_radius
            within = (d.min(axis=-1) < margin) & alive
            assert within.sum() / alive.sum() <= share + 1e-12
    s = summarize(eps)
    assert "near_margin" in s and s["near_margin"]["n"] == len(eps)
    pd_cfg = formation_env.make_config("paper_obstacle")
    (pd,) = run_episodes(PDPolicy(pd_cfg), pd_cfg, [10_000])
    assert pd["near_margin"] > 0  # PD alone flies into the paper's cylinders


def _summary(success, low, high, collided, c_low, c_high):
    return {
        "success": {"mean": success, "low": low, "high": high},
        "agents_collided": {"mean": collided, "low": c_low, "high": c_high},
    }


def test_a_loss_is_an_interval_wholly_on_the_wrong_side():
    m = refs.SHIPPED_MODEL
    by = {
        "apf": _summary(0.5, 0.4, 0.6, 1.0, 0.8, 1.2),
        "apf_los": _summary(0.9, 0.8, 0.95, 0.5, 0.4, 0.6),
        m: _summary(0.75, 0.65, 0.85, 0.55, 0.45, 0.65),
    }
    assert refs.losses(by, m) == []  # overlapping intervals: no clear loss
    assert refs.losses(by, m, means=True) == [
        "success 0.75 against 0.90 (APF + PD, line of sight)",
        "agents collided 0.55 against 0.50 (APF + PD, line of sight)",
    ]
    by[m] = _summary(0.2, 0.1, 0.3, 1.5, 1.3, 1.7)
    why = refs.losses(by, m)
    assert len(why) == 2 and "0.20 against 0.90" in why[0] and "1.50 against 0.50" in why[1]


@pytest.mark.skipif(not os.path.exists(PUBLISHED), reason="no scores yet")
@pytest.mark.parametrize("section,scen,pol", [("families", "walls", "apf_los"), ("agents", "forest_n6", "apf")])
def test_published_generalisation_cells_reproduce(section, scen, pol):
    with open(PUBLISHED) as f:
        ref = json.load(f)
    if section not in ref or pol not in ref[section]["policies"]:
        pytest.skip(f"no {section} section")
    sec = ref[section]
    got = refs.compute([pol], [scen], sec["episodes"])[scen][pol]
    for m, s in sec["results"][scen][pol].items():
        for k in ("mean", "low", "high"):
            a, b = s[k], got[m][k]
            assert (a is None and not np.isfinite(b)) or a == pytest.approx(b, rel=1e-12, abs=1e-12), (m, k)


def test_where_both_baselines_fail_pairs_the_episodes_by_seed():
    m = refs.SHIPPED_MODEL
    successes = {
        "apf": [1, 0, 0, 1, 0, 0, 0, 1],
        "apf_los": [0, 0, 1, 1, 0, 0, 0, 0],
        m: [1, 1, 0, 0, 1, 0, 1, 0],
    }
    collided = {"apf": [0] * 8, "apf_los": [0] * 8, m: [0, 2, 1, 3, 0, 1, 0, 2]}
    rec = refs.where_baselines_fail(successes, collided, m)
    # Both fail on episodes 1, 4, 5 and 6; the model reaches the goal on 1, 4 and 6, and fails
    # on 2, 3 and 7, where a baseline reaches it.
    assert rec["episodes"] == 4 and rec["model_fails_where_a_baseline_succeeds"] == 3
    wilson = stats.binomtest(3, 4).proportion_ci(confidence_level=0.95, method="wilson")
    assert rec["success"] == pytest.approx({"mean": 0.75, "low": wilson.low, "high": wilson.high, "n": 4})
    # 0 of 4: the lower bound is 0 and the upper one z^2 / (n + z^2).
    z2 = stats.norm.ppf(0.975) ** 2
    assert rec["baselines_success"] == pytest.approx({"mean": 0.0, "low": 0.0, "high": z2 / (4 + z2), "n": 4})
    there = np.array([2.0, 0.0, 1.0, 0.0])
    low, high = stats.t.interval(0.95, len(there) - 1, loc=there.mean(), scale=stats.sem(there))
    assert rec["agents_collided"] == pytest.approx({"mean": 0.75, "low": low, "high": high, "n": 4})
    # Never failing together: a count, no interval; a policy missing: no record; unpaired: refused.
    apart = {**successes, "apf_los": [1 - s for s in successes["apf"]]}
    assert refs.where_baselines_fail(apart, collided, m) == {
        "episodes": 0,
        "model_fails_where_a_baseline_succeeds": 4,
    }
    assert refs.where_baselines_fail({"apf": [0], m: [1]}, {"apf": [0], m: [0]}, m) is None
    with pytest.raises(ValueError, match="do not pair up"):
        refs.where_baselines_fail({**successes, m: [1]}, collided, m)


def _where_fail(episodes, success, low, high, baselines_high, fails=0):
    """A where_baselines_fail record with these bounds (agents collided: none)."""
    return {
        "episodes": episodes,
        "model_fails_where_a_baseline_succeeds": fails,
        "success": {"mean": success, "low": low, "high": high, "n": episodes},
        "agents_collided": {"mean": 0.0, "low": 0.0, "high": 0.0, "n": episodes},
        "baselines_success": {"mean": 0.0, "low": 0.0, "high": baselines_high, "n": episodes},
    }


WHERE_FAIL = {
    "apart": _where_fail(31, 18 / 31, 0.408, 0.736, 0.110, fails=2),
    "overlapping": _where_fail(20, 0.1, 0.028, 0.301, 0.161),
    "never_together": {"episodes": 0, "model_fails_where_a_baseline_succeeds": 5},
}


def test_strictly_better_where_both_fail_is_its_interval_wholly_above_theirs():
    assert refs.strictly_better_where_baselines_fail(WHERE_FAIL) == ["apart"]
    lines = refs.where_baselines_fail_markdown(WHERE_FAIL)
    verdict = next(line for line in lines if line.startswith("Scenarios where"))
    assert verdict.endswith("(its success interval there wholly above theirs): **apart**.")
    assert "| apart | 31 | 0.581 [0.408, 0.736] | [0, 0.110] | 0.00 [0.00, 0.00] | 2 |" in lines
    assert "| never_together | 0 | - | - | - | 5 |" in lines
    without = {k: v for k, v in WHERE_FAIL.items() if k != "apart"}
    verdict = next(line for line in refs.where_baselines_fail_markdown(without) if line.startswith("Scenarios where"))
    assert verdict.endswith("wholly above theirs): nowhere.")


def test_the_sections_show_where_both_baselines_fail_only_when_recorded():
    m = refs.SHIPPED_MODEL
    zero = {k: {"mean": 0.0, "low": 0.0, "high": 0.0} for k in refs.TABLE_METRICS}
    row = {**zero, **_summary(0.5, 0.4, 0.6, 0.1, 0.0, 0.2)}
    results = {scen: {pol: row for pol in ("apf", "apf_los", m)} for scen in WHERE_FAIL}
    suite = {"episodes": 10, "command": "cmd", "commit": "abc", "policies": ["apf", "apf_los", m], "results": results}
    title = "**Where both classical baselines fail.**"
    # Scores made before the records: the tables as they were.
    assert title not in refs.markdown(suite)
    assert title not in "\n".join(refs.general_markdown(suite, "Held-out layout families"))
    text = refs.markdown({**suite, "where_baselines_fail": WHERE_FAIL})
    assert text.count(title) == 1 and "| apart | 31 |" in text
    # After the verdicts on the whole scenario, before the first scenario's own table.
    assert text.index("clearly loses to the better") < text.index(title) < text.index("## apart")
    section = refs.general_markdown({**suite, "where_baselines_fail": WHERE_FAIL}, "Held-out layout families")
    starts = [i for i, line in enumerate(section) if line.startswith((title, "Behind it on the means only"))]
    assert len(starts) == 2 and section[starts[1]].startswith(title)  # after the verdicts on the means


def test_the_rows_of_a_scenario_the_shipped_policy_trained_on_are_marked():
    m = refs.SHIPPED_MODEL
    zero = {k: {"mean": 0.0, "low": 0.0, "high": 0.0} for k in refs.GENERAL_METRICS}
    results = {scen: {pol: zero for pol in ("apf", "apf_los", m)} for scen in ("walls", "funnel")}
    section = {"episodes": 4, "command": "cmd", "commit": "abc", "results": results, "trained": ["funnel"]}
    rows = [line.split(" | ")[0] for line in refs.general_markdown(section, "Held-out layout families")]
    assert rows.count("| funnel (in its training)") == 3 and rows.count("| walls") == 3
    assert "| funnel" not in rows  # every row of it marked
    del section["trained"]  # scores made before the mark: the rows as they were
    assert [r.split(" | ")[0] for r in refs.general_markdown(section, "t")].count("| funnel") == 3


def test_cost_per_agent_step_counts_every_step_of_the_batch():
    cfg = formation_env.make_config("paper_obstacle", episode_seconds=3.0)
    cost: dict[str, float] = {}
    eps = run_episodes(APFPDPolicy(cfg), cfg, [10_000, 10_001], cost=cost)
    steps = max(int(e["length"]) for e in eps)  # the batch steps until its last episode ends
    assert cost["agent_steps"] == (steps - 1) * 2 * cfg.num_agents  # the first step left out
    assert cost["policy_s"] > 0 and cost["env_s"] > 0
    per = per_agent_step(cost)
    assert per["env_us"] == pytest.approx(1e6 * cost["env_s"] / cost["agent_steps"])


@pytest.mark.skipif(not os.path.exists(PUBLISHED), reason="no scores yet")
def test_published_swarm_cell_reproduces_and_shows_its_cost():
    with open(PUBLISHED) as f:
        ref = json.load(f)
    if "swarms" not in ref:
        pytest.skip("no swarms section")
    sec, scen, pol = ref["swarms"], "swarm_64_forest", "apf"
    got = refs.compute([pol], [scen], sec["episodes"], with_cost=True)[scen][pol]
    published = sec["results"][scen][pol]
    for m, s in published.items():
        if m == "cost":  # wall time: not reproducible, only present
            assert s["policy_us"] > 0 and s["env_us"] > 0 and s["agent_steps"] == got["cost"]["agent_steps"]
            continue
        for k in ("mean", "low", "high"):
            a, b = s[k], got[m][k]
            assert (a is None and not np.isfinite(b)) or a == pytest.approx(b, rel=1e-12, abs=1e-12), (m, k)
    table = "\n".join(refs.swarm_markdown(sec))
    assert "| swarm_256_forest | APF + PD, line of sight |" in table and "core step (us / agent step)" in table


@pytest.mark.skipif(not os.path.exists(PUBLISHED), reason="no scores yet")
def test_published_where_baselines_fail_record_reproduces(monkeypatch, shipped_model, assert_cell_reproduces):
    with open(PUBLISHED) as f:
        ref = json.load(f)
    sec, scen = ref.get("families", {}), "u_facing"
    if scen not in sec.get("where_baselines_fail", {}):
        pytest.skip("the published families section has no where_baselines_fail record (made before it was)")
    monkeypatch.chdir(ROOT)  # the record pairs the policies by their names in the scores
    paired: dict = {}
    refs.compute(refs.HELD_OUT_POLICIES, [scen], sec["episodes"], paired=paired)
    published, got = sec["where_baselines_fail"][scen], paired[scen]
    for count in ("episodes", "model_fails_where_a_baseline_succeeds"):
        assert published[count] == got[count], count
    summaries = {k: v for k, v in published.items() if isinstance(v, dict)}
    assert_cell_reproduces(summaries, got, learned=True, where=(scen,))


def test_the_notes_name_every_formation_a_model_trained_on(tmp_path, shipped_model, copy_model):
    alone = copy_model(shipped_model, tmp_path / "alone.zip", scenario="forest_dense", mix=None)
    assert refs.trained_on(alone) == "`forest_dense` (3 quadrotors)"
    mixed = copy_model(shipped_model, tmp_path / "mixed.zip", scenario="train_traps", mix=[["forest_n24", 2]])
    assert refs.trained_on(mixed) == "`train_traps` (3 quadrotors) with `forest_n24` (24 quadrotors) beside it"
    three = copy_model(shipped_model, tmp_path / "three.zip", mix=[["v_forest", 8], ["forest_n12", 4], ["funnel", 4]])
    assert refs.trained_on(three).endswith(
        "with `v_forest` (5 quadrotors), `forest_n12` (12 quadrotors) and `funnel` (3 quadrotors) beside it"
    )
    note = refs.NOTES["agents"].format(trained_on=refs.trained_on(mixed))
    assert "`forest_n24` (24 quadrotors)" in note and "zero-shot" in note
    assert refs.trained_on(str(tmp_path / "nowhere.zip")) == "an unknown scenario"


def test_the_families_note_names_the_families_a_model_trained_on(tmp_path, shipped_model, copy_model):
    # A family in the model's mix is not held out: the note says which it is.
    none = copy_model(shipped_model, tmp_path / "none.zip", scenario="train_traps", mix=[["v_forest", 8]])
    assert refs.section_note("families", none).endswith("; none of these families was in its training.")
    one = copy_model(shipped_model, tmp_path / "one.zip", scenario="train_traps", mix=[["funnel", 4]])
    assert refs.section_note("families", one).endswith(
        "; of these families, `funnel` was in its training, and the others were not."
    )
    two = copy_model(shipped_model, tmp_path / "two.zip", scenario="slalom", mix=[["funnel", 4], ["forest_n12", 4]])
    note = refs.section_note("families", two)
    assert "`funnel` and `slalom` were in its training" in note and "`forest_n12` (12 quadrotors)" in note
    assert "funnel" in refs.FAMILIES and "slalom" in refs.FAMILIES and "forest_n12" not in refs.FAMILIES


def test_the_suite_section_says_where_the_shipped_policy_clearly_loses():
    m = refs.SHIPPED_MODEL
    zero = {k: {"mean": 0.0, "low": 0.0, "high": 0.0} for k in refs.TABLE_METRICS}

    def row(*summary):
        return {**zero, **_summary(*summary)}

    level = {"apf": row(0.9, 0.8, 0.95, 0.1, 0.0, 0.2), "apf_los": row(0.9, 0.8, 0.95, 0.1, 0.0, 0.2)}
    data = {
        "episodes": 10,
        "command": "cmd",
        "commit": "abc",
        "policies": ["apf", "apf_los", m],
        "results": {
            "even": {**level, m: row(0.85, 0.75, 0.9, 0.15, 0.05, 0.25)},
            "behind": {**level, m: row(0.2, 0.1, 0.3, 0.1, 0.0, 0.2)},
        },
    }
    text = refs.markdown(data)
    verdict = next(line for line in text.splitlines() if line.startswith(f"Where {refs.policy_label(m)}"))
    assert "**behind**: success 0.20 against 0.90" in verdict and "even" not in verdict
    data["results"].pop("behind")
    assert (
        f"Where {refs.policy_label(m)} clearly loses to the better classical baseline (95% intervals apart): nowhere."
        in refs.markdown(data)
    )


def test_the_robustness_note_names_the_settings_each_model_flies(tmp_path, shipped_model):
    # From the model JSON: the shipped model trained with every setting it flies but its
    # geofence; a value set after training (run_time_settings) is marked as such.
    assert refs.flown_with(shipped_model).endswith(
        "`residual_base_obstacles` 4, `residual_margin` 0.12, `residual_geofence` 0.3 (set after training)"
    )
    assert "`residual_clearance` 0.15" in refs.flown_with(shipped_model)
    randomised = os.path.join(os.path.dirname(shipped_model), os.path.basename(refs.RANDOMISED_MODEL))
    assert refs.flown_with(randomised) == "with `residual_clearance` 0.1 (set after training)"
    assert refs.flown_with(str(tmp_path / "nowhere.zip")) == "with the settings of an unknown model"
