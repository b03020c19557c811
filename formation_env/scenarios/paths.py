"""Open-field scenarios on the other leader paths: a circle and a waypoint zigzag."""

from __future__ import annotations

from typing import Any

from formation_env.formation import Circle


def circle() -> dict[str, Any]:
    """Three quadrotors in a triangle around a 4 m circle centred on (6, 0), for 40 s."""
    return dict(
        num_agents=3,
        formation="triangle",
        leader_path=Circle(center=(6.0, 0.0), radius=4.0, speed=0.5),
        start="slots",
        obstacles=(),
        episode_seconds=40.0,
    )


def waypoints() -> dict[str, Any]:
    """Four quadrotors abreast following a zigzag of waypoints to (12, 0)."""
    return dict(
        num_agents=4,
        formation="line",
        formation_spacing=1.2,
        leader_path="zigzag",
        leader_speed=0.5,
        obstacles=(),
        episode_seconds=45.0,
    )
