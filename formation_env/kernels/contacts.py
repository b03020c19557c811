"""Contacts and crashes: the end flags of one agent after its step."""

from __future__ import annotations

import numpy as np

from formation_env.dynamics import PHI, THETA, X, Y, Z
from formation_env.kernels.compiling import inline
from formation_env.kernels.records import FLAG_AGENT, FLAG_CRASH, FLAG_OBSTACLE, FLAG_OUT_OF_BOUNDS


@inline
def end_flags(state, i, min_clearance, min_z, closest, contact, bounds):
    """The end-flag bits of agent ``i``: it hit an obstacle (its least surface clearance over the
    substeps ``min_clearance`` < 0), touched a quadrotor (the nearest one's centre ``closest``
    within ``contact``), crashed (at or below the ground at the end or at a substep's end
    ``min_z``, or tilted a right angle), or, not having crashed, left ``bounds`` (3, 2)."""
    f = 0
    if min_clearance < 0.0:
        f |= FLAG_OBSTACLE
    if closest < contact:
        f |= FLAG_AGENT
    px, py, pz = state[i, X], state[i, Y], state[i, Z]
    ground = bounds[2, 0]
    if pz <= ground or min_z <= ground or abs(state[i, PHI]) >= np.pi / 2 or abs(state[i, THETA]) >= np.pi / 2:
        f |= FLAG_CRASH
    elif not (
        bounds[0, 0] <= px <= bounds[0, 1] and bounds[1, 0] <= py <= bounds[1, 1] and bounds[2, 0] <= pz <= bounds[2, 1]
    ):
        f |= FLAG_OUT_OF_BOUNDS
    return f
