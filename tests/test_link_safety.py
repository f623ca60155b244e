"""The link as a safety boundary (issue 6): signing, fuzzing, a lossy link, failsafes, crash-safe logs.

Every test runs the real bridge and controller processes on loopback UDP and compares the plant
trajectory with a clean run of the same scenario: whatever is injected, nothing may change it.
"""

import json
import math
import random
import select
import signal
import socket
import subprocess
import threading
import time
from collections import Counter

import numpy as np
import pytest
from cosim import Processes, Relay, plant_trajectory, udp_socket, uuv, wait_for_event
from mcap.reader import make_reader
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.cli.launcher import launch
from uuv.mavlink import wire
from uuv.mavlink.signing import Signing, wall_timestamp
from uuv.runlog.reader import read_run, repair_log
from uuv.scenario import load_scenario

DURATION = 10.0  # s: the lossy link's 5 % of each direction's ~1000 datagrams (its counts > 10 each)
SIGNED_DURATION = 5.0  # s: the attack goes in at 1 s; a lockstep run's trajectory is the clean one's prefix
pytestmark = pytest.mark.slow  # every test here runs the two processes
CONTROLLER, VEHICLE = (wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT), (wire.VEHICLE_SYSTEM, wire.VEHICLE_COMPONENT)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    assert launch(load_scenario("paper_bgf"), out, duration=DURATION)["exit_code"] == 0
    return plant_trajectory(out)


@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("key") / "link.key"
    path.write_text("a passphrase both ends share\n")
    return path


def pack(message, source=CONTROLLER, key=None, timestamp=None) -> bytes:
    mav = mavlink.MAVLink(None, *source)
    if key is not None:
        Signing(key).sign_outgoing(mav)
        if timestamp is not None:
            mav.signing.timestamp = timestamp
    return bytes(message.pack(mav))


