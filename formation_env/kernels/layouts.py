"""The inner loop of the obstacle fields' generator, compiled: candidates tested in turn against
the points to keep clear and the cylinders kept before them.

:class:`formation_env.scenarios.suite.ObstacleField` draws the candidates (its generator's
stream, in Python) and calls :func:`place_cylinders` on each batch. Every test decides as
``np.hypot(dx, dy) < limit`` in the plain loop the generator replaced: numba's ``math.hypot``
is the C library's ``hypot``, which numpy's ``hypot`` calls too, so the layouts are the same to
the bit (``tests/scenarios/test_layout_streams.py`` compares them with that loop).

:func:`layout_clear` is the check of every generated layout at a reset
(:func:`formation_env.validation.check_layout`'s checks in one compiled pass).
"""

from __future__ import annotations

import math

import numpy as np

from formation_env.kernels.compiling import inline, kernel
from formation_env.kernels.draws import bounded, next_double


@inline
def _first_above(a, m, v, strict):
    """The first index ``i < m`` of the ascending ``a[:m]`` with ``a[i] > v`` (``strict``) or
    ``a[i] >= v``; ``m`` if none: ``bisect_right`` and ``bisect_left``."""
    lo, hi = 0, m
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] > v or (not strict and a[mid] == v):
            hi = mid
        else:
            lo = mid + 1
    return lo


def _place_cylinders(cands, px, py, reach, keep, gap, apart, out, kx, ky, kr, count):
    """Test the candidates ``cands`` (k, 3: x, y, r) in turn and keep each that is clear: farther
    than ``r + keep`` from every point ``(px, py)`` (ascending in x) and than ``r + r' + gap``
    from every cylinder kept before it. Kept ones go to ``out[count:]`` in the order kept and,
    ascending in x, into ``kx, ky, kr`` (``count`` entries filled before).
    Only the points within ``reach`` in x and the cylinders within ``apart + r`` are tested (the
    others lie farther than the limit by a margin far above any rounding). Returns the count."""
    m = count
    npts = px.shape[0]
    for j in range(cands.shape[0]):
        x, y, r = cands[j, 0], cands[j, 1], cands[j, 2]
        w = reach + 1e-9 * abs(x)
        clear = True
        for i in range(_first_above(px, npts, x - w, False), _first_above(px, npts, x + w, True)):
            if math.hypot(px[i] - x, py[i] - y) < r + keep:
                clear = False
                break
        if not clear:
            continue
        w = apart + abs(r) + 1e-9 * abs(x)
        for i in range(_first_above(kx, m, x - w, False), _first_above(kx, m, x + w, True)):
            if math.hypot(kx[i] - x, ky[i] - y) < r + kr[i] + gap:
                clear = False
                break
        if not clear:
            continue
        out[m, 0], out[m, 1], out[m, 2] = x, y, r
        at = _first_above(kx, m, x, True)
        for i in range(m, at, -1):
            kx[i], ky[i], kr[i] = kx[i - 1], ky[i - 1], kr[i - 1]
        kx[at], ky[at], kr[at] = x, y, r
        m += 1
    return m


place_cylinders = kernel(_place_cylinders)
_place_cylinders = inline(_place_cylinders)


def _fields(gens, envs, count_low, count_span, low, span, tries, px, py, reach, keep, gap, apart, cands, kx, ky, kr, out, counts):  # fmt: skip
    """Obstacle fields for environments ``envs``, each drawn from its own generator (``gens``, the
    table of :mod:`formation_env.kernels.draws`) as
    :meth:`formation_env.scenarios.suite.ObstacleField.__call__` draws it: a count
    ``count_low + integers(0, count_span + 1)``, then candidates ``low + span u`` (x, y, r), in
    batches of as many as are still missing, until that many are kept or ``tries`` drawn. Field
    ``k`` goes to ``out[k, :counts[k]]``; ``cands``, ``kx``, ``ky``, ``kr`` are scratch."""
    for k in range(envs.shape[0]):
        e = envs[k]
        n = count_low + bounded(gens, e, count_span)
        kept = drawn = 0
        while kept < n and drawn < tries:
            batch = min(n - kept, tries - drawn)
            for j in range(batch):
                for i in range(3):
                    cands[j, i] = low[i] + span[i] * next_double(gens, e)
            drawn += batch
            kept = _place_cylinders(cands[:batch], px, py, reach, keep, gap, apart, out[k], kx, ky, kr, kept)
        counts[k] = kept


