"""Named scenarios: each is a small module whose ``config()`` returns overrides of the defaults.

``formation_env.scenario_names()`` lists them; ``formation_env.parallel_env(scenario=NAME, ...)``
builds one, further keyword arguments overriding the scenario's own values.
"""

from __future__ import annotations

from typing import Any, Callable

from formation_env.scenarios import paper, paths

_REGISTRY: dict[str, Callable[[], dict[str, Any]]] = {
    "paper_open": paper.paper_open,
    "paper_obstacle": paper.paper_obstacle,
    "circle": paths.circle,
    "waypoints": paths.waypoints,
}


def scenario_names() -> list[str]:
    """Every named scenario, sorted."""
    return sorted(_REGISTRY)


def get_scenario(name: str) -> dict[str, Any]:
    """The overrides that define scenario ``name``."""
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; valid: {scenario_names()}") from None
