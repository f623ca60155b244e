"""The navigation filter's acceleration bias ([navigation] acceleration_bias; controller/navigation.py,
docs/CONTROL.md "Navigation filter"): it recovers the nominal model's error in closed form, it frees
the velocity estimate of that error, both kernels carry it alike, and off it is not there at all."""

import numpy as np
import pytest

from controller import fast as fast_layout
from controller.navigation import NavigationFilter
from controller.node import Controller
from uuv.core.quaternion import Smtrx
from uuv.scenario import load_scenario

EXTENDED = "current_spiral_extended"
U, YAW_RATE = 2.0, 0.2  # m/s surge, rad/s: a steady turn, so the current (NED) turns in the body and b does not
MODEL_FACTOR = 0.8  # the filter's M, Dl, Dq against the vehicle's


def _scenario(bias: bool, factor: float = MODEL_FACTOR, **overrides):
    true = load_scenario(EXTENDED).navigation  # its nominal model is the plant's
    wrong = {f"navigation.{key}": [factor * x for x in getattr(true, key)]
             for key in ("inertia", "linear_drag", "quadratic_drag")}
    return load_scenario(EXTENDED, {**wrong, "navigation.acceleration_bias": bias, **overrides}), true


def _closed_form_bias(true, nominal) -> np.ndarray:
    """b = v_dot - the nominal model's v_dot on the steady turn, the wrench the one that holds it:
    tau = S(omega) M v + D(v) v, so b = -M'^-1 (S(omega) (M - M') v + (D(v) - D'(v)) v)."""
    v, omega = np.array([U, 0.0, 0.0]), np.array([0.0, 0.0, YAW_RATE])
    M, M_ = np.array(true.inertia), np.array(nominal.inertia)
    D = np.array(true.linear_drag) + np.array(true.quadratic_drag) * np.abs(v)
    D_ = np.array(nominal.linear_drag) + np.array(nominal.quadratic_drag) * np.abs(v)
    return -(Smtrx(omega) @ ((M - M_) * v) + (D - D_) * v) / M_


