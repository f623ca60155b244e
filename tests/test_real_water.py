"""Real water (README "Real water"): the current and the sensors between plant and controller, the
same in both runners; the law's extensions and their bounds; the evidence of current_spiral."""
import dataclasses
import json
import math
import subprocess

import numpy as np
import pytest

from controller.projection import metric_projection
from uuv.analysis import water
from uuv.analysis.runs import load_run
from uuv.cli.plugins import simulate
from uuv.core.disturbance import OceanCurrent
from uuv.core.sensors import SensorSuite
from uuv.scenario import ScenarioError, load_scenario

from cosim import uuv

EXTENDED = "current_spiral_extended"


# -- bad input ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, message", [
    ("[controller]\nprojection = true\na_min = [1.0, " + "0.0, " * 17 + "]\n",
     r"\[controller\] a_min: element 0 \(1.0\) excludes a_hat\(0\) = 0.0"),
    ("[controller]\nprojection = true\ninitial_estimate = 0.5\na_max = [" + "100.0, " * 18 + "]\n",
     r"\[controller\] a_max: element 0 \(100.0\) excludes a_hat\(0\) = 107.5"),
    ("[controller]\nprojection = true\na_min = [0.0, 0.0]\n", r"a_min: expected 18 values, one per parameter"),
    ("[controller]\na_max = [" + "1.0, " * 18 + "]\n", r"a_max: bounds without projection = true would be ignored"),
    ("[controller]\nlaw = 'known'\ndisturbance = true\n", r"\[controller\] disturbance: the known law adapts nothing"),
    ("[controller]\nlaw = 'known'\nprojection = true\n", r"\[controller\] projection: the known law adapts nothing"),
    ("[controller]\nrelative_drag = true\n", r"\[controller\] relative_drag: needs the navigation filter's current estimate; "
     r"set \[navigation\] filter = true"),
    ("[controller]\ndead_zone = -0.1\n", r"\[controller\] dead_zone: -0.1 is out of range, must be >= 0"),
    ("[sensors.position]\nsigma = -0.05\n", r"\[sensors.position\] sigma: -0.05 is out of range, must be >= 0"),
    ("[sensors.velocity]\nrate = -5\n", r"\[sensors.velocity\] rate: -5.0 is out of range, must be >= 0"),
    ("[sensors.angular_rate]\nbias_walk = -1e-4\n", r"\[sensors.angular_rate\] bias_walk: -0.0001 is out of range"),
    ("[sensors.position]\nlatency = 0.105\n", r"\[sensors.position\] latency: 0.105 s is not a multiple of \[run\] dt"),
    ("[sensors.attitude]\nrate = 30\n", r"\[sensors.attitude\] rate: 30.0 Hz is not a whole number of \[run\] dt"),
    ("[sensors]\nseed = 1.5\n", r"\[sensors\] seed: expected an integer \(got 1.5\)"),
    ("[sensors]\nseed = true\n", r"\[sensors\] seed: expected an integer \(got True\)"),
    ("[current]\nseed = 'x'\n", r"\[current\] seed: expected an integer \(got 'x'\)"),
    ("[current]\nsigma = [0.1, -0.1, 0]\n", r"\[current\] sigma: -0.1 is out of range, must be >= 0"),
    ("[sensors.position]\nsigam = 1\n", r"\[sensors.position\]: unknown key 'sigam' \(did you mean 'sigma'\?\)"),
    ("[sensors]\npositon = {sigma = 1}\n", r"\[sensors\]: unknown key 'positon' \(did you mean 'position'\?\)"),
    ("[navigation]\nfiltre = true\n", r"\[navigation\]: unknown key 'filtre' \(did you mean 'filter'\?\)"),
    ("[navigation]\nacceleration_bias = true\n",
     r"\[navigation\] acceleration_bias: a state of the navigation filter, which is off; set filter = true"),
    ("[navigation]\nacceleration_bias_noise = 0.0\n",
     r"\[navigation\] acceleration_bias_noise: 0.0 is out of range, must be > 0"),
    ("[navigation]\nposition_step = 'rk4'\n", r"\[navigation\] position_step: 'rk4' is not one of euler, midpoint"),
    ("[navigation]\ncurrent_noise = [0.01, 0.01]\n", r"\[navigation\] current_noise: expected a number or expected a "
     r"list of 3 numbers, not 2"),
    ("[navigation]\ncurrent_noise = [0.01, 0.0, 0.01]\n", r"\[navigation\] current_noise: 0.0 is out of range, must be > 0"),
    ("[sensors.position]\nlatency = -0.1\n", r"\[sensors.position\] latency: -0.1 is out of range, must be >= 0"),
    ("[sensors.angular_rate]\nlatency = -0.02\n", r"\[sensors.angular_rate\] latency: -0.02 is out of range"),
    ("[controller]\nlaw = 'known'\ndead_zone = 0.1\n", r"\[controller\] dead_zone: the known law adapts nothing"),
    ("[controller]\nlaw = 'known'\nleakage = 0.1\n", r"\[controller\] leakage: the known law adapts nothing"),
    ("[controller]\nleakage = -1.0\n", r"\[controller\] leakage: -1.0 is out of range, must be >= 0"),
    ("[controller]\nprojection = true\na_min = [5.0, " + "0.0, " * 17 + "]\na_max = [1.0, " + "1e4, " * 17 + "]\n",
     r"\[controller\] a_min: element 0 \(5.0\) exceeds a_max \(1.0\)"),
    ("[controller]\nprojection = true\na_max = [1.0, 1.0]\n",
     r"\[controller\] a_max: expected 18 values, one per parameter .* got 2"),
    ("[controller]\nrestoring = true\ndisturbance = true\nprojection = true\na_min = [" + "0.0, " * 18 + "]\n",
     r"\[controller\] a_min: expected 22 values, one per parameter .* got 18"),
    ("[sensors.velocity]\nrate = 1000\n", r"\[sensors.velocity\] rate: 1000.0 Hz is not a whole number of \[run\] dt"),
])
def test_bad_real_water_input_names_the_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_overrides_reach_the_sensor_subtables_and_the_paper_defaults_are_perfect():
    for name in ("paper_teb", "paper_bgf", "paper_scaling", "station_keeping"):
        s = load_scenario(name)
        assert s.sensors.perfect and not OceanCurrent(s.current_mean, s.current, s.run.dt).varying
        c = s.controller
        assert (c.n_parameters, c.projection, c.dead_zone, c.leakage, s.navigation.filter) == (18, False, 0.0, 0.0, False)
    s = load_scenario("paper_bgf", {"sensors.position.rate": 5.0, "sensors.position.latency": 0.1})
    assert (s.sensors.position.rate, s.sensors.position.latency, s.sensors.velocity.rate) == (5.0, 0.1, 0.0)
    assert not s.sensors.perfect
    unbounded = dataclasses.replace(load_scenario(EXTENDED).controller, a_min=None, a_max=None)
    assert unbounded.bounds() == ((0.0,) * 18 + (-math.inf,) * 4, (1e4,) * 18 + (math.inf,) * 4)  # the issue's defaults
    ext = load_scenario(EXTENDED)  # bounds the restoring pair by what it knows of its vehicle: 0.1 W, 0.1 m W
    lower, upper = ext.controller.bounds()
    W = ext.plant.value("W")
    assert ext.controller.n_parameters == 22 and lower == (0.0,) * 18 + (-0.1 * W, -0.1 * W, -math.inf, -math.inf)
    assert upper == (1e4,) * 18 + (0.1 * W, 0.1 * W, math.inf, math.inf)
    assert load_scenario(EXTENDED, {"controller.projection": False}).controller.a_min is None  # they go with it
    with pytest.raises(ScenarioError, match=r"a_max: bounds without projection"):  # unless given with it
        load_scenario(EXTENDED, {"controller.projection": False, "controller.a_max": [1.0] * 22})


