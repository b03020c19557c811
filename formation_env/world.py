"""The world: obstacles and bounds.

Obstacles are vertical cylinders ``(x, y, radius)`` from the ground up, stored per environment
as ``(B, M, 3)`` with a validity mask ``(B, M)`` so that environments of a batch may hold
different layouts. A quadrotor is a sphere of radius ``quad_radius`` for every test. The tests
themselves (obstacle clearance at every physics step, quadrotor contact, ground, flips, bounds)
run inside the compiled step, :func:`formation_env.kernels.advance` and
:func:`formation_env.kernels.assess`, and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.validation import MAX_MAGNITUDE, pair


@dataclass(frozen=True)
class Bounds:
    """The flight volume (m). Leaving it ends the episode for that agent; ``z_min`` is the ground."""

    x: tuple[float, float] = (-5.0, 17.0)
    y: tuple[float, float] = (-6.0, 6.0)
    z: tuple[float, float] = (0.0, 4.0)

    def __post_init__(self) -> None:
        for name in ("x", "y", "z"):
            lo_hi = pair(
                f"Bounds.{name}",
                getattr(self, name),
                -MAX_MAGNITUDE,
                ordered=True,
                what="a finite (low, high) pair with low < high",
            )
            object.__setattr__(self, name, lo_hi)

    def as_array(self) -> NDArray[np.float64]:
        """``[[x_lo, x_hi], [y_lo, y_hi], [z_lo, z_hi]]``."""
        return np.array([self.x, self.y, self.z], dtype=np.float64)

    def contains(self, p: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether points (..., 3) lie inside, at least ``margin`` m from every face."""
        q = np.asarray(p, dtype=np.float64)
        b = self.as_array()
        return np.all((q >= b[:, 0] + margin) & (q <= b[:, 1] - margin), axis=-1)
