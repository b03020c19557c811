"""Named scenarios: each is a small module whose ``config()`` returns overrides of the defaults.

``formation_env.scenario_names()`` lists them; ``formation_env.parallel_env(scenario=NAME, ...)``
builds one, further keyword arguments overriding the scenario's own values.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from formation_env.config import FormationConfig, from_dict
from formation_env.scenarios import airframes, families, paper, paths, sensing, suite, swarm
from formation_env.scenarios.suite import EVAL_SEED_BASE, VALIDATION_SEED_BASE
from formation_env.validation import ConfigError

__all__ = ["EVAL_SEED_BASE", "SUITE", "SWARMS", "VALIDATION_SEED_BASE", "get_scenario", "make_config", "scenario_names"]

_REGISTRY: dict[str, Callable[[], dict[str, Any]]] = {
    "paper_open": paper.paper_open,
    "paper_obstacle": paper.paper_obstacle,
    "circle": paths.circle,
    "waypoints": paths.waypoints,
    "forest": suite.forest,
    "forest_dense": suite.forest_dense,
    "forest_6": suite.forest_6,
    "wall": suite.wall,
    "u_trap": suite.u_trap,
    "narrow_gap": suite.narrow_gap,
    "v_forest": suite.v_forest,
    "train_mix": suite.train_mix,
    "train_traps": suite.train_traps,
    "train_woods": suite.train_woods,
    "swarm_64_forest": swarm.swarm_64_forest,
    "swarm_256_forest": swarm.swarm_256_forest,
    "swarm_64_rings": swarm.swarm_64_rings,
    "paper_obstacle_noisy": sensing.paper_obstacle_noisy,
    "forest_noisy": sensing.forest_noisy,
    "cf_paper": airframes.cf_paper,
    "cf_forest": airframes.cf_forest,
    "cf_forest_light_wind": airframes.cf_forest_light_wind,
    "cf_forest_strong_wind": airframes.cf_forest_strong_wind,
    "cf_forest_randomised": airframes.cf_forest_randomised,
    "train_traps_randomised": airframes.train_traps_randomised,
    **families.REGISTRY,
}
# The swarms (64 and 256 quadrotors): tests run the checkers on them separately, in few steps.
SWARMS = ("swarm_64_forest", "swarm_256_forest", "swarm_64_rings")
# The benchmark suite: the scenarios reference scores are published for.
SUITE = (
    "paper_obstacle",
    "forest",
    "forest_dense",
    "forest_6",
    "wall",
    "u_trap",
    "narrow_gap",
    "v_forest",
    "circle",
    "waypoints",
)


def scenario_names() -> list[str]:
    """Every named scenario, sorted."""
    return sorted(_REGISTRY)


def get_scenario(name: str) -> dict[str, Any]:
    """The overrides that define scenario ``name``."""
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; valid: {scenario_names()}") from None


def make_config(scenario: str | None = None, **overrides: Any) -> FormationConfig:
    """The named scenario's config (default ``"paper_obstacle"``) with ``overrides`` applied and
    validated."""
    name = "paper_obstacle" if scenario is None else scenario
    base = dict(get_scenario(name))
    base["scenario"] = name
    base.update(overrides)
    return from_dict(base)
