"""Per-agent observation vectors from the batched state, and their layout.

The layout (earth frame, relative to the observing quadrotor), with ``K`` neighbour slots and
``M`` obstacle slots:

=========================  ====================================================  =====
index                      quantity                                              unit
=========================  ====================================================  =====
0-2                        slot error ``T_i - p_i`` (target minus position)      m
3-5                        own velocity                                          m/s
6-8                        slot velocity (the virtual leader's)                  m/s
9-11                       attitude ``phi, theta, psi``                          rad
12-14                      attitude rates                                        rad/s
15                         altitude ``z``                                        m
16 + 7k .. 16 + 7k + 2     neighbour ``k``: position relative to own             m
16 + 7k + 3 .. + 5         neighbour ``k``: velocity relative to own             m/s
16 + 7k + 6                neighbour ``k`` present (1) or empty slot (0)         -
16 + 7K + 4j .. + 1        obstacle ``j``: centre relative to own (x, y)         m
16 + 7K + 4j + 2           obstacle ``j``: radius                                m
16 + 7K + 4j + 3           obstacle ``j`` present (1) or empty slot (0)          -
G .. G + 2                 ``apf_residual`` only: the setpoint that the action   m
                           corrects (``residual_base``), relative to own position
G + 3                      ``apf_residual`` only: the correction acts (1: the    -
                           APF search runs, a repulsor is near; with
                           ``residual_gate="diverted"``, and the search's
                           setpoint is not the slot target) or not (0)
R .. R + 3                 ``rotor_speed`` and ``thrust_torque`` on a rotor-     -
                           level airframe only: the four rotor speeds, each
                           scaled to [-1, 1] over ``[speed_min, speed_max]``
=========================  ====================================================  =====

with ``G = 16 + 7K + 4M`` and ``R`` = G, or G + 4 after the guidance entries. The rotor speeds are
what an action below the PD cascade needs to lead the motors' lag (the ESCs' speed telemetry);
the core appends them from the rotor state, as exact as the attitude rates' truth is. The two guidance entries let a residual policy see what it corrects;
they are appended by :class:`formation_env.core.FormationCore`, from this observation's other
entries through :func:`formation_env.guidance.apf_setpoint`.

Neighbours are the other live quadrotors whose centres lie within the sensing radius, nearest
first; obstacles are those whose surface lies within it, nearest surface first. Empty slots are
all zeros. Values are clipped to the bounds of the observation space. Neighbours are the agents
that flew during the step just taken (one that crashed in it is seen where it crashed, once).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

OWN_DIM = 16
NEIGHBOR_DIM = 7
OBSTACLE_DIM = 4
GUIDANCE_DIM = 4
ROTOR_SPEEDS_DIM = 4
GUIDANCE_BOUND = 60.0  # m: |slot error| <= 50 plus the lead (< 1 s) times |slot velocity| <= 10
SLOT_ERROR = slice(0, 3)
VELOCITY = slice(3, 6)
SLOT_VELOCITY = slice(6, 9)
ATTITUDE = slice(9, 12)
RATES = slice(12, 15)
ALTITUDE = 15
# The entries of one neighbour slot (NEIGHBOR_DIM) and of one obstacle slot (OBSTACLE_DIM), from
# the slot's first entry.
NEIGHBOR_POSITION = 0  # relative position x, y, z (m): 3 entries
NEIGHBOR_VELOCITY = 3  # relative velocity (m/s): 3 entries
NEIGHBOR_PRESENT = 6  # 1 for a sensed neighbour, 0 for an empty slot
OBSTACLE_CENTRE = 0  # relative centre x, y (m): 2 entries
OBSTACLE_RADIUS = 2  # m
OBSTACLE_PRESENT = 3  # 1 for a sensed obstacle, 0 for an empty slot


@dataclass(frozen=True)
class ObservationLayout:
    """Where each quantity sits in an agent's observation vector."""

    num_neighbors: int
    num_obstacles: int
    sensing_radius: float
    guidance: bool = False  # the apf_residual entries after the obstacles
    rotor_speeds: bool = False  # the four scaled rotor speeds at the end

    @property
    def dim(self) -> int:
        return self.rotor_slice.stop

    @property
    def rotor_slice(self) -> slice:
        """The four rotor speeds, each scaled to [-1, 1]; empty without ``rotor_speeds``."""
        start = self.guidance_slice.stop
        return slice(start, start + ROTOR_SPEEDS_DIM * self.rotor_speeds)

    @property
    def guidance_slice(self) -> slice:
        """The APF setpoint (3) and its flag (1); empty without ``guidance``."""
        start = self.obstacle_slice.stop
        return slice(start, start + GUIDANCE_DIM * self.guidance)

    @property
    def neighbor_slice(self) -> slice:
        return slice(OWN_DIM, OWN_DIM + NEIGHBOR_DIM * self.num_neighbors)

    @property
    def obstacle_slice(self) -> slice:
        start = OWN_DIM + NEIGHBOR_DIM * self.num_neighbors
        return slice(start, start + OBSTACLE_DIM * self.num_obstacles)

    def neighbors(self, obs: NDArray) -> NDArray:
        """(..., K, 7): relative position (3), relative velocity (3), present (1)."""
        return obs[..., self.neighbor_slice].reshape(obs.shape[:-1] + (self.num_neighbors, NEIGHBOR_DIM))

    def obstacles(self, obs: NDArray) -> NDArray:
        """(..., M, 4): relative centre (2), radius (1), present (1)."""
        return obs[..., self.obstacle_slice].reshape(obs.shape[:-1] + (self.num_obstacles, OBSTACLE_DIM))

    def bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Finite low and high bounds of the observation space (copies)."""
        low, high = self.limits
        return low.copy(), high.copy()

    @functools.cached_property
    def limits(self) -> NDArray[np.float32]:
        """Low and high (2, D), read-only."""
        r = self.sensing_radius
        own = np.array([50.0] * 3 + [20.0] * 3 + [10.0] * 3 + [np.pi] * 3 + [50.0] * 3 + [20.0])
        nb = np.tile([r, r, r, 40.0, 40.0, 40.0, 1.0], self.num_neighbors)
        ob = np.tile([r + 20.0, r + 20.0, 20.0, 1.0], self.num_obstacles)
        guide = [GUIDANCE_BOUND] * 3 + [1.0] if self.guidance else []
        rotors = [1.0] * ROTOR_SPEEDS_DIM if self.rotor_speeds else []
        high = np.concatenate([own, nb, ob, guide, rotors]).astype(np.float32)
        low = -high
        if self.guidance:
            low[self.guidance_slice.stop - 1] = 0.0
        low[OWN_DIM + NEIGHBOR_PRESENT : self.neighbor_slice.stop : NEIGHBOR_DIM] = 0.0
        low[self.obstacle_slice.start + OBSTACLE_RADIUS : self.obstacle_slice.stop : OBSTACLE_DIM] = 0.0
        low[self.obstacle_slice.start + OBSTACLE_PRESENT : self.obstacle_slice.stop : OBSTACLE_DIM] = 0.0
        low[ALTITUDE] = -1.0
        out = np.stack([low, high])
        out.flags.writeable = False
        return out
