"""Two real processes over MAVLink/UDP: the bridge (plant FMU) and the controller, logged to MCAP.

One shortened paper_bgf run is shared by most tests (module fixture); the failure tests start the
processes by hand so they can kill one or inject datagrams into the bridge's port.
"""

import json
import math
import random
import socket
from collections import Counter

import jsonschema
import numpy as np
import pytest
import background
from background import FAST_STEPS
from cosim import Processes, Relay, plant_trajectory
from mcap.reader import make_reader
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.plant import plant_from_scenario
from controller.closed_loop import simulate
from uuv.cli import launcher
from uuv.cli.launcher import launch
from uuv.mavlink import wire
from uuv.runlog.reader import read_run
from uuv.runlog.topics import TOPICS
from uuv.runlog.writer import IDLE_MAX_QUEUE, LOCKSTEP_WRITE_EVERY, STEP_MESSAGES
from uuv.scenario import load_scenario

DURATION = 15.0  # s of the 100-s spiral: the ramp, the first turn, and the BGF transient
ATTACKED_DURATION = 5.0  # s: the bad input goes in at 2 s, and 3 s more show whether any of it was applied
pytestmark = pytest.mark.slow  # every test here runs the two processes


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper_bgf")


@pytest.fixture(scope="module")
def run(scenario, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    summary = launch(scenario, out, duration=DURATION)
    assert summary["exit_code"] == 0, summary
    return out, summary


@pytest.fixture(scope="module")
def logs(run):
    out, _ = run
    return {name: read_run(out / f"{name}.mcap") for name in ("bridge", "controller")}


def angle(q_a, q_b):
    return 2 * math.acos(min(1.0, abs(float(np.dot(q_a, q_b)))))


def test_the_mavlink_run_matches_the_in_process_simulation(run, scenario):
    out, summary = run
    with plant_from_scenario(scenario) as plant:
        reference = simulate(scenario, plant, duration=DURATION)
    mavlink_run = plant_trajectory(out)
    assert len(mavlink_run) == len(reference.time)  # the same number of control steps
    assert np.allclose(mavlink_run[:, 0], reference.time)
    position = np.max(np.linalg.norm(mavlink_run[:, 1:4] - reference.pos, axis=1))
    attitude = max(angle(a, b) for a, b in zip(mavlink_run[:, 4:8], reference.quat))
    assert position < 1e-3 and attitude < 1e-3, (position, attitude)  # float32 on the wire: close (or exact)
    simulated = reference.summary()
    for key in ("rms_position_error_m", "rms_attitude_error_rad", "sigma_end_s"):
        assert summary[key] == pytest.approx(simulated[key], rel=1e-3), key
    assert summary["duration_s"] == pytest.approx(DURATION)


def test_two_runs_give_identical_plant_trajectories(run, scenario, tmp_path):
    out, _ = run
    again = launch(scenario, tmp_path, duration=DURATION)
    assert again["exit_code"] == 0
    assert np.array_equal(plant_trajectory(out), plant_trajectory(tmp_path))


def test_the_summary_has_the_simulate_keys_and_the_message_counts(run):
    _, summary = run
    for key in ("scenario", "duration_s", "wall_s", "rms_position_error_m", "rms_attitude_error_rad",
                "max_position_error_m", "sigma_end_s", "messages_sent", "messages_received", "log_files"):
        assert key in summary, key
    assert len(summary["peak_requested_wrench"]) == len(summary["peak_applied_wrench"]) == 6
    assert len(summary["final_parameter_estimate"]) == 18
    steps = round(DURATION / 0.01)
    retries = summary["counters"]["bridge"]["retries"]  # a state re-sent after a slow answer
    assert summary["messages_sent"]["bridge"]["ODOMETRY"] == steps + 1 + retries
    duplicates = summary["counters"]["bridge"]["duplicate_commands"]  # the answers to those re-sent states
    assert summary["messages_sent"]["controller"]["HIL_ACTUATOR_CONTROLS"] == steps + duplicates
    out, _ = run
    bridge = json.loads((out / "bridge_summary.json").read_text())
    assert bridge["sim_time_s"] == pytest.approx(DURATION) and bridge["steps"] == steps
    # the real-time factor is simulated time over the loop's wall time (how fast is `uuv bench cosim`'s)
    assert summary["loop_wall_s"] == bridge["loop_wall_s"] and summary["loop_wall_s"] <= summary["wall_s"]
    assert summary["real_time_factor"] == pytest.approx(DURATION / summary["loop_wall_s"])
    # the controller's interval between states, merged (`uuv bench` sets its median against the mean step)
    controller = json.loads((out / "controller_summary.json").read_text())
    assert summary["state_interval_ms"] == controller["state_interval_ms"] and controller["state_interval_ms"]["median"] > 0


def frames(log, direction):
    return [r.message for r in log.topics["/mavlink/raw"] if r.channel.metadata["direction"] == direction]


def test_every_message_sent_is_received_and_logged_on_both_sides(run, logs):
    _, summary = run
    for sender, receiver in (("bridge", "controller"), ("controller", "bridge")):
        sent, received = frames(logs[sender], "out"), frames(logs[receiver], "in")
        assert sent == received  # byte-exact, in order, none lost on loopback
        sent_types = Counter(mavlink.MAVLink(None).decode(bytearray(f)).get_type() for f in sent)
        assert sent_types == Counter(summary["messages_sent"][sender])
        assert sent_types == Counter(summary["messages_received"][receiver])
        for name, count in sent_types.items():  # and each has its decoded JSON copy
            assert len(logs[sender].topics[f"/mavlink/out/{name}"]) == count
            assert len(logs[receiver].topics[f"/mavlink/in/{name}"]) == count
        assert summary["counters"][receiver]["sequence_gaps"] == 0


def test_both_logs_hold_every_contract_topic_with_valid_messages(run):
    out, _ = run
    expected = {"/mavlink/raw": "", "/plant/state": "uuv.PlantState", "/plant/wrench": "uuv.PlantWrench",
                "/controller/state": "uuv.ControllerState", "/tf": "foxglove.FrameTransform",
                "/vehicle/pose": "foxglove.PoseInFrame", "/reference/pose": "foxglove.PoseInFrame",
                "/scene": "foxglove.SceneUpdate", "/log": "foxglove.Log",
                "/mavlink/out/ODOMETRY": "mavlink.ODOMETRY", "/mavlink/in/HIL_ACTUATOR_CONTROLS":
                    "mavlink.HIL_ACTUATOR_CONTROLS"}
    has = {"bridge": {"/plant/state", "/plant/wrench", "/tf", "/vehicle/pose", "/reference/pose", "/scene", "/log",
                      "/mavlink/out/ODOMETRY", "/mavlink/in/HIL_ACTUATOR_CONTROLS"},
           "controller": {"/controller/state", "/reference/pose", "/scene", "/log"}}
    for name in ("bridge", "controller"):
        with open(out / f"{name}.mcap", "rb") as f:
            reader = make_reader(f)  # the seeking reader: summary and footer were written
            summary = reader.get_summary()
            schemas = {c.topic: summary.schemas[c.schema_id].name if c.schema_id else "" for c in
                       summary.channels.values()}
            counts = Counter()
            validators = {}
            for schema, channel, message in reader.iter_messages():
                counts[channel.topic] += 1
                if channel.message_encoding == "json":
                    if schema.id not in validators:
                        validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
                    validators[schema.id].validate(json.loads(message.data))
                else:
                    assert channel.message_encoding == "mavlink" and channel.topic == "/mavlink/raw"
            metadata = {m.name for m in reader.iter_metadata()}
        assert {"scenario", "versions", "run"} <= metadata
        assert ("fmu" in metadata) == (name == "bridge")
        assert counts["/mavlink/raw"] > 0
        for topic in has[name]:
            assert schemas.get(topic) == expected[topic] and counts[topic] > 0, (name, topic)
        for topic, schema_name in schemas.items():
            if topic in TOPICS:
                assert schema_name == TOPICS[topic].schema_name


@pytest.fixture(scope="module")
def fast_run(cold_fast_run, tmp_path_factory):
    """One `uuv run` with kernel = "fast" from a cold numba cache (`background.cold_fast_run`), as
    (its run folder, its summary). Started in the background by the suite; where that failed, run here.
    Shared by the two tests below: one compile, not two."""
    if cold_fast_run is not None:
        return cold_fast_run[0] / "run", cold_fast_run[1]
    out = tmp_path_factory.mktemp("fast")
    return out / "run", background.cold_fast_run(out)


def test_the_fast_kernel_over_mavlink_logs_and_sums_what_the_reference_kernel_does(fast_run, logs):
    """kernel = "fast" logs /controller/state from the kernel's row read by name (no ControllerState
    built): every field of every step as the reference kernel's run logs it (the kernels agree to
    round-off), and the controller's running tracking figures equal those recomputed from its log."""
    from uuv.analysis.metrics import tracking
    from uuv.analysis.runs import load_run

    out, summary = fast_run
    assert summary["exit_code"] == 0, summary
    fast = read_run(out / "controller.mcap").topics["/controller/state"]
    reference = logs["controller"].topics["/controller/state"][:FAST_STEPS]
    assert len(fast) == FAST_STEPS and [r.log_time for r in fast] == [r.log_time for r in reference]
    for ours, theirs in zip(fast, reference):
        assert ours.message.keys() == theirs.message.keys() == TOPICS["/controller/state"].fields
        for name, value in theirs.message.items():
            assert np.allclose(ours.message[name], value, rtol=1e-7, atol=1e-9), (ours.log_time, name)
    from_log = tracking(load_run(out))
    for key in ("rms_position_error_m", "rms_attitude_error_rad", "max_position_error_m", "peak_margin"):
        assert summary[key] == pytest.approx(from_log[key], rel=1e-9), key


def test_with_the_fast_kernel_both_logs_are_written_every_n_steps_and_hold_no_more(fast_run, logs):
    """`RunLog`'s `write_every` in real runs: with the fast kernel the bridge writes its log's queue on
    every LOCKSTEP_WRITE_EVERY-th state and the controller in the wait that follows it, neither log
    holding more than that many steps' messages; with the reference kernel the idle turns write, as
    before (bound IDLE_MAX_QUEUE). Every message reaches the file either way."""
    out, _ = fast_run
    fast = {name: read_run(out / f"{name}.mcap") for name in ("bridge", "controller")}
    for kernel, runs in (("fast", fast), ("reference", logs)):
        for name, log in runs.items():
            stats = {key: float(value) for key, value in log.metadata["log_stats"].items()}
            states = len(log.topics["/plant/state" if name == "bridge" else "/controller/state"])
            assert stats["messages"] == sum(len(records) for records in log.topics.values()), (kernel, name)
            if kernel == "fast":
                assert stats["lockstep_writes"] == pytest.approx(states / LOCKSTEP_WRITE_EVERY, abs=1), name
                assert 0 < stats["max_backlog"] <= LOCKSTEP_WRITE_EVERY * STEP_MESSAGES, name
            else:
                assert stats["lockstep_writes"] == 0 and stats["max_backlog"] <= IDLE_MAX_QUEUE, name


def test_the_bridge_log_shows_the_reference_it_was_asked_to_follow(logs):
    bridge, controller = logs["bridge"], logs["controller"]
    poses = bridge.topics["/reference/pose"]
    assert len(poses) == round(DURATION / wire.TARGET_PERIOD_S)
    desired = {r.log_time: r.message["pos_d"] for r in controller.topics["/controller/state"]}
    for pose in poses:
        p = pose.message["pose"]["position"]
        assert np.allclose([p["x"], p["y"], p["z"]], desired[pose.log_time], atol=1e-5)
    path = bridge.topics["/scene"][-1].message["entities"][1]["lines"][0]["points"]
    assert len(path) == len(poses)


def test_killing_the_controller_trips_the_failsafe_and_the_bridge_exits_non_zero(tmp_path):
    run = Processes(tmp_path, "paper_bgf", 200.0, bridge_args=["--command-timeout", "2"])  # > a loaded machine's stall
    run.wait_for_progress(2.0)
    run.kill("controller")
    bridge_code = run.bridge.wait(60)
    assert bridge_code == 3  # EXIT_FAILSAFE
    bridge = read_run(tmp_path / "bridge.mcap")
    assert not bridge.tail.torn
    assert any("failsafe" in r.message["message"] for r in bridge.topics["/log"])
    assert bridge.topics["/plant/wrench"][-1].message["requested"] == [0.0] * 6  # the failsafe was applied
    assert any(r.message["text"].startswith("failsafe") for r in bridge.topics["/mavlink/out/STATUSTEXT"])
    summary = json.loads((tmp_path / "bridge_summary.json").read_text())
    assert summary["outcome"] == "failsafe" and summary["counters"]["failsafes"] == 1
    controller = read_run(tmp_path / "controller.mcap")  # killed: torn, but readable up to the tear
    assert controller.tail.torn and len(controller.topics["/controller/state"]) > 100


def test_killing_the_bridge_makes_the_controller_stop_cleanly(tmp_path):
    run = Processes(tmp_path, "paper_bgf", 200.0, controller_args=["--state-timeout", "2"])  # > a loaded machine's stall
    run.wait_for_progress(2.0)
    run.kill("bridge")
    assert run.controller.wait(60) == 0
    controller = read_run(tmp_path / "controller.mcap")
    assert not controller.tail.torn
    assert any("no state from the vehicle" in r.message["message"] for r in controller.topics["/log"])
    last = controller.topics["/mavlink/out/HIL_ACTUATOR_CONTROLS"][-1].message
    assert last["mode"] == 0 and last["controls"] == [0.0] * 16  # neutral, disarmed
    summary = json.loads((tmp_path / "controller_summary.json").read_text())
    assert summary["outcome"] == "vehicle silent"


def forged(message) -> bytes:
    """A frame that claims to come from the controller (sysid 255, compid 190)."""
    return bytes(message.pack(mavlink.MAVLink(None, srcSystem=wire.CONTROLLER_SYSTEM,
                                              srcComponent=wire.CONTROLLER_COMPONENT)))


def test_bad_input_into_the_bridge_is_counted_and_never_reaches_the_plant(tmp_path, run):
    clean, _ = run
    rng = random.Random(7)
    junk = [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))) for _ in range(200)]
    nan = [forged(mavlink.MAVLink_hil_actuator_controls_message(0, [math.nan] * 16, 128, 1)) for _ in range(50)]
    stale = [forged(mavlink.MAVLink_hil_actuator_controls_message(1, [0.9] * 16, 128, 1)) for _ in range(50)]
    relays = []
    processes = Processes(tmp_path, "paper_bgf", ATTACKED_DURATION, via=Relay.via(relays))
    relays[0].hold_after(200)  # mid-run, 2 s in: the controller is attached and flying
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for datagram in junk + nan + stale:
                s.sendto(datagram, ("127.0.0.1", processes.port))
    finally:
        relays[0].release()
    assert processes.wait() == (0, 0)
    relays[0].stop()
    counters = json.loads((tmp_path / "bridge_summary.json").read_text())["counters"]
    frame_rejections = sum(v for k, v in counters.items() if k.startswith("rejected_frame_"))
    assert frame_rejections == len(junk)
    assert counters["rejected_non_finite"] == len(nan)
    assert counters.get("rejected_stale_time", 0) + counters.get("rejected_future_time", 0) == len(stale)
    attacked = plant_trajectory(tmp_path)
    assert len(attacked) == round(ATTACKED_DURATION / 0.01) + 1
    # a lockstep run's trajectory does not depend on how long it goes on: the attacked run's is the
    # clean (longer) run's up to its end, bit for bit -- not one of them was applied
    assert np.array_equal(attacked, plant_trajectory(clean)[:len(attacked)])


