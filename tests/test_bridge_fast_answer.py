"""The bridge's fast answer (`bridge/fast_answer.py`) changes when the bridge answers, never what it
logs, counts or flies: a lockstep run with it and one with the general path only (the same scenario,
unsigned so that the frames' bytes can be compared, and signed) give the same MCAP messages, topic by
topic, and the same counters; and it takes the common case only, declining everything else before
anything changes."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from cosim import announced_port, uuv
from uuv.mavlink.handover import CONNECTED, LISTENING
from uuv.runlog.reader import read_run

DURATION = 3.0
FAILED = (2, 0)  # (bridge, controller) exit codes of a run whose FMU failed (exit_codes.ERROR; the controller: told)
# The controller's 10-Hz reference report follows its command in a datagram of its own: the bridge
# logs it at the step it reads it in, this one or the next, however it answers (a matter of timing).
REPORT_NAMES = ("POSITION_TARGET_LOCAL_NED", "ATTITUDE_TARGET")
REPORT_TOPICS = {f"/mavlink/in/{name}" for name in REPORT_NAMES}
REPORT_IDS = {mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET}
# Sent once per wall-clock second: how many, and at which steps, depends on the machine's speed
WALL_CLOCK_TOPICS = {"/log", "/mavlink/in/HEARTBEAT", "/mavlink/out/HEARTBEAT"}
BRIDGE = """
import atexit, runpy, sys
from bridge import vehicle
answered, path = [], sys.argv.pop(1)
if path.endswith("+fail"):  # the FMU's doStep fails at step 50's command, whoever steps it
    path, log_state = path[:-5], vehicle.SimVehicle._log_state
    def failing(self):
        log_state(self)
        if self.k == 50:
            self.plant.time += 1.0  # "fmi2DoStep: currentCommunicationPoint = 1.5 but the FMU is at t = 0.5"
    vehicle.SimVehicle._log_state = failing
if path == "general":
    vehicle.SimVehicle.fast_answer = False
if path == "python":  # the Python answer whatever the kernel
    vehicle.SimVehicle._compiled_answer = lambda self: False
install = vehicle.SimVehicle._install_fast_answer
def counted(self, limit_steps):
    install(self, limit_steps)
    answer = self._fast
    if answer is not None:
        kind = type(answer.__self__).__name__
        def counted_answer(data):
            try:
                taken = answer(data)
            except Exception:
                answered.append(kind + "-raised")
                raise
            answered.extend([kind] if taken else [])
            return taken
        self._fast = counted_answer
