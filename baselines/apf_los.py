"""APF + PD with a line of sight: the paper's policy with the one change that removes most of its
collisions in obstacle fields (:func:`formation_env.guidance.line_of_sight`). Not the paper's
method: a stronger classical reference, and the base a residual policy can correct
(``residual_base="apf_los"``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from baselines.apf_pd import APFPDPolicy
from formation_env.guidance import apf_setpoint


class APFLOSPolicy(APFPDPolicy):
    """The APF + PD setpoint, replaced where the straight line to it is not clear by the APF's
    margin with the nearest candidate whose line is."""

    name = "apf_los"

    def setpoint(self, obs: NDArray) -> NDArray[np.float64]:
        return apf_setpoint(obs, self.layout, self.config.quad_radius, self.params, self.lead_time, los=True)