def test_a_longer_duration_keeps_flying_the_reference(tmp_path):
    """--duration beyond the scenario's own [run] duration flies on to it (station keeping, its
    duration cut to 1 s here so the run stays short: 3 s flown)."""
    path = tmp_path / "short_station_keeping.toml"
    text = load_scenario("station_keeping").source
    path.write_text(open(text).read().replace("duration = 30.0", "duration = 1.0", 1))
    scenario = load_scenario(path)
    assert scenario.run.duration == 1.0
    summary = launch(scenario, tmp_path / "run", duration=3.0)
    assert summary["exit_code"] == 0
    assert summary["sigma_end_s"] == pytest.approx(3.0) and summary["duration_s"] == pytest.approx(3.0)
    assert summary["max_position_error_m"] < 1.5


def test_real_time_mode_paces_the_run_to_the_wall_clock(tmp_path):
    """Paced, a run can fall behind the clock on a loaded machine but never get ahead of it: step k
    starts no earlier than k dt / rate after the first. (How late steps start is a benchmark's figure.)"""
    scenario, rate = load_scenario("station_keeping"), 2.0
    summary = launch(scenario, tmp_path, duration=2.0, realtime=True, rate=rate)
    assert summary["exit_code"] == 0 and summary["mode"] == "realtime"
    states = read_run(tmp_path / "bridge.mcap").topics["/plant/state"]
    assert len(states) >= round(2.0 / scenario.run.dt) + 1  # (and a few more until the disarm arrives)
    sim = np.array([r.log_time for r in states]) / 1e9
    wall = np.array([r.publish_time for r in states]) / 1e9
    ahead = (sim - sim[0]) / rate - (wall - wall[0])  # > 0: published before its time
    assert ahead.max() < 2e-3, ahead.max()  # the clocks' resolution; lockstep would be ~0.9 s ahead here
    assert summary["loop_wall_s"] >= (2.0 - scenario.run.dt) / rate
    flown = json.loads((tmp_path / "bridge_summary.json").read_text())["sim_time_s"]  # 2 s and the steps to the disarm
    assert summary["real_time_factor"] == pytest.approx(flown / summary["loop_wall_s"])
    assert summary["step_lateness_ms"]["median"] is not None  # measured (its size: a benchmark's business)
    stats = read_run(tmp_path / "bridge.mcap").metadata["log_stats"]
    assert int(stats["lockstep_writes"]) == 0  # paced: the idle turns write the log (`RunLog`'s write_every)


