"""Wind: the wind velocity of every environment at every physics substep of one agent step.

Batch-first over environments. Per environment, its Dryden filters' state (STATE_ROWS), its gust
(GUST_ROWS), its turbulence's clock (SAMPLE_ROWS: the last two draws, physics steps since), its
key and counter: the normals come from a counter-based generator (SplitMix64 of
``key + counter * golden``, Box-Muller), so each environment's draws depend on its own key and
counter only (a batch gives the bits of a single environment). See :mod:`formation_env.wind`
for the model and its sources.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from formation_env.kernels.compiling import serial_and_threaded
from formation_env.wind import C_DIR, C_GUST_AMP, C_GUST_P, C_GUST_RATE, C_U_A, C_U_S, C_V, C_W, SAMPLE_ROWS

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
DRAWS_PER_STEP = 9  # uniforms per environment and physics step (the counter's stride)


@numba.njit(cache=True, inline="always")
def _uniform(key, counter):
    """A uniform in (0, 1) from SplitMix64's output function of ``key + counter * golden``."""
    z = key + counter * _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return ((z >> _S11) + 0.5) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True, inline="always")
def _second_order(x1, x2, c, base, n1, n2):
    y1 = c[base] * x1 + c[base + 1] * x2 + c[base + 4] * n1
    y2 = c[base + 2] * x1 + c[base + 3] * x2 + c[base + 5] * n1 + c[base + 6] * n2
    return y1, y2


