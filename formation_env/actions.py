"""Action types: one object per way an agent acts, asked by the config, the core and the baselines.

An action type owns its dimension, its default agent step, the kernel command mode with its
scaling, any per-step cache it needs, and the inverse the baselines use (a position setpoint
relative to the quadrotor -> the action that flies it). Actions are ``Box(-1, 1)`` and clipped.

==================  ===  ==========  ==========================================================
name                dim  agent step  action
==================  ===  ==========  ==========================================================
``position``        3    0.1 s       setpoint offset ``a * (pxy, pxy, pz)`` from the quadrotor
                                     (``position_range``), flown by the PD cascade
``thrust_torque``   4    0.02 s      ``u1 = (a0 + 1) u1_max / 2``, ``u2, u3 = a * max_torque_xy``,
                                     ``u4 = a3 * max_torque_z``, held over the step
``apf_residual``    3    0.1 s       a correction ``a * (rxy, rxy, rz)`` (``residual_range``) of the
                                     APF + PD setpoint (``residual_base``), acting where the gate
                                     opens (``residual_gate``)
``rotor_speed``     4    0.01 s      rotor speed commands ``w_i = mid + a_i half`` (``mid``, ``half``
                                     of ``[rotors.speed_min, rotors.speed_max]``), held over the
                                     step; rotor-level airframes only
==================  ===  ==========  ==========================================================

A new action type is one subclass of :class:`ActionType` registered in :data:`ACTION_TYPES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env import observations as O
from formation_env.airframes import mixer, rotor_command
from formation_env.control import pd_control
from formation_env.dynamics import ATT, RATES, STATE_DIM, VEL, Z
from formation_env.guidance import repulsors, residual_guidance, safe_setpoint
from formation_env.kernels.records import POSITION, ROTOR_SPEED, THRUST_TORQUE, Command
from formation_env.observations import ObservationLayout


class ActionType:
    """How an agent's action becomes the command the compiled integrator flies.

    ``config`` arguments are :class:`formation_env.config.FormationConfig` instances.
    """

    name: str = ""
    dim: int = 0
    default_ctrl_dt: float = 0.1  # s, the agent step when ctrl_dt is not given
    observes_guidance: bool = False  # the observation ends with the guidance entries
    rotor_level: bool = False  # commands rotors: for rotor-level airframes only
    reads_position: bool = False  # kernel_actions is given where the quadrotors are (``position``)

    def command(self, config: Any) -> Command:
        """The kernel's command mode, scale and offset."""
        raise NotImplementedError

    def new_cache(self, num_envs: int, num_agents: int, layout: ObservationLayout) -> Any:
        """What the action type keeps between steps of a batch (None: nothing)."""
        return None

    def observed(self, obs: NDArray[np.float32], cache: Any, envs: Any, config: Any) -> None:
        """A new observation (len(envs), N, D) of environments ``envs`` was made: fill in the
        entries the action type owns and update ``cache`` for them (None: a look that changes
        nothing, as :meth:`formation_env.core.FormationCore.observe`)."""

    def kernel_actions(
        self, actions: NDArray[np.float64], cache: Any, config: Any, position: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """The checked actions (B, N, A), C-contiguous, as the kernel's per-agent inputs (B N, A');
        ``position`` (B, N, 2), where the quadrotors are in the plane, is given to the action types
        that read it (``reads_position``) and to no other, so that one written without it still flies."""
        b, n = actions.shape[:2]
        return actions.reshape(b * n, -1)

    def from_setpoint(self, setpoint: NDArray, obs: NDArray, config: Any) -> NDArray[np.float32]:
        """The action (..., dim) that flies the position ``setpoint`` (..., 3), relative to the
        quadrotor, from observations ``obs`` (..., D): the baselines' inverse."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<action type {self.name!r}>"


def _position_scale(config: Any) -> NDArray[np.float64]:
    pxy, pz = config.position_range
    return np.array([pxy, pxy, pz, 0.0])


class PositionAction(ActionType):
    name = "position"
    dim = 3

    def command(self, config: Any) -> Command:
        return Command(POSITION, _position_scale(config), np.zeros(4))

    def from_setpoint(self, setpoint: NDArray, obs: NDArray, config: Any) -> NDArray[np.float32]:
        return np.clip(setpoint / _position_scale(config)[:3], -1.0, 1.0).astype(np.float32)


class ThrustTorqueAction(ActionType):
    name = "thrust_torque"
    dim = 4
    default_ctrl_dt = 0.02  # raw thrust and torques need a faster loop to stabilise the attitude

    def command(self, config: Any) -> Command:
        half = 0.5 * config.limits.max_thrust(config.quad)
        lim = config.limits
        return Command(
            THRUST_TORQUE,
            np.array([half, lim.max_torque_xy, lim.max_torque_xy, lim.max_torque_z]),
            np.array([half, 0.0, 0.0, 0.0]),
        )

    def from_setpoint(self, setpoint: NDArray, obs: NDArray, config: Any) -> NDArray[np.float32]:
        """The PD cascade (evaluated once per agent step) on the observed state, the quadrotor at
        the horizontal origin; on a rotor-level airframe led by the observed rotor speeds
        (:func:`_led_rotor_speeds`) and mixed back to thrust and torques."""
        u = _pd_on_observation(setpoint, obs, config)
        if config.observes_rotor_speeds:
            r = config.rotors
            w1, w2, w3, w4 = _led_rotor_speeds(u, obs, config)
            u = np.stack(mixer(w1, w2, w3, w4, r.arm_offset, r.thrust_lin, r.thrust_quad, r.torque_ratio), axis=-1)
        lim = config.limits  # the inverse of command(): u1 = (a0 + 1) u1_max / 2, the torques a * max
        a = np.stack(
            [
                2.0 * u[..., 0] / lim.max_thrust(config.quad) - 1.0,
                u[..., 1] / lim.max_torque_xy,
                u[..., 2] / lim.max_torque_xy,
                u[..., 3] / lim.max_torque_z,
            ],
            axis=-1,
        )
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def _pd_on_observation(setpoint: NDArray, obs: NDArray, config: Any) -> NDArray[np.float64]:
    """``u1..u4`` (..., 4) of the config's PD cascade on the observed state, the quadrotor at the
    horizontal origin, for the position ``setpoint`` relative to it."""
    state = np.zeros(obs.shape[:-1] + (STATE_DIM,))
    state[..., Z] = obs[..., O.ALTITUDE]
    state[..., VEL] = obs[..., O.VELOCITY]
    state[..., ATT] = obs[..., O.ATTITUDE]
    state[..., RATES] = obs[..., O.RATES]
    target = np.array(setpoint, dtype=np.float64)
    target[..., 2] += state[..., Z]
    return pd_control(state, target, config.gains, config.limits, config.quad)


class RotorSpeedAction(ActionType):
    """Normalised rotor speed commands: ``a_i`` in [-1, 1] spans ``[speed_min, speed_max]``; each
    rotor follows its command through the motor's first-order lag (rotor-level airframes)."""

    name = "rotor_speed"
    dim = 4
    default_ctrl_dt = 0.01  # the motor and attitude dynamics need a fast loop (as thrust_torque)
    rotor_level = True

    def command(self, config: Any) -> Command:
        r = config.rotors
        mid, half = r.speed_mid_half
        return Command(ROTOR_SPEED, np.full(4, half), np.full(4, mid))

    def from_setpoint(self, setpoint: NDArray, obs: NDArray, config: Any) -> NDArray[np.float32]:
        """The PD cascade on the observed state (as ``thrust_torque``), through the inverse mixer
        and the rotor-speed loop on the observed rotor speeds (:func:`_led_rotor_speeds`; a
        rotor-level airframe, the only one this action flies, observes them)."""
        mid, half = config.rotors.speed_mid_half
        w = _led_rotor_speeds(_pd_on_observation(setpoint, obs, config), obs, config)
        return np.clip((np.stack(w, axis=-1) - mid) / half, -1.0, 1.0).astype(np.float32)


def _led_rotor_speeds(u: NDArray, obs: NDArray, config: Any) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Rotor speed commands (four arrays, rad/s) for ``u1..u4`` (..., 4): the inverse mixer's
    speeds led by the observed ones as the cascade's rotor-speed loop leads them in the kernel,
    ``w + (motor_tau / speed_loop_tau) (w_des - w)`` within the rotors' range, here once per
    agent step (:mod:`formation_env.airframes`)."""
    r = config.rotors
    mid, half = r.speed_mid_half
    seen = mid + half * obs[..., config.observation_layout.rotor_slice].astype(np.float64)
    want = rotor_command(
        u[..., 0], u[..., 1], u[..., 2], u[..., 3], r.arm_offset, r.thrust_lin, r.thrust_quad,
        r.torque_ratio, r.speed_min, r.speed_max,
    )  # fmt: skip
    lead = r.motor_tau / r.speed_loop_tau
    w1, w2, w3, w4 = (
        np.clip(seen[..., k] + lead * (want[k] - seen[..., k]), r.speed_min, r.speed_max) for k in range(4)
    )
    return w1, w2, w3, w4


@dataclass
class ResidualCache:
    """What the APF search made of a batch's last observation (which shows the first two), for
    the next step: the setpoint relative to the quadrotor (B, N, 3), whether the correction acts
    (B, N), the sensed repulsors (positions (B, N, R, 2), contact radii and presence (B, N, R),
    neighbours first) and the neighbours' relative velocities (B, N, K, 2)."""

    base: NDArray[np.float64]
    acts: NDArray[np.bool_]
    repulsors: NDArray[np.float64]
    radii: NDArray[np.float64]
    present: NDArray[np.bool_]
    neighbor_velocity: NDArray[np.float64]

    def store(self, envs: Any, base: NDArray, acts: NDArray, reps: tuple, neighbor_velocity: NDArray) -> None:
        fields = (self.base, self.acts, self.repulsors, self.radii, self.present, self.neighbor_velocity)
        for cached, new in zip(fields, (base, acts, *reps, neighbor_velocity)):
            cached[envs] = new

    def shield_repulsors(self, config: Any) -> tuple[NDArray, NDArray, NDArray]:
        """The repulsors ``residual_safety`` checks a correction against: the sensed ones, each
        neighbour ``residual_neighbor_margin`` larger."""
        if not config.residual_neighbor_margin:
            return self.repulsors, self.radii, self.present
        radii = self.radii.copy()
        radii[..., : self.neighbor_velocity.shape[-2]] += config.residual_neighbor_margin
        return self.repulsors, radii, self.present

    def closing(self, radii: NDArray, horizon: float) -> NDArray[np.bool_]:
        """(B, N): whether a sensed neighbour that is closing in comes within its contact radius
        (``radii``'s first K) in the plane within ``horizon`` s if both keep their present
        velocities (one already that near but moving away does not count: holding would keep it)."""
        k = self.neighbor_velocity.shape[-2]
        p, v = self.repulsors[..., :k, :], self.neighbor_velocity
        approach = -(p * v).sum(axis=-1)  # > 0 while closing in
        t = np.clip(approach / np.maximum((v * v).sum(axis=-1), 1e-12), 0.0, horizon)  # the closest approach
        nearest = np.linalg.norm(p + t[..., None] * v, axis=-1)
        return np.any(self.present[..., :k] & (approach > 0.0) & (nearest < radii[..., :k]), axis=-1)


def geofenced(
    setpoint: NDArray[np.float64], base: NDArray[np.float64], position: NDArray[np.float64], bounds: Any, margin: float
) -> NDArray[np.float64]:
    """Corrected setpoints (..., 2) in the plane, relative to quadrotors at ``position`` (..., 2),
    kept ``margin`` inside the x and y faces of ``bounds`` (a :class:`formation_env.world.Bounds`),
    each coordinate no further out than the base setpoint ``base`` where that already lies beyond:
    a quadrotor that leaves the volume does so on the base's setpoint, never on a correction. The
    position is the one the kernel flies a position setpoint from (the vehicle's own)."""
    box = bounds.as_array()[:2]
    low, high = box[:, 0] + margin - position, box[:, 1] - margin - position
    return np.clip(setpoint, np.minimum(low, base), np.maximum(high, base))


def _residual_scale(config: Any) -> NDArray[np.float64]:
    rxy, rz = config.residual_range
    return np.array([rxy, rxy, rz])


class APFResidualAction(ActionType):
    """A learned correction of the APF + PD setpoint (``residual_base``: the paper's, or the same
    kept to a line of sight), acting where the AP search runs (``residual_gate="search"``) or
    only where its setpoint is not the slot target (``"diverted"``); elsewhere the setpoint is
    the base's, so the formation's precision at its slots is the base's too."""

    name = "apf_residual"
    dim = 3
    observes_guidance = True
    reads_position = True  # residual_geofence measures from where the quadrotor is

    def command(self, config: Any) -> Command:
        return Command(POSITION, _position_scale(config), np.zeros(4))

    def new_cache(self, num_envs: int, num_agents: int, layout: ObservationLayout) -> ResidualCache:
        b, n, r = num_envs, num_agents, layout.num_neighbors + layout.num_obstacles
        return ResidualCache(
            np.zeros((b, n, 3)),
            np.zeros((b, n), dtype=bool),
            np.zeros((b, n, r, 2)),
            np.zeros((b, n, r)),
            np.zeros((b, n, r), dtype=bool),
            np.zeros((b, n, layout.num_neighbors, 2)),
        )

    def observed(self, obs: NDArray[np.float32], cache: ResidualCache | None, envs: Any, config: Any) -> None:
        """The base setpoint and the gate of each observation, written into its guidance entries
        (agents not sensed, all-zero observations, get a zero setpoint and no correction)."""
        layout = config.observation_layout
        reps = repulsors(obs, layout, config.quad_radius)
        base, acts = residual_guidance(obs, layout, config, reps)
        g = layout.guidance_slice
        low, high = layout.limits
        obs[..., g.start : g.start + 3] = np.clip(base, low[g][:3], high[g][:3])
        obs[..., g.start + 3] = acts
        if cache is not None:
            velocity = layout.neighbors(obs)[..., O.NEIGHBOR_VELOCITY : O.NEIGHBOR_VELOCITY + 2]
            cache.store(envs, base, acts, reps, velocity)

    def kernel_actions(
        self,
        actions: NDArray[np.float64],
        cache: ResidualCache,
        config: Any,
        position: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        """The base setpoint from the observation the agents just had, corrected where the gate
        is open, and kept to the APF's own admissibility with ``residual_safety`` (and to
        ``residual_clearance``, with the neighbours as :meth:`ResidualCache.shield_repulsors` counts them),
        and inside the flight volume with ``residual_geofence`` (:func:`geofenced`)."""
        b, n = actions.shape[:2]
        setpoint = cache.base + np.clip(actions, -1.0, 1.0) * _residual_scale(config) * cache.acts[..., None]
        if config.residual_safety:
            reps = cache.shield_repulsors(config)
            setpoint = safe_setpoint(
                reps, config.residual_apf, setpoint, cache.base, clearance=config.residual_clearance
            )
            if config.residual_neighbor_horizon:  # a setpoint line does not stop a quadrotor closing fast
                setpoint[cache.closing(reps[1], config.residual_neighbor_horizon), :2] = 0.0
        if config.residual_geofence is not None:
            if position is None:
                raise ValueError("residual_geofence needs the quadrotors' positions (B, N, 2); got position=None")
            setpoint[..., :2] = geofenced(
                setpoint[..., :2], cache.base[..., :2], position, config.bounds, config.residual_geofence
            )
        return (setpoint / _position_scale(config)[:3]).reshape(b * n, -1)

    def from_setpoint(self, setpoint: NDArray, obs: NDArray, config: Any) -> NDArray[np.float32]:
        base = residual_guidance(obs, config.observation_layout, config)[0]
        return np.clip((setpoint - base) / _residual_scale(config), -1.0, 1.0).astype(np.float32)


ACTION_TYPES: dict[str, ActionType] = {
    a.name: a for a in (PositionAction(), ThrustTorqueAction(), APFResidualAction(), RotorSpeedAction())
}


def action_type(name: str) -> ActionType:
    """The action type called ``name``; a ValueError lists the valid names."""
    try:
        return ACTION_TYPES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown action_type {name!r}; valid: {list(ACTION_TYPES)}") from None
