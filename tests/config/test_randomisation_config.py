"""The vehicle randomisation's config block (formation_env.randomisation): defaults off, and every
bad range refused with the field, the value and what is valid."""

import pytest

import formation_env
from formation_env.randomisation import VehicleRandomisation
from formation_env.validation import ConfigError, ConfigTypeError


def test_default_is_off_and_fixed_ranges_are_normalised():
    r = formation_env.make_config("cf_paper").randomisation
    assert r == VehicleRandomisation() and not r.active
    r = VehicleRandomisation(mass=[0.9, 1.1], drag=(0, 2))
    assert r.mass == (0.9, 1.1) and r.drag == (0.0, 2.0) and r.vehicle_on and not r.wind_on
    assert formation_env.make_config("cf_forest_randomised").randomisation.active


@pytest.mark.parametrize(
    "scenario,ranges,error,match",
    [
        (
            "cf_paper",
            {"mass": (0.0, 1.0)},
            ConfigError,
            r"VehicleRandomisation.mass\[0\] must be a finite number in \(0",
        ),
        ("cf_paper", {"mass": (1.2, 1.0)}, ConfigError, r"mass must be a \(low, high\) pair .* got \(1.2, 1.0\)"),
        ("cf_paper", {"inertia": (0.5, 11.0)}, ConfigError, r"inertia must be .* high <= 10, got \(0.5, 11.0\)"),
        ("cf_paper", {"thrust": 1.1}, ConfigTypeError, r"thrust must be a \(low, high\) pair"),
        ("cf_paper", {"mas": (1, 1)}, ConfigTypeError, r"unknown randomisation key\(s\) \['mas'\]; valid: \['mass'"),
        ("cf_paper", {"thrust": (0.5, 0.6)}, ConfigError, r"weakest vehicle's thrust-to-weight is 0.767"),
        ("cf_paper", {"inertia": (0.01, 1.0)}, ConfigError, r"inertia=\(0.01, 1.0\).*phi loop diverge"),
        ("cf_paper", {"motor_tau": (0.01, 1.0)}, ConfigError, r"sim_dt=0.01 s is too long for rotors.motor_tau"),
        ("paper_obstacle", {"mass": (0.9, 1.1)}, ConfigError, r"airframe 'paper' has no motors.*airframe='crazyflie'"),
        (
            "cf_paper",
            {"wind_mean": (0.5, 1.5)},
            ConfigError,
            r"wind_mean=\(0.5, 1.5\) scales the mean wind, and wind.mean",
        ),
        ("cf_paper", {"wind_turbulence": (0.5, 1.5)}, ConfigError, r"wind.w20 and wind.gust_amplitude are 0"),
        ("cf_windy", {"wind_mean": (1.0, 6.0)}, ConfigError, r"strongest wind .* wind.mean\[1\] must be"),
    ],
)
def test_bad_ranges_raise_clear_errors(scenario, ranges, error, match):
    extra = {}
    if scenario == "cf_windy":  # a 20 m/s mean wind: six times that is beyond wind.mean's 100 m/s
        scenario, extra = "cf_paper", {"wind": {"mean": (0.0, 20.0, 0.0)}}
    with pytest.raises(error, match=match):
        formation_env.make_config(scenario, randomisation=ranges, **extra)
