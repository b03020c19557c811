"""The rotor-level airframe's discrete cascade (docs/control.md, "Crazyflie"): the PD cascade, the
inverse mixer and the rotor-speed loop evaluated every ``control_dt`` and their rotor commands
held in between, against the same controller computed in numpy and the open-loop rotor model
flown under its commands; the hold kept across a split agent step; the zero-order-hold stability
checks against scipy's discretisation."""

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

import formation_env
from formation_env import airframes as AF
from formation_env import kernels
from formation_env.control import pd_law
from formation_env.kernels.records import ROTOR_SPEED, SETPOINT, Command, Rotors, Vehicle, World, physics_rows
from formation_env.validation import ConfigError, zoh_pd_radius

CF, Q, GAINS, LIMITS = AF.CRAZYFLIE, AF.CRAZYFLIE_QUAD, AF.CRAZYFLIE_GAINS, AF.CRAZYFLIE_LIMITS
VEHICLE = Vehicle(Q.as_array(), GAINS.as_array(), LIMITS.as_array(Q))
MID, HALF = 0.5 * (CF.speed_max + CF.speed_min), 0.5 * (CF.speed_max - CF.speed_min)


def _states(n, seed=0):
    """``n`` quadrotors near hover, moving and tilted, with their rotors off the hover speed."""
    rng = np.random.default_rng(seed)
    s = np.zeros((n, 12))
    s[:, :3] = rng.uniform(-1, 1, (n, 3)) + [0, 0, 1]
    s[:, 3:6] = rng.normal(scale=0.5, size=(n, 3))
    s[:, 6:9] = rng.normal(scale=0.2, size=(n, 3))
    s[:, 9:] = rng.normal(scale=1.0, size=(n, 3))
    w = CF.hover_speed(Q) + rng.normal(scale=150.0, size=(n, 4))
    setpoints = np.concatenate([s[:, :3] + rng.uniform(-1, 1, (n, 3)), np.zeros((n, 4))], axis=1)
    return s, np.clip(w, CF.speed_min, CF.speed_max), setpoints


def _advance(state, speeds, actions, mode, substeps, dt=0.01, control_every=1, first=0, held=None):
    n = state.shape[0]
    command = (
        Command(SETPOINT, np.ones(4), np.zeros(4))
        if mode == SETPOINT
        else Command(ROTOR_SPEED, np.full(4, HALF), np.full(4, MID))
    )
    held = np.empty((n, 4)) if held is None else held
    params = CF.as_array()
    rotors = Rotors(params, speeds, np.zeros((1, 1, 3)), physics_rows(Q.as_array(), params, n), held)
    world = World(n, np.zeros((1, 0, 3)), np.zeros((1, 0), dtype=np.bool_), 0.0)
    kernels.advance_rotors(
        state, rotors, np.ascontiguousarray(actions), command, np.ones(n, dtype=bool), world, VEHICLE, dt,
        substeps, control_every, first,
    )  # fmt: skip
    return held


def _numpy_cascade(s, w, sp):
    """The controller's rotor commands, computed in numpy: eqs. 7-16, the inverse mixer, the lead."""
    u = pd_law(*s.T, *sp.T, GAINS.as_array(), LIMITS.as_array(Q), Q.mass, Q.g)
    d = np.stack(AF.rotor_command(*u, CF.arm_offset, CF.thrust_lin, CF.thrust_quad, CF.torque_ratio,
                                  CF.speed_min, CF.speed_max), axis=1)  # fmt: skip
    lead = CF.motor_tau / CF.speed_loop_tau
    return np.clip(w + lead * (d - w), CF.speed_min, CF.speed_max)