def inject(port: int, datagrams, batch: int = 100) -> None:
    """Send datagrams paced in batches, so the receiver's socket buffer never overflows (a drop
    there would not be the receiver's doing)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i, datagram in enumerate(datagrams):
            s.sendto(datagram, ("127.0.0.1", port))
            if i % batch == batch - 1:
                time.sleep(0.003)


def counters(path) -> dict:
    return json.loads(path.read_text())["counters"]


# -- signing --------------------------------------------------------------------------------------------

def test_a_signed_run_refuses_unsigned_wrong_key_replayed_and_forged_future_frames(tmp_path, clean, key_file):
    signing = ["--signing-key", key_file]
    relays = []
    run = Processes(tmp_path, "paper_bgf", SIGNED_DURATION, bridge_args=signing, controller_args=signing,
                    via=Relay.via(relays))
    relays[0].hold_after(100)  # 1 s in
    genuine = relays[0].to_bridge[-40:]  # captured off the air, replayed below
    go = mavlink.MAVLink_hil_actuator_controls_message(0, [0.9] * 16, 128, 1)
    future = wall_timestamp() + 365 * 86400 * 100_000  # a year ahead: pymavlink would lock the stream out
    attacks = {
        "unsigned": [pack(go) for _ in range(40)],
        "bad_signature": [pack(go, key=bytes(32)) for _ in range(40)]
        + [pack(go, key=bytes(32), timestamp=future + i) for i in range(40)],
        "replayed": genuine,
    }
    try:
        inject(run.port, [d for datagrams in attacks.values() for d in datagrams])
    finally:
        relays[0].release()
    assert run.wait() == (0, 0)  # the genuine controller was never locked out
    relays[0].stop()
    got = counters(tmp_path / "bridge_summary.json")
    for reason, datagrams in attacks.items():
        assert got[f"rejected_frame_{reason}"] == len(datagrams), reason
    signed = plant_trajectory(tmp_path)  # the clean run's to its end, bit for bit (lockstep: its length is all)
    assert len(signed) == round(SIGNED_DURATION / 0.01) + 1 and np.array_equal(signed, clean[:len(signed)])
    metadata = read_run(tmp_path / "bridge.mcap").topics["/mavlink/raw"][0].channel.metadata
    assert metadata["signing"] == "on"
    assert all(frame[2] & mavlink.MAVLINK_IFLAG_SIGNED for frame in genuine)  # what it sent was signed


def test_a_controller_with_another_key_cannot_attach(tmp_path, key_file):
    other = tmp_path / "other.key"
    other.write_text("not the same passphrase")
    # the bridge waits as long as it takes (a slow machine may take seconds to start the controller);
    # the controller heartbeats for 2 s from its announcement on, hears no vehicle, and gives up
    run = Processes(tmp_path, "paper_bgf", DURATION, bridge_args=["--signing-key", key_file, "--connect-timeout", "120"],
                    controller_args=["--signing-key", other, "--connect-timeout", "2"])
    assert run.controller.wait(60) == 4  # no vehicle: the bridge never answered it
    run.bridge.send_signal(signal.SIGINT)  # rather than wait out its connect timeout
    assert run.bridge.wait(60) == 130
    summary = json.loads((tmp_path / "bridge_summary.json").read_text())
    assert summary["outcome"] == "interrupted" and summary["steps"] == 0  # it never flew
    assert summary["counters"].get("rejected_frame_bad_signature", 0) > 0  # the controller's heartbeats
    events = [r.message["message"] for r in read_run(tmp_path / "bridge.mcap").topics["/log"]]
    assert not any("attached" in e for e in events), events


# -- fuzz -------------------------------------------------------------------------------------------------

def _frames_for(target: str, rng: random.Random) -> dict[str, list[bytes]]:
    """Thousands of bad datagrams by the reason the target must count them under. The contract-level
    ones claim the real peer's identity: only their content is wrong."""
    if target == "bridge":
        good = pack(mavlink.MAVLink_hil_actuator_controls_message(0, [0.1] * 16, 128, 1))
        contract = {
            "rejected_unexpected_message": [pack(mavlink.MAVLink_param_request_list_message(1, 1)),
                                            pack(mavlink.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))],
            "rejected_wrong_target": [pack(mavlink.MAVLink_command_long_message(
                42, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))],
            "rejected_wrong_source": [pack(mavlink.MAVLink_hil_actuator_controls_message(0, [0.1] * 16, 128, 1),
                                           source=(77, 1))],
            "rejected_non_finite": [pack(mavlink.MAVLink_hil_actuator_controls_message(0, [v] * 16, 128, 1))
                                    for v in (math.nan, math.inf, -math.inf)],
            "rejected_out_of_range": [pack(mavlink.MAVLink_hil_actuator_controls_message(0, [3.0] * 16, 128, 1))],
            "rejected_stale_time": [pack(mavlink.MAVLink_hil_actuator_controls_message(1, [0.1] * 16, 128, 1))],
            "rejected_future_time": [pack(mavlink.MAVLink_hil_actuator_controls_message(10**12, [0.1] * 16, 128, 1))],
        }
    else:
        good = pack(wire.odometry(5, [1, 2, 3], [1, 0, 0, 0], [0] * 6), source=VEHICLE)

        def state(time_usec=1, pos=(1, 2, 3), quat=(1, 0, 0, 0), source=VEHICLE, **fields):
            message = wire.odometry(time_usec, pos, quat, [0] * 6)
            for name, value in fields.items():
                setattr(message, name, value)
            return pack(message, source=source)
        contract = {
            "rejected_unexpected_message": [pack(mavlink.MAVLink_manual_control_message(255, 0, 0, 500, 0, 0),
                                                 source=VEHICLE)],
            "rejected_wrong_target": [pack(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 42, 1), source=VEHICLE)],
            "rejected_wrong_source": [state(source=(9, 1))],
            "rejected_non_finite": [state(pos=(math.nan, 0, 0)), state(quat=(math.inf, 0, 0, 0))],
            "rejected_out_of_range": [state(pos=(1e9, 0, 0)), state(quat=(0.5, 0, 0, 0))],
            "rejected_bad_frame": [state(frame_id=mavlink.MAV_FRAME_BODY_FRD)],
            "rejected_stale_time": [state(time_usec=1)],
            "rejected_future_time": [state(time_usec=10**15)],
        }
    frames = {reason: [rng.choice(options) for _ in range(250)] for reason, options in contract.items()}
    truncated = [good[:rng.randint(1, len(good) - 1)] for _ in range(300)]
    corrupt = []
    for _ in range(300):
        frame = bytearray(good)
        frame[rng.randint(10, len(frame) - 3)] ^= 1 << rng.randint(0, 7)
        corrupt.append(bytes(frame))
    noise = [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280))) for _ in range(1000)]
    frames["rejected_frame_*"] = truncated + corrupt + noise
    return frames


