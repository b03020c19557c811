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
=========================  ====================================================  =====

Neighbours are the other live quadrotors whose centres lie within the sensing radius, nearest
first; obstacles are those whose surface lies within it, nearest surface first. Empty slots are
all zeros. Values are clipped to the bounds of the observation space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

OWN_DIM = 16
NEIGHBOR_DIM = 7
OBSTACLE_DIM = 4
SLOT_ERROR = slice(0, 3)
VELOCITY = slice(3, 6)
SLOT_VELOCITY = slice(6, 9)
ATTITUDE = slice(9, 12)
RATES = slice(12, 15)
ALTITUDE = 15


@dataclass(frozen=True)
class ObservationLayout:
    """Where each quantity sits in an agent's observation vector."""

    num_neighbors: int
    num_obstacles: int
    sensing_radius: float

    @property
    def dim(self) -> int:
        return OWN_DIM + NEIGHBOR_DIM * self.num_neighbors + OBSTACLE_DIM * self.num_obstacles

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
        """Finite low and high bounds of the observation space."""
        r = self.sensing_radius
        own = np.array([50.0] * 3 + [20.0] * 3 + [10.0] * 3 + [np.pi] * 3 + [50.0] * 3 + [20.0])
        nb = np.tile([r, r, r, 40.0, 40.0, 40.0, 1.0], self.num_neighbors)
        ob = np.tile([r + 20.0, r + 20.0, 20.0, 1.0], self.num_obstacles)
        high = np.concatenate([own, nb, ob]).astype(np.float32)
        low = -high
        low[OWN_DIM + NEIGHBOR_DIM - 1: self.neighbor_slice.stop: NEIGHBOR_DIM] = 0.0
        low[self.obstacle_slice.start + 2: self.obstacle_slice.stop: OBSTACLE_DIM] = 0.0
        low[self.obstacle_slice.start + 3: self.obstacle_slice.stop: OBSTACLE_DIM] = 0.0
        low[ALTITUDE] = -1.0
        return low, high


def _nearest(dist: NDArray, valid: NDArray, k: int) -> tuple[NDArray, NDArray]:
    """Indices (..., k) of the k smallest valid distances along the last axis, and their validity."""
    d = np.where(valid, dist, np.inf)
    idx = np.argsort(d, axis=-1, kind="stable")[..., :k]
    return idx, np.take_along_axis(valid, idx, axis=-1)


def observe(
    layout: ObservationLayout,
    state: NDArray,
    alive: NDArray,
    slot_pos: NDArray,
    slot_vel: NDArray,
    obstacles: NDArray,
    obstacle_mask: NDArray,
) -> NDArray[np.float32]:
    """Observations (B, N, D) float32.

    ``state`` (B, N, 12); ``alive`` (B, N); ``slot_pos``, ``slot_vel`` (B, N, 3); ``obstacles``
    (B, M, 3) with ``obstacle_mask`` (B, M). Every agent gets an observation; dead agents are
    neither observed as neighbours nor observers of anything in particular.
    """
    b, n, _ = state.shape
    p = state[..., 0:3]
    v = state[..., 3:6]
    parts = [slot_pos - p, v, slot_vel, state[..., 6:9], state[..., 9:12], state[..., 2:3]]
    r = layout.sensing_radius
    if layout.num_neighbors:
        rel = p[:, None, :, :] - p[:, :, None, :]  # [b, i, j] = p_j - p_i
        dist = np.linalg.norm(rel, axis=-1)
        valid = alive[:, None, :] & ~np.eye(n, dtype=bool)[None] & (dist <= r)
        idx, ok = _nearest(dist, valid, layout.num_neighbors)
        relv = v[:, None, :, :] - v[:, :, None, :]
        nb_p = np.take_along_axis(rel, idx[..., None], axis=2)
        nb_v = np.take_along_axis(relv, idx[..., None], axis=2)
        nb = np.concatenate([nb_p, nb_v, np.ones(nb_p.shape[:-1] + (1,))], axis=-1) * ok[..., None]
        parts.append(nb.reshape(b, n, -1))
    if layout.num_obstacles:
        m = obstacles.shape[1]
        k = layout.num_obstacles
        if m:
            rel = obstacles[:, None, :, :2] - p[:, :, None, :2]  # (B, N, M, 2)
            surface = np.linalg.norm(rel, axis=-1) - obstacles[:, None, :, 2]
            valid = obstacle_mask[:, None, :] & (surface <= r)
            idx, ok = _nearest(surface, valid, min(k, m))
            o_rel = np.take_along_axis(rel, idx[..., None], axis=2)
            o_r = np.take_along_axis(np.broadcast_to(obstacles[:, None, :, 2], surface.shape), idx, axis=2)
            ob = np.concatenate([o_rel, o_r[..., None], np.ones(o_r.shape + (1,))], axis=-1) * ok[..., None]
            if m < k:
                ob = np.concatenate([ob, np.zeros((b, n, k - m, OBSTACLE_DIM))], axis=2)
        else:
            ob = np.zeros((b, n, k, OBSTACLE_DIM))
        parts.append(ob.reshape(b, n, -1))
    out = np.concatenate(parts, axis=-1)
    low, high = layout.bounds()
    return np.clip(out, low, high).astype(np.float32)
