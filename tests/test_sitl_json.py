"""`uuv bridge --profile sitl-json` against a stand-in for ArduPilot SITL's JSON backend.

No ArduSub binary can be built here: `sitl_standin` speaks SIM_JSON's side of the protocol from the
public spec (servo packets byte for byte, replies read the way SIM_JSON.cpp reads them), and every
reply is checked against a Plant stepped alongside with the same pulses, and against the bridge's own
MCAP log; the thrusts and wrench it logs are checked against an independent B T(c) of the pulses
(the T200 reading and the frame's geometry written out here), with and without the thrusters' lag.
Real UDP sockets on 127.0.0.1, a real `python -m uuv bridge` process, the real FMU in thruster mode;
every wait has a generous deadline and nothing asserts on wall-clock durations.
"""

import json
import math
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bridge.json_physics import GRAVITY, PacketError, decode_servo_packet, specific_force, state_json
from bridge.plant import plant_from_scenario
from bridge.sitl_json import thruster_scenario
from uuv.core.mixer import BLUEROV2_HEAVY, pwm_from_output
from uuv.core.quaternion import Rquat
from uuv.core.thruster import command_from_pwm
from uuv.mavlink.handover import LISTENING
from uuv.runlog.reader import read_run
from uuv.scenario import load_scenario

from sitl_standin import SimJsonParser, StandIn, check_framing, servo_packet

SCENARIO = "station_keeping"
NED_VELOCITY = ("der(pos_N)", "der(pos_E)", "der(pos_D)")


# -- the codec, without a process ---------------------------------------------------------------------------
@pytest.mark.parametrize("data, reason", [
    (b"", "servo_wrong_size"),
    (servo_packet(1)[:-1], "servo_wrong_size"),
    (servo_packet(1) + b"\0", "servo_wrong_size"),
    (servo_packet(1, channels=32)[:-2], "servo_wrong_size"),
    (b"\xff" * 1000, "servo_wrong_size"),
    (servo_packet(1, magic=29569), "servo_wrong_magic"),  # 32-channel magic in a 16-channel packet
    (servo_packet(1, channels=32, magic=18458), "servo_wrong_magic"),
    (servo_packet(1, magic=1234), "servo_wrong_magic"),
    (servo_packet(1, frame_rate=0), "servo_frame_rate_zero"),
    (servo_packet(1, frame_rate=10), "servo_frame_rate_out_of_range"),  # ArduPilot advances no time at 0.1 s
    (servo_packet(1, frame_rate=65535), "servo_frame_rate_out_of_range"),
])
def test_a_bad_servo_packet_is_refused_with_its_reason(data, reason):
    with pytest.raises(PacketError) as refused:
        decode_servo_packet(data)
    assert refused.value.reason == reason


def test_both_servo_layouts_decode_little_endian():
    pwm16, pwm32 = list(range(1100, 1900, 50)), list(range(1100, 1900, 25))
    p16 = decode_servo_packet(struct.pack("<HHI16H", 18458, 1200, 0x01020304, *pwm16))
    p32 = decode_servo_packet(struct.pack("<HHI32H", 29569, 400, 7, *pwm32))
    assert (p16.magic, p16.frame_rate, p16.frame_count, list(p16.pwm)) == (18458, 1200, 0x01020304, pwm16)
    assert (p32.magic, p32.frame_rate, p32.frame_count, list(p32.pwm)) == (29569, 400, 7, pwm32)
    assert p32.dt == 1 / 400


def test_a_level_vehicle_at_rest_reads_minus_g_on_its_accelerometer():
    zero = np.zeros(6)
    assert specific_force([1.0, 0.0, 0.0, 0.0], zero, zero) == [0.0, 0.0, -GRAVITY]
    roll = math.radians(90.0)  # rolled onto its starboard side: gravity along body +y, read as -g there
    q = [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]
    assert np.allclose(specific_force(q, zero, zero), Rquat(np.array(q)).T @ [0.0, 0.0, -GRAVITY])
    assert np.allclose(specific_force(q, zero, zero), [0.0, -GRAVITY, 0.0], atol=1e-12)