# -- the models -------------------------------------------------------------------------------------
class _Config:
    def __init__(self, **kw):
        self.__dict__.update(kw)


@pytest.mark.slow
def test_the_current_is_a_seeded_gauss_markov_process_with_the_stationary_sigma_asked():
    config = _Config(sigma=(0.1, 0.05, 0.0), time_constant=5.0, seed=3)
    series = []
    for seed in (3, 3, 4):
        current = OceanCurrent((0.5, 0.0, 0.0), _Config(**{**config.__dict__, "seed": seed}), 0.01)
        series.append(np.array([current.advance() for _ in range(100_000)]))
    assert np.array_equal(series[0], series[1]) and not np.array_equal(series[0], series[2])
    mean, std = series[0].mean(axis=0), series[0].std(axis=0)
    assert mean[0] == pytest.approx(0.5, abs=0.03) and np.all(series[0][:, 2] == 0.0)
    assert std[:2] == pytest.approx([0.1, 0.05], rel=0.15)  # 1000 s of a 5-s process: ~200 independent samples
    lag = int(5.0 / 0.01)  # correlation e^-1 at one time constant
    x = series[0][:, 0] - mean[0]
    assert np.dot(x[:-lag], x[lag:]) / np.dot(x, x) == pytest.approx(math.exp(-1), abs=0.1)


