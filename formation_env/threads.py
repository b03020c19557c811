"""numba's thread pool and torch's threads in one process.

numba's threaded loops run on OpenMP here (its default threading layer when the library is
present), as torch's do. When numba's pool starts with the compilation of a threaded kernel (one
not yet in numba's cache: a fresh install, an edited kernel), the process's OpenMP thread count
becomes numba's (every core), undoing a ``torch.set_num_threads`` made before. A training
process then runs torch on every core beside numba's threads: measured on this 2-core machine,
two runs on the Crazyflie side by side trained at 1.7k transitions per second each instead of
10k. Once the pool has started, neither a compilation nor a launch changes the count
(``tests/kernels/test_threads.py``). So start numba's pool first (:func:`start_numba_threads`),
then set torch's threads. :class:`formation_env.core.FormationCore` starts it itself for a batch
that runs the threaded kernels, keeping the count torch had (an RLlib env runner or a user's
script sets torch's threads before it builds its environments).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

import numba
import numpy as np
from numba import prange

from formation_env.kernels.compiling import start_threads


@numba.njit(parallel=True, cache=True)
def _count(out):
    for i in prange(out.shape[0]):
        out[i] = i


def start_numba_threads() -> None:
    """Start numba's thread pool now, if it has not started (a later call costs one launch), as
    the first threaded kernel would: OpenMP's workers waiting passively
    (:func:`formation_env.kernels.compiling.start_threads`)."""
    start_threads()
    _count(np.empty(numba.get_num_threads()))


@contextlib.contextmanager
def torch_threads_kept() -> Iterator[None]:
    """Within it, whatever starts numba's pool leaves torch's thread count (if torch is imported)
    as it was."""
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else 0
    try:
        yield
    finally:
        if torch is not None and torch.get_num_threads() != before:
            torch.set_num_threads(before)
