"""The paper's policy: the APF artificial-point search (eqs. 17-20) feeding the PD cascade."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.common import SetpointPolicy
from formation_env.apf import APFParams
from formation_env.guidance import apf_setpoint


class APFPDPolicy(SetpointPolicy):
    """Flies straight for the slot target until a sensed repulsor raises the potential, then
    steps to the best artificial point (:func:`formation_env.apf.select_setpoint`).

    Repulsors are what the observation holds: the neighbours (contact radius two quadrotor radii)
    and the obstacles (their radius plus the quadrotor's). Altitude is held at the slot's.
    """

    name = "apf"

    def __init__(self, env_or_config: Any, params: APFParams | None = None, lead: bool = True):
        super().__init__(env_or_config, lead=lead)
        self.params = self.config.apf if params is None else params

    def setpoint(self, obs: NDArray) -> NDArray[np.float64]:
        return apf_setpoint(obs, self.layout, self.config.quad_radius, self.params, self.lead_time)
