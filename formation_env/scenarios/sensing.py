"""Scenarios with realistic sensing: the paper's flight and the forest, flown on noisy, biased,
delayed observations (the model: :mod:`formation_env.sensing`, docs/sensing.md).

:data:`REALISTIC`'s own-state levels are those of the sensor model of Molchanov et al.,
"Sim-to-(Multi)-Real: Transfer of Low-Level Robust Control Policies to Multiple Quadrotors"
(IROS 2019; its quad-swarm-rl sensor noise): position 2 mm, velocity 0.01 m/s, attitude 0.5 deg,
and the gyro's white noise density 1.75e-4 rad/s/sqrt(Hz) (MPU-9250), here sampled once per
agent step of 0.1 s: 1.75e-4 sqrt(10) = 5.5e-4 rad/s. The rest are this project's choices, not
measurements: a 2 cm position bias and 1 cm altitude noise (an indoor positioning system's
systematic offset and a range finder's), relative sensing of neighbours and obstacles at 5 cm
and 5 cm/s with a 2 cm bias (an onboard relative sensor, a decimetre-class ranging radio or a
camera), a 20 s bias correlation time, one agent step (0.1 s) of observation latency (about
four times the 11-26 ms measured on a motion-capture Crazyflie swarm of 1 to 49 vehicles:
Preiss et al., "Crazyswarm: A Large Nano-Quadcopter Swarm", ICRA 2017, Sec. XI-A), and every
level drawn per episode between half and one and a half times these.
"""

from __future__ import annotations

from typing import Any

from formation_env.scenarios.paper import paper_obstacle
from formation_env.scenarios.suite import forest
from formation_env.sensing import SensingNoise

REALISTIC = SensingNoise(
    position=0.002,
    velocity=0.01,
    attitude=0.0087,  # 0.5 deg
    rate=5.5e-4,
    altitude=0.01,
    neighbor_position=0.05,
    neighbor_velocity=0.05,
    obstacle_position=0.05,
    obstacle_radius=0.02,
    position_bias=0.02,
    neighbor_position_bias=0.02,
    obstacle_position_bias=0.02,
    bias_time=20.0,
    observation_latency=1,
    action_latency=0,
    level_range=(0.5, 1.5),
)


def paper_obstacle_noisy() -> dict[str, Any]:
    """The paper's obstacle flight (Figs. 9-10) with :data:`REALISTIC` sensing."""
    return {**paper_obstacle(), "sensing": REALISTIC}


def forest_noisy() -> dict[str, Any]:
    """The forest with :data:`REALISTIC` sensing."""
    return {**forest(), "sensing": REALISTIC}
