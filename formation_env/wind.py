"""Wind: a mean wind, Dryden turbulence and discrete 1-cosine gusts (off by default).

The wind acts on a rotor-level airframe as the relative airspeed of its drag model
(:func:`formation_env.airframes.drag_acceleration`). Each environment has its own wind, drawn
from its own seeded generator; every quadrotor of a formation feels the same wind at a time.

**Dryden turbulence** (MIL-F-8785C, sec. 3.7.2-3.7.3; MIL-HDBK-1797, App. A, low altitude,
``h`` < 1000 ft). Components in a wind-aligned frame: ``u`` along the mean horizontal wind
(earth x when there is none), ``v`` horizontal across it, ``w`` vertical. Forms (``V`` the speed
that carries the frozen field past the vehicle, here ``max(|mean wind|, MIN_CONVECTION)``)::

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2   (w alike)

with the autocorrelations ``R_u(tau) = sigma_u^2 exp(-V tau / L_u)`` and
``R_v(tau) = sigma_v^2 (1 - V tau / (2 L_v)) exp(-V tau / L_v)``. (MIL-HDBK-1797 writes the
lateral and vertical forms with ``2 L_v``, ``2 L_w`` and halves the scale lengths: at low
altitude the two give the same spectra.) Low-altitude scale lengths and intensities, ``h`` in
ft: ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``; ``sigma_w = 0.1 W20``,
``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``, ``W20`` the wind speed at 20 ft
(the standard's light / moderate / severe: 15 / 30 / 45 knots). Below 10 ft the scale lengths
shrink toward zero with ``h``; they are held at their 10 ft values (a choice here: the standard
gives no form in the ground layer), so at the default 1 m ``L_u = L_v = 23.0 m``,
``L_w = 3.05 m``, ``sigma_u = 1.96 sigma_w``.

Each form is sampled exactly every ``h`` s (below; no discretisation error): ``u`` as the
first-order Gauss-Markov process ``u' = a u' + sigma_u sqrt(1 - a^2) n`` (``a = exp(-V h / L_u)``);
``v`` and ``w`` as the state-space realisation ``x' = A x + B n``, ``y = C x`` of the second-order
form, advanced by ``x <- e^{A h} x + chol(Q) n`` with ``Q = P - e^{A h} P e^{A h}^T`` (``P`` the
stationary covariance), ``n`` standard normal. The state starts from its stationary distribution
at every reset.

**The turbulence's own clock.** The forms are sampled so every ``sample_dt`` (default: the longest
whole number of physics steps within SAMPLE_DT = 0.1 s, ten of the Crazyflie's), counted from the
reset whatever the agent step, and the turbulence is linear between two samples (drawn ahead: the
wind is exogenous). At the samples it is the exact process at that period; in between the
interpolation leaves out the spectrum above the sample rate's Nyquist frequency (5 Hz, 31 rad/s),
against the forms' corner frequencies ``V / L`` (0.2 rad/s for ``u`` and ``v``, 1.6 rad/s for ``w``
at 5 m/s): a share of the variance of about ``2 V / (pi L omega_N)`` for ``u`` and
``3 V / (pi L omega_N)`` for ``v`` and ``w`` (the spectra's tails), under 0.01 for ``u`` and ``v``
and 0.05 for ``w``. The drag filters the wind with its time constant (2.2 s on the Crazyflie), so the
flight hardly sees it: a Crazyflie holding its position for 20 s in the strong-wind scenarios'
turbulence (3 m/s, W20 = 7.7 m/s) ends within 4-7 mm of itself between one realisation drawn every
10 ms and its every tenth value made linear, while the wind moves it by decimetres
(tests/equations/test_wind.py; docs/physics.md). Drawing was what a step of the full model spent
most on after the integrator: ten samples an agent step cost about 10 ms of a 55 ms step of
8192 x 3 quadrotors, one 1.6 ms (docs/benchmarks.md).

**Frozen field, formation-wide.** The standard's forms are one-dimensional: the turbulence is a
frozen field that the vehicle flies through along one line, a function of one coordinate (Taylor's
hypothesis), and it has no form for the variation across that line; the formation (1.5-3 m across)
is small against ``L_u = L_v = 23 m``, within which the along-wind components are correlated above
0.9 (``exp(-3 / 23)``). The vertical component (``L_w = 3 m``) is the one this approximates most.
So one wind per environment, at its time, acts on every quadrotor of the formation.

**Discrete gusts** (MIL-F-8785C sec. 3.7.4, the 1-cosine shape): gusts arrive as a Poisson
process of ``gust_rate`` per second; each, from a uniformly random horizontal direction, has the
speed ``(gust_amplitude / 2) (1 - cos(pi V t / gust_length))`` for ``0 <= V t <= 2 gust_length``
(the standard's rise over ``d_m = gust_length``, then the mirror fall: a gust that passes).

Random numbers: at each reset an environment draws its key and the turbulence's stationary
start from its generator (``FormationCore.rngs[e]``); the compiled step then draws its normals
from a counter-based generator (SplitMix64 of the key and a counter, Box-Muller), so that a
batch gives every environment the bits it gets alone.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from formation_env.validation import ConfigError, ConfigTypeError, non_negative, number, positive, whole_multiple

FT = 0.3048  # m
KNOT = 0.514444  # m/s
MIN_CONVECTION = 1.0  # m/s, the least speed V that carries the frozen field past the formation
MIN_ALTITUDE_FT, MAX_ALTITUDE_FT = 10.0, 1000.0  # the low-altitude forms' range used
# Rows of WindModel.coef
C_U_A, C_U_S = 0, 1  # u: AR(1) coefficient and innovation scale (m/s)
C_V = 2  # v: A_d (4, row-major), chol Q (3: l11, l21, l22), C (2): 9 entries
C_W = 11  # w: the same 9
C_DIR = 20  # the wind frame: cos and sin of the mean wind's heading
C_GUST_P, C_GUST_AMP, C_GUST_RATE = (
    22,
    23,
    24,
)  # start probability per step, amplitude (m/s), pi V / gust_length (rad/s)
C_ROWS = 25
STATE_ROWS = 5  # u, v (2 states), w (2 states)
GUST_ROWS = 3  # time since the gust started (s, inf: none), its direction's cos and sin
SAMPLE_ROWS = 7  # the turbulence's last two draws (earth frame, m/s, 3 + 3), physics steps since the first
SAMPLE_DT = 0.1  # s, the turbulence's default sample period (at most; see the module docstring)


@dataclass(frozen=True)
class WindParams:
    """The wind of every environment (all zero: no wind, the default). See the module docstring."""

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, earth frame
    w20: float = 0.0  # m/s, wind speed at 20 ft that sets the Dryden intensities (0: no turbulence)
    gust_amplitude: float = 0.0  # m/s, peak of a 1-cosine gust (0: no gusts)
    gust_length: float = 5.0  # m, the gust's rise length d_m
    gust_rate: float = 0.1  # gusts per second
    # s, the turbulence's sample period, a whole multiple of the physics step (None: the longest
    # such at most SAMPLE_DT, 0.1 s; the module docstring says why that is enough)
    sample_dt: float | None = None

    def __post_init__(self) -> None:
        m = self.mean
        if isinstance(m, (str, bytes)) or not hasattr(m, "__len__") or len(m) != 3:
            raise ConfigTypeError(f"wind.mean must be three finite numbers (x, y, z) in m/s, got {m!r}")
        object.__setattr__(self, "mean", tuple(number(f"wind.mean[{k}]", v, -100.0, 100.0) for k, v in enumerate(m)))
        object.__setattr__(self, "w20", non_negative("wind.w20", self.w20, 100.0))
        object.__setattr__(self, "gust_amplitude", non_negative("wind.gust_amplitude", self.gust_amplitude, 100.0))
        object.__setattr__(self, "gust_length", positive("wind.gust_length", self.gust_length))
        object.__setattr__(self, "gust_rate", non_negative("wind.gust_rate", self.gust_rate, 1e3))
        if self.sample_dt is not None:
            object.__setattr__(self, "sample_dt", positive("wind.sample_dt", self.sample_dt, 10.0))

    @property
    def enabled(self) -> bool:
        return any(v != 0.0 for v in self.mean) or self.w20 > 0.0 or self.gust_amplitude > 0.0

    @property
    def convection_speed(self) -> float:
        """V (m/s): the mean wind's speed, at least MIN_CONVECTION."""
        return max(float(np.linalg.norm(self.mean)), MIN_CONVECTION)


