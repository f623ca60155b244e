"""The closed loop on the real FMU: the known-parameter baseline, TEB against BGF on the paper's spiral
(the paper's claims as numbers), the halving of the control period, trajectory scaling (Fig. 6) and
the quaternion sign at the start. The 100-s runs are made once per module and shared."""

import math

import numpy as np
import pytest

from bridge.plant import plant_from_scenario
from controller.closed_loop import simulate
from controller.node import Controller, trajectory_from
from fmu_src.variables import PAPER_INERTIA, PAPER_LINEAR_DRAG, PAPER_QUADRATIC_DRAG
from uuv.core.quaternion import quat_product, quat_yaw
from uuv.scenario import load_scenario

PAPER_PARAMETERS = np.array(PAPER_INERTIA + PAPER_LINEAR_DRAG + PAPER_QUADRATIC_DRAG)  # a, paper eq. 20
NAMES = [f"{group}{i}" for group in ("m", "dl", "dq") for i in range(1, 7)]
EXCITED = ["m1", "m3", "m6", "dl1", "dl3", "dl6", "dq1", "dq3", "dq6"]


def run(name, overrides=None, on_step=None):
    scenario = load_scenario(name, overrides)
    with plant_from_scenario(scenario) as plant:
        return simulate(scenario, plant, on_step=on_step)


def position_error(result):
    return np.linalg.norm(result.pos_error, axis=1)


def rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


# -- the known-parameter baseline ------------------------------------------------------------------

OFFSET_ATTITUDE = [math.cos(math.radians(10)), *(math.sin(math.radians(10)) * np.array([1.0, -2.0, 2.0]) / 3.0)]


@pytest.mark.parametrize("name, start", [
    ("station_keeping", {"plant.initial_position": [0.6, -0.8, 5.0], "plant.initial_quaternion": OFFSET_ATTITUDE}),
    ("paper_bgf", {"plant.initial_position": [10.0, 0.8, 0.6],  # 1 m off the start, 20 deg about (1,-2,2)/3
                   "plant.initial_quaternion": quat_product(quat_yaw(math.pi / 2), OFFSET_ATTITUDE).tolist()}),
])
@pytest.mark.slow
def test_known_parameters_errors_decay_exponentially_from_1_m_and_20_deg(built_fmu, name, start):
    result = run(name, {"controller.law": "known", "run.duration": 20.0, **start})
    pos, att = position_error(result), result.attitude_error
    assert pos[0] == pytest.approx(1.0) and att[0] == pytest.approx(math.radians(20))
    windows = [(result.time >= t0) & (result.time < t0 + 2.0) for t0 in range(0, 20, 2)]
    for errors in (pos, att):
        peaks = np.array([errors[w].max() for w in windows])
        shrinking = peaks[:-1] > 1e-6  # below that, what is left is the 10 ms hold
        assert np.all(peaks[1:][shrinking] < 0.25 * peaks[:-1][shrinking]), peaks  # at least e^-0.69 per second
    assert pos[result.time >= 15].max() < 1e-3 and att[result.time >= 15].max() < 1e-3


# -- TEB against BGF on the 100-s spiral -------------------------------------------------------------

class GainCheck:
    """Called after every step of a BGF run: P = (P^-1)^-1 symmetric positive definite, ||P||_F <= k0."""

    def __init__(self):
        self.steps, self.max_asymmetry, self.min_eigenvalue, self.max_norm = 0, 0.0, np.inf, 0.0
        self.norm_mismatch = 0.0

    def __call__(self, controller):
        P_inverse, estimate = controller.estimate.P_inverse, controller.estimate
        self.steps += 1
        self.max_asymmetry = max(self.max_asymmetry, np.abs(P_inverse - P_inverse.T).max())
        self.min_eigenvalue = min(self.min_eigenvalue, np.linalg.eigvalsh(P_inverse).min())
        self.max_norm = max(self.max_norm, estimate.gain_norm)
        if self.steps % 100 == 1:  # the norm the forgetting uses, against an explicit inverse
            direct = np.linalg.norm(np.linalg.inv(P_inverse))
            self.norm_mismatch = max(self.norm_mismatch, abs(direct - estimate.gain_norm) / direct)