def _wind_step(means, coefs, state, gust, key, counter, samples, every, h, out):
    """Advance every environment's wind by ``out.shape[1]`` physics steps of ``h`` s, writing the
    wind velocity (m/s, earth frame) after each into ``out`` (B, S, 3); in place on ``state`` (B, 5),
    ``gust`` (B, 3), ``counter`` (B,) and ``samples`` (B, SAMPLE_ROWS). ``means`` (B, 3) and ``coefs``
    (B, C_ROWS): each environment's mean wind and model coefficients (its own level,
    formation_env.randomisation), the turbulence's for its sample period of ``every`` physics steps.

    The turbulence runs on its own clock: it is drawn (exactly, the filters advanced by the sample
    period) at every ``every``-th physics step since the reset, and linear between two draws, so an
    agent step of any length cuts no interval short (``samples`` holds the last two draws and the
    physics steps since the earlier). A gust starts only at a draw and moves at every physics step.
    With ``every`` 1 every physics step draws."""
    b, steps = out.shape[0], out.shape[1]
    two_pi = 2.0 * math.pi
    inv_every = 1.0 / every
    for e in prange(b):
        mean, coef = means[e], coefs[e]
        cu, su = coef[C_U_A], coef[C_U_S]
        ex, ey = coef[C_DIR], coef[C_DIR + 1]
        p_gust, amp, rate = coef[C_GUST_P], coef[C_GUST_AMP], coef[C_GUST_RATE]
        u, v1, v2, w1, w2 = state[e, 0], state[e, 1], state[e, 2], state[e, 3], state[e, 4]
        tg, gx, gy = gust[e, 0], gust[e, 1], gust[e, 2]
        k = key[e]
        ctr = counter[e]
        row = samples[e]
        lx, ly, lz, nx, ny, nz, phase = row[0], row[1], row[2], row[3], row[4], row[5], int(row[6])
        for s in range(steps):
            if phase == 0:  # a draw: the interval from the last one to the next starts here
                tv = coef[C_V + 7] * v1 + coef[C_V + 8] * v2
                if ctr == 0:  # fresh from a reset: the interval starts at the stationary start
                    nx, ny, nz = ex * u - ey * tv, ey * u + ex * tv, coef[C_W + 7] * w1 + coef[C_W + 8] * w2
                lx, ly, lz = nx, ny, nz
                # The uniforms of counters ctr .. ctr + 8 (the stride; the ninth is not used), each
                # drawn where it is used: the gust's two only when they can start one.
                r1, r3 = _uniform(k, ctr + np.uint64(1)), _uniform(k, ctr + np.uint64(3))
                # Box-Muller: three pairs of normals from six uniforms (five used).
                m0 = math.sqrt(-2.0 * math.log(_uniform(k, ctr)))
                m1 = math.sqrt(-2.0 * math.log(_uniform(k, ctr + np.uint64(2))))
                m2 = math.sqrt(-2.0 * math.log(_uniform(k, ctr + np.uint64(4))))
                n0 = m0 * math.cos(two_pi * r1)
                n1 = m0 * math.sin(two_pi * r1)
                n2 = m1 * math.cos(two_pi * r3)
                n3 = m1 * math.sin(two_pi * r3)
                n4 = m2 * math.cos(two_pi * _uniform(k, ctr + np.uint64(5)))
                u = cu * u + su * n0
                v1, v2 = _second_order(v1, v2, coef, C_V, n1, n2)
                w1, w2 = _second_order(w1, w2, coef, C_W, n3, n4)
                tv = coef[C_V + 7] * v1 + coef[C_V + 8] * v2
                nx, ny, nz = ex * u - ey * tv, ey * u + ex * tv, coef[C_W + 7] * w1 + coef[C_W + 8] * w2
                # A gust passes over 2 d_m / V: start one with probability p_gust when none is on.
                if tg == np.inf and _uniform(k, ctr + np.uint64(6)) < p_gust:
                    tg = 0.0
                    r7 = _uniform(k, ctr + np.uint64(7))
                    gx = math.cos(two_pi * r7)
                    gy = math.sin(two_pi * r7)
                ctr += np.uint64(DRAWS_PER_STEP)
            phase += 1
            g = 0.0
            if tg != np.inf:
                tg += h
                ph = rate * tg
                if ph >= two_pi:
                    tg = np.inf
                else:
                    g = 0.5 * amp * (1.0 - math.cos(ph))
            if phase == every:  # at a draw: the turbulence as drawn (the very bits of every = 1)
                tv = coef[C_V + 7] * v1 + coef[C_V + 8] * v2
                out[e, s, 0] = mean[0] + ex * u - ey * tv + g * gx
                out[e, s, 1] = mean[1] + ey * u + ex * tv + g * gy
                out[e, s, 2] = mean[2] + nz
                phase = 0
            else:
                f = phase * inv_every
                out[e, s, 0] = mean[0] + (lx + f * (nx - lx)) + g * gx
                out[e, s, 1] = mean[1] + (ly + f * (ny - ly)) + g * gy
                out[e, s, 2] = mean[2] + (lz + f * (nz - lz))
        state[e, 0], state[e, 1], state[e, 2], state[e, 3], state[e, 4] = u, v1, v2, w1, w2
        gust[e, 0], gust[e, 1], gust[e, 2] = tg, gx, gy
        counter[e] = ctr
        row[0], row[1], row[2], row[3], row[4], row[5], row[6] = lx, ly, lz, nx, ny, nz, phase


_wind_serial, _wind_threaded = serial_and_threaded(_wind_step, allocates=True)  # views of its rows


def wind_step(mean, coef, state, gust, key, counter, h, out, every=1, samples=None):
    """:func:`_wind_step` through the serial or the threaded loop (by the number of environments);
    ``mean`` (3,) and ``coef`` (C_ROWS,) for every environment alike, or (B, 3) and (B, C_ROWS);
    ``samples`` (B, SAMPLE_ROWS) carries the turbulence's clock from call to call (default: a
    fresh one, at a draw)."""
    b = out.shape[0]
    if mean.ndim == 1:
        mean = np.tile(np.asarray(mean, dtype=np.float64), (b, 1))
    if coef.ndim == 1:
        coef = np.tile(np.asarray(coef, dtype=np.float64), (b, 1))
    if samples is None:
        samples = np.zeros((b, SAMPLE_ROWS))
    f = _wind_threaded if b >= 64 else _wind_serial
    f(mean, coef, state, gust, key, counter, samples, int(every), float(h), out)
    return out