def _suite(**position):
    perfect = _Config(sigma=0.0, bias_walk=0.0, rate=0.0, latency=0.0, perfect=True)
    config = _Config(seed=7, position=_Config(**{**perfect.__dict__, **position, "perfect": False}),
                     attitude=perfect, velocity=perfect, angular_rate=perfect, perfect=False)
    return SensorSuite(config, 0.01)


def test_a_sensor_samples_holds_and_delivers_late():
    suite = _suite(rate=5.0, latency=0.1)  # every 20 steps, 10 steps late
    quat, nu = np.array([1.0, 0, 0, 0]), np.zeros(6)
    seen = [suite.measure(np.array([k, 0.0, 0.0]), quat, nu)[0][0] for k in range(100)]
    assert seen[:30] == [0.0] * 30  # the sample of t = 0 until the one of step 20 arrives at step 30
    assert seen[30:50] == [20.0] * 20 and seen[50:70] == [40.0] * 20


@pytest.mark.slow
def test_sensor_noise_and_bias_have_the_sizes_asked_and_leave_other_sensors_alone():
    quat, nu, pos = np.array([1.0, 0, 0, 0]), np.zeros(6), np.zeros(3)
    noisy = _suite(sigma=0.05)
    errors = np.array([noisy.measure(pos, quat, nu)[0] for _ in range(20_000)])
    assert errors.std() == pytest.approx(0.05, rel=0.03) and abs(errors.mean()) < 0.002
    walking = _suite(bias_walk=0.01)
    drift = np.array([walking.measure(pos, quat, nu)[0] for _ in range(10_000)])  # 100 s
    assert 0.01 * 10 / 5 < np.abs(drift[-1]).max() < 0.01 * 10 * 5  # ~ 0.01 sqrt(100) per axis
    assert np.array_equal(noisy.measure(pos, quat, nu)[1], quat)  # a perfect attitude sensor passes q through


def test_the_metric_projection_is_the_argmin_and_never_moves_away_from_a_point_inside():
    rng = np.random.default_rng(0)
    for _ in range(200):
        A = rng.standard_normal((8, 8))
        G = A @ A.T + 1e-3 * np.eye(8) + np.diag(rng.uniform(0, 1e4, 8))
        lower, upper = np.r_[np.zeros(5), [-np.inf] * 3], np.r_[np.full(5, 10.0), [np.inf] * 3]
        u = rng.uniform(-20, 30, 8)
        x = metric_projection(u, G, lower, upper)
        assert np.all(x >= lower) and np.all(x <= upper)
        g = G @ (x - u)  # KKT: free coordinates stationary, bounds pushing outwards
        free = (x > lower + 1e-9) & (x < upper - 1e-9)
        assert np.allclose(g[free], 0.0, atol=1e-6 * np.abs(G).max() * (1 + np.abs(u).max()))
        assert np.all(g[np.isclose(x, lower)] >= -1e-6 * np.abs(G).max()) and np.all(g[np.isclose(x, upper)] <= 1e-6 * np.abs(G).max())
        inside = rng.uniform(0, 10, 8)  # any point of the box (a true a): no farther in the metric G
        assert (x - inside) @ G @ (x - inside) <= (u - inside) @ G @ (u - inside) * (1 + 1e-9)


