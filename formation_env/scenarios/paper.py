"""The paper's scenarios (its Figs. 8-10): three quadrotors in a triangle behind a virtual
leader that flies a straight line to a destination.

The paper gives no layout; the one chosen here: the leader flies from (0, 0) to (12, 0) at
0.5 m/s (24 s), the triangle has 1.5 m sides with its apex ahead, the quadrotors start abreast
1.5 m behind the formation, and the episode lasts 35 s. ``paper_obstacle`` puts one cylinder of
0.3 m radius on each rear quadrotor's lane, at x = 4.5 m (y = +0.75) and x = 8 m (y = -0.75),
after the formation has formed: flown with PD only, those two quadrotors hit them (Fig. 9); the
apex passes 0.3 m clear of the first.
"""

from __future__ import annotations

from typing import Any

PAPER_OBSTACLES = ((4.5, 0.75, 0.3), (8.0, -0.75, 0.3))


def paper_open() -> dict[str, Any]:
    """Fig. 8: no obstacle."""
    return dict(
        num_agents=3,
        formation="triangle",
        formation_spacing=1.5,
        leader_path="line",
        leader_speed=0.5,
        obstacles=(),
        episode_seconds=35.0,
    )


def paper_obstacle() -> dict[str, Any]:
    """Figs. 9 and 10: the same flight with an obstacle on each rear quadrotor's lane."""
    return {**paper_open(), "obstacles": PAPER_OBSTACLES}
