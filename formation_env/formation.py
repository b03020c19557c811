"""Virtual-leader paths and formation shapes (the paper's section on leader-follower control).

Follower ``i`` aims at ``T_i = L(t) + f_i``: the virtual leader's position on a predefined path
plus a fixed offset (earth frame, as in the paper). Paths are evaluated for arrays of times, so
a batch of environments, each at its own time, costs one call.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

FORMATIONS = ("triangle", "line", "column", "v", "diamond", "circle", "grid", "rings")
# How quadrotors are matched to slots at reset: "fixed", quadrotor i to slot i; "hungarian", the
# matching of least total squared distance from the start positions (assign_slots).
SLOT_ASSIGNMENTS = ("fixed", "hungarian")


@runtime_checkable
class LeaderPath(Protocol):
    """A virtual-leader path in the horizontal plane."""

    def position(self, t: ArrayLike) -> NDArray[np.float64]:
        """Leader position (..., 2) in m at times ``t`` (...) in s."""

    def velocity(self, t: ArrayLike) -> NDArray[np.float64]:
        """Leader velocity (..., 2) in m/s."""

    @property
    def duration(self) -> float:
        """Time (s) at which the leader reaches its destination (inf for a closed path)."""

    def sample(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position and velocity together, ``((..., 2), (..., 2))``."""