def test_specific_force_is_the_inertial_acceleration_minus_gravity():
    rng = np.random.default_rng(1)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    nu, nu_dot = rng.normal(size=6), rng.normal(size=6)
    expected = nu_dot[:3] + np.cross(nu[3:], nu[:3]) - Rquat(q).T @ [0.0, 0.0, GRAVITY]
    assert np.allclose(specific_force(q, nu, nu_dot), expected, rtol=0, atol=1e-12)


def test_the_reply_is_compact_json_framed_by_newlines_as_sim_json_reads_it():
    data = state_json(0.25, [1.0, -2.0, 3.5], [1.0, 0.0, 0.0, 0.0], [0.1, 0.2, 0.3, 0.01, 0.02, 0.03],
                      np.zeros(6), [0.5, 0.6, 0.7])
    fields = check_framing(data)
    assert set(fields) == {"timestamp", "imu", "position", "quaternion", "velocity"}
    assert set(fields["imu"]) == {"gyro", "accel_body"}
    assert b": " not in data and b", " not in data
    parsed = SimJsonParser().feed(data)
    assert parsed is not None and parsed["timestamp"] == 0.25
    assert parsed["gyro"] == tuple(np.float32([0.01, 0.02, 0.03]).tolist())
    assert parsed["position"] == (1.0, -2.0, 3.5) and parsed["quaternion"] == (1.0, 0.0, 0.0, 0.0)


