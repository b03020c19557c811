"""Setpoints from observations: the APF + PD guidance that the ``apf_residual`` action type and
the baselines share (so the baseline and the env's residual base are one function).

Everything is relative to the observing quadrotor and batch-first: ``obs`` (..., D) -> (..., 3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from formation_env import observations as O
from formation_env.apf import APFParams, clearance, select_setpoint
from formation_env.control import Gains
from formation_env.observations import ObservationLayout


def lead_time(gains: Gains) -> float:
    """With zero desired velocity the PD position loop trails a target moving at ``v`` by
    ``v kd / kp``; aiming that far ahead of the slot cancels the lag. Returns ``kd / kp`` (s)."""
    return gains.kd_x / gains.kp_x if gains.kp_x > 0 else 0.0


def led_target(obs: NDArray, lead: float) -> NDArray[np.float64]:
    """The slot target relative to the quadrotor (..., 3), ``lead`` seconds of slot velocity ahead."""
    return obs[..., O.SLOT_ERROR].astype(np.float64) + lead * obs[..., O.SLOT_VELOCITY]


def repulsors(obs: NDArray, layout: ObservationLayout, quad_radius: float):
    """The sensed repulsors of an observation: positions (..., R, 2) relative to the quadrotor,
    contact radii (..., R) and presence (..., R). Neighbours touch at two quadrotor radii,
    obstacles at their radius plus the quadrotor's."""
    nb = layout.neighbors(obs).astype(np.float64)
    ob = layout.obstacles(obs).astype(np.float64)
    rep = np.concatenate([nb[..., 0:2], ob[..., 0:2]], axis=-2)
    radii = np.concatenate([np.full(nb.shape[:-1], 2 * quad_radius), ob[..., 2] + quad_radius], axis=-1)
    mask = np.concatenate([nb[..., 6], ob[..., 3]], axis=-1) > 0.5
    return rep, radii, mask


def safe_setpoint(reps: tuple, params: APFParams, proposed: NDArray, fallback: NDArray,
                  samples: int = 4) -> NDArray[np.float64]:
    """``proposed`` setpoints (..., 3) where the straight line to them keeps clear of every sensed
    repulsor (``reps``, from :func:`repulsors`) and they end at least ``params.margin`` from its
    surface (the APF's admissibility); ``fallback`` elsewhere. The line is checked at ``samples``
    points."""
    rep, radii, mask = reps
    frac = np.arange(1, samples + 1) / samples
    line = proposed[..., None, :2] * frac[:, None]  # (..., S, 2), the quadrotor at the origin
    clear = clearance(line, rep, radii, mask)
    ok = (clear[..., :-1].min(axis=-1, initial=np.inf) >= 0.0) & (clear[..., -1] >= params.margin)
    return np.where(ok[..., None], proposed, fallback)


def apf_setpoint(obs: NDArray, layout: ObservationLayout, quad_radius: float, params: APFParams,
                 lead: float, with_active: bool = False, reps: tuple | None = None):
    """The paper's APF + PD setpoint relative to the quadrotor (..., 3), from its observation.

    Repulsors are what the observation holds (:func:`repulsors`; pass ``reps`` if already made);
    the altitude is the slot's. With ``with_active``, also whether the AP search ran (a repulsor
    was near), (...).
    """
    rep, radii, mask = repulsors(obs, layout, quad_radius) if reps is None else reps
    target = led_target(obs, lead)
    sp_xy, active = select_setpoint(target[..., :2], rep, radii, mask, params)
    sp = np.concatenate([sp_xy, target[..., 2:3]], axis=-1)
    return (sp, active) if with_active else sp