@pytest.mark.slow
def test_the_restoring_columns_are_the_plants_g():
    """The known law with the restoring columns flies the heavy, bottom-weighted plant as it flies the
    neutral one (g cancelled exactly); without them it cannot."""
    known = {"run.duration": 20.0, "controller.law": "known"}
    heavy = {**known, "plant.W_minus_B": 20.0, "plant.z_GB": 0.02, "plant.W": 1815.0}
    neutral = simulate(load_scenario("paper_bgf", known))
    without = simulate(load_scenario("paper_bgf", heavy))
    with_them = simulate(load_scenario("paper_bgf", {**heavy, "controller.restoring": True}))
    assert np.abs(with_them.true_pos - neutral.true_pos).max() < 1e-6  # g(q) held over each 10-ms step
    assert np.abs(with_them.true_quat - neutral.true_quat).max() < 1e-6
    assert np.abs(without.true_pos - neutral.true_pos).max() > 1e-3


def test_the_relative_drag_columns_are_the_plants_drag_through_the_water():
    """Y0's drag columns with nu_c = [R^T c; 0], times the true Dl, Dq, are D(nu_rel) nu_rel: checked against
    the analysis's current_drag (R [D(nu) nu - D(nu_rel) nu_rel]), written independently for the figures."""
    from controller.regressor import regressor
    from uuv.core.disturbance import current_drag
    from uuv.core.quaternion import Rquat
    rng = np.random.default_rng(5)
    Dl, Dq = np.array([70.0, 100, 100, 30, 50, 50]), np.array([100.0, 200, 200, 50, 100, 100])
    for _ in range(20):
        nu, c = rng.normal(0.0, 1.0, 6), rng.normal(0.0, 0.5, 3)
        q = rng.normal(size=4)
        R = Rquat(q / np.linalg.norm(q))
        water = np.concatenate((R.T @ c, np.zeros(3)))
        drag = regressor(nu, nu, np.zeros(6), water)[:, 6:] @ np.concatenate((Dl, Dq))
        still = (Dl + Dq * np.abs(nu)) * nu  # D(nu) nu, the drag in still water
        expected = still - np.concatenate((R.T @ current_drag(nu, R, c, Dl[:3], Dq[:3]), np.zeros(3)))
        assert np.allclose(drag, expected, rtol=1e-12, atol=1e-9)
        assert np.array_equal(regressor(nu, nu, np.zeros(6)), regressor(nu, nu, np.zeros(6), None))


def test_attitude_prediction_carries_the_late_held_sample_to_the_present():
    """A vehicle turning at a constant body rate, seen by the scenario's 50-Hz, 20-ms-late attitude sensor
    (noise off): the predicted attitude is the present one to round-off (exp is exact for constant omega);
    as measured it lags by omega (L + age)."""
    from controller.navigation import NavigationFilter
    from uuv.core.quaternion import attitude_error_angle, rotated
    from uuv.core.sensors import sensors_from
    quiet = {"sensors.attitude.sigma": 0.0, "sensors.angular_rate.sigma": 0.0, "sensors.angular_rate.bias_walk": 0.0,
             "sensors.position.sigma": 0.0, "sensors.velocity.sigma": 0.0,
             "navigation.attitude_filter": False, "navigation.attitude_prediction": True}
    scenario = load_scenario(EXTENDED, quiet)
    sensors, dt = sensors_from(scenario), scenario.run.dt
    nav = NavigationFilter(scenario.navigation, scenario.sensors, dt)
    omega, q0 = np.array([0.05, -0.1, 0.4]), np.array([0.9, 0.1, -0.2, 0.3]) / np.linalg.norm([0.9, 0.1, -0.2, 0.3])
    lag, predicted = [], []
    for k in range(300):
        q = rotated(q0, omega * k * dt)
        pos_m, q_m, nu_m = sensors.measure(np.zeros(3), q, np.concatenate((np.zeros(3), omega)))
        _, q_law, _ = nav.update(0.0 if k == 0 else dt, pos_m, q_m / np.linalg.norm(q_m), nu_m, np.zeros(6), q_m)
        if k > 10:
            lag.append(attitude_error_angle(q_m, q))
            predicted.append(attitude_error_angle(q_law, q))
    speed = np.linalg.norm(omega)
    assert max(predicted) < 1e-9
    assert min(lag) == pytest.approx(speed * 0.02, rel=1e-6) and max(lag) == pytest.approx(speed * 0.03, rel=1e-6)


