"""Reference scores: every policy on every scenario of the suite, on the evaluation seeds; and
the generalisation sections: the classical baselines and the shipped policy on every layout
family (held out from its training) and on 5 to 24 quadrotors; and the robustness section: the
same three on the realistic scenarios (the Crazyflie airframe, wind, noisy sensing) and on sweeps
of wind speed and sensing noise.

    python -m baselines.reference_scores --episodes 500 --family-episodes 64 --out docs/reference_scores
    python -m baselines.reference_scores --sections families,agents --family-episodes 64
    python -m baselines.reference_scores --sections robustness --robust-episodes 128
    python -m baselines.reference_scores --sections swarms --swarm-episodes 16
    python -m baselines.reference_scores --table-only --readme README.md

Writes ``OUT.json`` (every metric: mean, 95% interval, n; per section, scenario and policy; and,
for the suite, the families and the agents, the shipped policy on the episodes where both classical
baselines fail, ``where_baselines_fail``) and ``OUT.md`` (the tables), with the commit and the
command of each section. ``--sections`` picks
what is computed (``suite``, ``families``, ``agents``, ``robustness``, ``swarms``); the others are kept from an existing
``OUT.json``. ``--readme`` makes a README's suite table from the suite's scores too (``--table-only``:
from ``OUT.json``, running nothing). Episodes use the evaluation seeds (``EVAL_SEED_BASE`` = 10,000 on); the baselines
fly each scenario's own settings, a saved model its own (``model.json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from baselines import cli
from baselines.evaluate import LABELS, evaluate, interval, json_safe
from baselines.sb3_policy import load_meta
from baselines.train_sb3 import git_commit
from formation_env.scenarios import EVAL_SEED_BASE, SUITE, SWARMS, make_config
from formation_env.scenarios.airframes import LIGHT_WIND, STRONG_WIND
from formation_env.scenarios.families import AGENT_SWEEP, FAMILIES
from formation_env.scenarios.sensing import REALISTIC

SHIPPED_MODEL = "baselines/models/ppo_apf_residual.zip"
# PPO on the position action alone: no APF at run time (docs/training.md).
APF_FREE_MODEL = "baselines/models/ppo_position.zip"
DEFAULT_POLICIES = ("apf", "apf_los", "pd", "random", SHIPPED_MODEL, APF_FREE_MODEL)
# The shipped policy's recipe trained under disturbance (train_traps_randomised, docs/training.md):
# flown in the robustness section only.
RANDOMISED_MODEL = "baselines/models/ppo_apf_residual_randomised.zip"
TABLE_METRICS = (
    "success",
    "agents_collided",
    "obstacle_collisions",
    "inter_agent_collisions",
    "crashes",
    "formation_rmse",
    "final_formation_error",
    "min_obstacle_clearance",
    "time_to_goal",
    "return",
)


# The generalisation sections: the two classical baselines and the shipped policy.
HELD_OUT_POLICIES = ("apf", "apf_los", SHIPPED_MODEL)
SECTIONS = ("suite", "families", "agents", "robustness", "swarms")
GENERAL_METRICS = (
    "success",
    "agents_collided",
    "obstacle_collisions",
    "inter_agent_collisions",
    "crashes",
    "min_obstacle_clearance",
    "near_margin",
    "formation_rmse",
    "time_to_goal",
)
BASELINES = ("apf", "apf_los")
NOTES = {
    "families": "The shipped policy was trained on {trained_on}, as its model JSON records; {families}.",
    "agents": "The shipped policy was trained on {trained_on}, as its model JSON records; it flies the other agent counts "
    "zero-shot.",
}


# The robustness section: (a) the named realistic scenarios, (b) a sweep of the mean wind across
# the path (+y) on the Crazyflie forest, (c) a sweep of the sensing noise on the forest.
ROBUST_SCENARIOS = (
    "cf_paper",
    "cf_forest_light_wind",
    "cf_forest_strong_wind",
    "cf_forest_randomised",
    "paper_obstacle_noisy",
    "forest_noisy",
)
# Each robust scenario's undisturbed counterpart in the suite (the paper's airframe, still air, exact sensing).
UNDISTURBED = {
    "cf_paper": "paper_obstacle",
    "cf_forest_light_wind": "forest",
    "cf_forest_strong_wind": "forest",
    "cf_forest_randomised": "forest",
    "paper_obstacle_noisy": "paper_obstacle",
    "forest_noisy": "forest",
    "cf_forest": "forest",
}
WIND_SPEEDS = (0.0, 1.0, 2.0, 3.0, 4.0)  # m/s, mean wind across the path
NOISE_LEVELS = (0.0, 0.5, 1.0, 2.0, 4.0)  # times REALISTIC's standard deviations


def turbulence_w20(speed: float) -> float:
    """The Dryden ``W20`` (m/s) that goes with a mean wind ``speed``: piecewise linear through the
    scenarios' own pairs, still air (0, 0), light wind (1, 3) and strong wind (3, 7.7), extended
    past 3 m/s with the last slope (so 4 m/s gets 10.05 m/s)."""
    pairs = [(0.0, 0.0)] + [(float(w["mean"][1]), float(w["w20"])) for w in (LIGHT_WIND, STRONG_WIND)]  # type: ignore[index, arg-type]
    (x0, y0), (x1, y1), (x2, y2) = pairs
    if speed <= x1:
        return y0 + (y1 - y0) * (speed - x0) / (x1 - x0)
    return y1 + (y2 - y1) * (speed - x1) / (x2 - x1)


def robust_cells() -> dict[str, dict[str, Any]]:
    """Every cell of the robustness section: its label, scenario and config overrides (JSON-safe)."""
    cells: dict[str, dict[str, Any]] = {
        name: {"group": "scenarios", "scenario": name, "overrides": {}} for name in ROBUST_SCENARIOS
    }
    for v in WIND_SPEEDS:
        over = {"wind": {"mean": [0.0, v, 0.0], "w20": round(turbulence_w20(v), 6)}} if v > 0 else {}
        cells[f"cf_forest, wind {v:g} m/s"] = {"group": "wind", "scenario": "cf_forest", "overrides": over}
    for k in NOISE_LEVELS:
        sensing = dataclasses.asdict(dataclasses.replace(REALISTIC, level_range=(0.5 * k, 1.5 * k)))
        cells[f"forest, noise {k:g}x"] = {"group": "noise", "scenario": "forest", "overrides": {"sensing": sensing}}
    return cells


def _overrides(over: dict[str, Any]) -> dict[str, Any]:
    """A cell's JSON overrides as config values (the sensing block as a SensingNoise)."""
    out = dict(over)
    if "sensing" in out:
        fields = dict(out["sensing"])
        fields["level_range"] = tuple(fields["level_range"])
        out["sensing"] = dataclasses.replace(REALISTIC, **fields)
    if "wind" in out:
        out["wind"] = {**out["wind"], "mean": tuple(out["wind"]["mean"])}
    return out