@pytest.mark.parametrize("control_every,substeps", [(1, 1), (2, 2), (4, 4)])
def test_the_cascade_is_evaluated_once_a_period_and_its_commands_held(control_every, substeps):
    """A control period of the closed loop is the open-loop rotor model flown under the commands
    the cascade gives at the period's start (and at no later state)."""
    s0, w0, sp = _states(37)
    commands = _numpy_cascade(s0, w0, sp)
    closed_s, closed_w = s0.copy(), w0.copy()
    held = _advance(closed_s, closed_w, sp, SETPOINT, substeps, dt=0.01 / control_every, control_every=control_every)
    np.testing.assert_allclose(held, commands, rtol=1e-13)
    open_s, open_w = s0.copy(), w0.copy()
    _advance(open_s, open_w, (commands - MID) / HALF, ROTOR_SPEED, substeps, dt=0.01 / control_every)
    np.testing.assert_allclose(closed_s, open_s, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(closed_w, open_w, rtol=1e-11)
    # A cascade evaluated at every physics step instead flies another trajectory.
    if control_every > 1:
        every = s0.copy()
        _advance(every, w0.copy(), sp, SETPOINT, substeps, dt=0.01 / control_every, control_every=1)
        assert np.abs(every - closed_s).max() > 1e-9


def test_an_agent_step_split_in_two_calls_holds_the_commands_across_the_split():
    """With the period two physics steps, a call that stops after three (an action latency's
    split) leaves the command the next call flies on: the two calls give one call's bits."""
    s0, w0, sp = _states(41, seed=1)
    one_s, one_w = s0.copy(), w0.copy()
    _advance(one_s, one_w, sp, SETPOINT, 10, dt=0.005, control_every=2)
    two_s, two_w = s0.copy(), w0.copy()
    held = _advance(two_s, two_w, sp, SETPOINT, 3, dt=0.005, control_every=2)
    _advance(two_s, two_w, sp, SETPOINT, 7, dt=0.005, control_every=2, first=3, held=held)
    assert np.array_equal(one_s, two_s) and np.array_equal(one_w, two_w)


def _scipy_radius(kp, kd, scale, period):
    a, b, *_ = cont2discrete((np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.eye(2), 0), period)
    closed = a - b @ np.array([[scale * kp, scale * kd]])
    return np.abs(np.linalg.eigvals(closed)).max()


def test_the_zero_order_hold_radius_is_scipys_discretisation():
    rng = np.random.default_rng(3)
    for _ in range(200):
        kp, kd, scale, period = rng.uniform(0, 5), rng.uniform(0, 2), 10 ** rng.uniform(0, 5), rng.uniform(1e-3, 0.05)
        assert zoh_pd_radius(kp, kd, scale, period) == pytest.approx(_scipy_radius(kp, kd, scale, period), rel=1e-9)
    # The Crazyflie's attitude loop at its 10 ms period is well inside.
    assert zoh_pd_radius(GAINS.kp_phi, GAINS.kd_phi, 1 / Q.ixx, AF.CRAZYFLIE_CONTROL_DT) < 0.95


def test_a_period_too_long_for_the_loops_is_refused_naming_it():
    # Stable continuous gains whose held loop grows at 50 ms: roll b T = kd/I T > 2 or so.
    kd = 3.0 * Q.ixx / 0.05
    assert _scipy_radius(0.1 * kd, kd, 1 / Q.ixx, 0.05) > 1
    with pytest.raises(ConfigError, match=r"phi loop diverge with the cascade evaluated every control_dt=0.05 s"):
        formation_env.make_config("cf_paper", sim_dt=0.005, control_dt=0.05, gains={"kp_phi": 0.1 * kd, "kd_phi": kd})
    # The rotor-speed loop held over a period: its error factor 1 - (tau_m / tau_l)(1 - exp(-T / tau_m)).
    factor = 1 - CF.motor_tau / 0.01 * (1 - math.exp(-0.05 / CF.motor_tau))
    assert factor < -1
    with pytest.raises(ConfigError, match=r"control_dt=0.05 s is too long for rotors.speed_loop_tau=0.01 s"):
        formation_env.make_config("cf_paper", rotors={"speed_loop_tau": 0.01}, control_dt=0.05)
    assert formation_env.make_config("cf_paper", rotors={"speed_loop_tau": 0.01}, control_dt=0.01).control_every == 1
