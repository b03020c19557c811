"""How the kernels are compiled: the two variants of a loop, and the inlined helpers.

Every kernel is compiled with ``cache=True`` (numba's on-disk cache; ``make install`` fills it,
see :mod:`formation_env.warmup`) and IEEE division (``error_model="numpy"``): the
division-by-zero check would stop the compiler from vectorising, and every divisor here is a
validated positive parameter or a floored tilt.
"""

from __future__ import annotations

import types

import numba

PARALLEL_THRESHOLD = 512  # agents per call from which the threaded loop pays for its start-up


def inline(fn):
    """``fn`` compiled for inlining into the kernels (its numpy source stays callable as is)."""
    return numba.njit(cache=True, inline="always")(fn)


def serial_and_threaded(fn):
    """Two compilations of one source: a serial loop and a threaded one (``prange``).

    Each gets its own name, so that numba's on-disk cache keeps them apart. Both are compiled
    lazily, at their first call (the threaded one only for batches of PARALLEL_THRESHOLD agents
    or more).
    """
    out = []
    for suffix, parallel in (("serial", False), ("threaded", True)):
        f = types.FunctionType(fn.__code__, fn.__globals__, f"{fn.__name__}_{suffix}", fn.__defaults__)
        f.__qualname__ = f"{fn.__qualname__}_{suffix}"
        out.append(numba.njit(cache=True, parallel=parallel, error_model="numpy")(f))
    return tuple(out)


def pick(serial, threaded, agents: int):
    """The variant for a call over ``agents`` agents."""
    return threaded if agents >= PARALLEL_THRESHOLD else serial