FAST = {"controller.kernel": "fast"}  # the reference's steps to round-off (tests/test_fast_kernel.py), ~10x quicker


@pytest.fixture(scope="module")
def spiral(built_fmu):
    """The paper's runs on the reference kernel (the claims, the gain's checks); the halved control
    period's 20,000-step runs on the fast kernel: within 1e-9 m of the reference, 5 % is the claim."""
    pytest.importorskip("numba")
    check = GainCheck()
    runs = {("bgf", 0.01): run("paper_bgf", on_step=check), ("teb", 0.01): run("paper_teb")}
    for law in ("teb", "bgf"):
        runs[law, 0.005] = run(f"paper_{law}", {"run.dt": 0.005, **FAST})
    return runs, check


def convergence_time(result, name, tolerance=0.1):
    """The time after which the estimate of `name` stays within tolerance of the truth (inf: never)."""
    i = NAMES.index(name)
    outside = np.nonzero(np.abs(result.a_hat[:, i] - PAPER_PARAMETERS[i]) > tolerance * PAPER_PARAMETERS[i])[0]
    if len(outside) == 0:
        return 0.0
    return math.inf if outside[-1] == len(result.time) - 1 else float(result.time[outside[-1] + 1])


def claims(result):
    force, torque = (np.linalg.norm(result.tau_requested[:, axes], axis=1) for axes in (slice(0, 3), slice(3, 6)))
    return {"rms position error (m)": rms(position_error(result)),
            "rms attitude error (rad)": rms(result.attitude_error),
            "peak |force| (N)": force.max(), "peak |torque| (N.m)": torque.max(),
            **{f"t({p}) within 10 % (s)": convergence_time(result, p) for p in EXCITED}}


@pytest.mark.slow
def test_tracking_errors_converge_under_both_laws(spiral):
    runs, _ = spiral
    for law in ("teb", "bgf"):
        result = runs[law, 0.01]
        early, late = result.time < 10, result.time >= 90
        for errors in (position_error(result), result.attitude_error):
            assert errors[late].max() < 0.1 * errors[early].max(), law
    bgf = runs["bgf", 0.01]
    assert position_error(bgf)[bgf.time >= 20].max() < 1e-3 and bgf.attitude_error[bgf.time >= 20].max() < 1e-3


@pytest.mark.slow
def test_bgf_gain_stays_bounded_symmetric_positive_definite(spiral):
    runs, check = spiral
    assert check.steps == len(runs["bgf", 0.01].time)
    assert check.max_asymmetry == 0.0 and check.min_eigenvalue > 0.0
    assert check.max_norm <= 10000.0 and runs["bgf", 0.01].P_norm.max() <= 10000.0
    assert runs["bgf", 0.01].P_norm.max() > 0.99 * 10000.0  # the bound is reached, and held
    assert check.norm_mismatch < 1e-6
    assert runs["bgf", 0.01].forgetting.min() >= 0.0


@pytest.mark.slow
def test_bgf_prediction_error_becomes_small(spiral):
    result = spiral[0]["bgf", 0.01]
    e1, late = np.linalg.norm(result.e1, axis=1), result.time >= 50
    applied = np.linalg.norm(result.tau_applied, axis=1)
    assert e1.max() > 10.0  # it starts large (a_hat(0) = 0) ...
    assert e1[late].max() < 1e-4 * applied[late].max()  # ... and ends at the O(h^2) of the filters


@pytest.mark.slow
@pytest.mark.parametrize("law", ["teb", "bgf"])
def test_halving_the_control_period_barely_changes_the_rms_errors(spiral, law):
    runs, _ = spiral
    coarse, fine = runs[law, 0.01], runs[law, 0.005]
    assert coarse.time[-1] == fine.time[-1] == 100.0
    for metric in (lambda r: rms(position_error(r)), lambda r: rms(r.attitude_error)):
        assert metric(fine) == pytest.approx(metric(coarse), rel=0.05)


