"""Real water's terms against independent references (README "Real water", docs/CONTROL.md "Extensions"):
the earth-fixed disturbance columns against R(q), the BGF prediction with all 22 columns on the FMU,
BGF's dead zone and leakage against the closed form of one step, and the ArduSub profile streaming
the measurement (the refusals at load: tests/test_real_water.py's table)."""

import math
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.ardusub_vehicle import NED_VELOCITY, ArduSubVehicle
from bridge.plant import Plant, plant_from_scenario
from controller.adaptation import BGF, Robust
from controller.prediction import FilteredRegressor
from controller.regressor import N_PARAMETERS
from controller.restoring import ExtraColumns
from fmu_src.variables import PAPER_INERTIA, PAPER_LINEAR_DRAG, PAPER_QUADRATIC_DRAG
from uuv.cli.plugins import simulate
from uuv.core.quaternion import Rquat
from uuv.core.sensors import sensors_from
from uuv.runlog.writer import RunLog
from uuv.scenario import load_scenario

PAPER_PARAMETERS = np.array(PAPER_INERTIA + PAPER_LINEAR_DRAG + PAPER_QUADRATIC_DRAG)
E = np.eye(3)  # e_N, e_E, e_D

rng = np.random.default_rng(20261223)


def random_quat():
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


# -- 1. the earth-fixed disturbance columns ----------------------------------------------------------
@pytest.mark.parametrize("restoring", [False, True])
def test_the_disturbance_columns_are_the_earth_axes_seen_from_the_body(restoring):
    """Force rows: -R(q)^T e_i, the wrench that cancels a force along earth axis i; moment rows 0.
    With the restoring pair, no d_D: its column would be W - B's, [-k_b; 0], at every attitude."""
    extra = ExtraColumns(restoring=restoring, disturbance=True)
    axes = 2 if restoring else 3
    assert (extra.disturbance_axes, extra.count) == (axes, 2 * restoring + axes)
    for _ in range(50):
        q = random_quat()
        R = Rquat(q)
        columns = extra(q)[:, 2 * restoring:]
        assert columns.shape == (6, axes)
        for i in range(axes):
            assert np.allclose(columns[:3, i], -R.T @ E[i], rtol=0, atol=1e-15)
        assert not columns[3:].any()
        if restoring:  # d_D's column, were it there, is W - B's own
            d_D = np.concatenate((-R.T @ E[2], np.zeros(3)))
            assert np.allclose(extra(q)[:, 0], d_D, rtol=0, atol=1e-15)
            assert np.linalg.matrix_rank(np.column_stack((extra(q)[:, 0], d_D))) == 1


@pytest.mark.slow
def test_bgf_with_the_disturbance_estimate_finds_the_plants_net_weight():
    """The plant's one constant earth-fixed force is W - B, down (NED +D), with z_GB = 0 no moment; the
    disturbance estimate without restoring columns is d = [0, 0, W - B]. The 18 parameters start at
    the truth, so d is the only unknown: within 2.5 % of W - B (0.5 N) after 10 s of the spiral
    (measured at 10 s: 19.71 of 20 N and -14.86 of -15 N, worst over the last second 0.30 and 0.14 N off;
    N and E within 0.003 N; the reference kernel)."""
    for weight in (20.0, -15.0):
        scenario = load_scenario("paper_bgf", {"run.duration": 10.0, "plant.W_minus_B": weight,
                                               "controller.disturbance": True, "controller.initial_estimate": 1.0})
        assert scenario.controller.n_parameters == 21
        d_hat = simulate(scenario).a_hat[-100:, 18:]  # the last second
        assert np.abs(d_hat[:, :2]).max() < 0.05
        assert np.abs(d_hat[:, 2] - weight).max() < 0.5, d_hat[-1]


