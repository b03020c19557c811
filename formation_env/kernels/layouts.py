"""The inner loop of the obstacle fields' generator, compiled: candidates tested in turn against
the points to keep clear and the cylinders kept before them.

:class:`formation_env.scenarios.suite.ObstacleField` draws the candidates (its generator's
stream, in Python) and calls :func:`place_cylinders` on each batch. Every test decides as
``np.hypot(dx, dy) < limit`` in the plain loop the generator replaced: numba's ``math.hypot``
is the C library's ``hypot``, which numpy's ``hypot`` calls too, so the layouts are the same to
the bit (``tests/scenarios/test_layout_streams.py`` compares them with that loop).
"""

from __future__ import annotations

import math

from formation_env.kernels.compiling import inline, kernel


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