fields = kernel(_fields)


def _layout_clear(obs, starts, destinations, quad_radius, max_magnitude):
    """Whether the layout ``obs`` (M, 3: x, y, r) is finite within ``max_magnitude``, has radii
    above 0 and keeps every surface at least ``quad_radius`` from the points ``starts`` and
    ``destinations`` (N, 2 each; none: an empty array), each clearance as
    ``np.sqrt(dx * dx + dy * dy) - r``, the arithmetic of the checks over whole arrays."""
    m = obs.shape[0]
    for j in range(m):
        x, y, r = obs[j, 0], obs[j, 1], obs[j, 2]
        if not (abs(x) <= max_magnitude and abs(y) <= max_magnitude and abs(r) <= max_magnitude and r > 0):
            return False  # NaN fails too
    for points in (starts, destinations):
        for i in range(points.shape[0]):
            for j in range(m):
                dx, dy = points[i, 0] - obs[j, 0], points[i, 1] - obs[j, 1]
                if math.sqrt(dx * dx + dy * dy) - obs[j, 2] < quad_radius:
                    return False
    return True


_layout_clear_kernel = kernel(_layout_clear)
_NO_POINTS = np.zeros((0, 2))
_layout_clear_inline = inline(_layout_clear)


def _layouts_clear(layouts, counts, capacity, starts, destinations, quad_radius, max_magnitude, ok):
    """``ok[k]``: whether layout ``layouts[k, :counts[k]]`` (E, M, 3) fits ``capacity`` and passes
    :func:`_layout_clear` on the starts ``starts[k]`` (E, N, 2)."""
    for k in range(layouts.shape[0]):
        ok[k] = counts[k] <= capacity and _layout_clear_inline(
            layouts[k, : counts[k]], starts[k], destinations, quad_radius, max_magnitude
        )


_layouts_clear_kernel = kernel(_layouts_clear)


def layouts_clear(layouts, counts, capacity, starts, destinations, quad_radius, max_magnitude) -> np.ndarray:
    """(E,) bool: :func:`layout_clear` of each generated layout ``layouts[k, :counts[k]]`` (an
    (E, M, 3) float64 array) on its starts ``starts[k]`` (E, N, 2), in one call."""
    ok = np.zeros(len(counts), dtype=np.bool_)
    d = _NO_POINTS if destinations is None else np.ascontiguousarray(destinations, dtype=np.float64)
    _layouts_clear_kernel(
        np.ascontiguousarray(layouts, dtype=np.float64), np.ascontiguousarray(counts, dtype=np.int64), int(capacity),
        np.ascontiguousarray(starts, dtype=np.float64), d, float(quad_radius), float(max_magnitude), ok,
    )  # fmt: skip
    return ok


def layout_clear(obs, capacity, starts, destinations, quad_radius, max_magnitude) -> bool:
    """Whether a generated layout passes every check of
    :func:`formation_env.validation.check_layout` (an (M, 3) float64 array, ``M <= capacity``,
    and :func:`_layout_clear`), in one compiled pass; anything that does not goes to those checks,
    which name what fails."""
    if not isinstance(obs, np.ndarray) or obs.dtype != np.float64 or obs.ndim != 2 or obs.shape[1] != 3:
        return False
    if len(obs) > capacity:
        return False
    d = _NO_POINTS if destinations is None else np.ascontiguousarray(destinations, dtype=np.float64)
    return bool(
        _layout_clear_kernel(
            np.ascontiguousarray(obs), np.ascontiguousarray(starts, dtype=np.float64), d, float(quad_radius),
            float(max_magnitude),
        )
    )  # fmt: skip