# -- 2. BGF's prediction with the extra columns ---------------------------------------------------------
@pytest.mark.parametrize("restoring", [False, True])
def test_the_filtered_regressor_predicts_the_fmus_wrench_with_restoring_and_disturbance(restoring, built_fmu):
    """W a = y for the constant a of all 22 (restoring) or 21 columns, on the real plant: W - B and
    z_GB from the FMU's own g(q), an earth-fixed force d added to the wrench it gets as R(q)^T d
    (refreshed every ms, so that it is the smooth force the first-order hold assumes). The filters
    see only the commanded wrench: tau = Y0 a - R^T d + g's part. Without the restoring columns the
    plant's W - B is d_D's (z_GB = 0: no moment to leave out); with them d_D stays out and an added
    force down just adds to W - B (the collinearity)."""
    dt, sub, weight, z_GB, W = 0.01, 10, 20.0, (0.02 if restoring else 0.0), 1815.0
    d = np.array([30.0, -45.0, 12.0])
    extra = ExtraColumns(restoring=restoring, disturbance=True)
    if restoring:
        a = np.concatenate((PAPER_PARAMETERS, [weight + d[2], z_GB * W], d[:2]))
    else:
        a = np.concatenate((PAPER_PARAMETERS, d[:2], [d[2] + weight]))
    assert len(a) == N_PARAMETERS + extra.count
    filters = FilteredRegressor(lambda_f=10.0, extra=extra.count)
    values = {"W_minus_B": weight, "z_GB": z_GB, "W": W}
    with Plant(values, nu=[0.5, -0.2, 0.1, 0.05, -0.1, 0.2], quat=random_quat()) as plant:
        mismatch, scale, tau = [], [], np.zeros(6)
        for k in range(600):
            W_f, y = filters.update(dt if k else 0.0, plant.nu, tau, extra(plant.quat))
            mismatch.append(W_f @ a - y)
            scale.append(y)
            t = k * dt
            tau = np.array([300 * np.sin(t), 150 * np.cos(2 * t), -80, 20 * np.sin(3 * t), 40, -60 * np.cos(t)])
            for _ in range(sub):
                force = Rquat(plant.quat).T @ d
                plant.set_wrench(tau + np.concatenate((force, np.zeros(3))))
                plant.step(dt / sub)
    mismatch, scale = np.array(mismatch), np.array(scale)
    assert np.abs(mismatch).max() < 1e-4 * np.abs(scale).max()


# -- 3. BGF's dead zone and leakage, one step against its closed form --------------------------------------
P0, LAMBDA0, K0, LAMBDA_F, H = 0.5, 10.0, 1e4, 10.0, 0.01


def _bgf_closed_form(a, a0, W, y, tracking, sigma):
    """One robust BGF step from P(0) = P0 I: P^-1+ = e^(-lam h) P^-1 + (1 - e^(-lam h)) / lam W^T W,
    lam = lambda0 (1 - ||P0 I||_F / k0), then (P^-1+ + h (W^T W + sigma I)) (a+ - a) = -h (tracking +
    W^T (W a - y) + sigma (a - a0))."""
    n = len(a)
    lam = LAMBDA0 * (1.0 - P0 * math.sqrt(n) / K0)
    P_inverse = math.exp(-lam * H) * np.eye(n) / P0 + (1.0 - math.exp(-lam * H)) / lam * W.T @ W
    G = P_inverse + H * (W.T @ W + sigma * np.eye(n))
    return a - H * np.linalg.solve(G, tracking + W.T @ (W @ a - y) + sigma * (a - a0))


def _one_step(robust, s, a0, start, nu0, nu1, tau):
    law = BGF(a0, P0, LAMBDA0, K0, LAMBDA_F, robust)
    law.update(0.0, np.zeros((6, 18)), s, nu0, np.zeros(6))
    law.a_hat = start.copy()
    filters = FilteredRegressor(LAMBDA_F)  # the same W, y the law's own filters get
    filters.update(0.0, nu0, np.zeros(6))
    W, y = (x.copy() for x in filters.update(H, nu1, tau))
    return law, W, y


def test_bgf_dead_zone_silences_the_tracking_term_but_not_the_prediction():
    """|s| <= delta: the step is the closed form without Y^T s, and a_hat still moves (the prediction
    term W^T e1 acts); |s| > delta: Y^T s scaled by 1 - delta / |s|."""
    Y, a0 = rng.standard_normal((6, 18)), np.ones(18)
    start = a0 + rng.normal(0.0, 5.0, 18)
    nu0, nu1, tau = rng.standard_normal(6), rng.standard_normal(6), 100.0 * rng.standard_normal(6)
    delta = 0.05
    for s, weight in ((np.full(6, 0.01), 0.0), (np.full(6, 0.1), 1.0 - delta / math.sqrt(6 * 0.1 ** 2))):
        law, W, y = _one_step(Robust(dead_zone=delta), s, a0, start, nu0, nu1, tau)
        law.update(H, Y, s, nu1, tau)
        expected = _bgf_closed_form(start, a0, W, y, weight * (Y.T @ s), 0.0)
        assert np.allclose(law.a_hat, expected, rtol=1e-12, atol=1e-12)
        assert np.abs(law.a_hat - start).max() > 1e-3  # the prediction moved it
        undamped = _bgf_closed_form(start, a0, W, y, Y.T @ s, 0.0)
        assert np.abs(law.a_hat - undamped).max() > 1e-6  # and the dead zone did change the step


