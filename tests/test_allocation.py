"""Allocation to thrusters (controller/allocation.py): the weighted pseudo-inverse against an independent
KKT solve, the saturation's direction, the margin on thrusters against hand computations, the T200's
inverse, and the refusals (rank, weights, curves, scenario keys)."""

import math

import numpy as np
import pytest

from controller.allocation import AllocationError, Allocator, allocator_from
from controller.ardusub_client import joystick_from
from controller.node import Controller
from uuv.core.mixer import BLUEROV2_HEAVY, Frame
from uuv.core.thruster import T200, ThrustCurve
from uuv.cli.main import main
from uuv.scenario import ScenarioError, load_scenario

H = 1.0 / math.sqrt(2.0)


def least_weighted_norm(B, w, tau):
    """min sum w_i f_i^2 subject to B f = tau, from its KKT system [2W B^T; B 0] [f; l] = [0; tau]."""
    n = B.shape[1]
    kkt = np.block([[2.0 * np.diag(w), B.T], [B, np.zeros((6, 6))]])
    return np.linalg.solve(kkt, np.concatenate([np.zeros(n), tau]))[:n]


@pytest.mark.parametrize("weights", [None, [1.0, 2.0, 0.5, 1.0, 3.0, 1.0, 1.0, 0.25]], ids=["identity", "weighted"])
def test_the_pseudo_inverse_is_the_least_weighted_norm_and_delivers_the_wrench(weights):
    allocator = Allocator(BLUEROV2_HEAVY, T200, weights)
    w = np.ones(8) if weights is None else np.array(weights)
    rng = np.random.default_rng(13)
    for _ in range(20):
        tau = rng.uniform(-1, 1, 6) * [20, 20, 20, 2, 2, 2]  # well inside the Heavy's limits
        allocated = allocator(tau)
        assert allocated.margin < 1.0
        assert np.allclose(allocated.thrust_requested, least_weighted_norm(BLUEROV2_HEAVY.allocation, w, tau),
                           rtol=1e-10, atol=1e-10)
        assert np.array_equal(allocated.thrust, allocated.thrust_requested)  # unsaturated: untouched
        assert np.allclose(allocated.wrench, tau, rtol=0, atol=1e-12)  # B B_W^+ tau = tau
        assert np.allclose(BLUEROV2_HEAVY.wrench(T200.thrust(allocated.command)), tau, atol=1e-12)


def test_a_saturated_wrench_keeps_its_direction_and_no_thruster_exceeds_its_own_limit():
    allocator = Allocator(BLUEROV2_HEAVY, T200)
    rng = np.random.default_rng(5)
    for _ in range(50):
        tau = rng.uniform(-1, 1, 6) * [400, 400, 400, 40, 40, 40]  # far beyond the Heavy's thrust
        allocated = allocator(tau)
        assert allocated.margin > 1.0
        delivered = allocated.wrench
        cosine = delivered @ tau / (np.linalg.norm(delivered) * np.linalg.norm(tau))
        assert cosine == pytest.approx(1.0, abs=1e-12)
        assert np.allclose(delivered * allocated.margin, tau, rtol=1e-12, atol=1e-9)  # tau / mu
        limits = np.where(allocated.thrust < 0, T200.reverse, T200.forward)
        assert np.max(np.abs(allocated.thrust) / limits) == pytest.approx(1.0, abs=1e-12)  # one thruster at its limit
        assert np.all(np.abs(allocated.command) <= 1.0)


