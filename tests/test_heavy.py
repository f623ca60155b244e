"""The BlueROV2 Heavy scenarios fly in process (controller + the real plant FMU through fmpy), in thruster
mode (thrust_cmd_1..8, the T200 table, a 50-ms lag): truth-based errors bounded, every command within
full scale, and the scaler on the Heavy's real limits slowing and then recovering.

Measured (README "BlueROV2 Heavy"): spiral 0.0112 m / 0.0098 rad RMS, station keeping 0.0919 m /
0.0586 rad RMS (from a 0.5 m / 20 deg offset); the bounds below are several times those, so they
catch a broken allocation, not a worse tuning."""

import subprocess

import numpy as np
import pytest
from cosim import port_of, udp_socket, uuv
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.plant import plant_from_scenario
from controller.closed_loop import simulate
from controller.node import Controller
from uuv import api
from uuv.mavlink import wire
from uuv.core.mixer import BLUEROV2_HEAVY
from uuv.core.thruster import T200
from uuv.scenario import load_scenario


def fly(name, overrides=None):
    """The whole run in process on the fast kernel (it allocates as the reference does,
    tests/test_fast_kernel.py and tests/test_allocation.py; ~10x quicker)."""
    pytest.importorskip("numba")
    scenario = load_scenario(name, {**(overrides or {}), "controller.kernel": "fast"})
    with plant_from_scenario(scenario) as plant:
        return scenario, simulate(scenario, plant)


def check_thrusters(run):
    """Every step: 8 finite commands in [-1, 1], and the wrench they deliver is the law's tau_applied."""
    assert run.command.shape == (len(run.time), 8) and np.all(np.isfinite(run.command))
    assert np.all(np.abs(run.command) <= 1.0)
    delivered = BLUEROV2_HEAVY.wrench(T200.thrust(run.command[-1]))
    assert np.allclose(delivered, run.tau_applied[-1], atol=1e-9)


@pytest.mark.parametrize("name, rms_position, rms_attitude", [
    ("bluerov2_heavy", 0.05, 0.05), ("bluerov2_heavy_station_keeping", 0.3, 0.2)])
@pytest.mark.slow
def test_the_heavy_flies_its_scenarios_with_bounded_truth_error(name, rms_position, rms_attitude):
    scenario, run = fly(name)
    summary = run.summary()
    assert summary["truth_rms_position_error_m"] < rms_position
    assert summary["truth_rms_attitude_error_rad"] < rms_attitude
    error = np.linalg.norm(run.true_pos - run.pos_desired, axis=1)
    last = run.time > run.time[-1] - 5.0
    assert error[last].max() < 0.01  # converged, not only bounded
    assert len(run.a_hat[0]) == 20  # the paper's 18 and the restoring pair (W - B, z_GB W)
    check_thrusters(run)
    assert run.margin.max() < 1.0  # these paths are within the Heavy's thrust


@pytest.mark.slow
def test_on_the_heavys_real_limits_the_scaler_slows_and_recovers():
    """Unscaled, the start asks the thrusters for more than they have (mu > 1); scaled, sigma_dot
    drops below 1 and comes back to 1. With the thrusters' 50-ms lag the demand still overshoots the
    limit for a few steps (measured: peak mu 1.057 on 0.1 % of the steps, against 1.239 and 1.4 %
    unscaled): the scaler slows the reference, not the law's own transient."""
    _, unscaled = fly("bluerov2_heavy_scaling", {"scaling.enabled": False})
    assert unscaled.margin.max() > 1.15
    _, run = fly("bluerov2_heavy_scaling")
    slowest = int(np.argmin(run.sigma_dot))
    assert run.sigma_dot[slowest] < 0.9  # measured 0.70 at t = 1.7 s
    assert run.sigma_dot[slowest:].max() > 0.99 and run.sigma_dot[-1] > 0.99  # back to full speed (3.3 s)
    assert run.margin.max() < unscaled.margin.max() - 0.1
    assert np.mean(run.margin > 1.0) < np.mean(unscaled.margin > 1.0) / 5
    assert run.sigma[-1] == pytest.approx(40.0, abs=0.01) and run.time[-1] > 40.0  # the whole path, later
    check_thrusters(run)


@pytest.mark.slow
def test_without_the_lag_the_scaled_demand_stays_within_every_thrusters_limit():
    _, run = fly("bluerov2_heavy_scaling", {"plant.thruster_time_constant": 0.0})
    assert run.sigma_dot.min() < 0.9 and run.sigma_dot[-1] > 0.99
    assert run.margin.max() <= 1.0  # measured 0.83


@pytest.mark.slow
def test_over_mavlink_the_controller_process_sends_the_eight_thruster_commands(tmp_path):
    """`uuv controller` on the Heavy against a vehicle on a real UDP socket: its HIL_ACTUATOR_CONTROLS
    answer to an ODOMETRY carries in controls[0:8] the commands the in-process Controller computes
    for the same state (float32 on the wire)."""
    scenario = load_scenario("bluerov2_heavy")
    pos, quat, nu = [1.2, 0.1, 0.05], [0.7, 0.0, 0.0, 0.714], [0.05, 0.0, 0.0, 0.0, 0.0, 0.02]
    expected = Controller(scenario).update(0.0, *wire.state_from_odometry(wire.odometry(0, pos, quat, nu))[1:])
    with udp_socket() as sock:
        sock.settimeout(0.2)
        process = subprocess.Popen(uuv("controller", "--scenario", "bluerov2_heavy", "--mavlink",
                                       f"udpout:127.0.0.1:{port_of(sock)}", "--log", tmp_path / "c.mcap"),
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        mav, decoder, answer = mavlink.MAVLink(None, wire.VEHICLE_SYSTEM, 1), mavlink.MAVLink(None), None
        try:
            for _ in range(300):  # a generous minute: the first import of the controller is slow on a loaded machine
                try:
                    data, peer = sock.recvfrom(65535)
                except TimeoutError:
                    continue
                for msg in decoder.parse_buffer(data) or []:
                    if msg.get_type() == "HEARTBEAT":
                        sock.sendto(wire.heartbeat(vehicle=True).pack(mav), peer)
                        sock.sendto(wire.odometry(0, pos, quat, nu).pack(mav), peer)
                    elif msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                        answer = msg
                if answer is not None:
                    break
        finally:
            process.terminate()
            process.wait(30)
    assert answer is not None, process.stderr.read()
    assert answer.time_usec == 0 and answer.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert np.allclose(answer.controls[:8], expected, rtol=0, atol=1e-6)  # float32
    assert np.any(np.abs(expected) > 0.01) and list(answer.controls[8:]) == [0.0] * 8


@pytest.mark.slow
def test_the_heavy_flies_over_mavlink_as_in_process(tmp_path):
    """`uuv run` (bridge and controller over UDP, lockstep, the eight commands in controls[0:8]) flies
    the Heavy's spiral as `uuv simulate` does, to float32 on the wire (measured over the full 60 s:
    0.01116 m / 0.00979 rad against 0.0112 / 0.0098 in process)."""
    scenario = load_scenario("bluerov2_heavy", {"run.duration": 5.0})
    summary = api.fly(scenario, tmp_path)
    assert summary["exit_code"] == 0
    reference = api.simulate(scenario).summary()
    assert summary["rms_position_error_m"] == pytest.approx(reference["rms_position_error_m"], abs=1e-4)
    assert summary["rms_attitude_error_rad"] == pytest.approx(reference["rms_attitude_error_rad"], abs=1e-4)
