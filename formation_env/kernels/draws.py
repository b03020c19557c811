"""Draws from numpy's own seeded generators inside compiled code, for a batch of environments in
one call: the draws of a reset, with the bits ``rng.uniform``, ``rng.random``,
``rng.standard_normal``, ``rng.integers(low, high)`` (a range below 2**32) and
``rng.integers(0, 2**64, dtype=np.uint64)`` give.

Each environment's ``np.random.Generator`` is advanced in place through its bit generator's
ctypes interface (numpy's documented way to draw from compiled code, "Extending via Numba": the
state's address and the ``next_uint64``, ``next_double`` and ``next_uint32`` functions). The addresses are passed
as run-time integers (:func:`formation_env.randomisation.generator_pointers` reads them), so the
kernels stay cacheable: a pointer baked in at compile time would be another in the next process.
The generator objects themselves stay with the caller, which must hold them while it draws.

The normal deviates follow numpy's ``random_standard_normal`` (its 256-layer ziggurat,
numpy/random/src/distributions/distributions.c) with numpy's tables, which numba ships for its
own Generator support; a test compares a million draws with numpy's.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.core.extending import intrinsic
from numba.np.random import _constants as zig

from formation_env.kernels.compiling import inline, kernel

# The rows of the (4, B) uint64 table of generator pointers each kernel takes
# (formation_env.randomisation.generator_table).
STATE, NEXT_UINT64, NEXT_DOUBLE, NEXT_UINT32 = 0, 1, 2, 3

KI = np.ascontiguousarray(zig.ki_double, dtype=np.uint64)
WI = np.ascontiguousarray(zig.wi_double, dtype=np.float64)
FI = np.ascontiguousarray(zig.fi_double, dtype=np.float64)
NOR_R = float(zig.ziggurat_nor_r)
NOR_INV_R = float(zig.ziggurat_nor_inv_r)
LOW_8 = np.uint64(0xFF)
MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
LOW_32 = np.uint64(0xFFFFFFFF)
U1, U8, S32 = np.uint64(1), np.uint64(8), np.uint64(32)


def _caller(return_type, ll_return):
    """An intrinsic calling the C function at address ``fn`` on the state at address ``state``."""

    @intrinsic
    def call(typingctx, fn, state):
        if not all(isinstance(t, types.Integer) and t.bitwidth == 64 for t in (fn, state)):
            return None
        sig = return_type(fn, state)

        def codegen(context, builder, signature, args):
            pointer = context.get_value_type(types.uintp)  # the C function's void * argument
            fn_type = ir.FunctionType(ll_return, (pointer,))
            target = builder.inttoptr(args[0], fn_type.as_pointer())
            return builder.call(target, (args[1],))

        return sig, codegen

    return call


_next_uint64 = _caller(types.uint64, ir.IntType(64))
_next_double = _caller(types.float64, ir.DoubleType())
_next_uint32 = _caller(types.uint32, ir.IntType(32))


@inline
def next_uint64(gens, e):
    """The next 64-bit output of environment ``e``'s bit generator."""
    return _next_uint64(gens[NEXT_UINT64, e], gens[STATE, e])


@inline
def next_double(gens, e):
    """The next double in [0, 1) of environment ``e``'s bit generator (numpy's ``random()``)."""
    return _next_double(gens[NEXT_DOUBLE, e], gens[STATE, e])


@inline
def next_uint32(gens, e):
    """The next 32-bit output of environment ``e``'s bit generator (half of a 64-bit one kept in
    the generator's state for the next call, as numpy's own draws keep it)."""
    return _next_uint32(gens[NEXT_UINT32, e], gens[STATE, e])


@inline
def bounded(gens, e, span):
    """numpy's ``rng.integers(low, low + span + 1)`` less ``low``, for ``0 <= span < 2**32 - 1``
    (its ``random_bounded_uint64_fill``: Lemire's multiply-and-reject on 32-bit outputs;
    ``span = 0`` draws nothing)."""
    if span == 0:
        return np.int64(0)
    excl = np.uint64(span) + U1
    m = np.uint64(next_uint32(gens, e)) * excl
    leftover = m & LOW_32
    if leftover < excl:
        threshold = (LOW_32 - np.uint64(span)) % excl
        while leftover < threshold:
            m = np.uint64(next_uint32(gens, e)) * excl
            leftover = m & LOW_32
    return np.int64(m >> S32)


@inline
def standard_normal(gens, e):
    """numpy's ``random_standard_normal`` on environment ``e``'s bit generator."""
    while True:
        r = next_uint64(gens, e)
        idx = np.int64(r & LOW_8)
        r = r >> U8
        sign = r & U1
        rabs = (r >> U1) & MANTISSA
        x = float(rabs) * WI[idx]
        if sign == U1:
            x = -x
        if rabs < KI[idx]:
            return x
        if idx == 0:  # the tail beyond NOR_R
            while True:
                xx = -NOR_INV_R * np.log1p(-next_double(gens, e))
                yy = -np.log1p(-next_double(gens, e))
                if yy + yy > xx * xx:
                    return -(NOR_R + xx) if (rabs >> U8) & U1 else NOR_R + xx
        elif (FI[idx - 1] - FI[idx]) * next_double(gens, e) + FI[idx] < np.exp(-0.5 * x * x):
            return x


def _uniforms(gens, envs, low, span, out):
    """Row ``k`` of ``out`` (E, m): environment ``envs[k]``'s next m draws ``low + span u``
    (``low``, ``span`` (m,)), in order: ``rng.uniform(low, low + span)`` entry by entry, or
    ``low + span * rng.random(m)``."""
    for k in range(envs.shape[0]):
        e = envs[k]
        for j in range(out.shape[1]):
            out[k, j] = low[j] + span[j] * next_double(gens, e)


def _normals(gens, envs, out):
    """Row ``k`` of ``out`` (E, m): environment ``envs[k]``'s next m ``rng.standard_normal()``."""
    for k in range(envs.shape[0]):
        e = envs[k]
        for j in range(out.shape[1]):
            out[k, j] = standard_normal(gens, e)


def _integers(gens, envs, low, span, out):
    """``out[k]``: environment ``envs[k]``'s ``rng.integers(low, low + span + 1)`` (see :func:`bounded`)."""
    for k in range(envs.shape[0]):
        out[k] = low + bounded(gens, envs[k], span)


def _raw(gens, envs, out):
    """``out[envs[k]]``: environment ``envs[k]``'s next 64-bit output, the bits of
    ``rng.integers(0, 2**64, dtype=np.uint64)`` (a draw over the whole range is one output)."""
    for k in range(envs.shape[0]):
        e = envs[k]
        out[e] = next_uint64(gens, e)


uniforms = kernel(_uniforms)
normals = kernel(_normals)
raw = kernel(_raw)
integers = kernel(_integers)
