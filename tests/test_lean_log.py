"""The lockstep processes' per-step log work against the general path, on the same inputs.

Per step the processes' logs take one batch (the idle log's queue entry, its records appended at
once by `mcap_append`) and write the lockstep pair's JSON copies straight from the frames' layout
(`uuv/runlog/lean_copy.py`). The general path -- a log written at each call, one record a message,
every copy through `lean.unpacked`, `fields_of` and the JSON encoder -- is the reference: both
processes' calls of a step, on recorded frames and states, must give the same messages, channel by
channel, byte for byte (fast and reference kernel, the navigation filter's topic, thruster mode).
"""

import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from controller.process import ControllerProcess, reference_report
from uuv.core.quaternion import Rquat, Rquat_times
from uuv.mavlink import wire
from uuv.runlog.writer import RunLog
from uuv.scenario import load_scenario

STEPS = 120  # 1.2 s at dt = 10 ms: the 25-Hz poses, the 10-Hz reports, a /counters (bridge) and a chunk or two


class _Ends:
    """A process whose link sends nowhere: the frames it would send are kept (`sent`) and logged as on the wire."""

    def __init__(self, process, path: Path, lean: bool):
        process.log = RunLog(path, process.name, background="idle" if lean else False, link={},
                             chunk_size=16 * 1024, compiled=lean and process._compiled_log())
        if not lean:
            process.log._lean_copies = None  # every copy on the general path
        process.link = process._open_link()
        process._next_heartbeat = math.inf  # no wall-clock HEARTBEATs
        self.sent = []
        process.link.transport.write = lambda data: self.sent.append(bytes(data))

    @staticmethod
    def close(process) -> None:
        process.log.close()
        process.link.close()


def _controller(scenario, path: Path, lean: bool):
    process = ControllerProcess(scenario, "udpin:127.0.0.1:0", path)
    ends = _Ends(process, path, lean)
    process.peer = (wire.VEHICLE_SYSTEM, wire.VEHICLE_COMPONENT)
    process._draw_reference()
    return process, ends


def _bridge(scenario, path: Path, lean: bool):
    from bridge.vehicle import SimVehicle
    vehicle = SimVehicle(scenario, "udpin:127.0.0.1:0", path)
    ends = _Ends(vehicle, path, lean)
    vehicle.peer = (wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT)
    return vehicle, ends


def _controller_step(process, ends, state: bytes) -> bytes | None:
    """What the controller process logs for one lockstep ODOMETRY (the fast path's calls, in its
    order: the frame counted and logged at the last step's time, the answer, the step's logs)."""
    t_usec, pos, quat, nu = wire.state_from_odometry(wire_decode(state))
    process.link.count_in("ODOMETRY", process.peer, state[4], frame=state)
    process.t_usec = t_usec
    wrench = process.controller.update(t_usec * 1e-6, pos, quat, nu)
    process._last_usec = t_usec
    if process.controller.finished:
        return None
    process._send(process._command(t_usec, wrench))
    process._logged_step(t_usec)
    return ends.sent[-1] if ends.sent[-1][7] == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS else ends.sent[-3]


def wire_decode(frame: bytes):
    return mavlink.MAVLink(None).decode(bytearray(frame))


def _bridge_step(vehicle, command: bytes) -> None:
    """What the bridge logs for one lockstep command: counted and logged, accepted, the FMU's step,
    the next state sent and logged."""
    msg = wire_decode(command)
    vehicle.link.count_in("HIL_ACTUATOR_CONTROLS", vehicle.peer, command[4], frame=command)
    value = (wire.commands_from_actuator_controls(msg) if vehicle.thrusters
             else wire.wrench_from_actuator_controls(msg, vehicle.full_scale))
    vehicle._accepted(msg.time_usec, 0.0, 0.0, 0)
    vehicle._step(value)
    vehicle._publish_state()


def _fly(tmp_path: Path, scenario, lean: bool, commands: list | None = None, states: list | None = None):
    """Both processes' logs of STEPS lockstep steps: flown in closed loop (`commands`, `states` None:
    the frames recorded), or each process replaying the other's recorded frames."""
    from bridge.plant import plant_from_scenario
    name = "lean" if lean else "general"
    controller, controller_ends = _controller(scenario, tmp_path / f"{name}-controller.mcap", lean)
    vehicle, vehicle_ends = _bridge(scenario, tmp_path / f"{name}-bridge.mcap", lean)
    recorded_states, recorded_commands = [], []
    with plant_from_scenario(scenario, instance_name=f"test-{name}") as vehicle.plant:
        vehicle._publish_state()
        for k in range(STEPS):
            state = states[k] if states is not None else vehicle_ends.sent[-1]
            recorded_states.append(state)
            command = _controller_step(controller, controller_ends, state)
            if command is None:
                break
            command = commands[k] if commands is not None else command
            recorded_commands.append(command)
            _bridge_step(vehicle, command)
            while controller.log.work() | vehicle.log.work():  # each process's wait for the other (lean)
                pass
    _Ends.close(controller)
    _Ends.close(vehicle)
    return recorded_states, recorded_commands, (controller, vehicle)