def dryden_low_altitude(altitude_m: float, w20: float) -> tuple[float, float, float, float, float, float]:
    """``(L_u, L_v, L_w, sigma_u, sigma_v, sigma_w)`` (m, m/s) at ``altitude_m`` (held within
    10-1000 ft) for the wind speed ``w20`` (m/s) at 20 ft: MIL-HDBK-1797's low-altitude forms."""
    h = min(max(altitude_m / FT, MIN_ALTITUDE_FT), MAX_ALTITUDE_FT)
    base = 0.177 + 0.000823 * h
    lu = h / base**1.2 * FT
    lw = h * FT
    sw = 0.1 * w20
    su = sw / base**0.4
    return lu, lu, lw, su, su, sw


def second_order(length: float, sigma: float, v: float, h: float):
    """``(A_d, chol Q, C)`` of the Dryden v/w form sampled every ``h`` s (see the module docstring)."""
    a = v / length  # the double pole, 1/s
    # x1' = x2, x2' = -a^2 x1 - 2 a x2 + n; y = k (x1 + sqrt(3) x2 / a). Stationary covariance of x
    # under unit white noise: diag(1 / (4 a^3), 1 / (4 a)); var(y) = k^2 / a^3, so k = sigma a^1.5.
    p = np.diag([1.0 / (4.0 * a**3), 1.0 / (4.0 * a)])
    e = math.exp(-a * h)
    ad = e * np.array([[1.0 + a * h, h], [-a * a * h, 1.0 - a * h]])
    q = p - ad @ p @ ad.T
    q = 0.5 * (q + q.T)
    l11 = math.sqrt(max(q[0, 0], 0.0))
    l21 = q[1, 0] / l11 if l11 > 0 else 0.0
    l22 = math.sqrt(max(q[1, 1] - l21 * l21, 0.0))
    k = sigma * a**1.5
    return ad, np.array([l11, l21, l22]), np.array([k, k * math.sqrt(3.0) / a]), p


