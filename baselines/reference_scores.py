"""Reference scores: every policy on every scenario of the suite, on the evaluation seeds.

    python -m baselines.reference_scores --episodes 500 --out docs/reference_scores

Writes ``OUT.json`` (every metric: mean, 95% interval, n; per scenario and policy) and ``OUT.md``
(the tables), with the commit and the command. Episodes use the evaluation seeds
(``EVAL_SEED_BASE`` = 10,000 on); the baselines fly each scenario's own settings, a saved model
its own (``model.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines import cli
from baselines.evaluate import LABELS, evaluate, json_safe
from baselines.train_sb3 import git_commit
from formation_env.scenarios import EVAL_SEED_BASE, SUITE

SHIPPED_MODEL = "baselines/models/ppo_apf_residual.zip"
DEFAULT_POLICIES = ("apf", "apf_los", "pd", "random", SHIPPED_MODEL)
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


def policy_label(p: str) -> str:
    return {"apf": "APF + PD", "apf_los": "APF + PD, line of sight", "pd": "PD only", "random": "random"}.get(
        p, p.rsplit("/", 1)[-1].removesuffix(".zip")
    )


def compute(policies: Sequence[str], scenarios: Sequence[str], episodes: int, progress: bool = False) -> dict[str, Any]:
    results: dict[str, Any] = {}
    for scen in scenarios:
        results[scen] = {}
        for pol in policies:
            r = evaluate(pol, scen, episodes, EVAL_SEED_BASE, progress=progress)
            results[scen][pol] = r["summary"]
    return results


def _cell(s: dict[str, float], metric: str) -> str:
    if not np.isfinite(s["mean"]):
        return "-"
    f = (
        ".2f"
        if metric in ("success", "agents_collided", "obstacle_collisions", "inter_agent_collisions", "crashes")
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
        "",
    ]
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
    return "\n".join(lines)


PROG = "python -m baselines.reference_scores"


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
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    policies, scenarios = args.policies, args.scenarios
    command = "python -m baselines.reference_scores " + " ".join(sys.argv[1:] if argv is None else argv)
    data = {
        "episodes": args.episodes,
        "policies": policies,
        "scenarios": scenarios,
        "command": command.strip(),
        "commit": git_commit(),
        "results": compute(policies, scenarios, args.episodes, not args.no_progress),
    }
    cli.atomic_write(args.out + ".json", json.dumps(json_safe(data), indent=1))
    cli.atomic_write(args.out + ".md", markdown(data))
    print(markdown(data))
    print(f"wrote {args.out}.json and {args.out}.md")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (see :func:`baselines.cli.run`)."""
    return cli.run(_main, PROG, argv)


if __name__ == "__main__":
    sys.exit(main())
