"""Setpoints from observations: the APF + PD guidance that the ``apf_residual`` action type and
the baselines share (so the baseline and the env's residual base are one function), and its
line-of-sight variant (:func:`line_of_sight`, not the paper's).

Everything is relative to the observing quadrotor and batch-first: ``obs`` (..., D) -> (..., 3).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from formation_env import observations as O
from formation_env.apf import APFParams, clearance, select_setpoint
from formation_env.control import Gains
from formation_env.observations import ObservationLayout

# The sensed repulsors of observations: positions (..., R, 2), contact radii and presence (..., R).
Repulsors = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]

# What an apf_residual action corrects: the paper's APF + PD setpoint, or the same kept to a
# clear line of sight (line_of_sight, not the paper's).
RESIDUAL_BASES = ("apf", "apf_los")
# Where an apf_residual correction acts: wherever the AP search runs ("search": a repulsor is near),
# or only where its setpoint is not the slot target ("diverted": the search turned the quadrotor
# away from the straight line to its slot, so a formation at rest between near neighbours keeps
# the base's precision).
RESIDUAL_GATES = ("search", "diverted")


def lead_time(gains: Gains) -> float:
    """With zero desired velocity the PD position loop trails a target moving at ``v`` by
    ``v kd / kp``; aiming that far ahead of the slot cancels the lag. Returns ``kd / kp`` (s)."""
    return gains.kd_x / gains.kp_x if gains.kp_x > 0 else 0.0


def led_target(obs: NDArray, lead: float) -> NDArray[np.float64]:
    """The slot target relative to the quadrotor (..., 3), ``lead`` seconds of slot velocity ahead."""
    return obs[..., O.SLOT_ERROR].astype(np.float64) + lead * obs[..., O.SLOT_VELOCITY]


def repulsors(obs: NDArray, layout: ObservationLayout, quad_radius: float) -> Repulsors:
    """The sensed repulsors of an observation: positions (..., R, 2) relative to the quadrotor,
    contact radii (..., R) and presence (..., R). Neighbours touch at two quadrotor radii,
    obstacles at their radius plus the quadrotor's."""
    nb = layout.neighbors(obs).astype(np.float64)
    ob = layout.obstacles(obs).astype(np.float64)
    nb_xy = nb[..., O.NEIGHBOR_POSITION : O.NEIGHBOR_POSITION + 2]  # the APF acts in the plane
    ob_xy = ob[..., O.OBSTACLE_CENTRE : O.OBSTACLE_CENTRE + 2]
    rep = np.concatenate([nb_xy, ob_xy], axis=-2)
    contact = ob[..., O.OBSTACLE_RADIUS] + quad_radius
    radii = np.concatenate([np.full(nb.shape[:-1], 2 * quad_radius), contact], axis=-1)
    mask = np.concatenate([nb[..., O.NEIGHBOR_PRESENT], ob[..., O.OBSTACLE_PRESENT]], axis=-1) > 0.5
    return rep, radii, mask


def safe_setpoint(
    reps: Repulsors,
    params: APFParams,
    proposed: NDArray,
    fallback: NDArray,
    samples: int = 4,
    clearance: float = 0.0,
) -> NDArray[np.float64]:
    """``proposed`` setpoints (..., 3) where the straight line to them keeps clear of every sensed
    repulsor (``reps``, from :func:`repulsors`) and they end at least ``params.margin`` from its
    surface (the APF's admissibility); ``fallback`` elsewhere. The line is checked at ``samples``
    points.

    ``clearance`` > 0 (m): the line must also keep at least ``clearance`` from every contact
    surface, or as much as the line to ``fallback`` keeps where that is less. So a correction
    never takes a quadrotor closer to a repulsor than its base setpoint does, nor within
    ``clearance`` where the base keeps more; where the base itself passes closer (deep in a trap)
    the correction may go as close as it."""
    ends = proposed[..., None, :2] if clearance <= 0.0 else np.stack([proposed[..., :2], fallback[..., :2]], axis=-2)
    lines = _along_lines(ends, reps, samples)  # (..., 1 or 2, S): the proposed line (and the fallback's)
    clear = lines[..., 0, :]
    ok = (clear[..., :-1].min(axis=-1, initial=np.inf) >= 0.0) & (clear[..., -1] >= params.margin)
    if clearance > 0.0:
        ok &= clear.min(axis=-1) >= np.minimum(clearance, lines[..., 1, :].min(axis=-1))
    return np.where(ok[..., None], proposed, fallback)


def apf_setpoint(
    obs: NDArray,
    layout: ObservationLayout,
    quad_radius: float,
    params: APFParams,
    lead: float,
    with_active: bool = False,
    reps: Repulsors | None = None,
    los: bool = False,
):
    """The paper's APF + PD setpoint relative to the quadrotor (..., 3), from its observation;
    with ``los``, kept to a clear line of sight (:func:`line_of_sight`, not the paper's).

    Repulsors are what the observation holds (:func:`repulsors`; pass ``reps`` if already made);
    the altitude is the slot's. With ``with_active``, also whether the AP search ran (a repulsor
    was near), (...).
    """
    reps = repulsors(obs, layout, quad_radius) if reps is None else reps
    target = led_target(obs, lead)
    rep, radii, mask = reps
    sp_xy, active = select_setpoint(target[..., :2], rep, radii, mask, params)
    sp = np.concatenate([sp_xy, target[..., 2:3]], axis=-1)
    if los:
        sp = line_of_sight(sp, active, reps, params)
    return (sp, active) if with_active else sp


