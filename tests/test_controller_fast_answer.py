"""The controller process's fast path (controller/fast_answer.py) against its general path: the same
datagrams on the vehicle's own socket -- valid states, and one of each refusal -- give the same
answers, counters and logs, and its command frames are pymavlink's."""

import math
import re
import socket
import threading
import time

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import uuv.mavlink.lifetime

pytest.importorskip("numba")

from controller.fast_answer import STATE, FastAnswer
from controller.process import ControllerProcess, ControllerTimeouts
from cosim import wait_for
from uuv.mavlink import wire
from uuv.mavlink.signing import Signing, wall_timestamp
from uuv.runlog.writer import RunLog
from uuv.scenario import load_scenario


VEHICLE = (wire.VEHICLE_SYSTEM, wire.VEHICLE_COMPONENT)
KEY = bytes(range(32))


class Vehicle:
    """The bridge's side, scripted: frames signed with KEY from timestamps fixed in advance, so both
    paths get the very same bytes."""

    def __init__(self, source=VEHICLE, signed: bool = True):
        self.mav = mavlink.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
        if signed:
            self.mav.signing.secret_key, self.mav.signing.sign_outgoing = KEY, True
            self.mav.signing.timestamp = wall_timestamp()

    def frame(self, message) -> bytes:
        return message.pack(self.mav)


def _odometry(k: int, dt: float, **changes) -> mavlink.MAVLink_odometry_message:
    pos, quat, nu = [0.01 * k, -0.02 * k, 0.5], [math.cos(0.01 * k), 0.0, 0.0, math.sin(0.01 * k)], [0.1] * 6
    message = wire.odometry(changes.pop("time_usec", wire.usec(k * dt)), pos, quat, nu)
    for name, value in changes.items():
        setattr(message, name, value)
    return message


def _resigned(frame: bytes, index: int) -> bytes:
    """`frame` with byte `index` changed and its signature made again: a bad CRC under a valid signature."""
    import hashlib
    damaged = bytearray(frame)
    damaged[index] ^= 0x55
    damaged[-6:] = hashlib.sha256(KEY + bytes(damaged[:-6])).digest()[:6]
    return bytes(damaged)


def _script(dt: float, signed: bool) -> list[tuple[str, bytes]]:
    """(kind, datagram): "attach" the vehicle's HEARTBEAT, "state" wants an answer, "bad" none: the
    refusals, between valid states (unsigned: those that do not need a signature)."""
    vehicle, stranger, unsigned = Vehicle(signed=signed), Vehicle((7, 1), signed=signed), Vehicle(signed=False)
    script, k = [("attach", vehicle.frame(wire.heartbeat(vehicle=True)))], 0

    def state(**changes):
        return vehicle.frame(_odometry(k, dt, **changes))

    for k in range(3):
        script.append(("state", state()))
    good = script[-1][1]
    if signed:
        script += [
            ("bad", unsigned.frame(_odometry(k, dt))),  # unsigned
            ("bad", good[:-1] + bytes((good[-1] ^ 1,))),  # bad_signature
            ("bad", good),  # replayed
            ("bad", _resigned(state(), 20)),  # bad_crc
        ]
    script += [
        ("bad", stranger.frame(_odometry(k + 1, dt))),  # wrong_source
        ("bad", state(time_usec=wire.usec((k + 1) * dt), frame_id=mavlink.MAV_FRAME_BODY_FRD)),  # bad_frame
        ("bad", state(time_usec=wire.usec((k + 1) * dt), x=math.nan)),  # non_finite
        ("bad", state(time_usec=wire.usec((k + 1) * dt), q=[1.01, 0.0, 0.0, 0.0])),  # out_of_range
        ("bad", state(time_usec=wire.usec((k + 1) * dt), y=2e5)),  # out_of_range
        ("bad", state(time_usec=wire.usec((k - 1) * dt))),  # stale_time
        ("bad", state(time_usec=wire.usec(k * dt + 2.0))),  # future_time
        ("bad", state()[:-3]),  # truncated
        ("bad", vehicle.frame(wire.heartbeat(vehicle=True))),  # a HEARTBEAT on the state's socket
        ("bad", vehicle.frame(wire.heartbeat(vehicle=True)) + state(time_usec=1)),  # two frames: stale_time
        ("state", state()),  # the same time again: the last answer re-sent
    ]
    k += 1
    script.append(("state", state(vx=wire.MAX_SPEED_M_S, vy=0.0, vz=0.0)))  # on the wire's bound: the general path's (the margin)
    for k in range(k + 1, 400):
        script.append(("state", state()))
    return script, vehicle