@pytest.mark.parametrize("step", ["euler", "midpoint"])
def test_the_filters_position_step_on_a_turn_is_the_closed_form(step):
    """Pure prediction (no new fix) of a vehicle turning at omega = 0.4 rad/s at V = 4 m/s, the wrench that
    holds its body velocity given. In NED as complex numbers (north + i east), theta = omega h: Euler's
    p += h R(q_k) v is the polygon h V (e^(i theta k) - 1) / (e^(i theta) - 1), its centre V h / 2 off the
    circle's (0.04 m from the truth across a half turn); the midpoint attitude gives h V (e^(i theta k) - 1)
    / (2 i sin(theta / 2)), the circle but for the chord's length, (theta^2 / 24) of the radius."""
    from controller.navigation import NavigationFilter
    from uuv.core.quaternion import rotated
    scenario = load_scenario(EXTENDED, {"navigation.position_step": step})
    nav, h, n = NavigationFilter(scenario.navigation, scenario.sensors, scenario.run.dt), scenario.run.dt, 785
    omega, v = np.array([0.0, 0.0, 0.4]), np.array([4.0, 0.0, 0.0])
    M, D = np.array(nav.M), nav.Dl + nav.Dq * np.abs(v)
    tau = np.concatenate((np.cross(omega, M * v) + D * v, np.zeros(3)))  # v_dot = 0 in the filter's model
    for k in range(n + 1):
        p, _, nu = nav.update(0.0 if k == 0 else h, np.zeros(3), rotated(np.array([1.0, 0.0, 0.0, 0.0]), omega * k * h),
                              np.concatenate((v, omega)), tau)
    theta, turn = 0.4 * h, np.exp(1j * 0.4 * h * n) - 1.0
    expected = 4.0 * h * turn / ((np.exp(1j * theta) - 1.0) if step == "euler" else 2j * math.sin(theta / 2))
    truth = 4.0 * turn / 0.4j
    assert np.allclose(nu[:3], v, atol=1e-12) and p[2] == 0.0
    assert abs(complex(p[0], p[1]) - expected) < 1e-9
    assert abs(expected - truth) == (pytest.approx(4.0 * h, rel=1e-3) if step == "euler" else pytest.approx(
        10.0 * abs(turn) * theta ** 2 / 24, rel=1e-3))


def test_the_current_noise_is_per_axis_or_one_for_all():
    from controller.navigation import NavigationFilter
    for value, expected in ((0.02, [0.02] * 3), ([0.01, 0.02, 0.003], [0.01, 0.02, 0.003])):
        scenario = load_scenario(EXTENDED, {"navigation.current_noise": value})
        Q = NavigationFilter(scenario.navigation, scenario.sensors, scenario.run.dt).Q
        assert np.allclose(np.sqrt(np.diag(Q)[6:]), expected, rtol=1e-15) and np.count_nonzero(Q - np.diag(np.diag(Q))) == 0


@pytest.mark.slow
def test_the_laws_drag_sees_no_vertical_current_where_the_filter_carries_w_minus_b():
    """The known law (true parameters and restoring pair), every sensor perfect, still water: the filter's
    c_D takes up W - B, which its model leaves out; the law's relative drag against that fictitious
    vertical current holds the vehicle pitched, against the horizontal current only it flies as
    without the filter. On the fast kernel (the reference's steps to round-off, tests/test_fast_kernel.py)."""
    pytest.importorskip("numba")
    perfect = {f"sensors.{s}.{k}": 0.0 for s in ("position", "velocity", "attitude", "angular_rate")
               for k in ("sigma", "rate", "latency")}
    still = {"run.duration": 60.0, "controller.kernel": "fast", "controller.law": "known", "controller.disturbance": False,
             "controller.projection": False, "navigation.attitude_filter": False, "current.mean": [0.0, 0.0, 0.0],
             "current.sigma": [0.0, 0.0, 0.0], "sensors.angular_rate.bias_walk": 0.0, **perfect}
    pitch = {}
    for label, extra in (("vertical", {"navigation.vertical_current": True}), ("horizontal", {}),
                         ("no filter", {"navigation.filter": False, "controller.relative_drag": False})):
        scenario = load_scenario(EXTENDED, {**still, **extra})
        pitch[label] = simulate(scenario).summary()["truth_rms_attitude_error_rad"]
    assert pitch["vertical"] > 0.01 and pitch["horizontal"] < 0.001 and pitch["no filter"] < 0.001, pitch


