"""Setpoints from observations: the APF + PD guidance that the ``apf_residual`` action type and
the baselines share (so the baseline and the env's residual base are one function).

Everything is relative to the observing quadrotor and batch-first: ``obs`` (..., D) -> (..., 3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from formation_env import observations as O
from formation_env.apf import APFParams, select_setpoint
from formation_env.control import Gains
from formation_env.observations import ObservationLayout


def lead_time(gains: Gains) -> float:
    """With zero desired velocity the PD position loop trails a target moving at ``v`` by
    ``v kd / kp``; aiming that far ahead of the slot cancels the lag. Returns ``kd / kp`` (s)."""
    return gains.kd_x / gains.kp_x if gains.kp_x > 0 else 0.0


def led_target(obs: NDArray, lead: float) -> NDArray[np.float64]:
    """The slot target relative to the quadrotor (..., 3), ``lead`` seconds of slot velocity ahead."""
    return obs[..., O.SLOT_ERROR].astype(np.float64) + lead * obs[..., O.SLOT_VELOCITY]


def apf_setpoint(obs: NDArray, layout: ObservationLayout, quad_radius: float, params: APFParams,
                 lead: float, with_active: bool = False):
    """The paper's APF + PD setpoint relative to the quadrotor (..., 3), from its observation.

    Repulsors are what the observation holds: the neighbours (contact radius two quadrotor radii)
    and the obstacles (their radius plus the quadrotor's); the altitude is the slot's. With
    ``with_active``, also whether the AP search ran (a repulsor was near), (...).
    """
    nb = layout.neighbors(obs).astype(np.float64)
    ob = layout.obstacles(obs).astype(np.float64)
    rep = np.concatenate([nb[..., 0:2], ob[..., 0:2]], axis=-2)
    radii = np.concatenate([np.full(nb.shape[:-1], 2 * quad_radius), ob[..., 2] + quad_radius], axis=-1)
    mask = np.concatenate([nb[..., 6], ob[..., 3]], axis=-1) > 0.5
    target = led_target(obs, lead)
    sp_xy, active = select_setpoint(target[..., :2], rep, radii, mask, params)
    sp = np.concatenate([sp_xy, target[..., 2:3]], axis=-1)
    return (sp, active) if with_active else sp