def _fly(tmp_path, name: str, fast: bool, monkeypatch, scenario: str = "paper_bgf", signed: bool = True,
         poison_after: int | None = None) -> dict:
    """The controller process against the script, on the fast path or not; what came out of it.
    `poison_after`: the BGF gain P^-1 made negative definite after that many answers, the states
    then sent without waiting, until the process stops on the vehicle's silence."""
    scenario = load_scenario(scenario).updated({"controller.kernel": "fast", "run.duration": 0.3})
    script, vehicle = _script(scenario.run.dt, signed)
    if poison_after is not None:
        script = [entry for entry in script if entry[0] != "bad"][:poison_after + 6]
    monkeypatch.setattr(uuv.mavlink.lifetime, "HEARTBEAT_PERIOD", 1e9)  # one HEARTBEAT: the same sequence numbers
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10)
    process = ControllerProcess(scenario, f"udpout:127.0.0.1:{sock.getsockname()[1]}", tmp_path / f"{name}.mcap",
                                timing=ControllerTimeouts(connect_timeout=30, state_timeout=30 if poison_after is None else 1.0,
                                                          ack_timeout=30),
                                signing=Signing(KEY) if signed else None)
    answered, reported = [], []
    report = ControllerProcess._report_reference  # the general path's report: the fast path frames its own
    monkeypatch.setattr(ControllerProcess, "_report_reference", lambda self, t_usec, s: (
        t_usec >= self._next_report_usec and reported.append(t_usec)) or report(self, t_usec, s))  # the due ones
    compiled_reports = []
    if fast:  # count what the fast path answered (and reported) itself
        compiled_report = FastAnswer.report
        monkeypatch.setattr(FastAnswer, "report", lambda self, *a: compiled_reports.append(a) or compiled_report(self, *a))
        call = FastAnswer.__call__
        monkeypatch.setattr(FastAnswer, "__call__", lambda self, data: answered.append(call(self, data)) or answered[-1])
    else:
        monkeypatch.setattr(process, "_fast_answer", lambda: None)
    process.log = RunLog(process.log_path, "controller", background="idle", link={})
    process.link = process._open_link()
    result = {}
    thread = threading.Thread(target=lambda: result.update(code=process._fly()))
    thread.start()
    received = []

    def until(kind, time_usec=None):
        while True:
            data, address = sock.recvfrom(65535)
            received.append(data)
            msg = mavlink.MAVLink(None).decode(bytearray(data))
            if msg.get_type() == kind and (time_usec is None or msg.time_usec == time_usec):
                return address
            if msg.get_type() == "COMMAND_LONG":
                return None

    address = until("HEARTBEAT")
    for i, (kind, datagram) in enumerate(script):
        if poison_after is not None and i == poison_after + 1:  # the process waits for the next state
            process.controller._fast.P_inverse[:] = -np.eye(len(process.controller._fast.P_inverse))
        if poison_after is not None and i > poison_after:  # one at a time: the logs' order is the handling's
            handled = process.rejected["handler_error"] + len(process.compute_s)
            sock.sendto(datagram, address)
            wait_for(lambda: process.rejected["handler_error"] + len(process.compute_s) > handled,
                                          "the state handled", timeout=10, every=0.001)
            continue
        sock.sendto(datagram, address)
        if kind == "attach":  # every state after it on the vehicle's own socket: the fast path's
            deadline = time.monotonic() + 10
            while not process.link.transport.isolated and time.monotonic() < deadline:
                time.sleep(0.001)
        if kind == "state":
            time_usec = mavlink.MAVLink(None).decode(bytearray(datagram)).time_usec
            if until("HIL_ACTUATOR_CONTROLS", time_usec) is None:
                break
    if poison_after is not None:
        thread.join(60)
        process.log.close()
        process.link.close()
        sock.close()
        return {"process": process, "log": _messages(process.log_path), "answered": sum(a is STATE for a in answered)}
    ack = mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, wire.CONTROLLER_SYSTEM,
                                             wire.CONTROLLER_COMPONENT)
    # one datagram: both read at once, so the log's order does not depend on the scheduler
    sock.sendto(vehicle.frame(ack) + vehicle.frame(wire.heartbeat(vehicle=True, active=False)), address)
    thread.join(60)
    process.log.close()
    process.link.close()
    sock.close()
    assert result["code"] == 0 and process.outcome == "complete"
    return {"process": process, "received": received, "log": _messages(process.log_path),
            "answered": sum(a is STATE for a in answered), "states": len(process.compute_s), "reported": len(reported),
            "compiled_reports": len(compiled_reports)}