def compute_cells(
    policies: Sequence[str], cells: dict[str, dict[str, Any]], episodes: int, progress: bool = False
) -> dict[str, Any]:
    """Each policy on each cell; a cell a policy cannot fly records ``{"error": why}``."""
    results: dict[str, Any] = {}
    for label, cell in cells.items():
        results[label] = {}
        for pol in policies:
            try:
                r = evaluate(
                    pol, cell["scenario"], episodes, EVAL_SEED_BASE, progress=progress, **_overrides(cell["overrides"])
                )
                results[label][pol] = r["summary"]
            except Exception as e:  # noqa: BLE001 - reported in the table instead
                results[label][pol] = {"error": f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"}
    return results


ROBUST_NOTE = (
    "The baselines and the shipped policy act on the observation the scenario gives (noisy and one agent "
    "step late where the sensing is on); the shipped policy flies the Crazyflie zero-shot through its "
    "`apf_residual` action (trained on the paper's airframe, exact sensing, still air); "
    "`ppo_apf_residual_randomised` is the recipe of the shipped policy's first stage trained on "
    "`train_traps_randomised` (the Crazyflie, realistic sensing, every vehicle drawn and the wind from still "
    "air to strong), with the correction's cost (effort) 1.0 instead of 0.3. Each flies the residual "
    "settings its model JSON records (docs/training.md): the shipped policy {shipped_settings}; the "
    "randomised one {randomised_settings}. The Crazyflie's cascade "
    "is discrete "
    "(10 ms, its commands held; docs/control.md), its turbulence drawn every 0.1 s (linear in between; "
    "docs/physics.md) and its physics step Kutta's third-order method at 10 ms (docs/physics.md) since "
    "2026-12-22; the randomised model was trained on the continuous cascade at a 5 ms "
    "physics step with the turbulence drawn at every step, and flies the new ones as it is. "
    "`cf_forest_randomised` also draws each quadrotor's mass, inertia, motor time constant, thrust and drag "
    "and each episode's wind level (`VehicleRandomisation`, docs/physics.md); the controllers keep the "
    "nominal values. Wind sweep: "
    "`cf_forest` with a mean wind of the given speed across the path (+y) and Dryden turbulence with W20 "
    "piecewise linear through the scenarios' pairs (0, 0), (1, 3) and (3, 7.7) m/s (4 m/s: 10.05), no gusts "
    "(`cf_forest_strong_wind` adds them). Noise sweep: `forest` with `REALISTIC` sensing, every standard "
    "deviation and bias times the given factor (drawn per episode between 0.5 and 1.5 times it); the one "
    "agent step of observation latency is kept at every level, so 0x is latency alone."
)


def policy_label(p: str) -> str:
    return {"apf": "APF + PD", "apf_los": "APF + PD, line of sight", "pd": "PD only", "random": "random"}.get(
        p, p.rsplit("/", 1)[-1].removesuffix(".zip")
    )


def compute(
    policies: Sequence[str],
    scenarios: Sequence[str],
    episodes: int,
    progress: bool = False,
    with_cost: bool = False,
    paired: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Each policy on each scenario: its summary (with ``with_cost``, also its ``cost`` per agent step).

    ``paired``: a dict to which each scenario's :func:`where_baselines_fail` record is added, where
    both classical baselines and the shipped policy are among ``policies``."""
    results: dict[str, Any] = {}
    for scen in scenarios:
        results[scen] = {}
        successes: dict[str, list[float]] = {}
        collided: dict[str, list[float]] = {}
        for pol in policies:
            r = evaluate(pol, scen, episodes, EVAL_SEED_BASE, progress=progress)
            results[scen][pol] = {**r["summary"], "cost": r["cost"]} if with_cost else r["summary"]
            # Kept for the scenario only: every policy flies the same seeds, in order, so they pair up.
            successes[pol] = [e["success"] for e in r["episodes"]]
            collided[pol] = [e["agents_collided"] for e in r["episodes"]]
        if paired is not None and (record := where_baselines_fail(successes, collided)) is not None:
            paired[scen] = record
    return results


def where_baselines_fail(
    successes_by_policy: Mapping[str, Sequence[float]],
    collided_by_policy: Mapping[str, Sequence[float]],
    model: str = SHIPPED_MODEL,
) -> dict[str, Any] | None:
    """``model`` on the episodes where neither classical baseline reaches the goal, from each
    policy's per-episode success and agents collided on the same seeds, in the same order.

    The record: ``episodes``, how many such episodes there are; ``model_fails_where_a_baseline_succeeds``,
    the episodes ``model`` fails where at least one baseline reaches the goal; and, where there is
    at least one such episode, ``model``'s ``success`` (Wilson interval) and ``agents_collided``
    (Student t) on them and ``baselines_success``, 0 of ``episodes`` by construction (its Wilson
    interval), as :func:`baselines.evaluate.interval` gives them. None where ``model`` or a
    baseline is missing."""
    if not all(p in successes_by_policy and p in collided_by_policy for p in (*BASELINES, model)):
        return None
    lengths = {len(successes_by_policy[p]) for p in (*BASELINES, model)} | {len(collided_by_policy[model])}
    if len(lengths) != 1:
        raise ValueError(f"the policies' episodes do not pair up: {sorted(lengths)} episodes")
    succeeded = {p: np.asarray(successes_by_policy[p], dtype=bool) for p in (*BASELINES, model)}
    both_fail = ~np.any([succeeded[b] for b in BASELINES], axis=0)
    record: dict[str, Any] = {
        "episodes": int(both_fail.sum()),
        "model_fails_where_a_baseline_succeeds": int((~succeeded[model] & ~both_fail).sum()),
    }
    if record["episodes"] == 0:  # no interval of no episodes
        return record
    collided = np.asarray(collided_by_policy[model], dtype=np.float64)
    return {
        **record,
        "success": interval(succeeded[model][both_fail], rate=True),
        "agents_collided": interval(collided[both_fail]),
        "baselines_success": interval(np.zeros(record["episodes"]), rate=True),
    }


def strictly_better_where_baselines_fail(records: dict[str, Any]) -> list[str]:
    """The scenarios of ``records`` (scenario -> :func:`where_baselines_fail` record) where the
    model's success on the episodes both baselines fail has its 95% interval wholly above the
    baselines' there (0 of the same episodes)."""
    return [
        scen
        for scen, rec in records.items()
        if rec["episodes"] > 0 and rec["success"]["low"] > rec["baselines_success"]["high"]
    ]


def _cell(s: dict[str, float], metric: str) -> str:
    if s["mean"] is None or not np.isfinite(s["mean"]):
        return "-"
    f = (
        ".2f"
        if metric in ("success", "agents_collided", "obstacle_collisions", "inter_agent_collisions", "crashes")
        else ".3f"
        if metric == "near_margin"
        else ".3g"
    )
    return f"{s['mean']:{f}} [{s['low']:{f}}, {s['high']:{f}}]"


def markdown(data: dict[str, Any]) -> str:
    lines = [
        "# Reference scores",
        "",
        f"Every policy on every scenario of the suite, {data['episodes']} evaluation episodes each (seeds "
        f"{EVAL_SEED_BASE} to {EVAL_SEED_BASE + data['episodes'] - 1}): mean and 95% interval (Wilson for the success "
        "rate, Student t for means; means over the episodes where the metric is finite, e.g. a time to goal is "
        "only counted when the goal was reached).",
        "",
        f"Produced by `{data['command']}` at commit `{data['commit']}`.",
        "",
        "Policies: " + "; ".join(f"**{policy_label(p)}** (`{p}`)" for p in data["policies"]) + ".",
    ]
    lines += _where_it_loses(every_loss(data["results"]))
    lines += where_baselines_fail_markdown(data.get("where_baselines_fail"))
    for scen, by_policy in data["results"].items():
        lines += [
            f"## {scen}",
            "",
            "| policy | " + " | ".join(LABELS[m] for m in TABLE_METRICS) + " |",
            "|---|" + "---|" * len(TABLE_METRICS),
        ]
        for pol, s in by_policy.items():
            lines.append(f"| {policy_label(pol)} | " + " | ".join(_cell(s[m], m) for m in TABLE_METRICS) + " |")
        lines.append("")
    for key, title in (("families", "Held-out layout families"), ("agents", "Agent-count sweep")):
        if key in data:
            lines += general_markdown(data[key], title)
    if "robustness" in data:
        lines += robust_markdown(data["robustness"], data.get("results", {}))
    if "swarms" in data:
        lines += swarm_markdown(data["swarms"])
    return "\n".join(lines)


def losses(by_policy: dict[str, Any], model: str, means: bool = False) -> list[str]:
    """Where ``model`` clearly loses to the better of the two classical baselines: its success
    interval wholly below the better success's, or its agents-collided interval wholly above the
    lower count's (the intervals do not overlap). With ``means``: its mean below or above theirs."""
    if model not in by_policy or not all(b in by_policy for b in BASELINES):
        return []
    m, out = by_policy[model], []
    low, high = ("mean", "mean") if means else ("low", "high")
    best_s = max(BASELINES, key=lambda b: by_policy[b]["success"]["mean"])
    if m["success"][high] < by_policy[best_s]["success"][low]:
        out.append(
            f"success {m['success']['mean']:.2f} against {by_policy[best_s]['success']['mean']:.2f} ({policy_label(best_s)})"
        )
    best_c = min(BASELINES, key=lambda b: by_policy[b]["agents_collided"]["mean"])
    if m["agents_collided"][low] > by_policy[best_c]["agents_collided"][high]:
        out.append(
            f"agents collided {m['agents_collided']['mean']:.2f} against "
            f"{by_policy[best_c]['agents_collided']['mean']:.2f} ({policy_label(best_c)})"
        )
    return out


def every_loss(results: dict[str, Any], model: str = SHIPPED_MODEL, means: bool = False) -> list[tuple[str, str]]:
    """:func:`losses` of ``model`` in every scenario (or cell) of ``results``, as (scenario, why)."""
    return [(scen, why) for scen, by in results.items() for why in losses(by, model, means)]


def general_markdown(section: dict[str, Any], title: str) -> list[str]:
    """One table for a generalisation section: a row per scenario and policy, the list of the
    scenarios where the shipped policy clearly loses and, where the section has them, its
    records where both classical baselines fail."""
    n = section["episodes"]
    lines = [
        f"## {title}",
        "",
        f"{n} evaluation episodes per cell (seeds {EVAL_SEED_BASE} to {EVAL_SEED_BASE + n - 1}), fewer than the "
        "suite's to keep the run short; produced by "
        f"`{section['command']}` at commit `{section['commit']}`. {section.get('note', '')}".rstrip(),
        "",
        "| scenario | policy | " + " | ".join(LABELS[m] for m in GENERAL_METRICS) + " |",
        "|---|---|" + "---|" * len(GENERAL_METRICS),
    ]
    trained = set(section.get("trained", ()))  # the rows the shipped policy saw in training are marked
    for scen, by_policy in section["results"].items():
        name = f"{scen} (in its training)" if scen in trained else scen
        for pol, s in by_policy.items():
            cells = " | ".join(_cell(s[m], m) if m in s else "-" for m in GENERAL_METRICS)
            lines.append(f"| {name} | {policy_label(pol)} | {cells} |")
    lost = every_loss(section["results"])
    behind = every_loss(section["results"], means=True)
    behind = [b for b in behind if b not in lost]
    lines += [
        *_where_it_loses(lost),
        "Behind it on the means only (intervals overlapping): "
        + ("; ".join(f"{scen}: {why}" for scen, why in behind) if behind else "nowhere")
        + ".",
        "",
        *where_baselines_fail_markdown(section.get("where_baselines_fail")),
    ]
    return lines


ROBUST_METRICS = (
    "success",
    "agents_collided",
    "obstacle_collisions",
    "inter_agent_collisions",
    "min_obstacle_clearance",
    "formation_rmse",
)
ROBUST_GROUPS = (
    ("scenarios", "Realistic scenarios"),
    ("wind", "Wind-speed sweep (the Crazyflie on `forest`)"),
    ("noise", "Sensing-noise sweep (`forest`)"),
)


def collapses(section: dict[str, Any], suite: dict[str, Any], model: str = SHIPPED_MODEL) -> list[str]:
    """Where ``model``'s success under disturbance is clearly (95% intervals apart) below its own
    undisturbed success: a named scenario, and a sweep's first point (no wind, no noise), against
    its suite counterpart (:data:`UNDISTURBED`: the paper's airframe, still air, exact sensing);
    a sweep's other points against its first."""
    res, out = section["results"], []

    def ok(s: dict[str, Any] | None) -> bool:
        return s is not None and "error" not in s and s["success"]["mean"] is not None

    firsts: dict[str, str] = {}
    for label, cell in section["cells"].items():
        firsts.setdefault(cell["group"], label)
    for label, cell in section["cells"].items():
        s = res.get(label, {}).get(model)
        if cell["group"] == "scenarios":
            ref_name = UNDISTURBED.get(label, "")
            ref = suite.get(ref_name, {}).get(model)
        else:
            ref_name = firsts[cell["group"]]
            if ref_name == label:  # a sweep's first point against the suite's scenario
                ref_name = UNDISTURBED.get(cell["scenario"], cell["scenario"])
                ref = suite.get(ref_name, {}).get(model)
            else:
                ref = res.get(ref_name, {}).get(model)
        if s is not None and "error" in s:
            out.append(f"**{label}**: cannot run ({s['error']})")
        elif s is not None and ref is not None and ok(s) and ok(ref) and s["success"]["high"] < ref["success"]["low"]:
            out.append(
                f"**{label}**: success {s['success']['mean']:.2f} against {ref['success']['mean']:.2f} on {ref_name}"
            )
    return out


def robust_markdown(section: dict[str, Any], suite: dict[str, Any]) -> list[str]:
    """The robustness section: a table per group of cells, where the shipped policy collapses and
    where it loses to the classical baselines."""
    n = section["episodes"]
    lines = [
        "## Robustness",
        "",
        f"{n} evaluation episodes per cell (seeds {EVAL_SEED_BASE} to {EVAL_SEED_BASE + n - 1}); produced by "
        f"`{section['command']}` at commit `{section['commit']}`. {section.get('note', '')}".rstrip(),
        "",
    ]
    for group, title in ROBUST_GROUPS:
        labels = [k for k, c in section["cells"].items() if c["group"] == group]
        if not labels:
            continue
        lines += [
            f"### {title}",
            "",
            "| cell | policy | " + " | ".join(LABELS[m] for m in ROBUST_METRICS) + " |",
            "|---|---|" + "---|" * len(ROBUST_METRICS),
        ]
        for label in labels:
            for pol, s in section["results"][label].items():
                if "error" in s:
                    cells = f"cannot run: {s['error']}" + " |" * (len(ROBUST_METRICS) - 1)
                else:
                    cells = " | ".join(_cell(s[m], m) if m in s else "-" for m in ROBUST_METRICS)
                lines.append(f"| {label} | {policy_label(pol)} | {cells} |")
        lines.append("")
    for model in (m for m in (SHIPPED_MODEL, RANDOMISED_MODEL) if m in section["policies"]):
        lines += _robust_verdicts(section, suite, model)
    return lines


def _robust_verdicts(section: dict[str, Any], suite: dict[str, Any], model: str) -> list[str]:
    """Where ``model`` collapses under disturbance, where it clearly loses to the better
    classical baseline and where it keeps clearly more quadrotors than APF + PD."""
    results = {k: by for k, by in section["results"].items() if not any("error" in v for v in by.values())}
    fell = collapses(section, suite, model)
    lost = every_loss(results, model)
    kept = [(k, why) for k, by in results.items() if (why := fewer_collided(by, model, "apf"))]
    name = policy_label(model)

    def listed(items: list[tuple[str, str]]) -> str:
        return "; ".join(f"**{k}**: {why}" for k, why in items) if items else "nowhere"

    return [
        f"Where {name} collapses under disturbance (its success 95% interval wholly below its own undisturbed "
        "one: the suite's scenario for a named scenario and a sweep's first point, the sweep's first point for "
        "the others): " + ("; ".join(fell) if fell else "nowhere") + ".",
        "",
        f"Where {name} clearly loses to the better classical baseline (95% intervals apart): {listed(lost)}.",
        "",
        f"Where {name} keeps clearly more quadrotors than APF + PD (agents collided, 95% intervals apart): "
        f"{listed(kept)}.",
        "",
    ]


def fewer_collided(by_policy: dict[str, Any], model: str, baseline: str) -> str:
    """``model``'s agents collided against ``baseline``'s where ``model``'s 95% interval lies wholly
    below; "" elsewhere."""
    if model not in by_policy or baseline not in by_policy:
        return ""
    m, b = by_policy[model]["agents_collided"], by_policy[baseline]["agents_collided"]
    return f"{m['mean']:.2f} against {b['mean']:.2f}" if m["high"] < b["low"] else ""


SWARM_NOTE = (
    "Every episode of a cell flies in one batch ({episodes} formations side by side). Cost: microseconds of "
    "wall time per agent step (each batch's first step left out), of the policy's `act` (observations to "
    "actions: the baselines' APF + PD guidance in NumPy, the shipped policy's network) and of the core's "
    "step (the compiled physics, sensing with the cell list and bookkeeping; for the shipped policy also "
    "the line-of-sight APF + PD setpoint that its `apf_residual` action corrects, computed in the step); "
    "ended quadrotors are counted; the times are of one run on a 2-core machine and move with whatever "
    "else it runs, so compare the rows with each other. The shipped policy "
    "flies zero-shot: trained on {trained_on}, it observes its two nearest neighbours and eight nearest "
    "obstacles (its model JSON). Success needs every quadrotor of the swarm in its slot with none lost, so it "
    "is rare at this size: agents collided and the final formation error say more."
)


def swarm_markdown(section: dict[str, Any]) -> list[str]:
    """The swarm section: a row per scenario and policy, with the cost per agent step."""
    n = section["episodes"]
    metrics = GENERAL_METRICS + ("final_formation_error",)
    lines = [
        "## Swarms",
        "",
        f"{n} evaluation episodes per cell (seeds {EVAL_SEED_BASE} to {EVAL_SEED_BASE + n - 1}); produced by "
        f"`{section['command']}` at commit `{section['commit']}`. {section.get('note', '')}".rstrip(),
        "",
        "| scenario | policy | "
        + " | ".join(LABELS[m] for m in metrics)
        + " | policy (us / agent step) | core step (us / agent step) |",
        "|---|---|" + "---|" * (len(metrics) + 2),
    ]
    for scen, by_policy in section["results"].items():
        for pol, s in by_policy.items():
            cells = " | ".join(_cell(s[m], m) if m in s else "-" for m in metrics)
            cost = s.get("cost", {})
            lines.append(
                f"| {scen} | {policy_label(pol)} | {cells} | {cost.get('policy_us', float('nan')):.3g} | "
                f"{cost.get('env_us', float('nan')):.3g} |"
            )
    return lines + _where_it_loses(every_loss(section["results"]))


def _where_it_loses(lost: list[tuple[str, str]]) -> list[str]:
    """The sentence that lists where the shipped policy clearly loses (``lost``: scenario, why)."""
    return [
        "",
        f"Where {policy_label(SHIPPED_MODEL)} clearly loses to the better classical baseline "
        "(95% intervals apart): "
        + ("; ".join(f"**{scen}**: {why}" for scen, why in lost) if lost else "nowhere")
        + ".",
        "",
    ]


def where_baselines_fail_markdown(records: dict[str, Any] | None) -> list[str]:
    """The paragraph, table and verdict of a section's :func:`where_baselines_fail` records
    (scenario -> record); nothing for a section without them (scores made before they were)."""
    if not records:
        return []
    name = policy_label(SHIPPED_MODEL)
    neither = " nor ".join(f"**{policy_label(b)}**" for b in BASELINES)
    lines = [
        f"**Where both classical baselines fail.** Every policy flies the same seeds, so the episodes where "
        f"neither {neither} reaches the goal can be picked out, and {name}'s success on exactly those set "
        "against theirs, 0 of them by construction (95% intervals: Wilson for the success, Student t for "
        'agents collided; a scenario where the two never fail together has "-"). The last column counts the '
        "other side: the episodes it fails where a baseline reaches the goal.",
        "",
        f"| scenario | episodes both fail | {name}'s success there | the baselines' success there | {name}'s "
        "agents collided there | episodes it fails where a baseline succeeds |",
        "|---|---|---|---|---|---|",
    ]
    for scen, rec in records.items():
        if rec["episodes"] > 0:
            there = [
                _success_interval(rec["success"]),
                f"[0, {rec['baselines_success']['high']:.3f}]",
                _cell(rec["agents_collided"], "agents_collided"),
            ]
        else:
            there = ["-", "-", "-"]
        cells = [scen, str(rec["episodes"]), *there, str(rec["model_fails_where_a_baseline_succeeds"])]
        lines.append("| " + " | ".join(cells) + " |")
    better = strictly_better_where_baselines_fail(records)
    return lines + [
        "",
        f"Scenarios where {name} is strictly better on the episodes both classical baselines fail (its success "
        "interval there wholly above theirs): "
        + (", ".join(f"**{scen}**" for scen in better) if better else "nowhere")
        + ".",
        "",
    ]


def _success_interval(s: dict[str, float]) -> str:
    """A success rate and its interval to three decimals: with few episodes the bounds that decide
    the verdict can be within 0.01 of each other (8 of 64 against 0 of 64: 0.065 and 0.057)."""
    return f"{s['mean']:.3f} [{s['low']:.3f}, {s['high']:.3f}]"


def trained_on(model: str) -> str:
    """What a saved model was trained on, from its JSON: its scenario and the formations trained
    beside it (``--mix``), each with its number of quadrotors."""
    parts = trained_formations(model)
    if not parts:
        return "an unknown scenario"
    named = [f"`{scen}` ({make_config(scen).num_agents} quadrotors)" for scen in parts]
    return named[0] if len(named) == 1 else f"{named[0]} with {_listed(named[1:])} beside it"


def _listed(names: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


def trained_formations(model: str) -> list[str]:
    """The scenarios a saved model was trained on (its scenario, then its ``--mix``), from its JSON."""
    try:
        meta = load_meta(model)
        return [meta["scenario"]] + [scen for scen, _ in meta.get("mix") or []]
    except (FileNotFoundError, KeyError):
        return []


def held_out_families(model: str) -> str:
    """Which of the families a saved model saw in training, for the families section's note: a family
    trained on is not held out, and the reader must be told which it is."""
    trained = trained_formations(model)
    seen = [f"`{scen}`" for scen in FAMILIES if scen in trained]
    if not seen:
        return "none of these families was in its training"
    verb = "was" if len(seen) == 1 else "were"
    return f"of these families, {_listed(seen)} {verb} in its training, and the others were not"


def section_note(key: str, model: str) -> str:
    """The note of the families or the agents section for ``model``."""
    return NOTES[key].format(trained_on=trained_on(model), families=held_out_families(model))


# The residual settings a shipped model flies beyond its action's defaults, named in the notes.
RESIDUAL_SETTINGS = (
    "residual_clearance",
    "residual_neighbor_margin",
    "residual_neighbor_horizon",
    "residual_base_obstacles",
    "residual_margin",
    "residual_geofence",
)


def flown_with(model: str) -> str:
    """The residual settings a saved model flies, from its JSON, each marked where it was set
    after training (its ``run_time_settings``) rather than trained with."""
    try:
        meta = load_meta(model)
    except FileNotFoundError:
        return "with the settings of an unknown model"
    later = meta.get("run_time_settings", {})
    named = [
        f"`{k}` {meta['env'][k]}" + (" (set after training)" if k in later else "")
        for k in RESIDUAL_SETTINGS
        if meta["env"].get(k)
    ]
    if not named:
        return "with none of them"
    trained = "" if later else ", all as it was trained"
    return "with " + ", ".join(named) + trained


# The README's suite table, between these two lines, is made from the suite's scores (--readme).
README_BEGIN = "<!-- the suite table: python -m baselines.reference_scores --table-only --readme README.md -->"
README_END = "<!-- end of the suite table -->"
# Its columns: (heading, policy, metric, with the 95% interval).
README_COLUMNS = (
    ("APF + PD success", "apf", "success", True),
    ("policy success", SHIPPED_MODEL, "success", True),
    ("APF + PD collided", "apf", "agents_collided", True),
    ("policy collided", SHIPPED_MODEL, "agents_collided", True),
    ("line of sight success", "apf_los", "success", True),
    ("line of sight collided", "apf_los", "agents_collided", True),
    ("PD only success", "pd", "success", False),
    ("random success", "random", "success", False),
)


def _readme_cell(s: dict[str, float], interval: bool) -> str:
    """Two decimals, an interval only where it is not a single value (so 0.00 for a metric that
    never moved) and no ``-0.00``."""
    f = lambda v: f"{0.0 if abs(v) < 0.005 else v:.2f}"
    mean, low, high = f(s["mean"]), f(s["low"]), f(s["high"])
    return mean if not interval or low == high else f"{mean} [{low}, {high}]"


def readme_table(results: dict[str, Any]) -> list[str]:
    """The README's suite table (its lines) from the suite's ``results`` (OUT.json's), one row per
    scenario in their order; a ValueError names a policy the table needs and the results lack."""
    lines = [
        "| scenario | " + " | ".join(c[0] for c in README_COLUMNS) + " |",
        "|---|" + "---|" * len(README_COLUMNS),
    ]
    for scen, by_policy in results.items():
        missing = sorted({pol for _, pol, _, _ in README_COLUMNS} - set(by_policy))
        if missing:
            raise ValueError(f"the README's suite table needs {missing} on {scen!r}; the scores have {list(by_policy)}")
        cells = [_readme_cell(by_policy[pol][metric], iv) for _, pol, metric, iv in README_COLUMNS]
        lines.append(f"| {scen} | " + " | ".join(cells) + " |")
    return lines


def with_readme_table(readme: str, results: dict[str, Any], name: str = "README.md") -> str:
    """``readme`` (its text) with the suite table between README_BEGIN and README_END made again
    from ``results``; a ValueError, naming ``name``, if the two lines are not there once each, in order."""
    lines = readme.split("\n")
    counts = [lines.count(m) for m in (README_BEGIN, README_END)]
    if counts != [1, 1] or (begin := lines.index(README_BEGIN)) > (end := lines.index(README_END)):
        raise ValueError(
            f"{name}: needs the line {README_BEGIN!r} once, then {README_END!r} once, around the suite table "
            f"(found {counts[0]} and {counts[1]})"
        )
    return "\n".join(lines[: begin + 1] + readme_table(results) + lines[end:])


PROG = "python -m baselines.reference_scores"


def _section(text: str) -> str:
    if text not in SECTIONS:
        raise argparse.ArgumentTypeError(f"unknown section {text!r}; valid: {', '.join(SECTIONS)}")
    return text


def output_prefix(text: str) -> str:
    """``--out``: OUT.json and OUT.md must both be writable files."""
    if not text or text.endswith(os.sep):
        raise argparse.ArgumentTypeError(f"must be a path prefix (OUT of OUT.json and OUT.md), got {text!r}")
    for ext in (".json", ".md"):
        cli.output_file(text + ext)
    return text


def _main(argv: Sequence[str] | None = None) -> int:
    ap = cli.ArgumentParser(
        prog=PROG, description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--episodes", type=cli.positive_int, default=500)
    ap.add_argument(
        "--out",
        default="docs/reference_scores",
        type=output_prefix,
        help="writes OUT.json and OUT.md (the directory must exist)",
    )
    ap.add_argument(
        "--policies",
        default=",".join(DEFAULT_POLICIES),
        type=cli.listed(cli.policy),
        help="comma-separated: apf, apf_los, pd, random, model paths",
    )
    ap.add_argument(
        "--scenarios", default=",".join(SUITE), type=cli.listed(cli.scenario), help="comma-separated scenario names"
    )
    ap.add_argument(
        "--sections",
        default=",".join(SECTIONS),
        type=cli.listed(_section),
        help="comma-separated: suite, families (the held-out layout families), agents (the agent-count "
        "sweep), robustness (realistic scenarios, wind and noise sweeps), swarms (64 and 256 quadrotors); the others "
        "are kept from OUT.json",
    )
    ap.add_argument("--robust-episodes", type=cli.positive_int, default=128, help="episodes per cell of robustness")
    ap.add_argument(
        "--family-episodes", type=cli.positive_int, default=64, help="episodes per cell of families and agents"
    )
    ap.add_argument("--swarm-episodes", type=cli.positive_int, default=16, help="episodes per cell of swarms")
    ap.add_argument(
        "--readme",
        type=_readme_file,
        help="also make the suite table of this README (between its marker lines) from the suite's scores",
    )
    ap.add_argument("--table-only", action="store_true", help="run nothing: make --readme's suite table from OUT.json")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.readme:
        with open(args.readme) as f:
            with_readme_table(f.read(), {}, args.readme)  # its marker lines, checked before any run
    if args.table_only:
        _refuse_run_options(ap, args)
        return _table_only(ap, args.out + ".json", args.readme)
    policies, scenarios = args.policies, args.scenarios
    command = ("python -m baselines.reference_scores " + " ".join(sys.argv[1:] if argv is None else argv)).strip()
    data: dict[str, Any] = {}
    if os.path.exists(args.out + ".json") and set(args.sections) != set(SECTIONS):
        with open(args.out + ".json") as f:
            data = json.load(f)
    commit = git_commit()
    if "suite" in args.sections:
        paired: dict[str, Any] = {}
        results = compute(policies, scenarios, args.episodes, not args.no_progress, paired=paired)
        # Set even when empty (the policies lack a baseline or the shipped one): an older run's stays otherwise.
        data.update(
            episodes=args.episodes,
            policies=policies,
            scenarios=scenarios,
            command=command,
            commit=commit,
            results=results,
            where_baselines_fail=paired,
        )
    elif "results" not in data:
        ap.error(f"--sections without suite needs the suite's scores in {args.out}.json")
    general = [p for p in policies if p in HELD_OUT_POLICIES]
    shipped_training, shipped_formations = trained_on(SHIPPED_MODEL), trained_formations(SHIPPED_MODEL)
    for key, scens in (("families", FAMILIES), ("agents", AGENT_SWEEP)):
        if key in args.sections:
            paired = {}
            data[key] = {
                "episodes": args.family_episodes,
                "policies": general,
                "scenarios": list(scens),
                "command": command,
                "commit": commit,
                "results": compute(general, scens, args.family_episodes, not args.no_progress, paired=paired),
                "where_baselines_fail": paired,
                "trained": [scen for scen in scens if scen in shipped_formations],
            }
            data[key]["note"] = section_note(key, SHIPPED_MODEL)
    if "robustness" in args.sections:
        cells = robust_cells()
        robust = general + [RANDOMISED_MODEL]
        data["robustness"] = {
            "episodes": args.robust_episodes,
            "policies": robust,
            "cells": cells,
            "command": command,
            "commit": commit,
            "results": compute_cells(robust, cells, args.robust_episodes, not args.no_progress),
            "note": ROBUST_NOTE.format(
                shipped_settings=flown_with(SHIPPED_MODEL), randomised_settings=flown_with(RANDOMISED_MODEL)
            ),
        }
    if "swarms" in args.sections:
        data["swarms"] = {
            "episodes": args.swarm_episodes,
            "policies": general,
            "scenarios": list(SWARMS),
            "command": command,
            "commit": commit,
            "results": compute(general, SWARMS, args.swarm_episodes, not args.no_progress, with_cost=True),
            "note": SWARM_NOTE.format(episodes=args.swarm_episodes, trained_on=shipped_training),
        }
    cli.atomic_write(args.out + ".json", json.dumps(json_safe(data), indent=1))
    cli.atomic_write(args.out + ".md", markdown(data))
    print(markdown(data))
    print(f"wrote {args.out}.json and {args.out}.md")
    if args.readme:
        write_readme_table(args.readme, data["results"])
    return 0


def _readme_file(text: str) -> str:
    """``--readme``: a file that exists, to be written again."""
    cli.output_file(text)
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"no such file {text!r}")
    return text


def write_readme_table(path: str, results: dict[str, Any]) -> None:
    with open(path) as f:
        cli.atomic_write(path, with_readme_table(f.read(), results, path))
    print(f"wrote the suite table of {path}")


# What --table-only has no use for: it runs nothing, so giving one of these is a mistake to name.
RUN_OPTIONS = (
    "episodes",
    "policies",
    "scenarios",
    "sections",
    "robust_episodes",
    "family_episodes",
    "swarm_episodes",
    "no_progress",
)


def _refuse_run_options(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    defaults = vars(ap.parse_args([]))
    given = ["--" + dest.replace("_", "-") for dest in RUN_OPTIONS if getattr(args, dest) != defaults[dest]]
    if given:
        ap.error(f"--table-only runs nothing, so {', '.join(given)} would have no effect; leave them out")


def _table_only(ap: argparse.ArgumentParser, scores: str, readme: str | None) -> int:
    if not readme:
        ap.error("--table-only makes the table of --readme PATH, which is not given")
    if not os.path.isfile(scores):
        ap.error(f"--table-only reads the suite's scores from {scores}, which does not exist (see --out)")
    with open(scores) as f:
        data = json.load(f)
    if "results" not in data:
        ap.error(f"--table-only: {scores} has no suite scores ('results')")
    write_readme_table(readme, data["results"])
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (see :func:`baselines.cli.run`)."""
    return cli.run(_main, PROG, argv)


if __name__ == "__main__":
    sys.exit(main())