def test_ardusubs_group_normalisation_turns_the_direction_where_ours_does_not():
    """Full forward with full down (ArduSub demands 1, 1): its groups saturate separately and the
    symmetric clamp ignores the weaker reverse, so the delivered wrench turns; the allocator's does not."""
    outputs = BLUEROV2_HEAVY.ardusub_motor_outputs([1.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    ardusub = BLUEROV2_HEAVY.wrench(T200.thrust(outputs))
    asked = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    def angle(w):
        return math.degrees(math.acos(w @ asked / (np.linalg.norm(w) * np.linalg.norm(asked))))
    ours = Allocator(BLUEROV2_HEAVY, T200)(asked * 1000.0).wrench
    assert angle(ardusub) > 10.0  # measured: 12.8 deg (X 129.7 N, Z 205.9 N: forward rides reverse-limited fronts)
    assert angle(ours) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("X", [100.0, -100.0])
def test_the_margin_of_pure_surge_by_hand(X):
    """Pure surge on the Heavy: the four horizontal thrusters share it, |f_i| = |X| / (4 cos 45 deg)
    (the moments of the front and rear pairs cancel), and the front pair (+X) or the rear pair (-X)
    pushes in reverse: mu = |X| sqrt(2) / 4 / 40.2 N."""
    allocated = Allocator(BLUEROV2_HEAVY, T200)([X, 0, 0, 0, 0, 0])
    a = abs(X) / (4.0 * H)
    sign = math.copysign(1.0, X)
    assert np.allclose(allocated.thrust_requested, [-sign * a, -sign * a, sign * a, sign * a, 0, 0, 0, 0], atol=1e-12)
    assert allocated.margin == pytest.approx(a / (4.1 * 9.80665), rel=1e-12)


@pytest.mark.parametrize("Z, limit", [(50.0, 5.25 * 9.80665), (-50.0, 4.1 * 9.80665)], ids=["down", "up"])
def test_the_margin_of_pure_heave_uses_the_limit_of_its_direction(Z, limit):
    """Pure heave: the four vertical thrusters push Z/4 each; down is their forward, up their reverse."""
    allocated = Allocator(BLUEROV2_HEAVY, T200)([0, 0, Z, 0, 0, 0])
    assert np.allclose(allocated.thrust_requested, [0, 0, 0, 0] + [Z / 4] * 4, atol=1e-12)
    assert allocated.margin == pytest.approx(12.5 / limit, rel=1e-12)


def test_the_t200_inverse_gives_back_each_thrust_and_zero_for_zero():
    thrusts = np.linspace(-T200.reverse, T200.forward, 101)
    commands = T200.command(thrusts)
    assert np.allclose(T200.thrust(commands), thrusts, rtol=0, atol=1e-12)
    assert T200.command([0.0]).tolist() == [0.0]
    nonzero = commands[thrusts != 0.0]
    assert np.all(np.abs(nonzero) > T200.deadband)  # just outside the deadband, never inside
    assert T200.command([1e3, -1e3]).tolist() == [1.0, -1.0]  # beyond the limits: full scale, not more


def planar_frame(name, count=8):
    """Thrusters all in the body's x-y plane, pushing in it: no heave, roll or pitch authority."""
    angles = np.arange(count) * 2 * math.pi / count
    positions = tuple((0.2 * math.cos(a), 0.2 * math.sin(a), 0.0) for a in angles)
    directions = tuple((math.cos(a + 1.0), math.sin(a + 1.0), 0.0) for a in angles)
    return Frame(name, factors=((0,) * 6,) * count, positions=positions, directions=directions)


def test_a_frame_without_full_rank_is_refused_with_the_rank_and_the_axis():
    with pytest.raises(AllocationError, match=r"'flat'.* rank 3 < 6.* pure Z \(heave force\), K \(roll moment\) or M \(pitch moment\);"):
        Allocator(planar_frame("flat"), T200)
    no_yaw = Frame("no_yaw", factors=((0,) * 6,) * 6,  # six thrusters through the origin: no moment about z
                   positions=((0, 0, 0.2), (0, 0, -0.2), (0, 0, 0.2), (0, 0, -0.2), (0.2, 0, 0), (0, 0.2, 0)),
                   directions=((1, 0, 0), (1, 0, 0), (0, 1, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1)))
    with pytest.raises(AllocationError, match=r"rank 5 < 6.* pure N \(yaw moment\)"):
        Allocator(no_yaw, T200)


@pytest.mark.parametrize("weights", [[1.0] * 7, [1.0] * 7 + [0.0], [1.0] * 7 + [math.nan]])
def test_bad_weights_are_refused(weights):
    with pytest.raises(AllocationError, match="8 finite numbers > 0, one per thruster"):
        Allocator(BLUEROV2_HEAVY, T200, weights)


@pytest.mark.parametrize("kwargs, culprit", [(dict(forward=math.nan, reverse=40.0), "forward = nan"),
                                             (dict(forward=50.0, reverse=-1.0), "reverse = -1.0"),
                                             (dict(forward=50.0, reverse=40.0, deadband=1.0), "deadband = 1.0"),
                                             (dict(forward=50.0, reverse=40.0, deadband=math.nan), "deadband = nan")])
def test_a_curve_that_gives_no_thrust_or_nan_is_refused(kwargs, culprit):
    with pytest.raises(ValueError, match=f"thrust curve 'bad': {culprit}"):
        ThrustCurve("bad", **kwargs)


@pytest.mark.parametrize("overrides, culprit", [
    ({"controller.thruster_weights": [1.0] * 6}, "thruster_weights: expected 8 values"),
    ({"controller.thruster_weights": [1.0] * 7 + [-1.0]}, "thruster_weights: -1.0 is out of range"),
    ({"actuators.tau_max": [100.0] * 6}, "tau_max: in thruster mode the limits are the thrusters'"),
    ({"plant.frame": "bluerov2"}, "frame: 'bluerov2' is not one of bluerov2_heavy"),
    ({"plant.input_mode": "pwm"}, "input_mode: 'pwm' is not one of wrench, thrusters"),
])
def test_thruster_scenario_keys_are_checked_with_the_key_named(overrides, culprit):
    with pytest.raises(ScenarioError, match=culprit):
        load_scenario("bluerov2_heavy", overrides)


def test_weights_in_wrench_mode_are_refused():
    with pytest.raises(ScenarioError, match="thruster_weights: only with \\[plant\\] input_mode = 'thrusters'"):
        load_scenario("paper_bgf", {"controller.thruster_weights": [1.0] * 8})


def test_wrench_mode_has_no_allocator_and_answers_with_the_clamped_wrench():
    scenario = load_scenario("paper_scaling")
    assert allocator_from(scenario) is None
    controller = Controller(scenario)
    out = controller.update(0.0, [10.0, 0, 0], [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)], np.zeros(6))
    assert out.shape == (6,) and controller.thrusters is None


def test_in_thruster_mode_the_law_sees_the_delivered_wrench_and_the_thruster_margin():
    """Far off the path the Heavy saturates: the controller answers with 8 commands, its tau_applied
    (what BGF's y filters, and the navigation filter's input) is B f_sat, parallel to the request and
    smaller, and its margin is the thrusters'."""
    controller = Controller(load_scenario("bluerov2_heavy", {"controller.initial_estimate": 1.0}))
    command = controller.update(0.0, [3.0, 2.0, -1.0], [1.0, 0, 0, 0], np.zeros(6))
    state, allocated = controller.state, controller.thrusters
    assert command.shape == (8,) and np.array_equal(command, allocated.command)
    assert state.margin == allocated.margin > 1.0
    assert np.array_equal(state.tau_applied, allocated.wrench)
    assert np.array_equal(controller._tau_applied, BLUEROV2_HEAVY.allocation @ allocated.thrust)
    assert np.allclose(state.tau_applied * state.margin, state.tau_requested, rtol=1e-12, atol=1e-9)


FAST = {"controller.kernel": "fast"}


@pytest.mark.slow
def test_the_fast_kernel_allocates_as_the_reference_does(tmp_path, capsys):
    """In process and in the sim profile the fast kernel allocates too (it was refused before): far
    off the path, saturated, the same commands, thrusts, margin and delivered wrench as the reference
    (tests/test_fast_kernel.py compares whole runs); `uuv simulate` flies the file."""
    scenario = load_scenario("bluerov2_heavy", {"controller.initial_estimate": 1.0})
    reference, lean = Controller(scenario), Controller(scenario.updated(FAST))
    for t, pos in ((0.0, [3.0, 2.0, -1.0]), (0.01, [2.9, 2.1, -0.9])):
        a, b = (c.update(t, pos, [1.0, 0, 0, 0], np.zeros(6)) for c in (reference, lean))
        assert b.shape == (8,) and np.allclose(b, a, rtol=0.0, atol=1e-12)
        assert lean.thrusters.margin == pytest.approx(reference.thrusters.margin, rel=1e-12) and lean.thrusters.margin > 1
        for name in ("thrust_requested", "thrust", "wrench"):
            assert np.allclose(getattr(lean.thrusters, name), getattr(reference.thrusters, name), rtol=0.0, atol=1e-9)
        assert np.array_equal(lean.state.tau_applied, lean.thrusters.wrench)
    path = tmp_path / "heavy_fast.toml"
    path.write_text(load_scenario("bluerov2_heavy", FAST).toml())
    assert main(["simulate", str(path), "--duration", "0.5"]) == 0, capsys.readouterr().err


def test_in_the_ardusub_profile_the_fast_kernel_computes_the_reference_wrench():
    """No allocation there: the law's wrench clamped per axis to the sticks' reach, which the kernel
    computes. Both kernels fed the same measurements (the reference pose plus noise) give the same
    wrench, clamped steps included."""
    scenario = load_scenario("bluerov2_heavy")
    limits = joystick_from(scenario).limits()
    reference = Controller(scenario, allocate=False, tau_max=limits)
    lean = Controller(scenario.updated(FAST), allocate=False, tau_max=limits)
    rng, dt, clamped = np.random.default_rng(3), scenario.run.dt, 0
    for k in range(300):
        r = reference.trajectory.sample(k * dt)
        pos, quat, nu = r.pos + rng.normal(0.0, 0.2, 3), r.quat + rng.normal(0.0, 0.1, 4), r.nu + rng.normal(0.0, 0.3, 6)
        lean._fast.copy_state_of(reference)
        a, b = reference.update(k * dt, pos, quat, nu.copy()), lean.update(k * dt, pos, quat, nu.copy())
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-9)
        clamped += bool(np.any(np.abs(a) >= limits))
    assert 0 < clamped < 300  # the per-axis clamp was exercised, and not only
