"""Obstacles, bounds, distances and collision tests, batch-first.

Obstacles are vertical cylinders ``(x, y, radius)`` from the ground up, stored per environment
as ``(B, M, 3)`` with a validity mask ``(B, M)`` so that environments of a batch may hold
different layouts. A quadrotor is a sphere of radius ``quad_radius`` for every test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Bounds:
    """The flight volume (m). Leaving it ends the episode for that agent; ``z_min`` is the ground."""

    x: tuple[float, float] = (-5.0, 17.0)
    y: tuple[float, float] = (-6.0, 6.0)
    z: tuple[float, float] = (0.0, 4.0)

    def __post_init__(self) -> None:
        for name in ("x", "y", "z"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ValueError(f"Bounds.{name} must be a finite (low, high) pair with low < high, got {(lo, hi)}")
            object.__setattr__(self, name, (lo, hi))

    def as_array(self) -> NDArray[np.float64]:
        """``[[x_lo, x_hi], [y_lo, y_hi], [z_lo, z_hi]]``."""
        return np.array([self.x, self.y, self.z], dtype=np.float64)

    def contains(self, p: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether points (..., 3) lie inside, at least ``margin`` m from every face."""
        q = np.asarray(p, dtype=np.float64)
        b = self.as_array()
        return np.all((q >= b[:, 0] + margin) & (q <= b[:, 1] - margin), axis=-1)


def obstacle_clearance(
    xy: ArrayLike, obstacles: ArrayLike, mask: ArrayLike, quad_radius: float
) -> NDArray[np.float64]:
    """Horizontal surface clearance (B, N, M) in m between quadrotors and cylinders.

    ``xy`` (B, N, 2); ``obstacles`` (B, M, 3); ``mask`` (B, M). Negative means overlap; masked
    obstacles are at +inf.
    """
    p = np.asarray(xy, dtype=np.float64)
    o = np.asarray(obstacles, dtype=np.float64)
    d = np.linalg.norm(p[:, :, None, :] - o[:, None, :, :2], axis=-1) - o[:, None, :, 2] - quad_radius
    return np.where(np.asarray(mask)[:, None, :], d, np.inf)


def pairwise_distance(p: ArrayLike, alive: ArrayLike) -> NDArray[np.float64]:
    """Centre distances (B, N, N) between live agents; +inf on the diagonal and for dead agents."""
    q = np.asarray(p, dtype=np.float64)
    a = np.asarray(alive, dtype=bool)
    d = np.linalg.norm(q[:, :, None, :] - q[:, None, :, :], axis=-1)
    valid = a[:, :, None] & a[:, None, :] & ~np.eye(q.shape[1], dtype=bool)
    return np.where(valid, d, np.inf)


def crashed(state: ArrayLike, ground_z: float) -> NDArray[np.bool_]:
    """Hit the ground, or flipped past 90 degrees of roll or pitch. ``state`` (..., 12)."""
    s = np.asarray(state)
    return (s[..., 2] <= ground_z) | (np.abs(s[..., 6]) >= np.pi / 2) | (np.abs(s[..., 7]) >= np.pi / 2)
