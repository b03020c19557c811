"""The benchmark suite beyond the paper: obstacle fields, a narrow gap, APF's local minima,
other paths and formation shapes, 3 and 6 agents.

Procedural layouts are drawn at every reset from the environment's own generator, so a seed
fixes the layout: training uses seeds below :data:`EVAL_SEED_BASE`, evaluation seeds from it up.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property
from typing import Any

import numpy as np

from formation_env.config import FormationConfig
from formation_env.kernels.layouts import fields, place_cylinders
from formation_env.scenarios.paper import PAPER_OBSTACLES

# Evaluation episodes use seeds EVAL_SEED_BASE, EVAL_SEED_BASE + 1, ...; training seeds lie below,
# and model selection during training uses seeds from VALIDATION_SEED_BASE (below EVAL_SEED_BASE).
EVAL_SEED_BASE = 10_000
VALIDATION_SEED_BASE = 5_000


def _row(x0: float, y0: float, x1: float, y1: float, radius: float, spacing: float) -> tuple:
    """Cylinders of ``radius`` every ``spacing`` m from (x0, y0) to (x1, y1): a wall when spacing < 2 radius."""
    length = float(np.hypot(x1 - x0, y1 - y0))
    k = max(int(np.ceil(length / spacing)), 1)
    t = np.linspace(0.0, 1.0, k + 1)
    return tuple((float(x0 + s * (x1 - x0)), float(y0 + s * (y1 - y0)), float(radius)) for s in t)


# A wall across the path, 5 m long: the straight line to every slot runs into it (APF's local minimum).
WALL = _row(6.0, -2.5, 6.0, 2.5, 0.3, 0.45)
# A U open toward the formation, 3 m wide and 2 m deep: the formation flies into the cup.
U_TRAP = (
    _row(5.0, -1.5, 7.0, -1.5, 0.3, 0.45)[:-1]
    + _row(7.0, -1.5, 7.0, 1.5, 0.3, 0.45)
    + _row(7.0, 1.5, 5.0, 1.5, 0.3, 0.45)[1:]
)
# Two walls leaving a 1.3 m gap (surface to surface) on the path: the triangle must squeeze through.
NARROW_GAP = _row(6.0, 0.95, 6.0, 4.5, 0.3, 0.45) + _row(6.0, -0.95, 6.0, -4.5, 0.3, 0.45)


@dataclass(frozen=True)
class ObstacleField:
    """Random cylinders in a rectangle, drawn per reset: ``count`` and ``radius`` ranges (uniform),
    at least ``gap`` m between surfaces, none within ``keep_clear`` m of the ``clear_points``
    (start positions, the destination slots)."""

    region: tuple[float, float, float, float] = (2.5, 9.5, -3.0, 3.0)  # x0, x1, y0, y1 (m)
    count: tuple[int, int] = (4, 8)
    radius: tuple[float, float] = (0.2, 0.45)
    gap: float = 0.6
    keep_clear: float = 1.0
    clear_points: tuple = ()
    tries: int = 200

    @property
    def max_count(self) -> int:
        return int(self.count[1])

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        """Candidates ``(x, y, r)`` drawn one after another, each kept if clear of the points and
        of every cylinder kept before it, until ``n`` are kept or ``tries`` drawn.

        Bit for bit the numbers, their order and the layout of the plain loop (draw a candidate,
        test it, keep it or not; tests/scenarios/test_layout_streams.py has it): the candidates
        come in batches of as many as are still missing (each keeps at most one, so the plain
        loop draws every one of them too), and the compiled test of each batch
        (:func:`formation_env.kernels.layouts.place_cylinders`) decides as ``np.hypot(dx, dy) <
        limit`` there, for the clear points and cylinders within reach only."""
        n = int(rng.integers(self.count[0], self.count[1] + 1))
        low, high, px, py, reach, apart = self._constants
        keep, gap, tries = float(self.keep_clear), float(self.gap), int(self.tries)
        out = np.empty((n, 3))  # in the order kept
        kx, ky, kr = np.empty(n), np.empty(n), np.empty(n)  # the same, ascending in x
        kept = drawn = 0
        while kept < n and drawn < tries:
            k = min(n - kept, tries - drawn)
            c = _uniform(rng, low[: 3 * k], high[: 3 * k]).reshape(k, 3)  # x, y, r of each in turn
            drawn += k
            kept = place_cylinders(c, px, py, reach, keep, gap, apart, out, kx, ky, kr, kept)
        return out[:kept]

    def draw_many(self, generators: np.ndarray, envs: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """:meth:`__call__` for environments ``envs`` at once, in compiled code, each from its own
        generator (``generators``, the table of :mod:`formation_env.kernels.draws`): the same
        layouts to the bit. Returns the fields (len(envs), max_count, 3, zeros past each field's
        count) and the counts; None where this numpy's uniform draws are not the affine map that
        the compiled draws reproduce (:func:`_uniform_is_affine`): then draw them one by one."""
        if not _uniform_is_affine() or not 0 <= self.count[1] - self.count[0] < 2**32 - 1:
            return None
        low, high, px, py, reach, apart = self._constants
        m = self.max_count
        out, counts = np.zeros((len(envs), m, 3)), np.zeros(len(envs), dtype=np.int64)
        keep, gap, tries = float(self.keep_clear), float(self.gap), int(self.tries)
        fields(  # one candidate's bounds (x, y, r): the tiled bounds' first three, as __call__'s high - low
            generators, np.ascontiguousarray(envs, dtype=np.int64), int(self.count[0]),
            int(self.count[1] - self.count[0]), low[:3], high[:3] - low[:3], tries, px, py, reach, keep, gap, apart,
            np.empty((m, 3)), np.empty(m), np.empty(m), np.empty(m), out, counts,
        )  # fmt: skip
        return out, counts

    @cached_property
    def _constants(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]:
        """Lows and highs of the draws (x, y, r repeated for ``tries`` candidates), the clear
        points' x and y in order of x, the reach in x beyond which none can be in the way, and the
        distance in x beyond which no two cylinders can touch."""
        x0, x1, y0, y1 = (float(v) for v in self.region)
        r0, r1 = (float(v) for v in self.radius)
        t = max(int(self.tries), 0)
        low = np.tile(np.array([x0, y0, r0]), t)
        high = np.tile(np.array([x1, y1, r1]), t)
        pts = np.asarray(self.clear_points, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.argsort(pts[:, 0], kind="stable")]
        reach = (abs(r0) + abs(r1) + abs(float(self.keep_clear))) * (1.0 + 1e-6) + 1e-9
        apart = (abs(r0) + abs(r1) + abs(float(self.gap))) * (1.0 + 1e-6) + 1e-9 if t else 0.0
        return low, high, np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), reach, apart


def _uniform(rng: np.random.Generator, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``rng.uniform(low, high)`` for arrays, the same numbers (``low + (high - low) * u`` of one
    ``rng.random()`` each, in order) without its checks of the bounds, where this numpy computes
    its uniform draws that way (without a fused multiply-add: :func:`_uniform_is_affine`)."""
    if _uniform_is_affine():
        return low + (high - low) * rng.random(len(low))
    return rng.uniform(low, high)


