"""The link under attack (issue 11): floods, a hijack by one datagram, replays across restarts, key files.

Every test runs real `python -m uuv ...` processes on loopback UDP; every attack goes to 127.0.0.1.
Whatever is sent, the plant trajectory of a run that succeeds must be the clean run's, bit for bit.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from cosim import Processes, Relay, plant_trajectory, uuv
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.cli.launcher import launch
from uuv.mavlink import exit_codes, wire
from uuv.mavlink.handover import LISTENING
from uuv.runlog.reader import read_run
from uuv.scenario import load_scenario

DURATION = 5.0  # simulated s: 500 lockstep steps
# a run under attack flies longer: its log shows it flying up to 0.25 s of wall time late (its flush
# period), by which a fast machine has flown more than 5 s; its trajectory's first 5 s are the clean run's
ATTACKED_DURATION = 20.0
FLOOD = Path(__file__).with_name("flood.py")
FLOOD_RATE = 100_000  # datagrams/s in all, half to each process
FLOOD_MAX_S = 120  # the flood stops by itself after this, whatever happens to the test
CONTROLLER, VEHICLE = (wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT), (wire.VEHICLE_SYSTEM, wire.VEHICLE_COMPONENT)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    summary = launch(load_scenario("paper_bgf"), out, duration=DURATION)
    assert summary["exit_code"] == 0
    return plant_trajectory(out), summary["loop_wall_s"]


@pytest.fixture
def key_file(tmp_path):
    """A fresh 32-byte key: its replay window (in the cache) is this test's alone."""
    path = tmp_path / "link.key"
    path.write_bytes(os.urandom(32))
    return path


def summary(path: Path) -> dict:
    return json.loads(path.read_text())


def pack(message, source) -> bytes:
    return bytes(message.pack(mavlink.MAVLink(None, *source)))


# -- 1. floods --------------------------------------------------------------------------------------------

