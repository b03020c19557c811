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

import dataclasses
from dataclasses import dataclass

import numpy as np

from formation_env import validation as V

TERMS = ("formation", "collision", "crash", "effort", "proximity")
NUM_TERMS = len(TERMS)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the named reward terms (the table above)."""

    formation: float = 1.0  # per step, times exp(-slot error / formation_scale)
    formation_scale: float = 1.0  # m
    collision: float = 10.0  # once, on hitting an obstacle or another quadrotor
    crash: float = 10.0  # once, on hitting the ground, flipping, or leaving the bounds
    effort: float = 0.01  # per step, times the mean squared normalised action
    proximity: float = 0.2  # per step, times max(0, 1 - clearance / safety_margin)
    safety_margin: float = 0.5  # m

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # scales are lengths (> 0), the rest weights (>= 0)
            check = V.positive if f.name in ("formation_scale", "safety_margin") else V.non_negative
            object.__setattr__(self, f.name, check(f"RewardWeights.{f.name}", getattr(self, f.name)))


def weights_array(w: RewardWeights) -> np.ndarray:
    """``[formation, formation_scale, collision, crash, effort, proximity, safety_margin]``."""
    return np.array([w.formation, w.formation_scale, w.collision, w.crash, w.effort, w.proximity, w.safety_margin])


def reward_terms(active, slot_error, collided, crashed, action_sq, clearance, w):
    """The terms of TERMS, elementwise (numpy arrays or, compiled, scalars); their sum, in TERMS
    order, is the reward. ``active``: the agent flew during this step; ``action_sq``: the mean
    squared normalised action; ``w``: :func:`weights_array`."""
    act = 1.0 * active
    formation = act * w[0] * np.exp(-slot_error / w[1])
    collision = -w[2] * (act * collided)
    crash = -w[3] * (act * crashed)
    effort = -act * w[4] * action_sq
    proximity = -act * w[5] * np.minimum(np.maximum(1.0 - clearance / w[6], 0.0), 1.0)
    return formation, collision, crash, effort, proximity