@cache
def _uniform_is_affine() -> bool:
    """Whether ``Generator.uniform(low, high)`` is ``low + (high - low) * Generator.random()``
    to the bit, on 4096 draws of assorted bounds (a multiply-add fused in numpy's C code would
    round once instead of twice, and differ in a good part of them)."""
    g = np.random.default_rng(20261217)
    low = g.uniform(-50.0, 50.0, 4096)
    high = low + g.uniform(0.0, 20.0, 4096)
    a = np.random.default_rng(1).uniform(low, high)
    b = low + (high - low) * np.random.default_rng(1).random(4096)
    return bool(np.array_equal(a, b))


def _clear_points(n: int, formation: str, spacing: float) -> tuple:
    """Start positions and destination slots of a straight-line flight from (0, 0) to (12, 0)."""
    cfg = FormationConfig(num_agents=n, formation=formation, formation_spacing=spacing)
    dest = cfg.path.position(cfg.path.duration) + cfg.offsets()[:, :2]
    return tuple(map(tuple, np.concatenate([cfg.start_positions()[:, :2], dest]).tolist()))


def _field(n=3, formation="triangle", spacing=1.5, **kw) -> ObstacleField:
    return ObstacleField(clear_points=_clear_points(n, formation, spacing), **kw)


def _base(**kw: Any) -> dict[str, Any]:
    base = dict(
        num_agents=3,
        formation="triangle",
        formation_spacing=1.5,
        leader_path="line",
        leader_speed=0.5,
        episode_seconds=35.0,
    )
    base.update(kw)
    return base


def forest() -> dict[str, Any]:
    """4-8 cylinders of 0.2-0.45 m radius across the path, a new layout every episode."""
    f = _field()
    return _base(obstacles=f, max_obstacles=f.max_count)


def forest_dense() -> dict[str, Any]:
    """8-14 cylinders, 0.45 m apart at least: gaps the triangle cannot keep its shape through."""
    f = _field(count=(8, 14), gap=0.45)
    return _base(obstacles=f, max_obstacles=f.max_count)


def forest_6() -> dict[str, Any]:
    """Six quadrotors in a triangle of three rows through a field of 4-8 cylinders."""
    f = _field(n=6, formation="triangle", spacing=1.2, region=(3.0, 9.5, -3.5, 3.5))
    return _base(num_agents=6, formation="triangle", formation_spacing=1.2, obstacles=f, max_obstacles=f.max_count)


def wall() -> dict[str, Any]:
    """A 5 m wall across the path at x = 6 m: a local minimum of the potential field."""
    return _base(obstacles=WALL)


def u_trap() -> dict[str, Any]:
    """A U of cylinders open toward the formation: the classic trap of potential fields."""
    return _base(obstacles=U_TRAP)


def narrow_gap() -> dict[str, Any]:
    """Two walls leaving a 1.3 m gap on the path."""
    return _base(obstacles=NARROW_GAP)


