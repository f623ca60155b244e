"""The attitude filter ([navigation] attitude_filter; controller/attitude_filter.py): against the
steady-state Kalman closed form on a constant-rate rotation seen through the real sensor model, the
gyro bias estimated, and its refusals."""

import math

import numpy as np
import pytest

from controller.attitude_filter import AttitudeFilter
from controller.node import Controller
from uuv.core.quaternion import quat_conj, quat_product, rotated
from uuv.core.sensors import sensors_from
from uuv.scenario import ScenarioError, load_scenario

FILTERED = {"navigation.attitude_prediction": False, "navigation.attitude_filter": True}


def _rotation_error(q, truth):
    e = quat_product(quat_conj(truth), q)
    return 2.0 * np.sign(e[0]) * e[1:]


def _steady_state_sigma(scenario) -> float:
    """Per axis, a random walk of intensity q_w = sigma_w^2 T_w over each AHRS period T against
    r = sigma_q^2: P- = (q + sqrt(q^2 + 4 q r)) / 2, P+ = P- r / (P- + r) (scalar Riccati, bias known)."""
    gyro, ahrs = scenario.sensors.angular_rate, scenario.sensors.attitude
    q, r = gyro.sigma ** 2 / gyro.rate / ahrs.rate, ahrs.sigma ** 2
    prior = (q + math.sqrt(q * q + 4.0 * q * r)) / 2.0
    return math.sqrt(prior * r / (prior + r))


@pytest.mark.slow
def test_a_constant_rate_rotation_with_a_known_gyro_bias():
    """The shipped AHRS (0.5 deg, 50 Hz, 20 ms late) and gyro (0.2 deg/s, 50 Hz, 20 ms late) on a body
    turning at a constant rate, the gyro off by a constant bias: the bias estimate converges to it, the
    attitude error falls to the closed form, ~11x below the raw sample's noise (which also lags)."""
    scenario = load_scenario("current_spiral_extended", {**FILTERED, "sensors.angular_rate.bias_walk": 0.0})
    sensors, dt = sensors_from(scenario), scenario.run.dt
    filt = AttitudeFilter(scenario.navigation, scenario.sensors, dt)
    omega, bias = np.array([0.05, -0.1, 0.4]), np.array([0.004, -0.003, 0.005])  # rad/s
    q0 = np.array([0.9, 0.1, -0.2, 0.3]) / np.linalg.norm([0.9, 0.1, -0.2, 0.3])
    filtered, raw, steps = [], [], 30000  # 300 s; the first 100 s to converge
    for k in range(steps):
        truth = rotated(q0, omega * k * dt)
        _, q_m, nu_m = sensors.measure(np.zeros(3), truth, np.concatenate((np.zeros(3), omega)))
        q_hat, rates = filt.update(0.0 if k == 0 else dt, q_m / np.linalg.norm(q_m), nu_m[3:] + bias, q_m)
        if k > steps // 3:
            filtered.append(_rotation_error(q_hat, truth))
            raw.append(_rotation_error(q_m, truth))
    filtered, raw = np.array(filtered), np.array(raw)
    expected = _steady_state_sigma(scenario)  # 0.00078 rad
    per_axis = np.sqrt(np.mean(filtered ** 2, axis=0))
    assert np.all(per_axis > 0.9 * expected) and np.all(per_axis < 1.2 * expected), (per_axis, expected)
    assert np.all(np.sqrt(np.mean(raw ** 2, axis=0)) > 10.0 * per_axis)
    assert np.abs(filt.bias - bias).max() < 0.05 * np.abs(bias).min()  # from 0, the whole bias off at the start
    assert np.allclose(rates, nu_m[3:] + bias - filt.bias)  # the law's rates: bias-corrected
    assert np.all(filt.sigma[:3] == pytest.approx(expected, rel=0.1))  # the filter knows its own error


def test_the_filter_replaces_the_measured_attitude_and_rates_in_the_law():
    scenario = load_scenario("current_spiral_extended", FILTERED)
    controller = Controller(scenario)
    sensors = sensors_from(scenario)
    truth = controller.trajectory.sample(0.0)
    for k in range(3):
        pos, quat, nu = sensors.measure(truth.pos, truth.quat, truth.nu)
        controller.update(k * scenario.run.dt, pos, quat, nu)
    state, attitude = controller.state, controller.attitude
    assert np.array_equal(state.quat, attitude.quat) and np.array_equal(state.nu[3:], nu[3:] - attitude.bias)
    assert np.array_equal(state.nu_raw, nu)


@pytest.mark.parametrize("overrides, message", [
    ({"navigation.attitude_prediction": True},
     r"\[navigation\] attitude_filter: carries the attitude to the present itself; set attitude_prediction = false"),
    ({**FILTERED, "sensors.attitude.sigma": 0.0},
     r"\[navigation\] attitude_filter: \[sensors.attitude\] sigma is 0, a perfect AHRS leaves nothing to filter"),
    ({**FILTERED, "navigation.initial_gyro_bias": 0.0},
     r"\[navigation\] initial_gyro_bias: 0.0 is out of range, must be > 0"),
])
def test_a_filter_that_makes_no_sense_is_refused_naming_the_key(overrides, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario("current_spiral_extended", overrides)


def test_the_paper_run_refuses_it_too():
    """The paper's perfect sensors: nothing to filter."""
    with pytest.raises(ScenarioError, match=r"paper_bgf.* \[navigation\] attitude_filter: \[sensors.attitude\] sigma"):
        load_scenario("paper_bgf", {"navigation.attitude_filter": True})