def model_coefficients(wind: WindParams, altitude: float, h: float) -> NDArray[np.float64]:
    """The compiled step's coefficients (C_ROWS,) for physics steps of ``h`` s."""
    v = wind.convection_speed
    lu, lv, lw, su, sv, sw = dryden_low_altitude(altitude, wind.w20)
    c = np.zeros(C_ROWS)
    a = math.exp(-v * h / lu)
    c[C_U_A], c[C_U_S] = a, su * math.sqrt(1.0 - a * a)
    for base, length, sigma in ((C_V, lv, sv), (C_W, lw, sw)):
        ad, chol, out, _ = second_order(length, sigma, v, h)
        c[base : base + 4] = ad.ravel()
        c[base + 4 : base + 7] = chol
        c[base + 7 : base + 9] = out
    heading = math.atan2(wind.mean[1], wind.mean[0]) if (wind.mean[0] or wind.mean[1]) else 0.0
    c[C_DIR], c[C_DIR + 1] = math.cos(heading), math.sin(heading)
    c[C_GUST_P] = -math.expm1(-wind.gust_rate * h) if wind.gust_amplitude > 0 else 0.0
    c[C_GUST_AMP] = wind.gust_amplitude
    c[C_GUST_RATE] = math.pi * v / wind.gust_length
    return c


def stationary_start(wind: WindParams, altitude: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """A draw (STATE_ROWS,) of the turbulence filters' state from their stationary distribution."""
    return stationary_states(stationary_scales(wind, altitude), rng.standard_normal((1, STATE_ROWS)))[0]


def stationary_scales(wind: WindParams, altitude: float) -> NDArray[np.float64]:
    """(STATE_ROWS,): ``sigma_u`` and the divisors of :func:`stationary_states`, for ``wind``."""
    return np.array(_stationary_scales(wind, altitude))


def stationary_states(scales: NDArray[np.float64], normals: NDArray[np.float64]) -> NDArray[np.float64]:
    """The filters' states (E, STATE_ROWS) from standard normal deviates ``normals`` (E, STATE_ROWS):
    the u filter's ``sigma_u n``, the v and w filters' ``n / divisor`` (``scales`` (STATE_ROWS,) or
    (E, STATE_ROWS) from :func:`stationary_scales`)."""
    scales = np.broadcast_to(scales, normals.shape)
    out = np.empty_like(normals)
    out[:, 0] = scales[:, 0] * normals[:, 0]
    out[:, 1:] = normals[:, 1:] / scales[:, 1:]
    return out


@functools.lru_cache(maxsize=256)
def _stationary_scales(wind: WindParams, altitude: float) -> tuple[float, float, float, float, float]:
    """``sigma_u`` and the divisors of the v and w filters' stationary deviations,
    ``2 a^1.5 = 1 / sqrt(1 / (4 a^3))`` and ``2 sqrt(a) = 1 / sqrt(1 / (4 a))``, ``a = V / L``: made
    once per wind (a reset of every environment would make them again)."""
    v = wind.convection_speed
    lu, lv, lw, su, sv, sw = dryden_low_altitude(altitude, wind.w20)
    av, aw = v / lv, v / lw
    return su, 2.0 * av**1.5, 2.0 * math.sqrt(av), 2.0 * aw**1.5, 2.0 * math.sqrt(aw)


def sample_every(wind: WindParams, sim_dt: float) -> int:
    """Physics steps of ``sim_dt`` s in the turbulence's sample period: ``wind.sample_dt``'s (a
    whole multiple of ``sim_dt``, checked), or the most that fit in SAMPLE_DT (at least one)."""
    if wind.sample_dt is None:
        return max(1, math.floor(SAMPLE_DT / sim_dt + 1e-9))
    return whole_multiple(
        "wind.sample_dt",
        wind.sample_dt,
        "sim_dt",
        sim_dt,
        f"a multiple, or None (the longest multiple at most {SAMPLE_DT} s)",
    )


def check_wind(wind: WindParams, rotor_airframe: bool, sim_dt: float) -> None:
    """Wind needs an airframe with a drag model (the paper's has none), and a sample period of
    whole physics steps."""
    if wind.enabled and not rotor_airframe:
        raise ConfigError(
            f"wind {wind} is on, but airframe 'paper' has no drag model for it to act through; "
            "valid: airframe='crazyflie' with wind, or no wind (the default)"
        )
    sample_every(wind, sim_dt)