def test_the_stand_in_fails_replies_sim_json_would_fail():
    """The stand-in is strict where SIM_JSON is: spaced JSON and unframed text do not parse."""
    good = state_json(1.0, [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 6, [0.0] * 6, [0.0] * 3)
    spaced = ("\n" + json.dumps(json.loads(good)) + "\n").encode()  # ", " and ": " separators
    assert SimJsonParser().feed(spaced) is None
    assert SimJsonParser().feed(good.strip() + b"\n") is None  # no leading newline: parsed one reply late


# -- the real process --------------------------------------------------------------------------------------
class Bridge:
    """`python -m uuv bridge --profile sitl-json` on an ephemeral port, ending after 2 s of silence."""

    def __init__(self, out, *extra):
        self.out = out
        self.process = subprocess.Popen(
            [sys.executable, "-m", "uuv", "bridge", "--profile", "sitl-json", "--scenario", SCENARIO,
             "--mavlink", "udpin:127.0.0.1:0", "--log", out / "bridge.mcap", "--summary", out / "summary.json",
             "--command-timeout", "1", "--failsafe-exit", "1", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.process.stdout.readline()
        assert line.startswith(LISTENING), (line, self.process.stderr.read() if self.process.poll() else "")
        self.port = int(line.rsplit(":", 1)[1])

    def finish(self, timeout: float = 60.0) -> dict:
        """Wait for its own end (SITL silent), then its summary."""
        assert self.process.wait(timeout) == 0, self.process.stderr.read()
        return json.loads((self.out / "summary.json").read_text())

    def log(self):
        return read_run(self.out / "bridge.mcap").topics

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(30)


@pytest.fixture
def bridge(tmp_path):
    b = Bridge(tmp_path)
    yield b
    b.close()


class Truth:
    """The same plant in thruster mode, stepped alongside with the same pulses as ESC commands."""

    def __init__(self):
        self.plant = plant_from_scenario(thruster_scenario(load_scenario(SCENARIO)), instance_name="truth")

    def step(self, pwm, frame_rate: int = 1200) -> dict:
        self.plant.set_thrust_commands(command_from_pwm(pwm[:8]))
        self.plant.step(1.0 / frame_rate)
        out = self.plant
        return {"timestamp": out.time, "gyro": out.nu[3:].tolist(), "position": out.pos.tolist(),
                "quaternion": out.quat.tolist(), "velocity": out.get(NED_VELOCITY),
                "accel_body": (out.nu_dot[:3] + np.cross(out.nu[3:], out.nu[:3])
                               - Rquat(out.quat).T @ [0.0, 0.0, GRAVITY]).tolist()}

    def close(self):
        self.plant.close()


def assert_reply_is_truth(reply: dict, parsed: dict, truth: dict) -> None:
    """json.loads's doubles equal the plant's (the accelerometer to rounding: it is computed in two
    ways); SIM_JSON's float32 reading equals them rounded to float32."""
    assert reply["timestamp"] == truth["timestamp"]
    for key in ("position", "quaternion", "velocity"):
        assert reply[key] == truth[key], key
    assert reply["imu"]["gyro"] == truth["gyro"]
    assert np.allclose(reply["imu"]["accel_body"], truth["accel_body"], rtol=0, atol=1e-12)
    assert parsed["gyro"] == tuple(np.float32(truth["gyro"]).tolist())
    assert parsed["velocity"] == tuple(np.float32(truth["velocity"]).tolist())
    assert parsed["quaternion"] == tuple(np.float32(truth["quaternion"]).tolist())
    assert parsed["position"] == tuple(truth["position"])  # a Vector3d in SIM_JSON
    assert parsed["timestamp"] == truth["timestamp"]


def pulses(k: int) -> list[int]:
    """ArduSub-like pulses: its vectored 6DOF mix of slowly turning demands on all six axes."""
    t = k / 1200.0
    demand = [0.6 * math.sin(2 * t), 0.4 * math.cos(3 * t), 0.5 * math.sin(t), 0.3 * math.sin(5 * t),
              0.3 * math.cos(4 * t), 0.5 * math.sin(1.5 * t)]
    return pwm_from_output(BLUEROV2_HEAVY.ardusub_motor_outputs(demand)) + [1500] * 8


@pytest.mark.slow
def test_lockstep_replies_are_the_plants_state_and_the_log_holds_the_exchange(bridge):
    sitl, truth, frames = StandIn(bridge.port), Truth(), 600
    sent = []
    try:
        for k in range(frames):
            data, reply, parsed = sitl.exchange(k, pulses(k))
            assert_reply_is_truth(reply, parsed, truth.step(pulses(k)))
            sent.append(data)
        last = truth.plant.outputs.copy()
    finally:
        sitl.close()
        truth.close()
    summary = bridge.finish()
    assert summary["outcome"] == "sitl stopped" and summary["steps"] == frames
    assert summary["counters"]["frames"] == frames
    assert not any(v for k, v in summary["counters"].items() if k.startswith("rejected") or k in (
        "lost_frames", "duplicate_frames", "resets", "pwm_clamped"))
    assert summary["messages_received"] == {"servo_16": frames}
    assert summary["messages_sent"] == {"json_state": frames}

    topics = bridge.log()
    states = topics["/plant/state"]
    assert len(states) == frames + 1  # the initial state, then one per frame
    assert states[0].message["time"] == 0.0 and states[-1].message["time"] == pytest.approx(frames / 1200)
    assert states[-1].message["pos"] == last[0:3].tolist()
    assert len(topics["/plant/wrench"]) == frames and len(topics["/plant/thrusters"]) == frames
    servo = topics["/sitl/servo"]
    assert [r.message["verdict"] for r in servo] == ["first"] + ["stepped"] * (frames - 1)
    assert bytes.fromhex(servo[5].message["bytes"]) == servo_packet(5, pulses(5))
    replies = topics["/sitl/state"]
    assert [r.message["text"].encode() for r in replies] == sent
    assert [r.message["frame_count"] for r in replies] == list(range(frames))


@pytest.mark.slow
def test_the_32_channel_packet_flies_the_same(bridge):
    sitl, truth = StandIn(bridge.port), Truth()
    try:
        for k in range(20):
            pwm = pulses(k) + [1234] * 16  # channels 17..32: not thrusters
            _, reply, parsed = sitl.exchange(k, pwm, channels=32)
            assert_reply_is_truth(reply, parsed, truth.step(pwm))
    finally:
        sitl.close()
        truth.close()
    assert bridge.finish()["messages_received"] == {"servo_32": 20}


@pytest.mark.slow
def test_lost_and_repeated_frames_step_once_each_and_are_counted(bridge):
    """A gap steps once (SITL advances no time on a frame it got an extra reply for); a repeated
    frame (SITL's re-send when our reply was lost) gets the same bytes back without a second step."""
    sitl, truth = StandIn(bridge.port), Truth()
    try:
        for k in range(10):
            sitl.exchange(k, pulses(k))
            truth.step(pulses(k))
        first, reply, parsed = sitl.exchange(15, pulses(15))  # frames 10..14 lost
        assert_reply_is_truth(reply, parsed, truth.step(pulses(15)))
        for _ in range(3):  # repeated, even with other pulses: the frame was already stepped
            again, _, _ = sitl.exchange(15, [1900] * 8)
            assert again == first
        _, reply, parsed = sitl.exchange(16, pulses(16))
        assert_reply_is_truth(reply, parsed, truth.step(pulses(16)))
    finally:
        sitl.close()
        truth.close()
    summary = bridge.finish()
    counters = summary["counters"]
    assert (counters["frames"], counters["lost_frames"], counters["duplicate_frames"]) == (12, 5, 3)
    assert counters["sequence_gaps"] == 5 and summary["messages_sent"] == {"json_state": 15}
    verdicts = [r.message["verdict"] for r in bridge.log()["/sitl/servo"]]
    assert verdicts[10:] == ["lost", "duplicate", "duplicate", "duplicate", "stepped"]


@pytest.mark.slow
def test_a_restarted_sitl_resets_the_vehicle(bridge):
    """frame_count back to 0 from a new socket (a new SITL process), and again from the same one: the
    plant starts over from its initial state at time 0, each time counted; the log's time runs on."""
    sitl = StandIn(bridge.port)
    for k in range(50):
        sitl.exchange(k, pulses(k))
    sitl.close()
    restarted, truth = StandIn(bridge.port), Truth()
    try:
        for k in range(30):
            _, reply, parsed = restarted.exchange(k, pulses(k))
            assert_reply_is_truth(reply, parsed, truth.step(pulses(k)))
        truth.close()
        truth = Truth()
        _, reply, parsed = restarted.exchange(0, pulses(0))  # same socket, count 0 again
        assert_reply_is_truth(reply, parsed, truth.step(pulses(0)))
    finally:
        restarted.close()
        truth.close()
    summary = bridge.finish()
    assert summary["counters"]["resets"] == 2 and summary["counters"]["frames"] == 81
    times = [r.message["time"] for r in bridge.log()["/plant/state"]]
    assert times == sorted(times) and times[-1] == pytest.approx(81 / 1200)


@pytest.mark.slow
def test_malformed_packets_are_counted_and_never_answered_or_fatal(bridge):
    """Garbage of every kind, a flood of it, stale frames and a second sender: each refused by reason,
    no reply to any of them (the next reply is the next good frame's), and the loop goes on."""
    sitl, intruder, truth = StandIn(bridge.port), StandIn(bridge.port), Truth()
    bad = [b"", b"\0", b"x" * 39, servo_packet(1) + b"\0", b"\xff" * 65000, servo_packet(1, magic=29569),
           servo_packet(1, channels=32, magic=18458), servo_packet(1, frame_rate=0),
           servo_packet(1, frame_rate=65535), servo_packet(1, frame_rate=5)]
    try:
        for data in bad:
            sitl.send(data)
        _, reply, parsed = sitl.exchange(0, pulses(0))
        assert_reply_is_truth(reply, parsed, truth.step(pulses(0)))
        for k in range(1, 4):
            sitl.exchange(k, pulses(k))
            truth.step(pulses(k))
        sitl.send(servo_packet(2, pulses(2)))  # stale: behind, same sender, not 0
        intruder.send(servo_packet(9, [1900] * 8))  # another sender mid-session
        for _ in range(20):  # a flood, in bursts the socket's buffer holds; a repeated frame paces them
            for _ in range(100):
                sitl.send(b"\x1aH" + bytes(38))  # the right magic and size, frame_rate 0
            sitl.exchange(3, pulses(3))
        _, reply, parsed = sitl.exchange(4, pulses(4))
        assert_reply_is_truth(reply, parsed, truth.step(pulses(4)))
        assert intruder.receive(timeout=0.5) is None
    finally:
        sitl.close()
        intruder.close()
        truth.close()
    summary = bridge.finish()
    c = summary["counters"]
    assert c["rejected_servo_wrong_size"] == 5 and c["rejected_servo_wrong_magic"] == 2
    assert c["rejected_servo_frame_rate_zero"] == 2001 and c["rejected_servo_frame_rate_out_of_range"] == 2
    assert c["rejected_stale_frame"] == 1 and c["rejected_wrong_source"] == 1
    assert c["frames"] == 5 and c["duplicate_frames"] == 20 and summary["messages_sent"] == {"json_state": 25}
    servo = bridge.log()["/sitl/servo"]
    assert servo[0].message["verdict"] == "refused:servo_wrong_size" and servo[0].message["pwm"] is None
    assert servo[4].message["size"] == 65000 and len(servo[4].message["bytes"]) == 512


@pytest.mark.slow
def test_pulses_out_of_range_are_clamped_and_counted(bridge):
    sitl, truth = StandIn(bridge.port), Truth()
    try:
        wild = [3000, 0, 900, 65535, 1500, 1500, 1500, 1500]
        _, reply, parsed = sitl.exchange(0, wild)
        assert_reply_is_truth(reply, parsed, truth.step([1900, 0, 1100, 1900, 1500, 1500, 1500, 1500]))
    finally:
        sitl.close()
        truth.close()
    assert bridge.finish()["counters"]["pwm_clamped"] == 1


@pytest.mark.parametrize("extra, message", [
    (["--realtime"], "ArduPilot SITL paces the physics"),
    (["--mavlink", "tcp:127.0.0.1:9002"], "listens for ArduPilot's servo packets on UDP"),
])
@pytest.mark.slow
def test_options_that_do_not_apply_are_user_errors(tmp_path, extra, message):
    result = subprocess.run([sys.executable, "-m", "uuv", "bridge", "--profile", "sitl-json", "--scenario", SCENARIO,
                             "--log", tmp_path / "b.mcap", *extra], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr


@pytest.mark.slow
def test_without_sitl_the_bridge_gives_up_after_the_connect_timeout(tmp_path):
    b = Bridge(tmp_path, "--connect-timeout", "0.5")
    try:
        assert b.process.wait(60) == 4
        assert json.loads((tmp_path / "summary.json").read_text())["outcome"] == "no sitl"
    finally:
        b.close()


THROUGHPUT_FRAMES = 6000  # 5 s at 1200 Hz: a rate, the same figure from 6000 frames as from 20000


@pytest.mark.slow
def test_lockstep_throughput_with_the_stand_in(tmp_path, capsys):
    """The figure for the docs: lockstep frames per second against the stand-in (printed, not asserted)."""
    b = Bridge(tmp_path)
    try:
        standin = Path(__file__).with_name("sitl_standin.py")
        result = subprocess.run([sys.executable, standin, "--port", str(b.port), "--frames", str(THROUGHPUT_FRAMES)],
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stderr
        summary = b.finish()
    finally:
        b.close()
    with capsys.disabled():
        print(f"\n{result.stdout.strip()}; backend latency median {summary['backend_latency_ms']['median']:.3f} ms")
    assert summary["counters"]["frames"] == THROUGHPUT_FRAMES


@pytest.mark.slow
def test_each_frame_steps_by_its_own_frame_rate(bridge):
    """SITL's frame_rate may change (SIM_RATE_HZ, or its own rounding of 1/step): each frame is one step
    of 1/frame_rate, timestamps are their sum, and changes are counted."""
    sitl, truth = StandIn(bridge.port), Truth()
    try:
        for k, rate in enumerate((1200, 1200, 400, 400, 1199, 1200)):
            _, reply, parsed = sitl.exchange(k, pulses(k), frame_rate=rate)
            assert_reply_is_truth(reply, parsed, truth.step(pulses(k), rate))
    finally:
        sitl.close()
        truth.close()
    assert bridge.finish()["counters"]["frame_rate_changes"] == 3


@pytest.mark.slow
def test_the_scenarios_time_limit_ends_the_run(tmp_path):
    text = Path(load_scenario(SCENARIO).source).read_text().replace("[run]\n", "[run]\ntime_limit = 0.01\n", 1)
    (tmp_path / "short.toml").write_text(text)
    b = Bridge(tmp_path, "--scenario", tmp_path / "short.toml")
    sitl = StandIn(b.port)
    try:
        k = 0
        while b.process.poll() is None and k < 1000:
            sitl.send(servo_packet(k, pulses(k)))
            # its reply, or the bridge's end (it does not answer the frame past its time limit): a slice
            # at a time, rather than waiting out the whole timeout on a bridge that has exited
            deadline = time.monotonic() + 5.0
            while sitl.receive(timeout=0.05) is None and b.process.poll() is None and time.monotonic() < deadline:
                pass
            k += 1
        assert b.process.wait(60) == 5
    finally:
        sitl.close()
        b.close()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "time limit" and summary["steps"] == 13  # 13 / 1200 s > 0.01 s


# -- the thrusters: the FMU's, checked against B T(c) written out here ----------------------------------------
T200_FORWARD, T200_REVERSE = 5.25 * 9.80665, 4.1 * 9.80665  # N at full command: Blue Robotics' T200, 16 V
T200_DEADBAND_US = 25  # the Basic ESC's, around 1500 us


def t200_thrust(pwm: int) -> float:
    """T(c) of one pulse, from the datasheet reading in docs/HIL.md: no pulse or within the deadband
    nothing, else linear from its edge to the maxima at 1900 / 1100 us (pulses clamped there)."""
    offset = min(max(pwm, 1100), 1900) - 1500
    if pwm == 0 or abs(offset) <= T200_DEADBAND_US:
        return 0.0
    magnitude = (abs(offset) - T200_DEADBAND_US) / (400 - T200_DEADBAND_US)
    return magnitude * (T200_FORWARD if offset > 0 else -T200_REVERSE)


def configuration_matrix() -> np.ndarray:
    """B, column i = [d_i; r_i x d_i], from the Heavy's thruster positions and directions."""
    columns = [np.concatenate([d, np.cross(r, d)]) for r, d in
               zip(np.array(BLUEROV2_HEAVY.positions), np.array(BLUEROV2_HEAVY.directions))]
    return np.array(columns).T


def heavy_scenario(tmp_path, time_constant: str) -> Path:
    """The shipped BlueROV2 Heavy station keeping with another thruster lag."""
    text = Path(load_scenario("bluerov2_heavy_station_keeping").source).read_text()
    assert "thruster_time_constant = 0.05" in text
    path = tmp_path / "heavy.toml"
    path.write_text(text.replace("thruster_time_constant = 0.05", f"thruster_time_constant = {time_constant}", 1))
    return path


@pytest.mark.slow
def test_without_lag_the_logged_thrusts_and_wrench_are_B_T_of_the_pulses(tmp_path):
    """thruster_time_constant = 0: each step's thrusts are T(c) of its pulses and the applied wrench
    B T(c) -- mixed demands, full scale both ways, the deadband's edges, no pulse and wild pulses."""
    b = Bridge(tmp_path, "--scenario", heavy_scenario(tmp_path, "0.0"))
    frames = [pulses(k)[:8] for k in range(0, 1200, 40)] + [
        [1900, 1100, 1900, 1100, 1100, 1900, 1100, 1900], [1525, 1526, 1475, 1474, 1500, 0, 1501, 1499],
        [3000, 0, 900, 65535, 1000, 2000, 1, 1899]]
    sitl = StandIn(b.port)
    try:
        for k, pwm in enumerate(frames):
            sitl.exchange(k, pwm)
    finally:
        sitl.close()
    summary = b.finish()
    topics = b.log()
    b.close()
    assert summary["input_mode"] == "thrusters" and summary["thruster_time_constant_s"] == 0.0
    assert summary["counters"]["pwm_clamped"] == 1
    B = configuration_matrix()
    servo, thrusters, wrenches = topics["/sitl/servo"], topics["/plant/thrusters"], topics["/plant/wrench"]
    assert len(servo) == len(thrusters) == len(wrenches) == len(frames)
    for pwm, packet, thruster, wrench in zip(frames, servo, thrusters, wrenches):
        assert packet.message["pwm"][:8] == pwm
        expected = np.array([t200_thrust(p) for p in pwm])
        assert np.allclose(thruster.message["thrust"], expected, rtol=1e-12, atol=1e-12)
        assert np.allclose(wrench.message["applied"], B @ expected, rtol=0, atol=1e-10)
        assert np.allclose(wrench.message["requested"], B @ expected, rtol=0, atol=1e-10)
    assert np.max(np.abs([t.message["thrust"] for t in thrusters])) == pytest.approx(T200_FORWARD)


@pytest.mark.slow
def test_with_the_lag_the_thrusts_follow_its_closed_form(bridge):
    """station_keeping (a wrench-mode file) flies the default lag, 0.05 s: held pulses from rest give
    f(t) = T(c) (1 - exp(-t / 0.05)), and after a change at t1, T(c') + (f(t1) - T(c')) exp(-(t - t1) / 0.05)
    -- the FMU's RK4 to 1e-8 of full thrust. The logged wrench is B f, the requested one B T(c)."""
    tau, rate, first, second = 0.05, 1200, 240, 120
    held = [1900, 1100, 1700, 1300, 1600, 1450, 1500, 0]
    changed = [1100, 1900, 1500, 1800, 1200, 1700, 1520, 1650]
    sitl = StandIn(bridge.port)
    try:
        for k in range(first + second):
            sitl.exchange(k, held if k < first else changed, frame_rate=rate)
    finally:
        sitl.close()
    summary = bridge.finish()
    assert summary["input_mode"] == "thrusters" and summary["thruster_time_constant_s"] == tau
    topics = bridge.log()
    B = configuration_matrix()
    target1, target2 = np.array([t200_thrust(p) for p in held]), np.array([t200_thrust(p) for p in changed])
    t1 = first / rate
    at_t1 = target1 * (1.0 - math.exp(-t1 / tau))
    for k, (thruster, wrench) in enumerate(zip(topics["/plant/thrusters"], topics["/plant/wrench"])):
        t = (k + 1) / rate  # each record's thrust is after its step
        if k < first:
            expected, target = target1 * (1.0 - math.exp(-t / tau)), target1
        else:
            expected, target = target2 + (at_t1 - target2) * math.exp(-(t - t1) / tau), target2
        assert np.allclose(thruster.message["thrust"], expected, rtol=0, atol=1e-8 * T200_FORWARD), k
        assert np.allclose(wrench.message["applied"], B @ np.array(thruster.message["thrust"]), rtol=0, atol=1e-10)
        assert np.allclose(wrench.message["requested"], B @ target, rtol=0, atol=1e-10)