@dataclass(frozen=True)
class Polyline:
    """Constant-speed flight along straight segments through ``points``, stopping at the last.

    Two points make the paper's straight line; more make a waypoint path.
    """

    points: tuple[tuple[float, float], ...]
    speed: float = 0.5  # m/s
    # Derived in __post_init__: the points as an array, the arc length at each, the unit directions.
    _pts: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _cum: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _dir: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"Polyline needs at least two (x, y) points, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("Polyline points must be finite")
        if not (np.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"Polyline speed must be positive, got {self.speed!r}")
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(seg <= 0):
            raise ValueError("Polyline points must be distinct from their neighbours")
        object.__setattr__(self, "points", tuple(map(tuple, pts.tolist())))
        object.__setattr__(self, "_pts", pts)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))
        object.__setattr__(self, "_dir", np.diff(pts, axis=0) / seg[:, None])  # unit vectors

    @property
    def length(self) -> float:
        return float(self._cum[-1])

    @property
    def duration(self) -> float:
        return self.length / self.speed

    def _segment(self, t: ArrayLike):
        s = np.clip(np.asarray(t, dtype=np.float64) * self.speed, 0.0, self.length)
        k = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._cum) - 2)
        return s, k

    def sample(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        tt = np.asarray(t, dtype=np.float64)
        s, k = self._segment(tt)
        a, d = self._pts[k], self._dir[k]
        pos = a + (s - self._cum[k])[..., None] * d
        vel = np.where((tt * self.speed < self.length)[..., None], d * self.speed, 0.0)
        return pos, vel

    def position(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.sample(t)[0]

    def velocity(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.sample(t)[1]


@dataclass(frozen=True)
class Circle:
    """Constant-speed flight around a circle, counter-clockwise from ``start_angle``; never ends."""

    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 4.0  # m
    speed: float = 0.5  # m/s
    start_angle: float = -np.pi / 2  # rad

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"Circle radius must be positive, got {self.radius!r}")
        if not (np.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"Circle speed must be positive, got {self.speed!r}")
        object.__setattr__(self, "center", tuple(float(c) for c in self.center))

    @property
    def duration(self) -> float:
        return float("inf")

    def _angle(self, t):
        return self.start_angle + np.asarray(t, dtype=np.float64) * self.speed / self.radius

    def position(self, t: ArrayLike) -> NDArray[np.float64]:
        a = self._angle(t)
        return np.stack([self.center[0] + self.radius * np.cos(a), self.center[1] + self.radius * np.sin(a)], -1)

    def velocity(self, t: ArrayLike) -> NDArray[np.float64]:
        a = self._angle(t)
        return self.speed * np.stack([-np.sin(a), np.cos(a)], -1)

    def sample(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.position(t), self.velocity(t)


def make_path(spec: LeaderPath | str | Sequence[Sequence[float]], speed: float | None = None) -> LeaderPath:
    """A path from a LeaderPath, a preset name (``"line"``, ``"circle"``) or a list of waypoints."""
    if isinstance(spec, LeaderPath):
        return spec
    kw: dict[str, Any] = {} if speed is None else {"speed": speed}
    if isinstance(spec, str):
        presets: dict[str, Callable[[], LeaderPath]] = {
            "line": lambda: Polyline(((0.0, 0.0), (12.0, 0.0)), **kw),
            "circle": lambda: Circle(**kw),
            "zigzag": lambda: Polyline(((0.0, 0.0), (4.0, 2.0), (8.0, -2.0), (12.0, 0.0)), **kw),
        }
        if spec not in presets:
            raise ValueError(
                f"unknown leader_path {spec!r}; valid names: {sorted(presets)}, "
                "or a list of (x, y) waypoints, or a LeaderPath object"
            )
        return presets[spec]()
    return Polyline(tuple(map(tuple, np.asarray(spec, dtype=np.float64).tolist())), **kw)


def formation_offsets(shape: str | ArrayLike, n: int, spacing: float = 1.5) -> NDArray[np.float64]:
    """Slot offsets (n, 2) in m from the virtual leader, earth frame; the leader flies toward +x.

    ``shape`` is one of :data:`FORMATIONS` or an explicit (n, 2) array. Named shapes keep
    ``spacing`` (m) between neighbouring slots and are centred on the leader.
    """
    if not isinstance(shape, str):
        off = np.asarray(shape, dtype=np.float64)
        if off.shape != (n, 2) or not np.all(np.isfinite(off)):
            raise ValueError(f"formation offsets must be a finite ({n}, 2) array, got shape {off.shape}")
        return off.copy()
    if n < 1:
        raise ValueError(f"num_agents must be at least 1, got {n}")
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"formation spacing must be positive, got {spacing!r}")
    i = np.arange(n, dtype=np.float64)
    if shape == "triangle":
        # Rows of 1, 2, 3, ... behind an apex: the paper's triangle for n = 3.
        rows = np.floor((np.sqrt(8 * i + 1) - 1) / 2)
        col = i - rows * (rows + 1) / 2
        off = np.stack([-rows * spacing * np.sqrt(3) / 2, (col - rows / 2) * spacing], -1)
    elif shape == "line":  # abreast, across the direction of flight
        off = np.stack([np.zeros(n), (i - (n - 1) / 2) * spacing], -1)
    elif shape == "column":  # in file, along the direction of flight
        off = np.stack([-(i - (n - 1) / 2) * spacing, np.zeros(n)], -1)
    elif shape == "v":
        k = np.ceil(i / 2)
        side = np.where(i % 2 == 1, 1.0, -1.0)
        off = np.stack([-k * spacing * np.cos(np.pi / 6), side * k * spacing * np.sin(np.pi / 6)], -1)
    elif shape in ("diamond", "circle"):
        # A ring; for n = 4 the diamond (apex ahead). Neighbouring slots are `spacing` apart.
        r = spacing / (2 * np.sin(np.pi / n)) if n > 1 else 0.0
        a = 2 * np.pi * i / max(n, 1)
        off = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    elif shape == "grid":
        cols = int(np.ceil(np.sqrt(n)))
        off = np.stack([-(i // cols) * spacing, (i % cols) * spacing], -1)
    elif shape == "rings":
        off = _rings(n, spacing)
    else:
        raise ValueError(f"unknown formation {shape!r}; valid names: {list(FORMATIONS)}, or an (n, 2) array")
    return off - off.mean(axis=0)


def _rings(n: int, spacing: float) -> NDArray[np.float64]:
    """Concentric rings around a centre slot: ring ``k`` (radius ``k spacing``) holds
    ``floor(2 pi k)`` slots (6, 12, 18, 25, ...), so that neighbours on a ring are at least
    ``spacing`` apart (the chord of ``2 pi / floor(2 pi k)`` at radius ``k spacing`` is
    ``2 k spacing sin(pi / floor(2 pi k)) >= spacing``); the outermost ring, when not full,
    spreads its slots evenly. The first slot of every ring is straight ahead (+x)."""
    out = [np.zeros((1, 2))]
    left, k = n - 1, 1
    while left > 0:
        m = min(int(np.floor(2 * np.pi * k)), left)
        a = 2 * np.pi * np.arange(m) / m
        out.append(k * spacing * np.stack([np.cos(a), np.sin(a)], -1))
        left -= m
        k += 1
    return np.concatenate(out)[:n]


def start_block(shape: str, n: int, spacing: float, slots: NDArray[np.float64], gap: float) -> NDArray[np.float64]:
    """Start positions (n, 2) in the shape of formation ``shape`` (a name of :data:`FORMATIONS`),
    ``spacing`` m between neighbours, behind the formation's ``slots`` (n, 2) at the start:
    its front row ``gap`` m behind the rearmost slot, centred across the path on the slots'
    mean. Quadrotor ``i`` starts at the shape's position ``i``."""
    block = formation_offsets(shape, n, spacing)
    dx = slots[:, 0].min() - gap - block[:, 0].max()
    return block + np.array([dx, slots[:, 1].mean()])


def assign_slots(starts: ArrayLike, slots: ArrayLike, live: ArrayLike | None = None) -> NDArray[np.int64]:
    """The slot index (n,) of each quadrotor: the matching of ``starts`` (n, 2) to ``slots``
    (n, 2) of least total squared distance, by ``scipy.optimize.linear_sum_assignment`` (the
    Hungarian method's problem, solved exactly; Crouse, IEEE TAES 52(4), 2016).

    ``live`` (n,) bool, default all: only these quadrotors are matched, to any of the n slots
    (the slots of quadrotors lost in flight can be taken); the others get the slots left over,
    in increasing order, so the result is still a permutation.

    Squared distances, not plain ones: (1) the matching does not change when every slot moves by
    the same vector (the cross term ``-2 d . sum(s_i - g_sigma(i))`` is the same for every
    matching), so it is the same for the slots at the start or anywhere along the leader's path;
    (2) no swap of two slots lowers the total, so ``(s_i - s_j) . (g_i - g_j) >= 0`` for every
    pair, and on straight flights that start and end together (identical linear position loops
    shrink every error along its own line by the same factor), ``x_i - x_j = (1 - a)(s_i - s_j)
    + a (g_i - g_j)`` keeps ``|x_i - x_j| >= min(|s_i - s_j|, |g_i - g_j|) / sqrt(2)`` at every
    ``a`` in [0, 1]: no two paths meet when starts and slots are well apart (the argument of
    Turpin, Michael and Kumar, "CAPT: Concurrent assignment and planning of trajectories for
    multiple robots", IJRR 33(1), 2014). Plain distances give paths that do not cross in the
    plane, but not that separation in time, and depend on where along the path slots are taken.
    """
    from scipy.optimize import linear_sum_assignment  # the assignment is optional: import on use

    s = np.asarray(starts, dtype=np.float64)
    g = np.asarray(slots, dtype=np.float64)
    matched = np.ones(len(s), dtype=bool) if live is None else np.asarray(live, dtype=bool)
    who = np.flatnonzero(matched)
    cost = ((s[who, None, :] - g[None, :, :]) ** 2).sum(axis=-1)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(len(s), dtype=np.int64)
    out[who[rows]] = cols
    out[~matched] = np.setdiff1d(np.arange(len(g)), cols)  # sorted: the slots left over in order
    return out