def test_fuzzing_both_processes_during_a_run_changes_nothing(tmp_path, clean):
    rng = random.Random(2026)
    relays = []
    run = Processes(tmp_path, "paper_bgf", DURATION, via=Relay.via(relays))
    relays[0].hold_after(100)  # 1 s in
    sent = {}
    try:
        for target, port in (("bridge", run.port), ("controller", run.controller_port)):
            sent[target] = _frames_for(target, rng)
            inject(port, [d for datagrams in sent[target].values() for d in datagrams])
    finally:
        relays[0].release()
    assert sum(len(d) for by_reason in sent.values() for d in by_reason.values()) > 6000
    assert run.wait() == (0, 0)  # nothing escaped: both loops ran to the end
    relays[0].stop()
    for target in ("bridge", "controller"):
        got = counters(tmp_path / f"{target}_summary.json")
        frame_level = sum(v for k, v in got.items() if k.startswith("rejected_frame_"))
        assert frame_level == len(sent[target].pop("rejected_frame_*")), target
        for reason, datagrams in sent[target].items():
            assert got.get(reason, 0) == len(datagrams), (target, reason)
        assert got.get("rejected_handler_error", 0) == 0
    assert np.array_equal(plant_trajectory(tmp_path), clean)  # nothing invalid was applied


# -- a lossy link ----------------------------------------------------------------------------------------

class LossyProxy:
    """Between the controller and the bridge: drops, duplicates and reorders `rate` of the datagrams in
    each direction (seeded), and counts what it did."""

    def __init__(self, bridge_port: int, rate: float = 0.05, seed: int = 1):
        self.to_bridge = ("127.0.0.1", bridge_port)
        self.front, self.back = udp_socket(), udp_socket()
        self.port = self.front.getsockname()[1]
        self.rate, self.rng, self.controller = rate, random.Random(seed), None
        self.done = Counter()
        self.held = {}  # direction -> (datagram, since): released after the next one, or 20 ms
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _forward(self, direction: str, data: bytes) -> None:
        out, to = (self.back, self.to_bridge) if direction == "up" else (self.front, self.controller)
        roll = self.rng.random()
        if roll < self.rate:
            self.done[f"{direction}_dropped"] += 1
            return
        if roll < 2 * self.rate:
            self.done[f"{direction}_duplicated"] += 1
            out.sendto(data, to)
        elif roll < 3 * self.rate and direction not in self.held:
            self.done[f"{direction}_reordered"] += 1
            self.held[direction] = (data, time.monotonic())
            return
        out.sendto(data, to)
        if direction in self.held:
            out.sendto(self.held.pop(direction)[0], to)

    def _run(self) -> None:
        while self.running:
            ready, _, _ = select.select([self.front, self.back], [], [], 0.005)
            for sock in ready:
                data, address = sock.recvfrom(65535)
                if sock is self.front:
                    self.controller = address
                self._forward("up" if sock is self.front else "down", data)
            for direction, (data, since) in list(self.held.items()):
                if time.monotonic() - since > 0.02:
                    del self.held[direction]
                    (self.back if direction == "up" else self.front).sendto(
                        data, self.to_bridge if direction == "up" else self.controller)

    def close(self) -> None:
        self.running = False
        self.thread.join()
        self.front.close()
        self.back.close()


def test_a_lossy_link_gives_the_identical_trajectory_and_reports_the_retries(tmp_path, clean):
    proxies = []

    def via(bridge_port):
        proxies.append(LossyProxy(bridge_port))
        return proxies[-1].port

    run = Processes(tmp_path, "paper_bgf", DURATION, via=via)
    try:
        codes = run.wait()
    finally:
        proxies[0].close()
    done = proxies[0].done
    assert min(done[f"{d}_{what}"] for d in ("up", "down") for what in ("dropped", "duplicated", "reordered")) > 10
    assert codes == (0, 0)
    assert np.array_equal(plant_trajectory(tmp_path), clean)
    bridge = counters(tmp_path / "bridge_summary.json")
    assert bridge["retries"] >= done["down_dropped"] * 0.5  # lost states and lost commands were re-sent
    assert bridge["failsafes"] == 0 and bridge["max_retries_per_step"] <= 6