def test_bgf_leakage_pulls_toward_a_hat0_at_sigma_P_with_no_excitation():
    """At rest (nu = 0, no wrench: W = 0, y = 0) and s = 0 only the leakage acts:
    a+ - a0 = (a - a0) / (1 + h sigma P), P = P0 e^(lam h): the rate sigma P of a_dot = -sigma P (a - a0)."""
    a0, sigma = np.linspace(1.0, 18.0, 18), 2.0
    start = a0 + rng.normal(0.0, 10.0, 18)
    law, W, y = _one_step(Robust(leakage=sigma), np.zeros(6), a0, start, np.zeros(6), np.zeros(6), np.zeros(6))
    assert not W.any() and not y.any()
    law.update(H, rng.standard_normal((6, 18)), np.zeros(6), np.zeros(6), np.zeros(6))
    lam = LAMBDA0 * (1.0 - P0 * math.sqrt(18) / K0)
    ratio = 1.0 / (1.0 + H * sigma * P0 * math.exp(lam * H))
    assert np.allclose(law.a_hat - a0, ratio * (start - a0), rtol=1e-12, atol=0)
    assert np.allclose(law.a_hat, _bgf_closed_form(start, a0, W, y, np.zeros(18), sigma), rtol=1e-12, atol=0)
    assert ratio < 0.99  # a visible pull in one step


# -- 4. the ArduSub profile streams the measurement ------------------------------------------------------
ATTITUDE, POSITION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def _streamed(scenario, tmp_path, steps):
    """The ArduSub vehicle of `scenario` stepped in-process (a real plant, log and UDP link; both streams
    asked for at every step), a ground socket as its peer: per step, the plant's truth before the step
    and the ATTITUDE_QUATERNION and LOCAL_POSITION_NED that arrived."""
    vehicle = ArduSubVehicle(scenario, "udpin:127.0.0.1:0", tmp_path / "bridge.mcap")
    vehicle.log = RunLog(vehicle.log_path, "bridge", background=False)
    vehicle.link = vehicle._open_link()
    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.settimeout(2.0)
    parser = mavlink.MAVLink(None)
    vehicle.link.reply_to(ground.getsockname())
    every_step = int(scenario.run.dt * 1e9) // 2  # due at every step, whatever the rounding of time_usec
    vehicle.intervals_ns = {ATTITUDE: every_step, POSITION: every_step}
    truth, sent = [], []
    try:
        with plant_from_scenario(scenario, instance_name="bridge") as vehicle.plant:
            for _ in range(steps):
                truth.append((vehicle.plant.pos, vehicle.plant.quat, vehicle.plant.nu,
                               np.array(vehicle.plant.get(NED_VELOCITY))))
                vehicle._publish_state()
                got = {}
                while len(got) < 2:
                    for msg in parser.parse_buffer(ground.recv(65536)) or []:
                        if msg.get_msgId() in (ATTITUDE, POSITION):
                            got[msg.get_msgId()] = msg
                sent.append(got)
                vehicle._step(vehicle.neutral)
    finally:
        vehicle.link.close()
        vehicle.log.close()
        ground.close()
    return truth, sent


def _as_sent(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)  # MAVLink's floats


@pytest.mark.parametrize("name", ["current_spiral_extended", "paper_bgf"])
def test_the_ardusub_profile_streams_what_the_sensors_measure(name, tmp_path, built_fmu):
    """Noisy sensors: ATTITUDE_QUATERNION and LOCAL_POSITION_NED carry the sensor model's output for the
    same seed (an independent SensorSuite fed the plant's truth), not the truth; perfect sensors: the
    truth, velocity the FMU's own NED one."""
    scenario = load_scenario(name)
    truth, sent = _streamed(scenario, tmp_path, 120)
    sensors = sensors_from(scenario)
    off = []
    for (pos, quat, nu, ned_velocity), got in zip(truth, sent):
        attitude, position = got[ATTITUDE], got[POSITION]
        if sensors.perfect:
            pos_m, quat_m, nu_m, velocity = pos, quat, nu, ned_velocity
        else:
            pos_m, quat_m, nu_m = sensors.measure(pos, quat, nu)
            velocity = Rquat(quat_m) @ nu_m[:3]
        assert np.array_equal(_as_sent([attitude.q1, attitude.q2, attitude.q3, attitude.q4]), _as_sent(quat_m))
        rates = [attitude.rollspeed, attitude.pitchspeed, attitude.yawspeed]
        assert np.array_equal(_as_sent(rates), _as_sent(nu_m[3:]))
        assert np.array_equal(_as_sent([position.x, position.y, position.z]), _as_sent(pos_m))
        assert np.array_equal(_as_sent([position.vx, position.vy, position.vz]), _as_sent(velocity))
        off.append(np.abs(np.array([position.x, position.y, position.z]) - pos).max())
    if sensors.perfect:
        assert max(off) < 1e-6
    else:
        assert max(off) > 0.05  # sigma 0.05 m at 5 Hz, 100 ms late: the truth was not what went out
