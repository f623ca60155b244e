"""The trajectory scaler's filters, designed and checked with python-control, and its invariants."""

import control
import numpy as np
import pytest

from controller.scaling import TrajectoryScaler, Unscaled, saturation_margin

SCALER = dict(rate=4.0, slow_down_above=0.9, speed_up_below=0.75)


def test_the_filter_is_critically_damped_with_unit_gain_and_no_overshoot():
    scaler = TrajectoryScaler(**SCALER)
    rate = scaler.rate
    system = scaler.filter()
    assert not system.A[:, 0].any()  # sigma feeds nothing back: (sigma_dot, sigma_ddot) is the filter
    speed = control.ss(system.A[1:, 1:], system.B[1:], [[1.0, 0.0]], 0.0)  # target -> sigma_dot
    assert np.allclose(np.sort(np.real(control.poles(system))), [-rate, -rate, 0.0], rtol=1e-6, atol=1e-9)
    poles = np.sort(np.real(control.poles(speed)))
    assert np.allclose(poles, [-rate, -rate], rtol=1e-6)
    _, zeta, _ = control.damp(speed, doprint=False)
    assert np.allclose(zeta, 1.0, atol=1e-6)
    assert control.dcgain(speed) == pytest.approx(1.0)
    info = control.step_info(speed)
    assert info["Overshoot"] == pytest.approx(0.0, abs=1e-6)
    assert info["SettlingTime"] == pytest.approx(5.83 / rate, rel=0.02)  # 2 % band of (1 + w t) e^-wt


@pytest.mark.parametrize("target", [0.0, 0.37, 1.0])
@pytest.mark.parametrize("h", [0.01, 0.005, 0.3])
def test_the_exact_flow_equals_python_control_c2d(target, h):
    """advance(h) is the zero-order-hold discretisation of the filter (its target held over h)."""
    rng = np.random.default_rng(7)
    discrete = control.c2d(TrajectoryScaler(**SCALER).filter(), h, method="zoh")
    for _ in range(5):
        scaler = TrajectoryScaler(**SCALER)
        scaler.target = target
        state = np.array([rng.uniform(0, 50), rng.uniform(0.2, 0.8), rng.uniform(-0.3, 0.3)])
        scaler.sigma, scaler.sigma_dot, scaler.sigma_ddot = state
        scaler.advance(h)
        expected = discrete.A @ state + discrete.B[:, 0] * target
        assert np.allclose([scaler.sigma, scaler.sigma_dot, scaler.sigma_ddot], expected, rtol=1e-10, atol=1e-12)


def test_any_margins_keep_sigma_dot_in_0_1_and_sigma_increasing():
    """Random margins blend the filters at random: 0 <= sigma_dot <= 1 and sigma never decreases,
    and (sigma_dot, sigma_ddot) move by at most h times their bounded rates (continuity)."""
    rng = np.random.default_rng(3)
    scaler, h = TrajectoryScaler(**SCALER), 0.01
    rate = SCALER["rate"]
    previous = (scaler.sigma, scaler.sigma_dot, scaler.sigma_ddot)
    margins = np.concatenate([rng.choice([0.2, 0.8, 3.0], size=10000, p=[0.45, 0.1, 0.45]),
                              rng.uniform(0.0, 1.5, size=10000)])
    for margin in margins:
        scaler.select(margin)
        scaler.advance(h)
        assert 0.0 <= scaler.sigma_dot <= 1.0
        assert scaler.sigma >= previous[0]
        assert abs(scaler.sigma_dot - previous[1]) <= h * rate * 1.01  # |sigma_ddot| <= rate in the wedge
        assert abs(scaler.sigma_ddot - previous[2]) <= h * (rate**2 + 2 * rate * rate) * 1.01
        previous = (scaler.sigma, scaler.sigma_dot, scaler.sigma_ddot)


def test_a_sustained_impossible_demand_stops_the_reference_without_going_backwards():
    scaler, h = TrajectoryScaler(**SCALER), 0.01
    sigmas = []
    for _ in range(6000):
        scaler.select(5.0)  # always saturated
        scaler.advance(h)
        sigmas.append(scaler.sigma)
    assert np.all(np.isfinite(sigmas)) and np.all(np.diff(sigmas) >= 0.0)
    assert scaler.sigma_dot < 1e-12 and abs(scaler.sigma_ddot) < 1e-12
    assert scaler.sigma == pytest.approx(2.0 / SCALER["rate"], rel=1e-6)  # int of (1 + w t) e^-wt
    for _ in range(1000):  # and it comes back when the demand does
        scaler.select(0.1)
        scaler.advance(h)
    assert scaler.sigma_dot == pytest.approx(1.0, abs=1e-6)


def test_the_target_falls_linearly_with_the_margin_between_the_thresholds():
    scaler = TrajectoryScaler(**SCALER)
    for margin, target in ((0.1, 1.0), (0.75, 1.0), (0.825, 0.5), (0.9, 0.0), (4.0, 0.0)):
        scaler.select(margin)
        assert scaler.target == pytest.approx(target) and scaler.slowing is (target < 1.0)
    assert saturation_margin([100.0, -600.0, 0, 0, 0, 0], np.array([500.0, 1000.0, 1, 1, 1, 1])) == 0.6
    unscaled = Unscaled()
    unscaled.select(100.0)
    unscaled.advance(0.25)
    assert (unscaled.sigma, unscaled.sigma_dot, unscaled.sigma_ddot) == (0.25, 1.0, 0.0)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="rate = 0"):
        TrajectoryScaler(**{**SCALER, "rate": 0.0})
    with pytest.raises(ValueError, match="speed_up_below"):
        TrajectoryScaler(**{**SCALER, "speed_up_below": 0.9})