# -- crashes and failsafes --------------------------------------------------------------------------------

def last_frame_wall(log, direction: str, sender) -> int:
    """Wall time (publish_time, ns) of the last frame of `direction` from/to `sender` in a log."""
    frames = [r for r in log.topics["/mavlink/raw"] if r.channel.metadata["direction"] == direction]
    decoder = mavlink.MAVLink(None)
    return max(r.publish_time for r in frames
               if (decoder.decode(bytearray(r.message)).get_srcSystem()) == sender)


@pytest.mark.parametrize("victim", ["bridge", "controller"])
def test_kill_9_loses_under_a_second_of_log_and_the_repair_is_seekable(tmp_path, victim):
    # the survivor notices the silence after 3 s (short enough to keep the test short, long enough
    # that a loaded machine's stall does not end the run before the kill)
    run = Processes(tmp_path, "paper_bgf", 200.0, bridge_args=["--command-timeout", "3"],
                    controller_args=["--state-timeout", "3"])
    run.wait_for_progress(3.0)
    run.kill(victim)
    survivor = run.controller if victim == "bridge" else run.bridge
    survivor.wait(60)
    torn = read_run(tmp_path / f"{victim}.mcap")
    assert torn.tail.torn
    repaired = repair_log(tmp_path / f"{victim}.mcap")
    with open(repaired, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        assert sum(1 for _ in reader.iter_messages()) == torn.tail.messages
    other = read_run(tmp_path / f"{'controller' if victim == 'bridge' else 'bridge'}.mcap")
    sender = wire.VEHICLE_SYSTEM if victim == "bridge" else wire.CONTROLLER_SYSTEM
    sent_by_victim = last_frame_wall(other, "in", sender)  # what the victim sent, as its peer saw it
    logged_by_victim = last_frame_wall(read_run(repaired), "out", sender)
    assert 0 <= (sent_by_victim - logged_by_victim) / 1e9 < 1.0


def test_a_controller_restarted_during_a_real_time_run_re_attaches(tmp_path):
    run = Processes(tmp_path, "station_keeping", 3.0, bridge_args=["--realtime", "--rate", "2",
                                                                   "--command-timeout", "1"])
    run.wait_for_progress(0.5)
    run.kill("controller")
    wait_for_event(tmp_path / "bridge.mcap", "failsafe")  # engaged (after 1 s of silence), as its log shows
    second = run.start_controller("controller2")
    assert run.bridge.wait(60) == 0 and second.wait(60) == 0
    events = [r.message["message"] for r in read_run(tmp_path / "bridge.mcap").topics["/log"]]
    failsafe = next(i for i, e in enumerate(events) if e.startswith("failsafe"))
    back = next(i for i, e in enumerate(events) if "failsafe released" in e)
    assert failsafe < back < next(i for i, e in enumerate(events) if "run complete" in e)
    summary = json.loads((tmp_path / "bridge_summary.json").read_text())
    assert summary["outcome"] == "complete" and summary["counters"]["failsafes"] == 1
    zeroed = [r.message["requested"] for r in read_run(tmp_path / "bridge.mcap").topics["/plant/wrench"]]
    assert [0.0] * 6 in zeroed  # the failsafe's zero wrench was applied while nobody commanded


def test_listening_beyond_loopback_without_signing_warns(tmp_path):
    result = subprocess.run(uuv("bridge", "--scenario", "paper_bgf", "--mavlink", "udpin:0.0.0.0:0", "--log",
                                tmp_path / "b.mcap", "--connect-timeout", "0.3"), capture_output=True, text=True)
    assert result.returncode == 4
    assert "without signing: anyone who can reach this host can command the vehicle" in result.stderr
    quiet = subprocess.run(uuv("bridge", "--scenario", "paper_bgf", "--mavlink", "udpin:127.0.0.1:0", "--log",
                               tmp_path / "c.mcap", "--connect-timeout", "0.3"), capture_output=True, text=True)
    assert "warning" not in quiet.stderr
