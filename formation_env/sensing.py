"""Sensing: what an agent's observation is made of beyond the truth: Gaussian white noise, a
slowly drifting bias, observation latency and action latency (all off by default).

Each noisy quantity ``q`` of the observation (:mod:`formation_env.observations`) is, at agent
step ``t``,

    o_t = clip(x_t + b_t + s_q w_t),            w_t ~ N(0, 1) white,
    b_t = phi b_{t-1} + sqrt(1 - phi^2) s_b,q v_t,  v_t ~ N(0, 1),  phi = exp(-dt / tau),

``x`` the true value, ``b`` a first-order Gauss-Markov bias with stationary standard deviation
``s_b,q`` and correlation time ``tau`` (``bias_time``), drawn from its stationary law at every
reset (Maybeck, *Stochastic Models, Estimation and Control* vol. 1, 1979, sec. 4.11; Farrell,
*Aided Navigation*, 2008, sec. 4.9; the model of the gyro bias in Molchanov et al.,
"Sim-to-(Multi)-Real", IROS 2019). ``dt`` is the agent step: the observation is formed once per
agent step. Clipping is to the observation space. The bias is one per agent and component:
its own position, velocity, attitude, rates and altitude, and one for the relative position,
one for the relative velocity of its neighbours, one for the obstacles' relative position and
their radius (a sensor's systematic error, common to everything it sees); the white noise is
drawn for every entry (every neighbour and obstacle slot its own). Presence flags, empty slots,
the slot velocity (the virtual leader's, a broadcast command), the ``apf_residual`` guidance
entries (computed from the perturbed observation) and the rotor speeds of the actions below the
cascade (the ESCs' telemetry) are not perturbed.

Latency: the observation handed out at agent step ``t`` is the one formed (and perturbed) from
the state at physics step ``t S - d``, ``S = ctrl_dt / sim_dt`` the physics steps of an agent
step and ``d = k_obs S + r`` (``observation_latency`` agent steps and ``observation_substeps``
physics steps, ``0 <= r < S``): for ``r > 0`` the integrator writes the states after ``S - r``
substeps aside and the core senses them (:mod:`formation_env.core`), and the ring here delays
them ``k_obs`` agent steps. The action applied in step ``t`` is the one given at ``t - k_act``
(``action_latency``) from physics step ``r_act`` of the agent step on (``action_substeps``,
``0 <= r_act < S``), the one given at ``t - k_act - 1`` before it: the core integrates the two
parts in turn, a relative setpoint keeping the absolute target it had where it took over
(:mod:`formation_env.core`). Until an episode has that many steps, the reset's observation is
repeated and the applied action is the hold (``position``: stay; ``thrust_torque``: hover
thrust, zero torques).

Per episode, each quantity's two standard deviations are scaled by a factor drawn uniformly
from ``level_range`` (part 5 of the domain randomisation), reported by
:meth:`Sensing.levels`.

Random numbers come from each environment's own stream (:mod:`formation_env.kernels.perturb`),
keyed at every reset from the environment's seeded numpy generator: the same seed gives the
same bits, a batch the same as its environments one by one, and the default (everything zero)
draws nothing.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env import validation as V
from formation_env.kernels import draws
from formation_env.kernels.perturb import GAMMA, MIX1, MIX2, UNIT, ZIG_F, ZIG_K, ZIG_R, ZIG_W, perturb
from formation_env.kernels.records import ROTOR_SPEED, THRUST_TORQUE, Command
from formation_env.observations import (
    ALTITUDE,
    ATTITUDE,
    NEIGHBOR_DIM,
    OBSTACLE_DIM,
    RATES,
    SLOT_ERROR,
    VELOCITY,
    ObservationLayout,
)

# The noisy quantities, in this order everywhere (units: m, m/s, rad, rad/s, m, m, m/s, m, m).
QUANTITIES = (
    "position",  # own position, as it enters the slot error (entries 0-2)
    "velocity",  # own velocity (3-5)
    "attitude",  # phi, theta, psi (9-11)
    "rate",  # attitude rates (12-14)
    "altitude",  # z (15), a sensor of its own (barometer or range finder)
    "neighbor_position",  # each neighbour's relative position (3)
    "neighbor_velocity",  # each neighbour's relative velocity (3)
    "obstacle_position",  # each obstacle's relative centre (2)
    "obstacle_radius",  # each obstacle's radius (1)
)
# Bias components per agent: (quantity, how many).
_COMPONENTS = ((0, 3), (1, 3), (2, 3), (3, 3), (4, 1), (5, 3), (6, 3), (7, 2), (8, 1))
COMPONENT_QUANTITY = np.array([q for q, k in _COMPONENTS for _ in range(k)], dtype=np.int64)
NUM_COMPONENTS = len(COMPONENT_QUANTITY)
MAX_LATENCY = 1_000  # agent steps


@dataclass(frozen=True)
class SensingNoise:
    """The sensing model's parameters (all zero: the exact, immediate observation).

    ``<quantity>`` is the white noise's standard deviation, ``<quantity>_bias`` the bias's
    stationary standard deviation (units of the quantity, see :data:`QUANTITIES`).
    """

    position: float = 0.0  # m
    velocity: float = 0.0  # m/s
    attitude: float = 0.0  # rad
    rate: float = 0.0  # rad/s
    altitude: float = 0.0  # m
    neighbor_position: float = 0.0  # m
    neighbor_velocity: float = 0.0  # m/s
    obstacle_position: float = 0.0  # m
    obstacle_radius: float = 0.0  # m
    position_bias: float = 0.0
    velocity_bias: float = 0.0
    attitude_bias: float = 0.0
    rate_bias: float = 0.0
    altitude_bias: float = 0.0
    neighbor_position_bias: float = 0.0
    neighbor_velocity_bias: float = 0.0
    obstacle_position_bias: float = 0.0
    obstacle_radius_bias: float = 0.0
    bias_time: float = 100.0  # s, the bias's correlation time tau
    observation_latency: int = 0  # agent steps
    observation_substeps: int = 0  # physics steps more, fewer than an agent step's (ctrl_dt / sim_dt)
    action_latency: int = 0  # agent steps
    action_substeps: int = 0  # physics steps more, fewer than an agent step's (ctrl_dt / sim_dt)
    level_range: tuple[float, float] = (1.0, 1.0)  # per-episode factor of every standard deviation

    def __post_init__(self) -> None:
        for name in QUANTITIES:
            for key in (name, f"{name}_bias"):
                object.__setattr__(self, key, V.non_negative(f"SensingNoise.{key}", getattr(self, key)))
        object.__setattr__(self, "bias_time", V.positive("SensingNoise.bias_time", self.bias_time))
        for key in ("observation_latency", "action_latency"):
            object.__setattr__(
                self,
                key,
                V.integer(
                    f"SensingNoise.{key}", getattr(self, key), 0, MAX_LATENCY, what=f"agent steps in [0, {MAX_LATENCY}]"
                ),
            )
        for key in ("observation_substeps", "action_substeps"):
            object.__setattr__(
                self,
                key,
                V.integer(
                    f"SensingNoise.{key}",
                    getattr(self, key),
                    0,
                    V.MAX_SUBSTEPS - 1,
                    what="physics steps, fewer than an agent step's (ctrl_dt / sim_dt)",
                ),
            )
        lo_hi = V.pair(
            "SensingNoise.level_range", self.level_range, 0.0, what="a (low, high) pair with 0 <= low <= high"
        )
        if lo_hi[0] > lo_hi[1]:
            raise V.ConfigError(f"SensingNoise.level_range must have low <= high, got {self.level_range!r}")
        object.__setattr__(self, "level_range", lo_hi)

    @property
    def white(self) -> NDArray[np.float64]:
        """The white noise's standard deviations (Q,), in QUANTITIES order."""
        return np.array([getattr(self, q) for q in QUANTITIES])

    @property
    def bias(self) -> NDArray[np.float64]:
        """The bias's stationary standard deviations (Q,), in QUANTITIES order."""
        return np.array([getattr(self, f"{q}_bias") for q in QUANTITIES])

    @property
    def noisy(self) -> bool:
        """Whether any noise or bias is on (random numbers are drawn)."""
        return bool(self.level_range[1] > 0 and (self.white.any() or self.bias.any()))

    @property
    def randomised(self) -> bool:
        """Whether the levels are drawn per episode."""
        return self.noisy and self.level_range[0] < self.level_range[1]

    @property
    def active(self) -> bool:
        """Whether the observation or the action differs from the exact, immediate one."""
        return (
            self.noisy
            or self.observation_latency > 0
            or self.observation_substeps > 0
            or self.action_latency > 0
            or self.action_substeps > 0
        )

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class EntryMaps:
    """Per observation entry (D,): its quantity (-1: exact), its bias component (-1: none) and
    the index of the presence flag of its slot (-1: an own entry)."""

    quantity: NDArray[np.int64]
    component: NDArray[np.int64]
    presence: NDArray[np.int64]