@pytest.mark.slow
def test_paper_claims_bgf_against_teb(spiral):
    """Paper §III.C: BGF tracks better, asks for smaller and smoother wrenches and converges faster.
    dl6 and dq6 are excited only in the fixed combination dl6 + a_omega dq6 on the plateau (constant
    yaw rate): neither law separates them, so the claim is checked on that combination."""
    runs, _ = spiral
    teb, bgf = claims(runs["teb", 0.01]), claims(runs["bgf", 0.01])
    print("\n{:<32} {:>12} {:>12}".format("paper claim (100-s spiral)", "TEB", "BGF"))
    for key in teb:
        print(f"{key:<32} {teb[key]:12.4g} {bgf[key]:12.4g}")
    for key in ("rms position error (m)", "rms attitude error (rad)", "peak |force| (N)", "peak |torque| (N.m)"):
        assert bgf[key] < teb[key], key
    for p in ("m1", "m3", "m6", "dl1", "dl3", "dq1", "dq3"):
        assert bgf[f"t({p}) within 10 % (s)"] < 5.0 and bgf[f"t({p}) within 10 % (s)"] < teb[f"t({p}) within 10 % (s)"]
    a_omega = 0.4
    for p in ("dl6", "dq6"):
        assert math.isinf(bgf[f"t({p}) within 10 % (s)"]) and math.isinf(teb[f"t({p}) within 10 % (s)"])
    combination = lambda a: a[11] + a_omega * a[17]  # noqa: E731
    truth = combination(PAPER_PARAMETERS)
    assert combination(runs["bgf", 0.01].a_hat[-1]) == pytest.approx(truth, rel=0.01)
    assert abs(combination(runs["teb", 0.01].a_hat[-1]) - truth) > 0.1 * truth


# -- trajectory scaling (paper §IV, Fig. 6) --------------------------------------------------------------

LIMIT = 500.0


@pytest.fixture(scope="module")
def scaling(built_fmu):
    """On the fast kernel (it scales and saturates as the reference does, tests/test_fast_kernel.py)."""
    pytest.importorskip("numba")
    return {"scaled": run("paper_scaling", FAST),
            "unscaled": run("paper_scaling", {"scaling.enabled": False, **FAST}),
            "unlimited": run("paper_scaling", {"scaling.enabled": False, "actuators.tau_max": [1e6] * 6, **FAST})}


@pytest.mark.slow
def test_scaling_keeps_the_requested_surge_force_near_the_limit(scaling):
    peaks = {k: np.abs(r.tau_requested[:, 0]).max() for k, r in scaling.items()}
    print(f"\npeak requested |X|: unlimited {peaks['unlimited']:.0f} N, unscaled with the 500 N limit "
          f"{peaks['unscaled']:.0f} N, scaled {peaks['scaled']:.0f} N (paper: ~6000 N unscaled, 510 N scaled)")
    # The spiral itself needs 4x the limit with our plateau reading (a_omega = 0.4 rad/s; the paper's
    # 6000 N is 12x); flown unscaled into the limit, the saturated loop asks for more than 8x.
    assert peaks["unlimited"] > 4 * LIMIT and peaks["unscaled"] > 8 * LIMIT
    assert peaks["scaled"] <= 1.05 * LIMIT
    assert position_error(scaling["unscaled"]).max() > 5.0 > 20 * position_error(scaling["scaled"]).max()
    # and smoothly: no relay chatter while it rides the limit (a switched design showed ~3400 N/s)
    scaled = scaling["scaled"]
    riding = scaled.time > 10.0
    surge_rate = np.diff(scaled.tau_requested[riding, 0]) / np.diff(scaled.time[riding])
    assert np.sqrt(np.mean(surge_rate**2)) < 100.0