def _messages(path: Path) -> dict:
    """Every message of a log by channel (topic and metadata): [(log_time, data), ...] in file order."""
    channels: dict = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            key = (channel.topic, tuple(sorted(channel.metadata.items())))
            channels.setdefault(key, []).append((message.log_time, bytes(message.data)))
    return channels


SCENARIOS = [("paper_bgf", "fast"), ("paper_bgf", "reference"), ("current_spiral_extended", "fast"),
             ("bluerov2_heavy", "fast")]


@pytest.mark.slow
@pytest.mark.parametrize("name, kernel", SCENARIOS)
def test_the_per_step_log_writes_the_general_paths_messages_byte_for_byte(tmp_path, name, kernel):
    if kernel == "fast":
        pytest.importorskip("numba")
    scenario = load_scenario(name).updated({"controller.kernel": kernel, "run.duration": 60.0})
    states, commands, (controller, vehicle) = _fly(tmp_path, scenario, lean=True)
    replayed = _fly(tmp_path, scenario, lean=False, commands=commands, states=states)
    assert replayed[:2] == (states, commands)  # the same inputs: the processes are deterministic
    for process in ("controller", "bridge"):
        lean, general = _messages(tmp_path / f"lean-{process}.mcap"), _messages(tmp_path / f"general-{process}.mcap")
        assert lean.keys() == general.keys()
        for channel, messages in general.items():
            assert lean[channel] == messages, f"{process} {channel[0]}: differs from the general path"
    topics = {topic for topic, _ in _messages(tmp_path / "lean-controller.mcap")} | {
        topic for topic, _ in _messages(tmp_path / "lean-bridge.mcap")}
    assert {"/mavlink/in/ODOMETRY", "/mavlink/out/HIL_ACTUATOR_CONTROLS", "/mavlink/in/HIL_ACTUATOR_CONTROLS",
            "/mavlink/out/ODOMETRY", "/controller/state", "/plant/state", "/plant/wrench",
            "/mavlink/out/POSITION_TARGET_LOCAL_NED", "/reference/pose"} <= topics
    if kernel == "fast":  # the lean logs' JSON was rendered compiled, and no renderer was found different
        compiled = [process for process in (controller, vehicle) if process.log.compiled]
        # the bridge's with its compiled answer only: lockstep, wrench mode, perfect sensors
        assert compiled == ([controller, vehicle] if name == "paper_bgf" else [controller])
        copies = [process.log._lean_copies._renderers for process in compiled]
        assert None not in copies, "a compiled copy of the lockstep pair was dropped"
        logged = {p: {topic.rsplit("/", 1)[-1] for topic, _ in _messages(tmp_path / f"lean-{p.name}.mcap")}
                  for p in compiled}  # the classes each log saw (the bridge here is sent no reference report)
        renderers = [renderer for p in compiled for cls, renderer in p.log._lean_copies._renderers.items()
                     if cls.msgname in logged[p]] + [controller._renderer]
        renderers += list(vehicle._renderers) if vehicle in compiled else []
        assert all(renderer.on and renderer.checked for renderer in renderers)
    if name == "current_spiral_extended":
        assert "/controller/navigation" in topics
    if name == "bluerov2_heavy":
        assert "/plant/thrusters" in topics


@pytest.mark.slow
def test_pos_dot_d_is_rquats_product_within_a_few_ulps():
    """`/controller/state`'s pos_dot_d (`Rquat_times`, the rotation written out) against `Rquat(q) @ v`:
    rounding only, at most 8 ulps of the largest component (6 seen)."""
    rng = np.random.default_rng(14)
    worst = 0.0
    for _ in range(20_000):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3) * 10.0 ** rng.integers(-3, 4)
        difference = np.abs(np.array(Rquat_times(q.tolist(), v.tolist())) - Rquat(q) @ v)
        worst = max(worst, float(np.max(difference) / np.spacing(np.max(np.abs(v)))))
    assert worst <= 8.0


def test_the_reference_report_packed_lean_is_pymavlinks_frames_signed():
    """The controller's 10-Hz report (POSITION_TARGET_LOCAL_NED, ATTITUDE_TARGET) framed from its
    layouts is the frame pymavlink sends for `wire.reference_report`'s messages, signature included."""
    rng = np.random.default_rng(3)
    pos, pos_dot, omega = rng.normal(size=3) * 20, rng.normal(size=3), rng.normal(size=3) * 0.1
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    frames = {}
    for how in ("pymavlink", "lean"):
        sent: list = []
        mav = mavlink.MAVLink(type("Sink", (), {"write": lambda self, data, sent=sent: sent.append(bytes(data))})(),
                              srcSystem=wire.CONTROLLER_SYSTEM, srcComponent=wire.CONTROLLER_COMPONENT)
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = bytes(range(32)), True, 10**12
        mav.seq = 200
        for message in (wire.reference_report if how == "pymavlink" else reference_report)(
                1_234_567_000, pos, pos_dot, quat, omega):
            if how == "pymavlink":
                mav.send(message)
            else:
                sent.append(message.pack(mav))
        frames[how] = (sent, mav.seq, mav.signing.timestamp)
    assert frames["lean"] == frames["pymavlink"]