def entry_maps(layout: ObservationLayout) -> EntryMaps:
    """Which entries of ``layout``'s observation are noisy, and how (see :data:`QUANTITIES`)."""
    d = layout.dim
    quantity = np.full(d, -1, dtype=np.int64)
    component = np.full(d, -1, dtype=np.int64)
    presence = np.full(d, -1, dtype=np.int64)
    first = np.concatenate([[0], np.cumsum([k for _, k in _COMPONENTS])])  # first component of each quantity

    def put(index, q: int, comp) -> None:
        quantity[index] = q
        component[index] = first[q] + np.asarray(comp)

    for q, part in enumerate((SLOT_ERROR, VELOCITY, ATTITUDE, RATES)):
        put(np.arange(part.start, part.stop), q, np.arange(3))
    put(ALTITUDE, 4, 0)
    base = layout.neighbor_slice.start
    for k in range(layout.num_neighbors):
        c0 = base + NEIGHBOR_DIM * k
        put(np.arange(c0, c0 + 3), 5, np.arange(3))
        put(np.arange(c0 + 3, c0 + 6), 6, np.arange(3))
        presence[c0 : c0 + 6] = c0 + 6
    base = layout.obstacle_slice.start
    for k in range(layout.num_obstacles):
        c0 = base + OBSTACLE_DIM * k
        put(np.arange(c0, c0 + 2), 7, np.arange(2))
        put(c0 + 2, 8, 0)
        presence[c0 : c0 + 3] = c0 + 3
    return EntryMaps(quantity, component, presence)


