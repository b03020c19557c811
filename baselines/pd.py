"""Formation tracking without avoidance: fly straight for the (led) slot target (Figs. 8-9)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from baselines.common import SetpointPolicy


class PDPolicy(SetpointPolicy):
    """Setpoint = the slot target, led by ``lead_time`` times the slot velocity."""

    name = "pd"

    def setpoint(self, obs: NDArray) -> NDArray[np.float64]:
        return self.target(obs)