def _along_lines(points: NDArray, reps: Repulsors, samples: int) -> NDArray[np.float64]:
    """Clearance (..., P, S) from the sensed repulsors ``reps`` (:func:`repulsors`) at ``samples``
    evenly spaced points of the straight lines from the quadrotor (the origin) to ``points``
    (..., P, 2), each line's end last."""
    frac = np.arange(1, samples + 1) / samples
    line = points[..., :, None, :] * frac[:, None]  # (..., P, S, 2)
    flat = line.reshape(*line.shape[:-3], -1, 2)
    return clearance(flat, *reps).reshape(line.shape[:-1])


def line_clearance(points: NDArray, reps: Repulsors, samples: int = 8) -> NDArray[np.float64]:
    """Least clearance (..., P) of the straight lines from the quadrotor (the origin) to ``points``
    (..., P, 2) from the sensed repulsors ``reps`` (:func:`repulsors`), checked at ``samples``
    evenly spaced points of each line, its end included."""
    return _along_lines(points, reps, samples).min(axis=-1)


@functools.lru_cache(maxsize=8)
def _rings(step: float, ring_points: int) -> NDArray[np.float64]:
    """The line-of-sight candidates' rings (2 ring_points, 2): at ``step`` and half of it."""
    ang = np.arange(ring_points) * (2 * np.pi / ring_points)
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    rings = np.concatenate([step * unit, 0.5 * step * unit])
    rings.flags.writeable = False
    return rings


def line_of_sight(
    setpoint: NDArray, active: NDArray, reps: Repulsors, params: APFParams, samples: int = 8, ring_points: int = 24
) -> NDArray[np.float64]:
    """The APF setpoints (..., 3) kept to a clear line of sight: not the paper's method.

    The AP search admits a point by its own clearance (``params.margin``), so the straight line
    to it can cut an obstacle's edge, and the quadrotor, which flies that line, grazes it. Where
    the search ran (``active``) and the line to the setpoint comes within ``params.margin`` of a
    sensed repulsor, the setpoint becomes, of the candidates (it shortened to 2/3 and 1/3, rings
    of ``ring_points`` points at the AP step and half of it), the one nearest to it whose line
    keeps that margin; if none does, the one whose line keeps the most clearance. Elsewhere the
    setpoint is unchanged (so a clear line gives exactly the APF's setpoint).
    """
    rep, radii, mask = reps
    lead = setpoint.shape[:-1]
    out = np.array(setpoint, dtype=np.float64).reshape(-1, 3)
    rep, radii, mask = rep.reshape(len(out), -1, 2), radii.reshape(len(out), -1), mask.reshape(len(out), -1)
    fix = np.asarray(active).reshape(-1) & (
        line_clearance(out[:, None, :2], (rep, radii, mask), samples)[:, 0] < params.margin
    )
    if fix.any():
        rows = (rep[fix], radii[fix], mask[fix])
        base = out[fix, :2]
        rings = _rings(params.step, ring_points)
        cand = np.concatenate(
            [base[:, None, :] * np.array([2 / 3, 1 / 3])[:, None], np.broadcast_to(rings, (len(base),) + rings.shape)],
            axis=1,
        )  # (F, C, 2)
        clear = line_clearance(cand, rows, samples)
        ok = clear >= params.margin
        dist = np.where(ok, np.linalg.norm(cand - base[:, None, :], axis=-1), np.inf)
        pick = np.where(ok.any(axis=-1), np.argmin(dist, axis=-1), np.argmax(clear, axis=-1))
        out[fix, :2] = np.take_along_axis(cand, pick[:, None, None], axis=1)[:, 0, :]
    return out.reshape(lead + (3,))


def residual_guidance(obs: NDArray, layout: ObservationLayout, config, reps: Repulsors | None = None):
    """``apf_residual``: the setpoint an action corrects (..., 3), relative to the quadrotor
    (``config.residual_base``: the APF + PD one, or it kept to a line of sight), and whether the
    correction acts (...) (``config.residual_gate``: where the AP search runs, or only where it
    has also left the slot target). With ``config.residual_base_obstacles``, the base senses only
    that many obstacles, nearest first (the observation's order); ``reps``, if given, stays whole.
    ``config`` is a :class:`formation_env.config.FormationConfig`."""
    lead = lead_time(config.gains)
    reps = repulsors(obs, layout, config.quad_radius) if reps is None else reps
    if config.residual_base_obstacles is not None:  # the base senses only the nearest obstacles
        rep, radii, mask = reps
        mask = mask.copy()
        mask[..., layout.num_neighbors + config.residual_base_obstacles :] = False
        reps = (rep, radii, mask)
    base, near = apf_setpoint(
        obs, layout, config.quad_radius, config.residual_apf, lead, True, reps, los=config.residual_base == "apf_los"
    )
    if config.residual_gate == "diverted":  # the search picks the target itself exactly when it keeps the course
        near = near & np.any(base[..., :2] != led_target(obs, lead)[..., :2], axis=-1)
    return base, near