def v_forest() -> dict[str, Any]:
    """Five quadrotors in a V along the waypoint zigzag, through a field of 3-6 cylinders."""
    f = ObstacleField(
        region=(2.0, 10.0, -2.5, 2.5), count=(3, 6), clear_points=_clear_points(5, "v", 1.2) + ((4.0, 2.0), (8.0, -2.0))
    )
    return _base(
        num_agents=5,
        formation="v",
        formation_spacing=1.2,
        leader_path="zigzag",
        obstacles=f,
        max_obstacles=f.max_count,
        episode_seconds=45.0,
    )


@dataclass(frozen=True)
class TrapField:
    """APF's local minima with a new geometry every reset, for training: a wall across the path
    (``kind="wall"``) or a U open toward the formation (``kind="u"``), of cylinders of 0.3 m
    radius every 0.45 m (no gap to pass). Uniform ranges: ``x`` of the wall or of the U's back,
    ``y`` of its centre, ``width`` (wall length, or the U's width between arm centres) and
    ``depth`` (the U's arms)."""

    kind: str = "u"
    x: tuple[float, float] = (5.5, 7.5)
    y: tuple[float, float] = (-1.5, 1.5)
    width: tuple[float, float] = (2.0, 4.0)
    depth: tuple[float, float] = (1.0, 2.5)

    def __post_init__(self) -> None:
        if self.kind not in ("wall", "u"):
            raise ValueError(f"TrapField.kind must be 'wall' or 'u', got {self.kind!r}")

    @property
    def max_count(self) -> int:
        arms = 2 * int(np.ceil(self.depth[1] / 0.45)) if self.kind == "u" else 0
        return int(np.ceil(self.width[1] / 0.45)) + 1 + arms

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        x, y = rng.uniform(*self.x), rng.uniform(*self.y)
        half = 0.5 * rng.uniform(*self.width)
        back = _row(x, y - half, x, y + half, 0.3, 0.45)
        if self.kind == "wall":
            return np.array(back)
        depth = rng.uniform(*self.depth)
        arm0 = _row(x - depth, y - half, x, y - half, 0.3, 0.45)[:-1]
        arm1 = _row(x, y + half, x - depth, y + half, 0.3, 0.45)[1:]
        return np.array(arm0 + back + arm1)  # in order along the U


@dataclass(frozen=True)
class Mixture:
    """One of several layouts per reset, for training across the suite: ``layouts`` holds static
    obstacle tuples or generators (ObstacleField, TrapField); ``weights`` (relative, one per
    layout) or ``None`` for equally likely."""

    layouts: tuple
    weights: tuple | None = None

    def __post_init__(self) -> None:
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=np.float64)
            if w.shape != (len(self.layouts),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
                raise ValueError(
                    f"Mixture.weights must be {len(self.layouts)} non-negative finite numbers, "
                    f"not all zero; got {self.weights!r}"
                )

    @property
    def max_count(self) -> int:
        return max(lay.max_count if callable(lay) else len(lay) for lay in self.layouts)

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        p, static = self._constants
        if p is None:
            k = int(rng.integers(len(self.layouts)))
        else:
            k = int(rng.choice(len(self.layouts), p=p))
        pick = self.layouts[k]
        return pick(rng) if callable(pick) else static[k].copy()

    @cached_property
    def _constants(self) -> tuple[np.ndarray | None, dict[int, np.ndarray]]:
        """The probabilities of the layouts (``None``: equally likely) and the static ones as (M, 3) arrays, by index."""
        p = None
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=np.float64)
            p = w / w.sum()
        static = {
            k: np.asarray(lay, dtype=np.float64).reshape(-1, 3)
            for k, lay in enumerate(self.layouts)
            if not callable(lay)
        }
        return p, static


def train_mix() -> dict[str, Any]:
    """For training: each episode one of the paper's layout, a forest, a dense forest, the wall,
    the U or the narrow gap (three quadrotors, the paper's flight)."""
    m = Mixture((PAPER_OBSTACLES, _field(), _field(count=(8, 14), gap=0.45), WALL, U_TRAP, NARROW_GAP))
    return _base(obstacles=m, max_obstacles=m.max_count)


def train_traps() -> dict[str, Any]:
    """For training: ``train_mix``'s layouts plus walls and U's of random size and place (a
    curriculum of local minima by variety: shallow or offset traps are easier to leave)."""
    return _base(obstacles=(m := _traps_mixture()), max_obstacles=m.max_count)


def train_woods() -> dict[str, Any]:
    """For training: ``train_traps``'s layouts with the two forests drawn twice as often (four
    episodes in ten in a forest instead of two in eight)."""
    return _base(obstacles=(m := _traps_mixture(weights=(1, 2, 2, 1, 1, 1, 1, 1))), max_obstacles=m.max_count)


def _traps_mixture(weights: tuple | None = None) -> Mixture:
    return Mixture(
        (
            PAPER_OBSTACLES,
            _field(),
            _field(count=(8, 14), gap=0.45),
            WALL,
            U_TRAP,
            NARROW_GAP,
            TrapField("wall", width=(3.0, 6.0)),
            TrapField("u"),
        ),
        weights,
    )