def hold_action(command: Command, mass: float, g: float, dim: int, hover_speed: float = 0.0) -> NDArray[np.float64]:
    """The kernel action (dim,) that holds the quadrotor: zeros (a setpoint at itself), for
    ``thrust_torque`` the hover thrust ``m g`` and zero torques, for ``rotor_speed`` every rotor
    at ``hover_speed`` (rad/s, the speed at which four rotors hold ``m g``)."""
    a = np.zeros(dim)
    if command.mode == THRUST_TORQUE:
        a[0] = (mass * g - command.offset[0]) / command.scale[0]
    elif command.mode == ROTOR_SPEED:
        a[:] = (hover_speed - command.offset) / command.scale
    return a


class Sensing:
    """The sensing state of a batch of ``num_envs`` environments of ``num_agents`` agents: the
    noise levels of each episode, the biases, the random streams, and the two latency rings."""

    def __init__(
        self,
        noise: SensingNoise,
        layout: ObservationLayout,
        num_envs: int,
        num_agents: int,
        agent_dt: float,
        hold: Callable[[int], NDArray[np.float64]],
    ):
        """``hold(dim)``: the kernel action (dim,) applied before an episode has ``action_latency``
        actions (:func:`hold_action`)."""
        self.noise = noise
        self.num_envs, self.num_agents = b, n = num_envs, num_agents
        self.maps = entry_maps(layout)
        # Which levels are drawn at all: the config's nonzero ones (so the draws depend on the config only).
        self.white_on = noise.white > 0
        self.bias_on = noise.bias[COMPONENT_QUANTITY] > 0
        low, high = layout.limits
        self.low, self.high = np.ascontiguousarray(low), np.ascontiguousarray(high)
        self.phi = float(np.exp(-agent_dt / noise.bias_time))
        self.drive = float(np.sqrt(-np.expm1(-2.0 * agent_dt / noise.bias_time)))  # sqrt(1 - phi^2)
        q = len(QUANTITIES)
        self.scale = np.ones((b, q))  # each episode's factor of the levels
        self.white = np.zeros((b, q))
        self.bias_sd = np.zeros((b, q))
        self.bias = np.zeros((b * n, NUM_COMPONENTS))
        self.rng = np.zeros(b, dtype=np.uint64)
        self._every_env = np.arange(b)
        k_obs = noise.observation_latency
        self._obs_ring = np.zeros((k_obs + 1, b, n, layout.dim), dtype=np.float32) if k_obs else None
        self._act_ring: NDArray[np.float64] | None = None  # (k_act + 1, B N, A'), made at the first step
        self._hold = hold
        self._unheld = np.zeros(b, dtype=np.bool_)  # environments reset since the ring was made
        self._tick = 0  # agent steps taken by the batch: the rings' position

    # ----------------------------------------------------------------- reset
    def reset(self, obs: NDArray[np.float32], idx: NDArray[np.int64], generators: NDArray[np.uint64]) -> None:
        """New episodes in environments ``idx``: their levels, stream keys and biases from their
        generators (``generators``, the table of :mod:`formation_env.kernels.draws`; drawn after
        everything else the reset draws), their first observations ``obs`` (len(idx), N, D)
        perturbed in place and the rings filled."""
        nz = self.noise
        n = self.num_agents
        if nz.noisy:
            lo, hi = nz.level_range
            if nz.randomised:  # each quantity's level factor, as rng.uniform(lo, hi, Q) draws it
                q = len(QUANTITIES)
                levels = np.empty((len(idx), q))
                draws.uniforms(generators, idx, np.full(q, float(lo)), np.full(q, float(hi) - float(lo)), levels)
                self.scale[idx] = levels
            else:
                self.scale[idx] = lo
            draws.raw(generators, idx, self.rng)
            self.white[idx] = self.scale[idx] * nz.white
            self.bias_sd[idx] = self.scale[idx] * nz.bias
            flat = obs.reshape(len(idx) * n, -1)
            self._perturb(flat, idx, np.ones(len(flat), dtype=np.bool_), True)
        if self._obs_ring is not None:
            self._obs_ring[:, idx] = obs
        if self.noise.action_latency or self.noise.action_substeps:
            self._unheld[idx] = True

    def _perturb(self, flat: NDArray[np.float32], idx: NDArray[np.int64], sensed: NDArray[np.bool_], fresh: bool):
        m = self.maps
        perturb(
            flat,
            np.ascontiguousarray(idx, dtype=np.int64),
            sensed,
            fresh,
            self.bias,
            self.rng,
            self.white,
            self.bias_sd,
            self.phi,
            self.drive,
            m.quantity,
            m.component,
            m.presence,
            COMPONENT_QUANTITY,
            self.white_on,
            self.bias_on,
            self.low,
            self.high,
        )

    # ------------------------------------------------------------------ step
    def act(self, kernel_actions: NDArray[np.float64]) -> tuple[NDArray[np.float64] | None, NDArray[np.float64]]:
        """The kernel actions (B N, A') to apply in this step, ``(before, after)``: ``after`` those
        given ``action_latency`` agent steps ago (``kernel_actions`` are this step's), flown from
        physics step ``action_substeps`` of the agent step on; ``before``, flown until then, those
        given a step earlier (None without ``action_substeps``)."""
        r = self.noise.action_substeps
        k = self.noise.action_latency + 1 + (r > 0)
        if k == 1:
            return None, kernel_actions
        if self._act_ring is None:
            self._act_ring = np.zeros((k,) + kernel_actions.shape)
        ring = self._act_ring
        if self._unheld.any():  # new episodes: the hold until they have given the actions delayed
            rows = (np.flatnonzero(self._unheld)[:, None] * self.num_agents + np.arange(self.num_agents)).reshape(-1)
            ring[:, rows] = self._hold(kernel_actions.shape[1])
            self._unheld[:] = False
        t = self._tick
        ring[t % k] = kernel_actions
        after = ring[(t - self.noise.action_latency) % k]
        return (ring[(t + 1) % k] if r else None), after

    def observe(self, obs: NDArray[np.float32], active: NDArray[np.bool_]) -> NDArray[np.float32]:
        """This step's true observations (B, N, D) perturbed in place (agents ``active`` (B, N),
        those that flew), and the observations to hand out: those formed ``observation_latency``
        steps ago (zeros for agents out of the episode). Advances the rings."""
        if self.noise.noisy:
            b, n = active.shape
            self._perturb(obs.reshape(b * n, -1), self._every_env, active.reshape(-1), False)
        ring = self._obs_ring
        self._tick += 1
        if ring is None:
            return obs
        k = len(ring)
        ring[(self._tick - 1) % k] = obs
        out = ring[self._tick % k].copy()
        if not active.all():
            out[~active] = 0.0
        return out

    # ---------------------------------------------------------------- report
    def levels(self, env: int) -> dict[str, float]:
        """Environment ``env``'s noise levels this episode: per quantity, the white noise's and
        the bias's standard deviations and their factor (``<q>``, ``<q>_bias``, ``<q>_scale``)."""
        out: dict[str, float] = {}
        for k, q in enumerate(QUANTITIES):
            out[q] = float(self.white[env, k])
            out[f"{q}_bias"] = float(self.bias_sd[env, k])
            out[f"{q}_scale"] = float(self.scale[env, k])
        return out