FLOODS = {  # kind -> (signed run?, the counter its frames end up in)
    "wrong_sysid": (False, "rejected_wrong_source"),
    "forged": (True, "rejected_frame_unsigned"),
    "wrong_key": (True, "rejected_frame_bad_signature"),
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", FLOODS)
def test_a_100k_frames_a_second_flood_slows_a_lockstep_run_but_changes_nothing(tmp_path, clean, key_file, kind):
    signed, counter = FLOODS[kind]
    signing = ["--signing-key", key_file] if signed else []
    run = Processes(tmp_path, "paper_bgf", DURATION, bridge_args=signing, controller_args=signing)
    flood = subprocess.Popen([sys.executable, FLOOD, kind, str(FLOOD_RATE), str(FLOOD_MAX_S), str(run.port),
                              str(run.controller_port)], stdout=subprocess.PIPE, text=True)
    try:
        codes = run.wait(300)
    finally:
        flood.terminate()
        report = flood.communicate(timeout=30)[0].strip()
    assert codes == (0, 0)  # neither loop starved: no failsafe, no "vehicle silent"
    assert np.array_equal(plant_trajectory(tmp_path), clean[0])
    bridge, controller = summary(tmp_path / "bridge_summary.json"), summary(tmp_path / "controller_summary.json")
    for who in (bridge, controller):
        assert who["counters"].get(counter, 0) > 0, who["process"]  # the flood arrived, and was counted
        assert who["counters"]["failsafes" if who is bridge else "reattached"] == 0
        assert who["max_rss_mb"] < 200  # flat: frames are not held (it grew past 1 GB before)
        # what the kernel shed, counted (whether it sheds any depends on how fast the loop reads: with the lean
        # wire it often keeps up; test_link.py's small-buffer test holds handled + dropped = sent exactly)
        assert 0 <= who["kernel_dropped"] == who["counters"]["kernel_dropped"]
    print(f"\n{kind}: {report}; loop wall {bridge['loop_wall_s']:.2f} s against {clean[1]:.2f} s clean = "
          f"x{bridge['loop_wall_s'] / clean[1]:.1f}; refused: bridge {bridge['counters'][counter]}, "
          f"controller {controller['counters'][counter]}; shed by the kernel: bridge {bridge['kernel_dropped']}, "
          f"controller {controller['kernel_dropped']}; max RSS {bridge['max_rss_mb']:.0f} / "
          f"{controller['max_rss_mb']:.0f} MB")


# -- 2. a hijack by one datagram ----------------------------------------------------------------------------

def _children(pid: int) -> dict[str, int]:
    """The `uuv run`'s bridge and controller processes, by name."""
    found = {}
    for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
        cmdline = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
        for name in ("bridge", "controller"):
            if name.encode() in cmdline:
                found[name] = int(child)
    return found


def _udp_port(pid: int) -> int | None:
    """The local port of the UDP socket a process holds (both of a link's sockets share it)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            return int(fields[1].split(":")[1], 16)
    return None


def _progress(log: Path) -> float:
    try:
        states = read_run(log).topics.get("/controller/state", [])
    except Exception:  # not written yet
        return 0.0
    return states[-1].log_time / 1e9 if states else 0.0


def _forgeries() -> tuple[list[bytes], list[bytes]]:
    """What the attacker of issue 11 sent: to the bridge the controller's HEARTBEAT, full-scale
    commands for every step and a DISARM; to the controller a state 0.9 s ahead of every step and
    a POWEROFF HEARTBEAT. All carry the right ids; only their address is wrong."""
    to_bridge = [pack(wire.heartbeat(vehicle=False), CONTROLLER)]
    to_bridge += [pack(wire.actuator_controls(wire.usec(k * 0.01), [3e5] * 6, [3e5] * 6), CONTROLLER)
                  for k in range(int(DURATION * 100) + 1)]
    to_bridge.append(pack(mavlink.MAVLink_command_long_message(*VEHICLE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                               0, 0, 0, 0, 0, 0, 0), CONTROLLER))
    to_controller = [pack(wire.odometry(wire.usec(k * 0.01 + 0.9), [5, 5, 5], [1, 0, 0, 0], [0] * 6), VEHICLE)
                     for k in range(int(DURATION * 100) + 1)]
    to_controller.append(pack(wire.heartbeat(vehicle=True, active=False), VEHICLE))
    return to_bridge, to_controller


@pytest.mark.slow
@pytest.mark.parametrize("flags, counter", [([], "rejected_frame_unsigned"), (["--no-signing"], "rejected_wrong_address")],
                         ids=["signed by default", "no-signing, latched"])
def test_uuv_run_cannot_be_hijacked_by_forged_datagrams(tmp_path, clean, flags, counter):
    out = tmp_path / "run"
    run = subprocess.Popen(uuv("run", "paper_bgf", "--duration", ATTACKED_DURATION, "--out", out, *flags),
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    printed = []
    reader = threading.Thread(target=lambda: printed.extend(run.stdout), daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    while _progress(out / "controller.mcap") <= 0 and time.monotonic() < deadline and run.poll() is None:
        time.sleep(0.02)  # until the controller is attached and flying: the bridge has latched it
    ports = {name: _udp_port(pid) for name, pid in _children(run.pid).items()}
    to_bridge, to_controller = _forgeries()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        while run.poll() is None:  # again and again, until the run is over
            for datagrams, port in ((to_bridge, ports["bridge"]), (to_controller, ports["controller"])):
                for i, datagram in enumerate(datagrams):
                    s.sendto(datagram, ("127.0.0.1", port))
                    if i % 100 == 99:
                        time.sleep(0.003)
    assert run.wait(120) == 0
    reader.join(10)
    assert "run succeeded" in "".join(printed)
    attacked = plant_trajectory(out)
    assert len(attacked) == round(ATTACKED_DURATION / 0.01) + 1
    assert np.array_equal(attacked[:len(clean[0])], clean[0])  # not one forged command was applied (lockstep: a prefix)
    bridge, controller = summary(out / "bridge_summary.json"), summary(out / "controller_summary.json")
    assert bridge["signing"] == controller["signing"] == ("off" if flags else "on")
    for who in (bridge, controller):
        assert who["counters"].get(counter, 0) > 0, who["process"]
        assert who["counters"]["reattached"] == 0 and who["outcome"] == "complete"


@pytest.mark.slow
def test_uuv_run_hands_its_fresh_key_over_without_a_trace_in_the_logs(tmp_path):
    key = os.urandom(32)
    result = launch(load_scenario("paper_bgf"), tmp_path, duration=0.5, signing_key=key)
    assert result["exit_code"] == 0
    raw = read_run(tmp_path / "bridge.mcap").topics["/mavlink/raw"]
    assert raw[0].channel.metadata["signing"] == "on" and all(r.message[2] & 1 for r in raw)  # every frame signed
    for path in tmp_path.rglob("*"):
        if path.is_file():
            data = path.read_bytes()
            assert key not in data and key.hex().encode() not in data, path
    assert not any((Path.home() / ".cache").rglob(key.hex()[:16]))  # nor a file named after it


def _wait_for_event(log: Path, text: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if any(text in r.message["message"] for r in read_run(log).topics.get("/log", [])):
                return
        except Exception:  # not written yet
            pass
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} in {log} within {timeout} s")


def _stall_and_replace(run: Processes, log: Path, failsafe_event: str):
    """SIGSTOP the first controller until the bridge logs `failsafe_event`, start a second one, wait
    for its re-attach, then let the first go on: the two controllers, (first, second)."""
    first = run.controller
    run.wait_for_progress(0.5)
    os.kill(first.pid, signal.SIGSTOP)
    try:
        _wait_for_event(log, failsafe_event)
        second = run.start_controller("controller2")
        _wait_for_event(log, "re-attached")
    finally:
        os.kill(first.pid, signal.SIGCONT)
    return first, second


def _stop(*controllers: subprocess.Popen) -> None:
    """SIGTERM the controllers once the bridge has ended: what is checked is the bridge's verdict, and
    left alone a controller waits out its state timeout (30 s for the re-attached ArduSub's)."""
    for controller in controllers:
        if controller.poll() is None:
            controller.terminate()
    for controller in controllers:
        controller.wait(60)


@pytest.mark.slow
def test_a_second_controller_accepted_while_the_first_lives_fails_the_run(tmp_path):
    """Real time, unsigned: the first controller stalls (SIGSTOP), the failsafe engages, a second one
    re-attaches -- allowed, and logged. Then the first comes back: two sources commanded the
    vehicle while both were alive, and the run must not report success."""
    run = Processes(tmp_path, "station_keeping", 8.0, bridge_args=["--realtime", "--rate", "2",
                                                                   "--command-timeout", "0.3"],
                    controller_args=["--state-timeout", "3"])
    first, second = _stall_and_replace(run, tmp_path / "bridge.mcap", "failsafe: no valid command")
    assert run.bridge.wait(120) == exit_codes.CONTESTED
    _stop(first, second)
    bridge = summary(tmp_path / "bridge_summary.json")
    assert bridge["outcome"].startswith("contested") and bridge["counters"]["reattached"] == 1
    assert bridge["counters"]["rejected_wrong_address"] > 0  # what the first sent once it was back
    _wait_for_event(tmp_path / "bridge.mcap", "run contested", timeout=1)


ARDUSUB = ["--profile", "ardusub"]


def _ground_station_forgeries() -> list[bytes]:
    """A second ground station as SYSID_MYGCS: its HEARTBEAT, full sticks, a mode change and a DISARM."""
    return [pack(wire.heartbeat(vehicle=False), CONTROLLER),
            pack(mavlink.MAVLink_manual_control_message(wire.VEHICLE_SYSTEM, 1000, 1000, 1000, 1000, 0), CONTROLLER),
            pack(mavlink.MAVLink_command_long_message(*VEHICLE, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 2, 0, 0, 0, 0, 0),
                 CONTROLLER),
            pack(mavlink.MAVLink_command_long_message(*VEHICLE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                      0, 0, 0, 0, 0, 0, 0), CONTROLLER)]


@pytest.mark.slow
def test_the_emulated_ardusub_unsigned_stays_latched_to_its_ground_station(tmp_path):
    """ArduSub re-points to any GCS that heartbeats; the emulated one must not: a spoofer on another
    port, as the controller's ids, gets no telemetry and no command of it is applied."""
    run = Processes(tmp_path, "station_keeping", 6.0, bridge_args=[*ARDUSUB, "--rate", "2"], controller_args=ARDUSUB)
    run.wait_for_progress(1.0)
    received = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as spoofer:
        spoofer.bind(("127.0.0.1", 0))
        spoofer.setblocking(False)
        while run.bridge.poll() is None:
            for datagram in _ground_station_forgeries():
                spoofer.sendto(datagram, ("127.0.0.1", run.port))
            time.sleep(0.01)
            try:
                while spoofer.recv(65535):
                    received += 1
            except BlockingIOError:
                pass
    assert run.wait() == (0, 0)
    assert received == 0  # not one datagram of the vehicle's went to the spoofer
    bridge = summary(tmp_path / "bridge_summary.json")
    assert bridge["outcome"] == "complete" and bridge["sim_time_s"] >= 5.9  # the genuine disarm ended it
    assert bridge["counters"]["reattached"] == 0 and bridge["counters"]["rejected_wrong_address"] > 0


@pytest.mark.slow
def test_the_emulated_ardusub_reattaches_unsigned_only_after_its_failsafe_and_a_contested_run_fails(tmp_path):
    """The first controller stalls (SIGSTOP): the pilot-input failsafe disarms, and a second one may
    re-attach (logged, counted). The first comes back: two ground stations were alive, exit 7."""
    run = Processes(tmp_path, "station_keeping", 8.0, bridge_args=[*ARDUSUB, "--rate", "2", "--failsafe-exit", "10"],
                    controller_args=[*ARDUSUB, "--state-timeout", "30"])
    first, second = _stall_and_replace(run, tmp_path / "bridge.mcap", "Lost manual control")
    # contested (7), or a failsafe (3) when the first's DISARM came first: refused, and the vehicle
    # was left armed until the pilot-input failsafe disarmed it again; never a success
    assert run.bridge.wait(120) in (exit_codes.CONTESTED, exit_codes.FAILSAFE)
    _stop(first, second)
    bridge = summary(tmp_path / "bridge_summary.json")
    assert bridge["counters"]["reattached"] == 1 and bridge["counters"]["rejected_wrong_address"] > 0
    events = [r.message["message"] for r in read_run(tmp_path / "bridge.mcap").topics["/log"]]
    assert any("re-attached" in e and "after the failsafe engaged" in e for e in events), events
    assert any(e.startswith("run contested") for e in events), events


@pytest.mark.slow
def test_every_link_reachable_beyond_loopback_without_signing_warns(tmp_path):
    for who, url in (("controller", "udpin:0.0.0.0:0"), ("bridge", "tcpin:0.0.0.0:0")):
        result = subprocess.run(uuv(who, "--scenario", "paper_bgf", "--mavlink", url, "--log", tmp_path / f"{who}.mcap",
                                    "--connect-timeout", "0.3"), capture_output=True, text=True, timeout=120)
        assert result.returncode == exit_codes.NO_PEER
        assert "without signing: anyone who can reach this host can command the vehicle" in result.stderr, who
        announced = result.stdout.splitlines()[0]
        assert int(announced.rsplit(":", 1)[1]) > 0, announced  # the port the system chose, not 0


# -- 3. signed replay across restarts ----------------------------------------------------------------------------

def _replayed_into_a_restarted_bridge(folder: Path, frames: list[bytes], signing: list) -> dict:
    """`frames` sent to a fresh bridge with the same key; its counters once it gave up (it must: nothing attaches)."""
    folder.mkdir()
    bridge = subprocess.Popen(uuv("bridge", "--scenario", "paper_bgf", "--duration", 1.0, "--mavlink",
                                  "udpin:127.0.0.1:0", "--log", folder / "bridge.mcap", "--summary",
                                  folder / "bridge_summary.json", "--connect-timeout", "3", *signing),
                              stdout=subprocess.PIPE, text=True)
    line = bridge.stdout.readline()
    assert line.startswith(LISTENING), line
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i, frame in enumerate(frames):
            s.sendto(frame, ("127.0.0.1", int(line.rsplit(":", 1)[1])))
            if i % 100 == 99:
                time.sleep(0.003)
    assert bridge.wait(120) == exit_codes.NO_PEER  # nothing attached, nothing was applied, no "complete"
    return summary(folder / "bridge_summary.json")["counters"]


@pytest.mark.slow
def test_a_capture_of_a_signed_run_replayed_into_a_restarted_bridge_is_refused(tmp_path, key_file):
    signing = ["--signing-key", key_file]
    (tmp_path / "first").mkdir()
    first = Processes(tmp_path / "first", "paper_bgf", 1.0, bridge_args=signing, controller_args=signing)
    assert first.wait() == (0, 0)
    captured = [r.message for r in read_run(tmp_path / "first" / "controller.mcap").topics["/mavlink/raw"]
                if r.channel.metadata["direction"] == "out"]  # HEARTBEATs, every command, the DISARM
    assert len(captured) > 100
    counters = _replayed_into_a_restarted_bridge(tmp_path / "restarted", captured, signing)
    assert counters["rejected_frame_replayed"] == len(captured)
    (tmp_path / "again").mkdir()
    again = Processes(tmp_path / "again", "paper_bgf", 1.0, bridge_args=signing, controller_args=signing)
    assert again.wait() == (0, 0)  # the kept window does not lock the genuine processes out


@pytest.mark.slow
def test_a_bridge_killed_mid_run_refuses_after_restart_every_frame_it_had_accepted(tmp_path, key_file):
    """SIGKILL leaves no time to write anything: the kept window must already be beyond every frame
    accepted (a lease), or a capture of the run's last moments replays into its restarted bridge
    (with the window written every 0.25 s, the frames of the last 0.25 s were accepted again)."""
    signing, relays = ["--signing-key", key_file], []
    (tmp_path / "killed").mkdir()
    run = Processes(tmp_path / "killed", "paper_bgf", 30.0, bridge_args=signing, controller_args=signing,
                    via=Relay.via(relays))
    relays[0].hold_after(150)  # 1.5 s in; killed while it waits there, certainly mid-run
    run.kill("bridge"), run.kill("controller")
    run.wait(30)
    captured = relays[0].stop()  # everything the killed bridge received, its last accepted commands included
    assert len(captured) > 100
    counters = _replayed_into_a_restarted_bridge(tmp_path / "restarted", captured, signing)
    assert counters["rejected_frame_replayed"] == len(captured), counters


# -- keys --------------------------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("kind", ["device", "fifo", "large"])
def test_a_key_file_that_is_not_small_and_regular_is_refused_in_one_line(tmp_path, kind):
    if kind == "device":
        path = Path("/dev/zero")
    elif kind == "fifo":
        path = tmp_path / "key.fifo"
        os.mkfifo(path)  # opening it to read would wait for a writer forever
    else:
        path = tmp_path / "large.key"
        path.write_bytes(b"x" * 100_000)
    for command in (["bridge", "--scenario", "paper_bgf"], ["run", "paper_bgf"]):
        result = subprocess.run(uuv(*command, "--signing-key", path, "--log" if command[0] == "bridge" else "--out",
                                    tmp_path / "out"), capture_output=True, text=True, timeout=120)
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0], result.stderr