@pytest.mark.slow
def test_scaling_flies_the_whole_path_with_continuous_sigma_dot_and_sigma_ddot(scaling):
    result, scenario = scaling["scaled"], load_scenario("paper_scaling")
    rate, h = scenario.scaling.rate, scenario.run.dt
    assert result.sigma[-1] == pytest.approx(100.0, abs=h) and result.time[-1] > 150.0
    assert np.all((0.0 <= result.sigma_dot) & (result.sigma_dot <= 1.0)) and result.sigma_dot.min() < 0.6
    assert np.all(np.diff(result.sigma) >= 0.0)
    # continuous: per step they move by at most h times their bounded rates
    assert np.abs(np.diff(result.sigma_dot)).max() <= h * np.abs(result.sigma_ddot).max() * 1.01
    assert np.abs(np.diff(result.sigma_ddot)).max() <= h * (rate**2 + 2 * rate * np.abs(result.sigma_ddot).max())
    assert result.slowing.any() and not result.slowing.all()


@pytest.mark.slow
def test_a_sustained_impossible_demand_stops_the_reference(built_fmu):
    """A 2 m/s head current needs 540 N of thrust just to hold still, more than the 500 N the vehicle
    has: the reference slows to a stop and stays there, nothing goes backwards or becomes NaN."""
    result = run("paper_scaling", {"controller.law": "known", "plant.current_E": -2.0, "run.time_limit": 30.0})
    assert result.time[-1] == pytest.approx(30.0) and result.sigma[-1] < 2.0
    assert result.sigma_dot[-1] < 1e-9 and result.margin[result.time > 10].min() > 1.0
    assert np.all(np.diff(result.sigma) >= 0.0) and np.all(result.sigma_dot >= 0.0)
    for name in ("tau_requested", "tau_applied", "a_hat", "sigma", "sigma_dot", "sigma_ddot"):
        assert np.all(np.isfinite(getattr(result, name))), name


# -- the quaternion sign at the start ----------------------------------------------------------------------

@pytest.mark.parametrize("name, attitude", [("station_keeping", "paper"), ("station_keeping", "sign_aware"),
                                            ("paper_bgf", "paper")])
@pytest.mark.slow
def test_a_start_with_negative_q_dot_qd_does_not_unwind(built_fmu, name, attitude):
    """q(0) is 10 deg off q_d(0) but of the opposite sign (heading written 360 deg further round)."""
    yaw_d = 0.0 if name == "station_keeping" else 90.0
    overrides = {"plant.initial_yaw_deg": yaw_d + 370.0, "controller.attitude": attitude, "run.duration": 15.0}
    result = run(name, overrides)
    q_d0 = trajectory_from(load_scenario(name)).sample(0.0).quat
    assert result.quat[0] @ q_d0 < 0 < result.quat[0] @ result.quat_desired[0]  # attracted to -q_d(0)
    assert result.attitude_error.max() <= math.radians(10.0) + 1e-3
    extra_turn = np.sum(np.abs(result.nu[:, 5]) - np.abs(result.nu_desired[:, 5])) * 0.01  # yaw the reference did not ask for
    assert extra_turn < math.radians(15.0)  # 10 deg, not 350


def test_without_the_sign_choice_the_same_start_unwinds(built_fmu):
    """The counter-example that makes the test above meaningful: force q_d's sign to + and the paper's
    law turns the long way round."""
    scenario = load_scenario("station_keeping", {"plant.initial_yaw_deg": 370.0, "controller.law": "known"})
    controller = Controller(scenario)
    controller.reference_sign.sign = 1.0  # as if no sign were chosen at the start
    with plant_from_scenario(scenario) as plant:
        errors = []
        for k in range(1500):
            controller.update(k * 0.01, plant.pos, plant.quat, plant.nu)
            errors.append(controller.state.attitude_error)
            plant.set_wrench(controller.state.tau_applied)
            plant.step(0.01)
    assert max(errors) > math.radians(170.0)