vehicle.SimVehicle._install_fast_answer = counted
out = sys.argv.pop(1)
atexit.register(lambda: open(out, "w").write(" ".join(answered + ["numba"] * ("numba" in sys.modules))))
runpy.run_module("uuv", run_name="__main__")
"""
# the fast kernel's runs: the bridge's compiled answer; in a varying current too (current_spiral's water,
# perfect sensors: the fast answer's case)
FAST = {"paper_bgf": {}, "varying_current": {"current.mean": [0.5, 0.0, 0.0], "current.sigma": [0.05, 0.05, 0.01],
                                             "current.time_constant": 60.0, "current.seed": 12}}


def _fly(out: Path, path: str, signing: list[str], scenario: str = "paper_bgf", codes=(0, 0)) -> list[str]:
    """A lockstep run of `scenario` (a name, or a file) into `out`, the bridge on `path` ("fast",
    "python" or "general"; "+fail": its FMU fails at step 50), both ending with `codes`; the class of the fast answer that took each command it took, then
    "numba" if the bridge had imported numba."""
    out.mkdir()
    common = ["--scenario", scenario, "--duration", DURATION, *signing]
    bridge = subprocess.Popen([sys.executable, "-c", BRIDGE, path, str(out / "answered"), "bridge", *map(str, common),
                               "--mavlink", "udpin:127.0.0.1:0", "--log", str(out / "bridge.mcap"), "--summary",
                               str(out / "bridge_summary.json")], stdout=subprocess.PIPE, text=True)
    port = announced_port(bridge, LISTENING)
    controller = subprocess.Popen(uuv("controller", *common, "--mavlink", f"udpout:127.0.0.1:{port}", "--log",
                                      out / "controller.mcap", "--summary", out / "controller_summary.json"),
                                  stdout=subprocess.PIPE, text=True)
    announced_port(controller, CONNECTED)
    assert (bridge.wait(120), controller.wait(120)) == codes
    return (out / "answered").read_text().split()


def _messages(path: Path, raw: bool) -> dict:
    """Per topic, (log time, message) of every message, the report's without its log time; `raw`:
    the frames' bytes too (the report's apart), without their sequence number and CRC: the heartbeats,
    sent by the wall clock, number the frames after them."""
    topics = read_run(path).topics
    for topic, records in topics.items():
        for r in records:
            if topic.startswith("/mavlink/") and topic != "/mavlink/raw":
                r.message["header"].pop("seq")
    messages = {topic: [(r.log_time if topic not in REPORT_TOPICS else None, r.message) for r in records]
                for topic, records in topics.items() if topic not in WALL_CLOCK_TOPICS | {"/mavlink/raw"}}
    if raw:
        frames = [r for r in topics["/mavlink/raw"] if r.message[7] != mavlink.MAVLINK_MSG_ID_HEARTBEAT]
        unnumbered = [(r.log_time, r.message[:4] + r.message[5:-2]) for r in frames]
        messages["/mavlink/raw"] = [f for f, r in zip(unnumbered, frames) if r.message[7] not in REPORT_IDS]
        messages["/mavlink/raw reports"] = [f[1] for f, r in zip(unnumbered, frames) if r.message[7] in REPORT_IDS]
    return messages


def _counters(path: Path) -> dict:
    summary = json.loads(path.read_text())
    for counts in (summary["messages_sent"], summary["messages_received"]):
        counts.pop("HEARTBEAT")
    return {k: summary[k] for k in ("counters", "messages_sent", "messages_received", "steps", "outcome")}


def _signing(tmp_path: Path, signed: bool) -> list[str]:
    if not signed:
        return []
    key = tmp_path / "key"
    key.write_bytes(bytes(range(32)))
    return ["--signing-key", str(key)]


def _same_logs_and_counts(tmp_path: Path, paths, signed: bool, reports: bool = True) -> None:
    """The bridge's logged messages and summary counters the same in each run of `paths`; `reports`
    False: the controller's reference reports apart."""
    logged = {path: _messages(tmp_path / path / "bridge.mcap", raw=not signed) for path in paths}
    counted = {path: _counters(tmp_path / path / "bridge_summary.json") for path in paths}
    if not reports:
        for path in paths:
            for topic in (*REPORT_TOPICS, "/mavlink/raw reports"):
                logged[path].pop(topic, None)
            for name in REPORT_NAMES:
                counted[path]["messages_received"].pop(name)
    first, *others = paths
    for path in others:
        assert logged[path].keys() == logged[first].keys()
        for topic in logged[first]:
            assert logged[path][topic] == logged[first][topic], (path, topic)
        assert counted[path] == counted[first], path


@pytest.mark.slow
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_the_fast_answer_logs_and_counts_what_the_general_path_does(tmp_path, signed):
    signing = _signing(tmp_path, signed)
    answered = {path: _fly(tmp_path / path, path, signing) for path in ("fast", "general")}
    steps = round(DURATION / 0.01)
    # all but a few: the first (behind the controller's HEARTBEAT in its read) and the last (the time limit's)
    assert answered["general"] == [] and len(answered["fast"]) >= 0.95 * steps
    assert set(answered["fast"]) == {"FastAnswer"}  # the reference kernel: the Python answer, no numba imported
    _same_logs_and_counts(tmp_path, ("fast", "general"), signed)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "signed"), [("paper_bgf", False), ("paper_bgf", True), ("varying_current", True)])