def _messages(path) -> list:
    with open(path, "rb") as f:
        return [(channel.topic, message.log_time, message.data) for _, channel, message in
                make_reader(f).iter_messages(log_time_order=False)]


def _unsigned_part(frame: bytes) -> bytes:
    """A signed frame up to its link id: what does not depend on the wall clock (each run's script is
    signed anew); an unsigned frame whole."""
    return frame[:-12] if len(frame) > 12 and frame[0] == 0xFD and frame[2] & mavlink.MAVLINK_IFLAG_SIGNED else frame


@pytest.mark.slow
@pytest.mark.parametrize("scenario, signed", [("paper_bgf", True), ("bluerov2_heavy", True), ("paper_bgf", False)])
def test_the_fast_path_answers_counts_and_logs_as_the_general_path(tmp_path, monkeypatch, scenario, signed):
    """A wrench, eight thruster commands; signed, and unsigned."""
    fast = _fly(tmp_path, "fast", True, monkeypatch, scenario, signed)
    general = _fly(tmp_path, "general", False, monkeypatch, scenario, signed)
    a, b = fast["process"], general["process"]
    assert fast["answered"] == fast["states"] - 2  # all but the re-sent state and the one on the bound
    assert fast["answered"] > 20 and general["answered"] == 0
    reports = sum(f[7] == mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET for f in fast["received"])
    assert general["reported"] == reports and fast["compiled_reports"] >= 2  # the fast path's own, but for a state
    assert fast["compiled_reports"] + fast["reported"] == reports  # of the general path's
    assert a.counters() == b.counters()
    signature = {"rejected_frame_unsigned", "rejected_frame_bad_signature", "rejected_frame_replayed",
                 "rejected_frame_bad_crc"}
    assert {"rejected_frame_truncated", "rejected_wrong_source", "rejected_bad_frame", "rejected_non_finite",
            "rejected_out_of_range", "rejected_stale_time", "rejected_future_time",
            *(signature if signed else ())} <= set(a.counters())
    assert a.counters()["rejected_out_of_range"] == 2 and a.counters()["rejected_stale_time"] == 2
    assert (a.link.sent, a.link.received) == (b.link.sent, b.link.received)
    assert len(a.compute_s) == len(b.compute_s) and a.tracking.summary() == b.tracking.summary()
    assert [_unsigned_part(f) for f in fast["received"]] == [_unsigned_part(f) for f in general["received"]]
    assert len(fast["log"]) == len(general["log"])
    for i, ((topic, time, data), (topic_b, time_b, data_b)) in enumerate(zip(fast["log"], general["log"])):
        assert (topic, time) == (topic_b, time_b), i
        if topic == "/mavlink/raw":
            data, data_b = _unsigned_part(data), _unsigned_part(data_b)
        if topic == "/log":  # each run's vehicle has a port of its own
            data, data_b = (re.sub(rb"127\.0\.0\.1:\d+", b"PORT", d) for d in (data, data_b))
        assert data == data_b, topic


def test_the_fast_paths_command_is_pymavlinks_frame_signed(tmp_path, monkeypatch):
    """Each command the fast path sent, packed again by pymavlink from its fields, sequence number,
    link id and timestamp: the same bytes, the signature included."""
    fast = _fly(tmp_path, "fast", True, monkeypatch)
    commands = [f for f in fast["received"] if f[7] == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS]
    assert len(commands) > 20
    for frame in commands:
        msg = mavlink.MAVLink(None).decode(bytearray(frame))
        mav = mavlink.MAVLink(None, srcSystem=frame[5], srcComponent=frame[6])
        mav.seq = frame[4]
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = KEY, True, frame[-13]
        mav.signing.timestamp = int.from_bytes(frame[-12:-6], "little")
        again = mavlink.MAVLink_hil_actuator_controls_message(msg.time_usec, msg.controls, msg.mode, msg.flags)
        assert again.pack(mav) == frame
    assert np.isfinite([mavlink.MAVLink(None).decode(bytearray(f)).controls[0] for f in commands]).all()