# ------------------------------------------------------------ numpy reference
_M64 = (1 << 64) - 1


def _mix(s: int) -> int:
    z = ((s ^ (s >> 30)) * int(MIX1)) & _M64
    z = ((z ^ (z >> 27)) * int(MIX2)) & _M64
    return z ^ (z >> 31)


def normals_reference(state: int, count: int) -> tuple[NDArray[np.float64], int]:
    """``count`` standard normal deviates of the kernel's stream from ``state`` and the state
    after them, in plain Python: SplitMix64 and the same ziggurat
    (:func:`formation_env.kernels.perturb.normal`)."""
    s = int(state)
    gamma = int(GAMMA)
    out = np.empty(count)

    def nxt() -> int:
        nonlocal s
        s = (s + gamma) & _M64
        return _mix(s)

    def uni() -> float:
        return ((nxt() >> 11) + 1.0) * UNIT

    for j in range(count):
        while True:
            z = nxt()
            iz, hz = z & 127, (z >> 32) - 2**31
            x = float(hz * ZIG_W[iz])
            if abs(hz) < ZIG_K[iz]:
                break
            if iz == 0:
                while True:
                    xt = -math.log(uni()) / ZIG_R
                    y = -math.log(uni())
                    if y + y >= xt * xt:
                        break
                x = ZIG_R + xt if hz > 0 else -ZIG_R - xt
                break
            if ZIG_F[iz] + uni() * (ZIG_F[iz - 1] - ZIG_F[iz]) < math.exp(-0.5 * x * x):
                break
        out[j] = x
    return out, s