def test_the_compiled_answer_logs_and_counts_what_the_python_answer_and_the_general_path_do(tmp_path, name, signed):
    """kernel = "fast": the bridge answers in one compiled call (`bridge/compiled_answer.py`); its run
    logs and counts what the Python answer's and the general path's do, message by message (unsigned:
    the frames' bytes too)."""
    pytest.importorskip("numba")
    from uuv.cli.launcher import scenario_file
    from uuv.scenario import load_scenario

    scenario = load_scenario("paper_bgf").updated({**FAST[name], "controller.kernel": "fast"})
    source = scenario_file(scenario, tmp_path)
    signing = _signing(tmp_path, signed)
    answered = {path: _fly(tmp_path / path, path, signing, source) for path in ("fast", "python", "general")}
    # Most, not all but a few: a command that comes while the bridge is still in the read that answered the
    # last one (the fast controller is quick) takes the general path; the slower the answer, the more often
    assert answered["fast"][-1] == "numba" and set(answered["fast"][:-1]) == {"CompiledAnswer"}
    assert len(answered["fast"]) > 0.5 * round(DURATION / 0.01) and answered["general"] == []
    assert answered["python"] and set(answered["python"]) == {"FastAnswer"}
    _same_logs_and_counts(tmp_path, ("fast", "python", "general"), signed)


def _vehicle(signing, frames: list):
    """What `FastAnswer` reads and calls of a `SimVehicle` waiting for step 7's command, the plant and
    the vehicle's own steps recorded in `frames`."""
    from types import SimpleNamespace

    from uuv.mavlink import wire

    mav = mavlink.MAVLink(None, srcSystem=wire.VEHICLE_SYSTEM, srcComponent=wire.VEHICLE_COMPONENT)
    if signing is not None:
        signing.sign_outgoing(mav)
    transport = SimpleNamespace(last_sender=("127.0.0.1", 5), peer=("127.0.0.1", 5), write=frames.append)
    link = SimpleNamespace(mav=mav, transport=transport, from_peer=lambda address: address == transport.peer,
                           count_in=lambda *a, **k: frames.append(("count", *a)),
                           count_out=lambda kind, frame: frames.append(("count_out", kind)), last_receive_wall=None)
    outputs = np.zeros(36)
    outputs[3] = 1.0
    v = SimpleNamespace(link=link, signing=signing, peer=(wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT),
                        full_scale=np.full(6, 100.0), k=7, dt=0.01, _waiting=(0.0, 0), _answered=False,
                        plant=SimpleNamespace(outputs=outputs, step=lambda h: frames.append(("step", h))))
    v.t_usec = wire.usec(v.k * v.dt)
    v._drive = lambda wrench: frames.append(("drive", wrench))
    v._accepted = lambda *a: frames.append(("accepted", *a[:1]))
    v._stepped = lambda wrench: frames.append(("stepped",))
    v._log_state = lambda: frames.append(("logged",))
    return v


def declines_a_stranger_and_an_unawaited_command(vehicle, answer, good: bytes, sent: list) -> None:
    """`answer` leaves `good` to the general path, sending nothing, when it comes from another address
    than the latched peer's (port 5) or when the vehicle waits for no command; the vehicle is left waiting."""
    vehicle.link.transport.last_sender = ("127.0.0.1", 6)
    assert answer(good) is None and sent == []  # from another address
    vehicle.link.transport.last_sender = ("127.0.0.1", 5)
    vehicle._waiting = None
    assert answer(good) is None and sent == []  # not waiting for a command
    vehicle._waiting = (0.0, 0)


