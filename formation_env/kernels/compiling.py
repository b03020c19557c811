"""How the kernels are compiled: the two variants of a loop, and the inlined helpers.

Every kernel is compiled with ``cache=True`` (numba's on-disk cache; ``make install`` fills it,
see :mod:`formation_env.warmup`) and IEEE division (``error_model="numpy"``): the
division-by-zero check would stop the compiler from vectorising, and every divisor here is a
validated positive parameter or a floored tilt.

Kernels that allocate no array are compiled without numba's reference counting (``_nrt=False``):
every array an inlined helper takes, or a row or a record field it reads, costs a pair of atomic
reference-count updates per call that numba's pruning cannot remove across the helper's loops.
Per agent that made sensing twice as slow as the same code written as one function; without
reference counting it is faster than that one function was. A kernel compiled so that tries to
allocate fails to compile, so the flag cannot hide a leak.

A threaded loop (``prange``) must not write a 1-d array at its own index: numba's parfor
dead-code removal dropped such writes to an array taken from a record (the time to goal was lost
in batches of PARALLEL_THRESHOLD agents or more); write rows of a 2-d array instead (a test
compares every output of the two variants).

numba's cache watches only the file a kernel is defined in, not the files whose functions it
inlines: an edit of :mod:`formation_env.dynamics` would leave the integrator's cached code
stale. So every kernel's cached name carries :data:`SOURCES_DIGEST`, a digest of every file the
kernels compile from, and an edit of any of them compiles the kernels anew.
"""

from __future__ import annotations

import hashlib
import os
import types
from pathlib import Path
from typing import Any

import numba

PARALLEL_THRESHOLD = 512  # agents per call from which the threaded loop pays for its start-up

# The modules the kernels compile from, besides the kernels package itself (a test checks the
# kernels import from no other).
_INLINED_MODULES = ("airframes.py", "control.py", "dynamics.py", "observations.py", "rewards.py", "wind.py")


def sources_digest(package: Path = Path(__file__).resolve().parent.parent) -> str:
    """A digest of the kernels' source files in ``package`` (formation_env's folder)."""
    digest = hashlib.sha256()
    for path in sorted(package.glob("kernels/*.py")) + [package / name for name in _INLINED_MODULES]:
        try:
            digest.update(path.read_bytes())
        except OSError:  # sources not on disk (a zipped install): numba then caches nothing anyway
            pass
    return digest.hexdigest()[:12]


SOURCES_DIGEST = sources_digest()


def kernel(fn, allocates: bool = False, parallel: bool = False, suffix: str = ""):
    """``fn`` compiled as a kernel: IEEE division, reference counting only if it ``allocates``,
    threaded if ``parallel`` (see the module docstring), cached under ``fn``'s name plus
    ``suffix``, SOURCES_DIGEST and those options (numba's cache tells compilations apart by name
    and argument types only)."""
    options = ("_refcount" if allocates else "") + ("_threaded" if parallel else "")
    name = f"{fn.__name__}{suffix}"
    compiled = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    compiled.__qualname__ = f"{fn.__qualname__}{suffix}_{SOURCES_DIGEST}{options}"
    compiled.__doc__, compiled.__module__ = fn.__doc__, fn.__module__
    refcount: dict[str, Any] = {"_nrt": allocates}  # numba's own option, which its type stubs omit
    return numba.njit(cache=True, parallel=parallel, error_model="numpy", **refcount)(compiled)


def inline(fn):
    """``fn`` compiled for inlining into the kernels (its numpy source stays callable as is)."""
    return numba.njit(cache=True, inline="always")(fn)


def serial_and_threaded(fn, allocates: bool = False):
    """Two compilations of one source: a serial loop and a threaded one (``prange``).

    Each gets its own name, so that numba's on-disk cache keeps them apart. Both are compiled
    lazily, at their first call (the threaded one only for batches of PARALLEL_THRESHOLD agents
    or more). ``allocates``: the kernel creates arrays, so it needs reference counting (see the
    module docstring).
    """
    return kernel(fn, allocates, False, "_serial"), kernel(fn, allocates, True, "_threaded")


def flat_entries(serial, threaded, *parts, namespace: dict, allocates: bool = False):
    """Entries of the two variants of a kernel that take its records' fields flat.

    ``parts`` name the kernel's parameters in order: a string for a plain argument, a record
    class (a namedtuple of :mod:`formation_env.kernels.records`) for one whose fields are passed
    flat and rebuilt inside compiled code. Why: numba types a namedtuple argument in Python at
    every call (about 1.3 us each), an array or a scalar in C, and building the record inside
    compiled code costs nothing. The entries are generated from the records' fields, so a record
    that gains a field cannot shift the arguments, and are defined in ``namespace`` (the kernel
    module's globals) with its file name, so that numba caches them beside the kernel.
    ``allocates`` as for :func:`serial_and_threaded`.
    """
    params: list[str] = []
    args: list[str] = []
    for part in parts:
        if isinstance(part, str):
            params.append(part)
            args.append(part)
        else:
            fields = [f"{part.__name__.lower()}_{name}" for name in part._fields]
            params += fields
            args.append(f"{part.__name__}({', '.join(fields)})")
    entries = []
    for body in (serial, threaded):
        name = f"{body.__name__}_entry"
        source = f"def {name}({', '.join(params)}):\n    return {body.__name__}({', '.join(args)})\n"
        exec(compile(source, body.py_func.__code__.co_filename, "exec"), namespace)
        entries.append(kernel(namespace[name], allocates))
    return tuple(entries)


def pick(serial, threaded, agents: int):
    """The variant for a call over ``agents`` agents (the first threaded one starts the threads,
    see :func:`start_threads`)."""
    if agents < PARALLEL_THRESHOLD:
        return serial
    if not _threads["started"]:
        start_threads()
    return threaded


_threads = {"started": False}


def start_threads() -> None:
    """Start numba's threads, OpenMP's waiting passively unless ``OMP_WAIT_POLICY`` is set.

    After each threaded loop, GNU OpenMP's workers spin by default, holding their core. On a
    machine with other work on it, a loop then waits for a worker that is off its core, and
    the spinning takes the core from the Python work between loops: with one of the two cores
    here busy elsewhere, a threaded step took 6-7 us per agent step instead of 0.57 (1,024
    environments of 3 quadrotors; ``bench/throughput.py``'s swarm stepper, docs/benchmarks.md). The policy is read once,
    when the OpenMP library loads with the threads, so it is set for that moment only: an
    OpenMP library loaded later (torch's, say) keeps its own default.
    """
    _threads["started"] = True
    if "OMP_WAIT_POLICY" in os.environ:
        numba.get_num_threads()  # starts the threads
        return
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    try:
        numba.get_num_threads()
    finally:
        del os.environ["OMP_WAIT_POLICY"]
