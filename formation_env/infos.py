"""What the adapters put in ``info``, shared by the PettingZoo, Gymnasium and SB3 entry points.

The env's own episode metrics go under :data:`EPISODE_KEY` (``"formation_episode"``) in every
entry point. ``info["episode"]`` is left to Gymnasium's ``RecordEpisodeStatistics`` and
SB3's ``Monitor`` / ``VecMonitor``, which write ``r``, ``l`` and ``t`` there.

What an episode drew of the configured ranges (the sensing model's noise levels, the vehicles'
and the wind's factors,
:meth:`formation_env.core.FormationCore.randomisation`) goes under :data:`RANDOMISATION_KEY`
(``"formation_randomisation"``), in the reset's infos and with the episode's metrics at its end,
when there is something drawn (the key is absent otherwise).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from formation_env.core import FormationCore
from formation_env.dynamics import POS

EPISODE_KEY = "formation_episode"
RANDOMISATION_KEY = "formation_randomisation"


def start_measures(core: FormationCore, envs: NDArray | list[int]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Slot error and clearance (each (len(envs), N), m) of the agents of freshly reset
    environments ``envs``, measured as a step measures them: the slot error is the distance from
    the agent to its slot, the clearance the least of the horizontal distance to any obstacle's
    surface and the distance to any other quadrotor's surface (``inf`` when there is neither)."""
    envs = np.asarray(envs, dtype=np.int64)
    c = core.config
    pos = core.state[envs, :, POS]  # (E, N, 3) m
    lead = core.leader()[envs, 0:2]  # (E, 2) m
    target = np.concatenate(
        [lead[:, None, :] + core.agent_offsets[envs], np.full(pos.shape[:2] + (1,), c.altitude)], axis=-1
    )
    slot_error = np.linalg.norm(target - pos, axis=-1)
    r = c.quad_radius
    clear = np.full(pos.shape[:2], np.inf)
    if core.obstacles.shape[1]:
        d = np.linalg.norm(pos[:, :, None, 0:2] - core.obstacles[envs][:, None, :, 0:2], axis=-1)
        d = d - core.obstacles[envs][:, None, :, 2] - r
        d = np.where(core.obstacle_mask[envs][:, None, :], d, np.inf)
        clear = np.minimum(clear, d.min(axis=-1))
    n = pos.shape[1]
    if n > 1:
        d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1) + np.where(
            np.eye(n, dtype=bool), np.inf, 0.0
        )
        clear = np.minimum(clear, d.min(axis=-1) - 2 * r)
    return slot_error, clear