def _steady_turn(scenario, true, seconds=300.0):
    """The filter fed the true steady turn, each sensor sampled at its rate and late by its latency
    (no noise); the filter and its velocity error at every step."""
    dt, sensors = scenario.run.dt, scenario.sensors
    nav = NavigationFilter(scenario.navigation, sensors, dt)
    v, omega = np.array([U, 0.0, 0.0]), np.array([0.0, 0.0, YAW_RATE])
    M, D = np.array(true.inertia), np.array(true.linear_drag) + np.array(true.quadratic_drag) * np.abs(v)
    tau = np.concatenate((Smtrx(omega) @ (M * v) + D * v, np.zeros(3)))  # what holds the turn

    def pose(t):
        yaw = YAW_RATE * t
        radius = U / YAW_RATE
        return (radius * np.array([np.sin(yaw), 1.0 - np.cos(yaw), 0.0]),
                np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]))

    def sampled(sensor, k):  # the sample in hand at step k: taken every period, `latency` late
        period, lag = round(1.0 / (sensor.rate * dt)), round(sensor.latency / dt)
        return max(0, (max(k - lag, 0) // period) * period) * dt

    velocity_error = []
    for k in range(round(seconds / dt)):
        pos, _ = pose(sampled(sensors.position, k))
        sample_v = sampled(sensors.velocity, k)  # the DVL's body velocity is steady: tell new samples apart
        nu = np.concatenate((v + [0.0, 0.0, 1e-12 * sample_v], omega))  # by a change far below any tolerance
        _, quat = pose(k * dt)
        _, _, nu_law = nav.update(dt, pos, quat, nu, tau)
        velocity_error.append(nu_law[:3] - v)
    return nav, np.array(velocity_error)


@pytest.mark.slow
def test_the_filter_recovers_the_nominal_models_error_in_closed_form():
    scenario, true = _scenario(bias=True)
    nav, _ = _steady_turn(scenario, true)
    expected = _closed_form_bias(true, scenario.navigation)
    assert np.abs(expected[:2]).min() > 0.05  # surge (the drag) and sway (the inertia on the turn) both wrong
    np.testing.assert_allclose(nav.bias, expected, rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(nav.current, 0.0, atol=1e-3)  # still water: the error is not taken for a current


@pytest.mark.slow
def test_the_bias_frees_the_velocity_estimate_of_the_models_error():
    """Without b the filter's v follows its wrong model between fixes (biased by cm/s); with b it is the truth."""
    errors = {}
    for bias in (False, True):
        scenario, true = _scenario(bias)
        _, error = _steady_turn(scenario, true)
        errors[bias] = np.sqrt(np.mean(np.sum(error[len(error) // 2:] ** 2, axis=1)))
    assert errors[False] > 0.005, errors
    assert errors[True] < 0.01 * errors[False], errors


@pytest.mark.slow
def test_an_exact_model_leaves_the_bias_at_zero():
    scenario, true = _scenario(bias=True, factor=1.0)
    nav, error = _steady_turn(scenario, true)
    np.testing.assert_allclose(nav.bias, 0.0, atol=1e-4)
    assert np.abs(error[len(error) // 2:]).max() < 1e-4


@pytest.mark.slow
def test_off_the_filter_has_its_nine_states_and_ignores_the_bias_keys():
    """The default: no b, and its noise and initial sigma change no bit of the filter."""
    runs = []
    for noise in (0.01, 0.5):
        scenario, true = _scenario(bias=False, **{"navigation.acceleration_bias_noise": noise,
                                                  "navigation.initial_acceleration_bias": 10 * noise})
        nav, error = _steady_turn(scenario, true, seconds=20.0)
        assert nav.x.shape == (9,) and nav.P.shape == (9, 9)
        np.testing.assert_array_equal(nav.bias, 0.0)
        runs.append((nav.x, nav.P, error))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_the_fast_kernel_carries_the_bias_as_the_reference_does():
    """Both kernels fed the same noisy measurements with the filter's model x0.8 (b large): the filter's
    12 states and P step by step to 1e-12 of their scale, each kernel on its own from the start."""
    pytest.importorskip("numba")
    scenario, _ = _scenario(bias=True)
    reference, lean = Controller(scenario), Controller(scenario.updated({"controller.kernel": "fast"}))
    nav, law = reference.navigation, lean._fast
    rng = np.random.default_rng(3)
    dt, states, P = scenario.run.dt, [], []
    pos = nu = quat = None
    for k in range(600):
        r = reference.trajectory.sample(k * dt)
        if pos is None or k % 20 == 0:  # 5-Hz fixes
            pos = r.pos + rng.normal(0.0, 0.05, 3)
        if nu is None or k % 20 == 5:
            nu = r.nu + rng.normal(0.0, 0.02, 6)
        if quat is None or k % 2 == 0:
            quat = r.quat + rng.normal(0.0, 0.005, 4)
        reference.update(k * dt, pos, quat, nu.copy())
        lean.update(k * dt, pos, quat, nu.copy())
        states.append((nav.x.copy(), law.st[fast_layout.S_NAV_X:fast_layout.S_NAV_X + 12].copy()))
        P.append((nav.P.copy(), law.nav_P.copy()))
    ref_x, fast_x = (np.array(s) for s in zip(*states))
    ref_P, fast_P = (np.array(s) for s in zip(*P))
    assert np.abs(ref_x[-1, 9:]).max() > 0.01  # b moved: the test sees its arithmetic
    scale = np.maximum(1.0, np.abs(ref_x).max(axis=0))
    assert (np.abs(fast_x - ref_x) / scale).max() < 1e-12
    assert np.abs(fast_P - ref_P).max() / np.abs(ref_P).max() < 1e-12