# -- both runners, the same water -----------------------------------------------------------------------
@pytest.mark.slow
def test_uuv_run_flies_the_same_current_and_sensors_as_uuv_simulate(tmp_path):
    """Real processes over MAVLink: the bridge feeds the same current sequence to the FMU and the same
    measurements (to float32) to the controller as the in-process runner; truth and measurement logged."""
    duration = 4.0
    done = subprocess.run(uuv("run", EXTENDED, "--duration", duration, "--out", tmp_path / "run"),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    logged = load_run(tmp_path / "run")
    run = simulate(load_scenario(EXTENDED, {"run.duration": duration}))
    plant, measured, nav = logged["/plant/state"], logged["/sensors/measured"], logged["/controller/navigation"]
    n = len(run.time)
    assert len(plant) == len(measured) == len(nav) == n
    assert np.array_equal(plant["current"], run.current)  # the same Gauss-Markov draws, bit for bit
    assert np.abs(plant["pos"] - run.true_pos).max() < 1e-3
    assert np.abs(measured["pos"] - run.pos_raw).max() < 1e-3  # the sensor model sits in the bridge
    assert np.abs(nav["pos"] - run.pos).max() < 1e-3  # and the filter in the controller
    assert measured["fresh"][:, 0].sum() == pytest.approx(duration * 5, abs=1)  # 5-Hz fixes
    assert np.abs(measured["pos"] - plant["pos"]).max() > 0.1  # the controller really saw another state


# -- the evidence ---------------------------------------------------------------------------------------
EVIDENCE_S = 120.0


@pytest.fixture(scope="module")
def flown():
    """The paper's BGF in real water and the extended law there (same seeds), on the fast kernel (equal
    to the reference to round-off, tests/test_fast_kernel.py)."""
    pytest.importorskip("numba")
    runs = {}
    for name in ("current_spiral", EXTENDED):
        scenario = load_scenario(name, {"run.duration": EVIDENCE_S, "controller.kernel": "fast"})
        run = simulate(scenario)
        runs[name] = (scenario, run, water.summary(water.from_simulation(run), scenario))
    return runs


@pytest.mark.slow
def test_the_unextended_law_is_measurably_worse_on_the_same_seed(flown):
    plain, extended = flown["current_spiral"][2], flown[EXTENDED][2]
    assert plain["truth_rms_position_error_m"] > 3 * extended["truth_rms_position_error_m"]
    assert plain["truth_rms_attitude_error_rad"] > 3 * extended["truth_rms_attitude_error_rad"]


@pytest.mark.slow
def test_the_navigation_filter_beats_the_measurement_it_is_given(flown):
    """What the filter is for (issue 12: "show both, raw and filtered"): against the truth, after the
    first 20 s, the position it hands the law is far better than the acoustic fix it is given (5 Hz, 100 ms
    late: on the 4-m/s spiral the held, late fix is ~0.8 m behind, measured; the filter 0.023 m), and the
    body velocity better than the DVL's (0.041 against 0.011 m/s)."""
    run = flown[EXTENDED][1]
    late = run.time > 20.0

    def rms(a, b):
        return float(np.sqrt(np.mean(np.sum((a[late] - b[late]) ** 2, axis=1))))
    filtered, raw = rms(run.pos, run.true_pos), rms(run.pos_raw, run.true_pos)
    assert filtered < 0.1 * raw and filtered < 0.05, (filtered, raw)
    filtered, raw = rms(run.nu[:, :3], run.true_nu[:, :3]), rms(run.nu_raw[:, :3], run.true_nu[:, :3])
    assert filtered < 0.5 * raw, (filtered, raw)


UNBOUNDED_RESTORING = {"controller.a_min": [0.0] * 18 + [-math.inf] * 4, "controller.a_max": [1e4] * 18 + [math.inf] * 4}


@pytest.fixture(scope="module")
def flown_600s():
    """The clean BGF, the extended law, and the extended law with its restoring pair unbounded (the
    default, which the scenario replaces by its bounds), over the issue's 600 s, with the fast kernel (equal to the
    reference to round-off, tests/test_fast_kernel.py; 10x quicker): over 120 s the start
    transient dominates both runs' RMS (clean 0.039 m, 0.010 rad; extended 0.051 m, 0.019 rad: within
    2x), which says nothing about the water, and the estimates have not settled."""
    pytest.importorskip("numba")
    runs = {}
    for label, name, overrides in (("clean", "paper_bgf", {}), ("extended", EXTENDED, {}),
                                   ("unbounded", EXTENDED, UNBOUNDED_RESTORING)):
        scenario = load_scenario(name, {"run.duration": 600.0, "controller.kernel": "fast", **overrides})
        run = simulate(scenario)
        runs[label] = (scenario, run, water.summary(water.from_simulation(run), scenario))
    return runs


@pytest.mark.slow
def test_no_estimate_leaves_its_bounds(flown_600s):
    scenario, run, _ = flown_600s["extended"]
    lower, upper = (np.array(b) for b in scenario.controller.bounds())
    assert np.all(run.a_hat >= lower) and np.all(run.a_hat <= upper)
    late = (np.arange(len(run.a_hat)) > 100)[:, None]
    assert np.any(np.isclose(run.a_hat[:, :18], 0.0, atol=1e-9) & late)  # it did bite: drag and inertia at 0
    assert np.any(np.isclose(run.a_hat[:, 19], lower[19], atol=1e-6) & late[:, 0])  # and z_GB W at -0.1 m W
    assert np.isfinite(run.a_hat).all()


@pytest.mark.slow
def test_the_extended_laws_estimates_stay_bounded(flown_600s):
    """No monotone growth over the last half (water.summary's `estimate_drifting`: |a_hat - a| rising
    over ten 30-s windows in a row, not held at a bound). The criterion can fail: the same run with the
    restoring pair unbounded drifts (z_GB W: -337 at 600 s, its error rising through all ten windows)."""
    scenario, _, figures = flown_600s["extended"]
    names = water.parameter_names(scenario)
    assert not any(figures["estimate_drifting"]), [n for n, d in zip(names, figures["estimate_drifting"]) if d]
    _, _, unbounded = flown_600s["unbounded"]
    assert "z_GB·W" in [n for n, d in zip(names, unbounded["estimate_drifting"]) if d]
    assert unbounded["final_estimate"][19] < -181.5  # past the bound (-337 at 600 s), and going (truth 36)


@pytest.mark.slow
def test_the_extended_laws_tracking_stays_within_twice_the_clean_bgf_run(flown_600s):
    """Issue 12's claim, over its 600 s (README "Real water": 0.0344 m and 0.0075 rad against the clean
    run's 0.0176 m and 0.0046 rad, 1.95x and 1.63x; 2.08x and 2.33x before the filter's midpoint
    position step and its process noise from the measured model error and the current's own walk)."""
    clean, extended = flown_600s["clean"][2], flown_600s["extended"][2]
    assert extended["truth_rms_position_error_m"] <= 2 * clean["truth_rms_position_error_m"]
    assert extended["truth_rms_attitude_error_rad"] <= 2 * clean["truth_rms_attitude_error_rad"]


@pytest.mark.slow
def test_the_navigation_filters_process_noise_is_what_its_model_misses():
    """current_spiral_extended's [navigation] acceleration_noise is the white-equivalent intensity of
    the nominal model's error, measured from the truth: per step, the true velocity change minus the
    model's (v_dot = M^-1 (tau - omega x (M v) - D (v - R^T c)), D = Dl + Dq |v - R^T c|, written here
    from docs/CONTROL.md, at the true state and current), summed over a position fix period T;
    sqrt(RMS^2 / T). As is, heave's is W - B, which the model leaves out; with the steady W - B taken
    out (the filter's c_D carries it as a state), the largest axis is the scenario's value."""
    from uuv.core.quaternion import Rquat, Smtrx
    scenario = load_scenario(EXTENDED, {"run.duration": 100.0, "controller.kernel": "fast"})
    run, nav, h = simulate(scenario), scenario.navigation, scenario.run.dt
    M, Dl, Dq = (np.array(x) for x in (nav.inertia, nav.linear_drag, nav.quadratic_drag))
    v, omega = run.true_nu[:-1, :3], run.true_nu[:-1, 3:]
    water_velocity = v - np.einsum("kji,kj->ki", np.array([Rquat(q) for q in run.true_quat[:-1]]), run.current[:-1])
    model = (run.tau_applied[:-1, :3] - np.einsum("kij,kj->ki", np.array([Smtrx(w) for w in omega]), M * v)
             - (Dl + Dq * np.abs(water_velocity)) * water_velocity) / M
    residual = (run.true_nu[1:, :3] - v - h * model)[500:]  # after the first 5 s
    k_b = np.array([Rquat(q)[2] for q in run.true_quat[:-1]])[500:]  # R^T e_3: where W - B pulls in the body
    period = round(1.0 / scenario.sensors.position.rate / h)

    def intensity(r):
        summed = r[:len(r) // period * period].reshape(-1, period, 3).sum(axis=1)
        return np.sqrt(np.mean(summed ** 2, axis=0) * scenario.sensors.position.rate)
    as_is, steady_out = intensity(residual), intensity(residual - h * 20.0 * k_b / M)
    assert as_is[2] == pytest.approx((20.0 / 265.0) * math.sqrt(0.2), rel=0.1)  # (W - B) / M_Z over T
    assert np.all(as_is[:2] < 0.1 * as_is[2])
    assert steady_out.max() == pytest.approx(nav.acceleration_noise, rel=0.1), steady_out


def test_the_paper_runs_log_nothing_new_and_keep_their_vector_sizes():
    """Default runs: perfect sensors are not simulated, the law has its 18 parameters, no new series
    but the truth (equal to the measurement)."""
    run = simulate(load_scenario("paper_bgf", {"run.duration": 1.0}))
    assert run.a_hat.shape[1] == 18 and np.array_equal(run.true_pos, run.pos) and np.array_equal(run.pos_raw, run.pos)
    assert np.array_equal(run.true_nu, run.nu) and not run.current.any() and not run.navigation_sigma.any()
    assert json.dumps(run.summary())  # serialisable as before


def test_dead_zone_and_leakage_do_what_they_say():
    """TEB's dead zone: no adaptation from |s| <= delta; sigma-modification: with no error, a_hat returns to
    a_hat(0); projection onto the bounds. (BGF's, whose prediction term still acts inside the dead zone:
    tests/test_real_water_terms.py, against the closed form of a step.)"""
    from controller.adaptation import TEB, Robust
    rng = np.random.default_rng(1)
    Y, nu, tau = rng.standard_normal((6, 18)), rng.standard_normal(6), rng.standard_normal(6)
    small = np.full(6, 0.01)  # |s| = 0.0245
    law = TEB(np.ones(18), 50.0, Robust(dead_zone=0.05))
    law.update(0.0, Y, small, nu, tau)
    before = law.a_hat.copy()
    law.update(0.01, Y, small, nu, np.zeros(6))
    assert np.array_equal(law.a_hat, before)
    leaky = TEB(np.ones(18), 50.0, Robust(leakage=1.0))
    leaky.a_hat = np.full(18, 3.0)
    for _ in range(500):  # 5 s at 1/s through gamma = 50: e^-250
        leaky.update(0.01, Y, np.zeros(6), nu, tau)
    assert np.allclose(leaky.a_hat, 1.0)
    bounded = TEB(np.zeros(18), 50.0, Robust(bounds=(np.zeros(18), np.full(18, 1e4))))
    bounded.update(0.01, Y, np.full(6, 100.0), nu, tau)
    assert np.all(bounded.a_hat >= 0.0) and np.any(bounded.a_hat == 0.0)