@pytest.mark.slow
def test_a_gain_that_fails_in_the_fast_path_is_handled_as_on_the_general_path(tmp_path, monkeypatch):
    """The kernel's gain check failing inside the compiled call (the step taken, P^-1 not positive
    definite): the same `handler_error` counts, the same error in the log, the same neutral end."""
    fast = _fly(tmp_path, "fast", True, monkeypatch, poison_after=3)
    general = _fly(tmp_path, "general", False, monkeypatch, poison_after=3)
    a, b = fast["process"], general["process"]
    assert fast["answered"] == 3 and a.counters() == b.counters() and a.counters()["rejected_handler_error"] == 4
    assert (a.link.sent, a.link.received, a.outcome) == (b.link.sent, b.link.received, "vehicle silent")
    errors = [[(time, orjson.loads(data)["message"].strip().splitlines()[-1]) for topic, time, data in run["log"]
               if topic == "/log" and b"error handling ODOMETRY" in data] for run in (fast, general)]
    assert len(errors[0]) == 4  # the five sent after it but the re-sent one (answered again)
    assert errors[0] == errors[1]  # at the same times, the same error (the traceback's last line)
    assert all("P^-1 is no longer positive definite" in e for _, e in errors[0])


@pytest.mark.parametrize("signed", [True, False], ids=["signed", "unsigned"])
def test_the_compiled_reference_report_is_pymavlinks_two_frames(signed):
    """The compiled 10-Hz report of a kernel row: POSITION_TARGET_LOCAL_NED and ATTITUDE_TARGET as
    pymavlink packs `wire.reference_report` of the row's reference (the velocity rotated as
    `Rquat_times`), consecutive sequence numbers (wrapping at 255) and signing timestamps; nothing
    framed (-1) when the second timestamp is beyond the kept window, which then must be written first."""
    from controller import fast
    from controller.fast_answer import (IO_COMPONENT, IO_LENGTH, IO_SEQ, IO_SIGN, IO_SIGNED, IO_SYSTEM, IO_TIME_USEC,
                                         KEY_LEN, N_IO, compiled)
    from uuv.core.quaternion import Rquat_times
    from uuv.mavlink import jit

    rng = np.random.default_rng(5)
    row = rng.uniform(-3, 3, fast.O_NU_D + 6)
    quat = rng.normal(size=4)
    row[fast.O_QUAT_D:fast.O_QUAT_D + 4] = quat / np.linalg.norm(quat)
    io, timestamp = np.zeros(N_IO, dtype=np.int64), 400_000_000_123
    io[IO_SYSTEM], io[IO_COMPONENT], io[IO_SIGNED] = wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT, signed
    io[IO_TIME_USEC], io[IO_SEQ], io[IO_SIGN + jit.SIGN_OUT] = 1_234_567_890, 255, timestamp
    report, payload = compiled(report=True), np.zeros(300, dtype=np.uint8)
    out = np.zeros(KEY_LEN + 200, dtype=np.uint8)
    out[:KEY_LEN] = np.frombuffer(KEY, dtype=np.uint8)
    io[IO_SIGN + jit.SIGN_LIMIT] = timestamp  # the second frame's timestamp beyond the window
    if signed:
        assert report(row, io, payload, out) == -1 and not out[KEY_LEN:].any()
    io[IO_SIGN + jit.SIGN_LIMIT] = timestamp + 1
    first = report(row, io, payload, out)
    mav = mavlink.MAVLink(None, srcSystem=wire.CONTROLLER_SYSTEM, srcComponent=wire.CONTROLLER_COMPONENT)
    mav.seq = 255
    if signed:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = KEY, True, timestamp
    pos, q, nu = (row[o:o + n] for o, n in ((fast.O_POS_D, 3), (fast.O_QUAT_D, 4), (fast.O_NU_D, 6)))
    expected = []
    for message in wire.reference_report(io[IO_TIME_USEC], pos.tolist(), Rquat_times(q.tolist(), nu[:3].tolist()),
                                         q.tolist(), nu[3:].tolist()):
        expected.append(bytes(message.pack(mav)))  # signing moves the timestamp on; `send` would the sequence
        mav.seq = (mav.seq + 1) % 256
    assert out[KEY_LEN:first].tobytes() == expected[0] and out[first:io[IO_LENGTH]].tobytes() == expected[1]
    assert [frame[4] for frame in expected] == [255, 0]
