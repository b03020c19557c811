"""Scenarios with the rotor-level Crazyflie 2.x airframe (formation_env.airframes), in still air
and in wind (formation_env.wind).

Light wind: 1 m/s across the path (+y) with Dryden turbulence for W20 = 3 m/s (sigma_u = 0.59,
sigma_w = 0.30 m/s at 1 m). Strong wind: 3 m/s across the path, turbulence for W20 = 7.7 m/s
(15 knots, the standard's "light" turbulence, which is strong for a 32 g vehicle: sigma_u = 1.5,
sigma_w = 0.77 m/s) and 1-cosine gusts of 2 m/s over 5 m, one every 10 s on average.

Randomised (``cf_forest_randomised``): the strong wind's forest with the realistic sensing of
``forest_noisy`` (:data:`formation_env.scenarios.sensing.REALISTIC`) and every vehicle drawn per
episode (:data:`RANDOMISED`, formation_env.randomisation). The ranges, as factors of the nominal
cf2x_L250 values, and where they come from:

* mass 0.9-1.1 (+-10%, about 3 g on the 32 g Crazyflie: a battery, a deck or a marker set; the
  commonly used +-10% of a nominal parameter, as in gym_art's ``perturb_dyn_parameters``, the
  domain randomisation of Molchanov et al., "Sim-to-(Multi)-Real", IROS 2019);
* inertia 0.8-1.2 (+-20%: drone-models marks the Crazyflie's inertia "TODO", the least certain
  number of the set);
* motor time constant 0.8-1.2 (+-20%: Aerial Gym's quadrotor configs draw each motor's rising
  time constant between 0.05 and 0.08 s, +-23% about their middle);
* thrust 0.9-1.1 (+-10%: gym_art draws a per-motor thrust asymmetry within 0.9-1.1);
* drag 0.8-1.2 (+-20%, this project's choice: the drag coefficients are identified from a few
  flights, and a deck or a guard changes the frontal area);
* wind: the mean from a third of the strong wind's to all of it (1-3 m/s, light to strong), the
  turbulence and gusts from 0.4 to 1 of its (W20 3.1-7.7 m/s, the light wind's turbulence to the
  strong's).

The weakest vehicle (thrust 0.9, mass 1.1) keeps a thrust-to-weight of 1.25 (nominal 1.53).

For training (``train_traps_randomised``): ``train_traps``'s layouts with the Crazyflie, the
realistic sensing and :data:`TRAINING_RANDOMISED`, which is :data:`RANDOMISED` with the wind
drawn from still air to the strong wind (mean and turbulence factors 0-1), so that one policy
sees every wind the robustness table flies.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from formation_env.randomisation import VehicleRandomisation
from formation_env.scenarios import paper, suite
from formation_env.scenarios.sensing import REALISTIC

LIGHT_WIND = {"mean": (0.0, 1.0, 0.0), "w20": 3.0}
STRONG_WIND = {"mean": (0.0, 3.0, 0.0), "w20": 7.7, "gust_amplitude": 2.0, "gust_length": 5.0, "gust_rate": 0.1}
RANDOMISED = VehicleRandomisation(
    mass=(0.9, 1.1),
    inertia=(0.8, 1.2),
    motor_tau=(0.8, 1.2),
    thrust=(0.9, 1.1),
    drag=(0.8, 1.2),
    wind_mean=(1.0 / 3.0, 1.0),
    wind_turbulence=(0.4, 1.0),
)
TRAINING_RANDOMISED = dataclasses.replace(RANDOMISED, wind_mean=(0.0, 1.0), wind_turbulence=(0.0, 1.0))


def cf_paper() -> dict[str, Any]:
    """The paper's obstacle flight (``paper_obstacle``) with the Crazyflie, still air."""
    return dict(paper.paper_obstacle(), airframe="crazyflie")


def cf_forest() -> dict[str, Any]:
    """``forest`` with the Crazyflie, still air."""
    return dict(suite.forest(), airframe="crazyflie")


def cf_forest_light_wind() -> dict[str, Any]:
    """``forest`` with the Crazyflie in light wind and turbulence."""
    return dict(suite.forest(), airframe="crazyflie", wind=dict(LIGHT_WIND))


def cf_forest_strong_wind() -> dict[str, Any]:
    """``forest`` with the Crazyflie in strong wind, turbulence and gusts."""
    return dict(suite.forest(), airframe="crazyflie", wind=dict(STRONG_WIND))


def cf_forest_randomised() -> dict[str, Any]:
    """``cf_forest_strong_wind`` with realistic sensing and every vehicle and wind level drawn per
    episode (:data:`RANDOMISED`)."""
    return dict(cf_forest_strong_wind(), sensing=REALISTIC, randomisation=RANDOMISED)


def train_traps_randomised() -> dict[str, Any]:
    """For training: ``train_traps``'s layouts with the Crazyflie in wind from still air to strong
    (gusts included), realistic sensing and every vehicle drawn per episode
    (:data:`TRAINING_RANDOMISED`)."""
    return dict(
        suite.train_traps(),
        airframe="crazyflie",
        wind=dict(STRONG_WIND),
        sensing=REALISTIC,
        randomisation=TRAINING_RANDOMISED,
    )
