"""The robustness section of the reference scores: its sweeps built from the scenarios' own wind
and sensing, published cells re-run to the bit, the same cell reached by two routes, and the
section rendered."""

import json
import os

import pytest

from baselines import reference_scores as refs
from formation_env.scenarios.airframes import LIGHT_WIND, STRONG_WIND

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PUBLISHED = os.path.join(ROOT, "docs", "reference_scores.json")


def _published() -> dict:
    if not os.path.exists(PUBLISHED):
        pytest.skip("no scores yet")
    with open(PUBLISHED) as f:
        ref = json.load(f)
    if "robustness" not in ref:
        pytest.skip("no robustness section")
    return ref


def test_the_wind_sweep_passes_through_the_scenarios_wind():
    # The scenarios' (mean wind, W20) pairs (formation_env/scenarios/airframes.py) lie on the sweep.
    for wind in (LIGHT_WIND, STRONG_WIND):
        assert refs.turbulence_w20(wind["mean"][1]) == pytest.approx(wind["w20"], rel=1e-12)
    assert refs.turbulence_w20(0.0) == 0.0
    assert refs.turbulence_w20(4.0) == pytest.approx(7.7 + (7.7 - 3.0) / 2, rel=1e-12)
    cells = refs.robust_cells()
    assert cells["cf_forest, wind 0 m/s"]["overrides"] == {}  # still air: no turbulence either
    noise = cells["forest, noise 2x"]["overrides"]["sensing"]
    assert noise["level_range"] == (1.0, 3.0) and noise["observation_latency"] == 1


def test_a_cell_a_policy_cannot_fly_is_reported():
    cells = {"bad": {"group": "scenarios", "scenario": "forest", "overrides": {"sim_dt": -1.0}}}
    got = refs.compute_cells(["apf"], cells, 1)["bad"]["apf"]
    assert set(got) == {"error"} and "sim_dt" in got["error"]


def test_one_cell_by_two_routes():
    # The wind sweep's 1 m/s point is cf_forest_light_wind's wind, and the noise sweep's 1x is
    # forest_noisy's sensing: the published numbers must be the same, to the bit.
    res = _published()["robustness"]["results"]
    for a, b in (("cf_forest, wind 1 m/s", "cf_forest_light_wind"), ("forest, noise 1x", "forest_noisy")):
        assert res[a] == res[b], (a, b)


@pytest.mark.parametrize(
    "label,pol",
    [("cf_forest_strong_wind", "apf_los"), ("forest, noise 4x", "apf"), ("cf_paper", refs.RANDOMISED_MODEL)],
)
def test_published_robustness_cells_reproduce(label, pol, assert_cell_reproduces):
    sec = _published()["robustness"]
    got = refs.compute_cells([pol], {label: sec["cells"][label]}, sec["episodes"])[label][pol]
    assert "error" not in got, got
    assert_cell_reproduces(sec["results"][label][pol], got, pol.endswith(".zip"), (label,))


def test_the_section_renders():
    ref = _published()
    text = refs.markdown(ref)
    assert "## Robustness" in text
    for _, title in refs.ROBUST_GROUPS:
        assert f"### {title}" in text
    for label in ref["robustness"]["cells"]:
        assert f"| {label} | " in text
    assert "collapses under disturbance" in text
    name = refs.policy_label(refs.RANDOMISED_MODEL)
    assert f"Where {name} keeps clearly more quadrotors than APF + PD" in text


def test_fewer_collided_needs_the_intervals_apart():
    def by(model, apf):
        return {
            "m": {"agents_collided": dict(zip(("mean", "low", "high"), model))},
            "apf": {"agents_collided": dict(zip(("mean", "low", "high"), apf))},
        }

    assert refs.fewer_collided(by((0.2, 0.1, 0.3), (0.9, 0.7, 1.1)), "m", "apf") == "0.20 against 0.90"
    assert refs.fewer_collided(by((0.2, 0.1, 0.75), (0.9, 0.7, 1.1)), "m", "apf") == ""  # overlapping
    assert refs.fewer_collided(by((0.9, 0.7, 1.1), (0.2, 0.1, 0.3)), "m", "apf") == ""  # more, not fewer
    assert refs.fewer_collided({"apf": {}}, "m", "apf") == ""  # not flown
