"""Named reward terms, summed into the per-agent reward.

=============  ============================================================  ====================
term           value per agent and step                                      default weight
=============  ============================================================  ====================
formation      ``w exp(-e / formation_scale)``, ``e`` the slot error (m)      1.0, scale 1 m
collision      ``-w`` on the step an agent hits an obstacle or a quadrotor    10
crash          ``-w`` on the step it hits the ground, flips or leaves bounds  10
effort         ``-w mean(a^2)`` of the normalised action                      0.01
proximity      ``-w max(0, 1 - c / safety_margin)``, ``c`` the clearance (m)  0.2, margin 0.5 m
=============  ============================================================  ====================

The formation term is positive, so that staying in the air is always worth more than ending
the episode early. An agent that is no longer in the episode gets zero for every term.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from formation_env.config import RewardWeights

TERMS = ("formation", "collision", "crash", "effort", "proximity")


def reward_terms(
    w: RewardWeights,
    active: NDArray,
    slot_error: NDArray,
    collided: NDArray,
    crashed: NDArray,
    action: NDArray,
    clearance: NDArray,
) -> dict[str, NDArray[np.float64]]:
    """Each term (B, N). ``active``: agents that were in the episode during this step."""
    act = active.astype(np.float64)
    return {
        "formation": act * w.formation * np.exp(-slot_error / w.formation_scale),
        "collision": -w.collision * (collided & active),
        "crash": -w.crash * (crashed & active),
        "effort": -act * w.effort * np.mean(np.square(action), axis=-1),
        "proximity": -act * w.proximity * np.clip(1.0 - clearance / w.safety_margin, 0.0, 1.0),
    }


def total(terms: dict[str, NDArray]) -> NDArray[np.float64]:
    """The reward: the sum of the terms, in TERMS order (so the float sum is reproducible)."""
    return sum((terms[k] for k in TERMS[1:]), terms[TERMS[0]].copy())