@pytest.mark.parametrize("signed", [False, True])
def test_the_fast_answer_takes_only_the_common_case_and_declines_without_a_trace(signed):
    """Every datagram that is not a whole armed command of the peer for the awaited step, with a good
    CRC and (signed) a good signature, is declined before anything changes -- the signing streams
    included -- so the general path sees it as it always did; the common case is answered."""
    from bridge.fast_answer import ANSWERED, FastAnswer
    from uuv.mavlink import lean, wire
    from uuv.mavlink.signing import Signing

    key = bytes(range(32))
    signing = Signing(key) if signed else None
    controller = mavlink.MAVLink(None, srcSystem=wire.CONTROLLER_SYSTEM, srcComponent=wire.CONTROLLER_COMPONENT)
    if signed:
        Signing(key).sign_outgoing(controller)

    def command(time_usec=70_000, wrench=(10.0, -20.0, 30.0, 0.0, 5.0, -1.0), mode=mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                mav=controller):
        return bytes(lean.actuator_controls(time_usec, np.array(wrench), np.full(6, 100.0), mode).pack(mav))

    stranger = mavlink.MAVLink(None, srcSystem=7, srcComponent=wire.CONTROLLER_COMPONENT)
    if signed:
        Signing(key).sign_outgoing(stranger)
    good = command()
    flipped = lambda frame, at: frame[:at] + bytes((frame[at] ^ 1,)) + frame[at + 1:]  # noqa: E731
    declined = {"the next step's": command(80_000), "the last step's": command(60_000),
                "disarmed": command(mode=0), "beyond full scale": command(wrench=(110.0, 0, 0, 0, 0, 0)),
                "NaN": command(wrench=(float("nan"), 0, 0, 0, 0, 0)), "a stranger's": command(mav=stranger),
                "a bad CRC": flipped(good, 10 + 81), "a damaged payload": flipped(good, 20),
                "cut": good[:-1], "with a byte more": good + b"\0", "a heartbeat": bytes(
                    wire.heartbeat(vehicle=False).pack(controller))}
    if signed:
        declined["a bad signature"] = flipped(good, len(good) - 1)
        declined["unsigned"] = bytes(lean.actuator_controls(70_000, np.zeros(6), np.ones(6)).pack(
            mavlink.MAVLink(None, srcSystem=wire.CONTROLLER_SYSTEM, srcComponent=wire.CONTROLLER_COMPONENT)))
    frames = []
    vehicle = _vehicle(signing, frames)
    answer = FastAnswer(vehicle, last_step=100).answer
    for what, data in declined.items():
        assert answer(data) is None, what
        assert frames == [] and (signing is None or signing.streams == {}), what
    declines_a_stranger_and_an_unawaited_command(vehicle, answer, good, frames)
    assert answer(good) is ANSWERED
    kinds = [f[0] if isinstance(f, tuple) else "sent" for f in frames]
    assert kinds == ["drive", "step", "sent", "count", "accepted", "stepped", "count_out", "logged"]
    assert frames[0][1] == [float(np.float32(w / 100.0)) * 100.0 for w in (10.0, -20.0, 30.0, 0.0, 5.0, -1.0)]
    assert answer(good) is None  # answered: what follows is the next step's, for the general path


@pytest.mark.slow
def test_a_failing_fmu_call_in_the_compiled_answer_ends_the_run_as_elsewhere(tmp_path):
    """The FMU's doStep failing under the compiled answer (kernel = "fast") ends the run as it ends under
    the Python answer and the general path: the same exit codes, outcome, summary counters, /log lines
    and logged messages. (The general path may have read the reference report behind the failing
    command before it stepped, the fast answers never do: the reports are compared between those two.)"""
    pytest.importorskip("numba")
    from uuv.cli.launcher import scenario_file
    from uuv.scenario import load_scenario

    source = scenario_file(load_scenario("paper_bgf").updated({"controller.kernel": "fast"}), tmp_path)
    signing = _signing(tmp_path, True)
    answered = {path: _fly(tmp_path / path, f"{path}+fail", signing, source, codes=FAILED)
                for path in ("fast", "python", "general")}
    assert "CompiledAnswer-raised" in answered["fast"] and "FastAnswer-raised" in answered["python"]
    logs = {path: [(r.log_time, r.message["level"], r.message["message"]) for r in read_run(
        tmp_path / path / "bridge.mcap").topics["/log"]] for path in ("fast", "python", "general")}
    assert logs["fast"] == logs["python"] == logs["general"]
    assert any("fmi2DoStep" in text and "currentCommunicationPoint" in text for _, _, text in logs["fast"])
    _same_logs_and_counts(tmp_path, ("fast", "python"), True)
    _same_logs_and_counts(tmp_path, ("fast", "general"), True, reports=False)