def perturb_reference(
    obs: NDArray[np.float32],
    sensed: NDArray[np.bool_],
    fresh: bool,
    bias: NDArray[np.float64],
    state: int,
    white: NDArray[np.float64],
    bias_sd: NDArray[np.float64],
    phi: float,
    drive: float,
    maps: EntryMaps,
    white_on: NDArray[np.bool_],
    bias_on: NDArray[np.bool_],
    low: NDArray,
    high: NDArray,
) -> tuple[NDArray[np.float32], NDArray[np.float64], int]:
    """The kernel's perturbation of one environment in numpy: observations ``obs`` (A, D),
    ``sensed`` (A,), biases ``bias`` (A, C), stream ``state``, levels ``white`` and ``bias_sd``
    (Q,), ``phi`` and ``drive = sqrt(1 - phi^2)``, which levels are drawn (``white_on`` (Q,),
    ``bias_on`` (C,)). Returns the new observations, biases and stream state."""
    a, d = obs.shape
    noisy = np.flatnonzero(maps.quantity >= 0)
    q = maps.quantity[noisy]
    drawn_entry = white_on[q]
    per_agent = int(bias_on.sum() + drawn_entry.sum())
    w, end = normals_reference(state, a * per_agent)
    w = w.reshape(a, per_agent)
    nb = int(bias_on.sum())
    wb = np.zeros((a, NUM_COMPONENTS))
    wb[:, bias_on] = w[:, :nb]
    we = np.zeros((a, len(noisy)))
    we[:, drawn_entry] = w[:, nb:]
    sd = bias_sd[COMPONENT_QUANTITY]
    new_bias = np.where(bias_on, sd * wb if fresh else phi * bias + drive * sd * wb, bias)
    comp = maps.component[noisy]
    value = obs[:, noisy].astype(np.float64) + white[q] * we
    value = value + np.where(comp >= 0, new_bias[:, np.maximum(comp, 0)], 0.0)
    value = np.clip(value, low[noisy].astype(np.float64), high[noisy].astype(np.float64))
    p = maps.presence[noisy]
    shown = sensed[:, None] & ((p < 0) | (obs[:, np.maximum(p, 0)] >= 0.5))
    out = obs.copy()
    out[:, noisy] = np.where(shown, value, obs[:, noisy]).astype(np.float32)
    return out, new_bias, end