def test_a_first_fast_kernel_run_compiles_into_a_cold_cache_and_still_flies(fast_run):
    """The controller compiles the fast kernel before it attaches: 10-20 s quiet, 73-78 s measured at a
    load average of 5-10, when the bridge's standalone 30-s wait for its HEARTBEAT ran out ("no
    controller", exit 4). Under `uuv run` the bridge waits as long as the launcher's controller lives."""
    out, summary = fast_run
    assert summary["exit_code"] == 0, summary
    assert any((out.parent / "numba").rglob("*.nbi"))  # it did compile, into the cold cache
    assert summary["outcome"] == {"bridge": "complete", "controller": "complete"}


def test_a_bridge_that_ends_before_it_listens_ends_the_controller_at_once(scenario, tmp_path, monkeypatch):
    """Both processes start together (issue 14, start-up): a bridge that stops before its link is
    open leaves the controller no vehicle to find, so `uuv run` ends it (SIGTERM: 143) instead of
    letting it wait for one. With the grace stretched, the controller would otherwise give up on its
    own after its connect timeout (exit 4, "no vehicle")."""
    monkeypatch.setattr(launcher, "FAILED_GRACE_S", 600.0)
    summary = launch(scenario, tmp_path, duration=0.5, bridge_args=["--no-such-option"])
    assert summary["exit_codes"] == {"controller": 143, "bridge": 2}, summary
    assert summary["exit_code"] == 2 and summary["outcome"]["controller"] == "interrupted"
