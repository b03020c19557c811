"""Artificial potential field (eqs. 17-20) and the paper's artificial-point (AP) search.

Everything is in the horizontal plane and relative to the quadrotor (its position is the
origin), batch-first: leading dimensions ``...`` are any batch, e.g. ``(B, N)``.

Cost of a point ``p`` (eq. 18): ``J(p) = J_obs(p) + J_T(p)`` with

* eq. 19, one term per repulsor: ``a_o exp(-mu_o s^2)``, where ``s`` is the *surface* distance
  ``max(|p - c| - R, 0)`` and ``R`` the repulsor's contact radius (obstacle radius plus the
  quadrotor's own, or twice the quadrotor radius for another quadrotor). With ``R = 0`` this is
  the printed equation; with it, the field keeps its shape for any obstacle size.
* eq. 20: ``-a_T exp(-mu_T |p - T|^2)``. Correction 4 of the notes: the paper prints ``a_o, mu_o``
  in this term; the text means ``a_T, mu_T``.

Defaults are the paper's: ``a_o = a_T = 1``, ``mu_o = mu_T = 4`` per m^2.

The AP search, where the paper's flowchart is not in its text, decided here:

1. *Detection.* Repulsors are what the sensor reports (the env's observation: obstacles and other
   quadrotors within the sensing radius). The search is active when the repulsive potential at
   the quadrotor exceeds ``activation`` (0.05 by default: surface distance under about 0.87 m);
   otherwise the quadrotor flies straight for its target (setpoint = target).
2. *Candidates.* ``num_points`` APs on a ring of radius ``step`` around the quadrotor, evenly
   spaced from the direction of the target; the target itself is a candidate too when it lies
   within ``step`` (so the search can settle on it instead of circling it).
3. *Admissible points.* An AP less than ``margin`` (0.1 m) from a repulsor's contact surface is
   no candidate: with the paper's equal depths of repulsor and target (``a_o = a_T``), the sum
   alone lets a quadrotor whose slot runs into an obstacle follow it in.
4. *Criteria.* For each candidate, the distance error ``e_d = |AP - T| - |now - T|`` and the
   potential error ``e_J = J(AP) - J(now)``. Among admissible candidates with both errors
   negative, the one with the smallest ``e_d + e_J``; if there is none, the admissible one with
   the smallest ``e_d + e_J`` (a sideways or backward step around the obstacle); if no AP is
   admissible, the one with the most clearance (an escape). Ties go to the first candidate, i.e.
   the one closest to the target direction, counter-clockwise first.
5. *Several obstacles* simply add in ``J_obs``; other quadrotors are repulsors of the same form.

The target term ``J_T`` is narrow (2% at 1 m): the distance criterion does the long-range work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.validation import integer, non_negative, positive


@dataclass(frozen=True)
class APFParams:
    """Parameters of eqs. 19-20 and of the AP search."""

    a_obs: float = 1.0
    mu_obs: float = 4.0  # 1/m^2
    a_target: float = 1.0
    mu_target: float = 4.0  # 1/m^2
    num_points: int = 16  # APs on the ring
    step: float = 0.75  # m, ring radius
    activation: float = 0.05  # repulsive potential above which the search runs
    margin: float = 0.1  # m, least surface clearance of an admissible AP

    def __post_init__(self) -> None:
        object.__setattr__(self, "margin", non_negative("APFParams.margin", self.margin))
        for name in ("a_obs", "mu_obs", "a_target", "mu_target", "step", "activation"):
            object.__setattr__(self, name, positive(f"APFParams.{name}", getattr(self, name)))
        object.__setattr__(self, "num_points", integer("APFParams.num_points", self.num_points, 3, 3600))


def clearance(points: ArrayLike, repulsors: ArrayLike, radii: ArrayLike, mask: ArrayLike) -> NDArray[np.float64]:
    """Least surface distance (..., P) in m from ``points`` (..., P, 2) to the present repulsors (+inf if none)."""
    p = np.asarray(points, dtype=np.float64)
    c = np.asarray(repulsors, dtype=np.float64)
    d = (
        np.linalg.norm(p[..., :, None, :] - c[..., None, :, :], axis=-1)
        - np.asarray(radii, dtype=np.float64)[..., None, :]
    )
    return np.where(np.asarray(mask, dtype=bool)[..., None, :], d, np.inf).min(axis=-1, initial=np.inf)


def repulsive_potential(
    points: ArrayLike, repulsors: ArrayLike, radii: ArrayLike, mask: ArrayLike, params: APFParams = APFParams()
) -> NDArray[np.float64]:
    """Eq. 19 summed over repulsors: ``points`` (..., P, 2), ``repulsors`` (..., R, 2), ``radii`` and ``mask`` (..., R) -> (..., P)."""
    p = np.asarray(points, dtype=np.float64)
    c = np.asarray(repulsors, dtype=np.float64)
    d = np.linalg.norm(p[..., :, None, :] - c[..., None, :, :], axis=-1)
    s = np.maximum(d - np.asarray(radii, dtype=np.float64)[..., None, :], 0.0)
    j = params.a_obs * np.exp(-params.mu_obs * s * s)
    return np.where(np.asarray(mask, dtype=bool)[..., None, :], j, 0.0).sum(axis=-1)


def target_potential(points: ArrayLike, target: ArrayLike, params: APFParams = APFParams()) -> NDArray[np.float64]:
    """Eq. 20 (corrected: ``a_T, mu_T``): ``points`` (..., P, 2), ``target`` (..., 2) -> (..., P)."""
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)[..., None, :]
    return -params.a_target * np.exp(-params.mu_target * np.sum((p - t) ** 2, axis=-1))


def potential(points, repulsors, radii, mask, target, params: APFParams = APFParams()) -> NDArray[np.float64]:
    """Eq. 18: ``J = J_obs + J_T`` at ``points`` (..., P, 2) -> (..., P)."""
    return repulsive_potential(points, repulsors, radii, mask, params) + target_potential(points, target, params)


def artificial_points(target: ArrayLike, params: APFParams = APFParams()) -> NDArray[np.float64]:
    """The AP ring (..., P, 2) around the origin, its first point toward ``target`` (..., 2)."""
    t = np.asarray(target, dtype=np.float64)
    heading = np.arctan2(t[..., 1], t[..., 0])[..., None]
    k = np.arange(params.num_points)
    # 0, +1, -1, +2, -2, ... steps of 2 pi / P: ties resolve toward the target direction.
    order = np.where(k % 2 == 1, (k + 1) // 2, -(k // 2)) * (2 * np.pi / params.num_points)
    ang = heading + order
    return params.step * np.stack([np.cos(ang), np.sin(ang)], axis=-1)


def select_setpoint(
    target: ArrayLike,
    repulsors: ArrayLike,
    radii: ArrayLike,
    mask: ArrayLike,
    params: APFParams = APFParams(),
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The paper's AP search, relative to the quadrotor at the origin.

    ``target`` (..., 2): the target relative to the quadrotor. ``repulsors`` (..., R, 2), ``radii``
    and ``mask`` (..., R): sensed repulsors, their contact radii and which are present. Returns the
    setpoint (..., 2) relative to the quadrotor and whether the search was active (...).
    """
    t = np.asarray(target, dtype=np.float64)
    origin = np.zeros(t.shape[:-1] + (1, 2))
    j_rep_now = repulsive_potential(origin, repulsors, radii, mask, params)[..., 0]
    active = j_rep_now > params.activation
    ring = artificial_points(t, params)
    dist_t = np.linalg.norm(t, axis=-1)
    # The target joins the candidates when it is within one step (else a copy of the first AP).
    near = (dist_t <= params.step)[..., None, None]
    cand = np.concatenate([np.where(near, t[..., None, :], ring[..., :1, :]), ring], axis=-2)
    j_now = j_rep_now + target_potential(origin, t, params)[..., 0]
    e_j = potential(cand, repulsors, radii, mask, t, params) - j_now[..., None]
    e_d = np.linalg.norm(cand - t[..., None, :], axis=-1) - dist_t[..., None]
    score = e_d + e_j
    clear = clearance(cand, repulsors, radii, mask)
    admissible = clear >= params.margin
    both = admissible & (e_d < 0) & (e_j < 0)
    best_both = np.argmin(np.where(both, score, np.inf), axis=-1)
    best_admissible = np.argmin(np.where(admissible, score, np.inf), axis=-1)
    escape = np.argmax(clear, axis=-1)
    pick = np.where(np.any(both, axis=-1), best_both, np.where(np.any(admissible, axis=-1), best_admissible, escape))
    chosen = np.take_along_axis(cand, pick[..., None, None], axis=-2)[..., 0, :]
    return np.where(active[..., None], chosen, t), active
