"""The bridge's compiled answer (`bridge/compiled_answer.py`, kernel = "fast") against the Python answer
(`FastAnswer`) and the general path's parts (`lean.decode`, `wire.wrench_from_actuator_controls`,
`Plant.set_wrench` / `set_current` / `step`, `lean.odometry(...).pack`), each on a plant of its own,
fed the same command datagrams: the same state frames byte for byte (and pymavlink's pack of the
same ODOMETRY), the same plant outputs bit for bit, the same calls into the vehicle in the same order;
every datagram outside the common case declined with nothing moved; a failing FMU call raising what
the Python answer raises. (Whole runs: tests/test_bridge_fast_answer.py.)"""

from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

pytest.importorskip("numba")

from test_bridge_fast_answer import declines_a_stranger_and_an_unawaited_command

from bridge import compiled_answer
from bridge.compiled_answer import CompiledAnswer
from bridge.fast_answer import STATE_VALUES, FastAnswer
from bridge.plant import PlantError, plant_from_scenario
from bridge.vehicle import ANSWERED, SimVehicle, Stats
from uuv.core.disturbance import current_from
from uuv.mavlink import lean, wire
from uuv.mavlink import signing as signing_module
from uuv.mavlink.signing import ReplayWindow, Signing
from uuv.scenario import load_scenario

KEY = bytes(range(32))
NOW = 400_000_000_000  # the signing clock (10 us units) both sides read: signed frames comparable byte for byte
VARYING = {"current.mean": [0.5, 0.0, 0.0], "current.sigma": [0.05, 0.05, 0.01], "current.time_constant": 60.0,
           "current.seed": 12}  # current_spiral's water, seen with perfect sensors (the fast answer's case)
SCENARIOS = {"paper_bgf": {}, "paper_bgf in a varying current": VARYING}
STEPS = 40
STREAM = (0, wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT)  # the commands' signing stream


@pytest.fixture(autouse=True)
def _frozen_signing_clock(monkeypatch):
    monkeypatch.setattr(signing_module, "wall_timestamp", lambda: NOW)


class Vehicle(SimpleNamespace):
    """What the fast answers read and call of a `SimVehicle` waiting for a command, with its own plant and
    ocean; the step's own methods are SimVehicle's, the calls around them recorded in `calls`."""

    t_usec = SimVehicle.t_usec
    _drive, _stepped, _accepted = SimVehicle._drive, SimVehicle._stepped, SimVehicle._accepted


def _vehicle(scenario, signed: bool, sent: list, calls: list) -> Vehicle:
    mav = mavlink.MAVLink(None, srcSystem=wire.VEHICLE_SYSTEM, srcComponent=wire.VEHICLE_COMPONENT)
    signing = Signing(KEY) if signed else None
    if signing is not None:
        signing.sign_outgoing(mav)
        signing.streams[STREAM] = NOW - 1  # the controller's HEARTBEAT at the attach: its stream is known
    transport = SimpleNamespace(last_sender=("127.0.0.1", 5), peer=("127.0.0.1", 5),
                                write=lambda frame: sent.append(bytes(frame)))
    link = SimpleNamespace(mav=mav, transport=transport, from_peer=lambda address: address == transport.peer,
                           count_in=lambda kind, source, seq, frame: calls.append(("in", kind, seq, bytes(frame))),
                           count_out=lambda kind, frame: calls.append(("out", kind, bytes(frame))),
                           last_receive_wall=None)
    v = Vehicle(link=link, signing=signing, peer=(wire.CONTROLLER_SYSTEM, wire.CONTROLLER_COMPONENT),
                full_scale=np.array(scenario.full_scale), k=0, dt=scenario.run.dt, _waiting=(0.0, 0),
                _answered=False, plant=plant_from_scenario(scenario), ocean=current_from(scenario), thrusters=False,
                stats=Stats(), _applied_usec=-1, _wrench_log=None, _last_command_wall=None, _state_sent=None)
    v.current = v.ocean.value.tolist()
    v._log_state = lambda: calls.append(("logged", v.k, v.plant.outputs.copy(), list(v.current), v._wrench_log))
    return v


def _commands(scenario, signed: bool):
    """The controller's signed (or unsigned) commands for steps 0 .. STEPS - 1: random wrenches within full scale."""
    controller = mavlink.MAVLink(None, srcSystem=wire.CONTROLLER_SYSTEM, srcComponent=wire.CONTROLLER_COMPONENT)
    if signed:
        Signing(KEY).sign_outgoing(controller)
    full_scale, rng = np.array(scenario.full_scale), np.random.default_rng(14)
    return [bytes(lean.actuator_controls(wire.usec(k * scenario.run.dt), rng.uniform(-0.9, 0.9, 6) * full_scale,
                                         full_scale).pack(controller)) for k in range(STEPS)]


def _bits(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.uint64)


@pytest.mark.slow
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_the_compiled_answer_is_the_python_answer_and_the_general_path_bit_for_bit(name, signed):
    scenario = load_scenario("paper_bgf").updated(SCENARIOS[name])
    commands = _commands(scenario, signed)
    runs = {}
    for kind, Answer in (("compiled", CompiledAnswer), ("python", FastAnswer)):
        sent, calls = [], []
        v = _vehicle(scenario, signed, sent, calls)
        answer, pymavlink_frames = Answer(v, last_step=STEPS + 5).answer, []
        for data in commands:
            mav = v.link.mav  # pymavlink's ODOMETRY of the state the answer sends, packed by a copy of the link's state
            copy = mavlink.MAVLink(None, srcSystem=mav.srcSystem, srcComponent=mav.srcComponent)
            copy.seq = mav.seq
            if signed:
                Signing(KEY).sign_outgoing(copy)
                copy.signing.timestamp = mav.signing.timestamp
            assert answer(data) is ANSWERED, (kind, v.k)
            assert v._answered
            v._answered, v._waiting = False, (0.0, 0)
            out = v.plant.outputs
            pymavlink_frames.append(bytes(wire.odometry(v.t_usec, out[0:3], out[3:7], out[7:13]).pack(copy)))
        runs[kind] = SimpleNamespace(sent=sent, calls=calls, v=v, pymavlink=pymavlink_frames)
        assert v.plant.time == pytest.approx(STEPS * scenario.run.dt)

    # the general path's parts, on a plant of their own
    general = _vehicle(scenario, signed, [], [])
    plant, ocean, frames, outputs = general.plant, general.ocean, [], []
    for k, data in enumerate(commands):
        wrench = wire.wrench_from_actuator_controls(lean.decode(data), general.full_scale)
        plant.set_wrench(wrench)
        if ocean.varying:
            plant.set_current(ocean.value)
            ocean.advance()
        plant.step(scenario.run.dt)
        if signed:
            general.signing.keep_near_wall_clock(general.link.mav)
        frames.append(bytes(lean.odometry(wire.usec((k + 1) * scenario.run.dt), *np.split(
            plant.outputs[STATE_VALUES], (3, 7))).pack(general.link.mav)))
        outputs.append(plant.outputs.copy())

    compiled, python = runs["compiled"], runs["python"]
    for i in range(STEPS):
        assert compiled.sent[i] == python.sent[i], ("compiled", i)
        assert python.sent[i] == frames[i], ("general", i)
        assert frames[i] == compiled.pymavlink[i], ("pymavlink", i)
    assert len(compiled.sent) == STEPS and len(set(compiled.sent)) == STEPS
    assert len(compiled.calls) == len(python.calls) == 3 * STEPS
    for mine, theirs in zip(compiled.calls, python.calls):
        assert mine[:2] == theirs[:2]
        if mine[0] == "logged":
            assert mine[1] == theirs[1] and mine[3] == theirs[3]
            assert np.array_equal(_bits(mine[2]), _bits(theirs[2]))
            assert mine[4][0] == theirs[4][0] and np.array_equal(_bits(mine[4][1]), _bits(theirs[4][1]))
        else:
            assert mine == theirs
    logged = [c for c in compiled.calls if c[0] == "logged"]
    for mine, theirs in zip(logged, outputs):
        assert np.array_equal(_bits(mine[2]), _bits(theirs))
    assert compiled.v.plant.time == python.v.plant.time == plant.time
    assert (compiled.v.k, compiled.v._applied_usec) == (python.v.k, python.v._applied_usec) == (STEPS, commands and
                                                                                            wire.usec((STEPS - 1) * 0.01))
    for v in (compiled.v, python.v):
        mav = v.link.mav
        assert (mav.seq, mav.total_packets_sent, mav.total_bytes_sent) == (general.link.mav.seq, STEPS,
                                                                           sum(map(len, frames)))
        if signed:
            assert mav.signing.timestamp == general.link.mav.signing.timestamp
            assert v.signing.streams == {STREAM: NOW + STEPS - 1}
    if SCENARIOS[name]:
        assert compiled.v.current == python.v.current == general.ocean.value.tolist() != general.current  # it varied


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_the_compiled_answer_declines_what_is_not_the_common_case_with_nothing_moved(signed):
    """Each refusal (the Python answer's own list, tests/test_bridge_fast_answer.py) returns None before
    anything changes -- the plant, the link's counters and sequence, the signing streams -- so the
    general path sees the datagram as it always did, and refuses it with its counter."""
    scenario = load_scenario("paper_bgf")
    controller = mavlink.MAVLink(None, srcSystem=wire.CONTROLLER_SYSTEM, srcComponent=wire.CONTROLLER_COMPONENT)
    stranger = mavlink.MAVLink(None, srcSystem=7, srcComponent=wire.CONTROLLER_COMPONENT)
    if signed:
        Signing(KEY).sign_outgoing(controller)
        Signing(KEY).sign_outgoing(stranger)
    full_scale = np.array(scenario.full_scale)

    def command(time_usec=0, wrench=(10.0, -20.0, 30.0, 0.0, 5.0, -1.0), mode=mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                mav=controller):
        return bytes(lean.actuator_controls(time_usec, np.array(wrench), full_scale, mode).pack(mav))

    good = command()
    flipped = lambda frame, at: frame[:at] + bytes((frame[at] ^ 1,)) + frame[at + 1:]
    declined = {"the next step's": command(10_000), "disarmed": command(mode=0),
                "beyond full scale": command(wrench=(1.2 * full_scale[0], 0, 0, 0, 0, 0)),
                "NaN": command(wrench=(float("nan"), 0, 0, 0, 0, 0)),
                "infinite": command(wrench=(0, 0, float("inf"), 0, 0, 0)), "a stranger's": command(mav=stranger),
                "a bad CRC": flipped(good, 10 + 81), "a damaged payload": flipped(good, 20),
                "truncated": good[:-1], "with a byte more": good + b"\0",
                "a heartbeat": bytes(wire.heartbeat(vehicle=False).pack(controller))}
    if signed:
        declined["a bad signature"] = flipped(good, len(good) - 1)
        declined["unsigned"] = bytes(lean.actuator_controls(0, np.zeros(6), full_scale).pack(
            mavlink.MAVLink(None, srcSystem=wire.CONTROLLER_SYSTEM, srcComponent=wire.CONTROLLER_COMPONENT)))
    sent, calls = [], []
    v = _vehicle(scenario, signed, sent, calls)
    answer, before = CompiledAnswer(v, last_step=100).answer, v.plant.outputs.copy()
    mav = v.link.mav
    for what, data in declined.items():
        assert FastAnswer(v, last_step=100).answer(data) is None, what  # the Python answer declines it too
        assert answer(data) is None, what
        assert sent == calls == [] and (v.signing is None or v.signing.streams == {STREAM: NOW - 1}), what
        assert np.array_equal(_bits(v.plant.outputs), _bits(before)) and v.plant.time == 0.0, what
        assert (v.k, mav.seq, mav.total_packets_sent) == (0, 0, 0), what
    declines_a_stranger_and_an_unawaited_command(v, answer, good, sent)
    assert CompiledAnswer(v, last_step=0).answer(good) is None and sent == []  # at the time limit's step
    assert answer(good) is ANSWERED and len(sent) == 1
    assert answer(command(10_000)) is None  # answered: what follows is the next step's, for the general path


def test_a_new_stream_and_the_kept_windows_edge_go_to_the_general_path(tmp_path):
    """What only the compiled check declines (`jit.verified`): a command of a stream not seen yet and one
    beyond the kept replay window go to the general path with nothing moved; `Signing.check` there takes
    them (the window written first), and the next command is the compiled call's again."""
    scenario = load_scenario("paper_bgf")
    controller = mavlink.MAVLink(None, srcSystem=wire.CONTROLLER_SYSTEM, srcComponent=wire.CONTROLLER_COMPONENT)
    Signing(KEY).sign_outgoing(controller)  # three commands for step 0, signed at NOW, NOW + 1, NOW + 2
    full_scale = np.array(scenario.full_scale)
    first, second, third = (bytes(lean.actuator_controls(0, 0.1 * full_scale, full_scale).pack(controller))
                            for _ in range(3))
    sent, calls = [], []
    v = _vehicle(scenario, True, sent, calls)
    answer, before = CompiledAnswer(v, last_step=10).answer, v.plant.outputs.copy()
    v.signing.streams.clear()
    assert answer(first) is None and v.signing.check(first) is None  # a new stream: the general path's
    v.signing.window = window = ReplayWindow(KEY, tmp_path)
    window.save(NOW)  # the kept window ends before the next command's timestamp (NOW + 1)
    assert answer(second) is None and sent == calls == [] and v.k == 0
    assert np.array_equal(_bits(v.plant.outputs), _bits(before)) and v.signing.streams == {STREAM: NOW}
    assert v.signing.check(second) is None and window.leased > NOW + 1  # written before it was accepted
    assert answer(third) is ANSWERED and v.signing.streams == {STREAM: NOW + 2} and len(sent) == 1


@pytest.mark.parametrize("call", ["fmi2SetReal", "fmi2DoStep"])
def test_a_failing_fmu_call_raises_what_the_python_answer_raises(call):
    """A failing FMU call inside the compiled call: the same PlantError (the FMU's message), the plant's
    time where `Plant.step` leaves it, and the command's read recorded (counted, accepted) as the
    Python answer records it; nothing sent, the step not taken, the signing stream accepted as there."""
    scenario = load_scenario("paper_bgf")
    data = _commands(scenario, True)[0]
    outcome = {}
    for kind, Answer in (("compiled", CompiledAnswer), ("python", FastAnswer)):
        sent, calls = [], []
        v = _vehicle(scenario, True, sent, calls)
        answer = Answer(v, last_step=10).answer
        if call == "fmi2DoStep":
            v.plant.time = 0.5  # the FMU is at t = 0: "currentCommunicationPoint = 0.5 but the FMU is at t = 0"
        else:
            v.plant._vr_tau[0] = 10**6  # the wrench's first value reference broken: "1000000 is not a Real value reference"
        with pytest.raises(PlantError) as raised:
            answer(data)
        outcome[kind] = (str(raised.value), v.plant.time, v.k, sent, [c[:2] for c in calls], v._applied_usec,
                         dict(v.signing.streams), v.link.last_receive_wall is not None)
    assert outcome["compiled"] == outcome["python"]
    assert call in outcome["compiled"][0] and outcome["compiled"][3] == [] and outcome["compiled"][4] == [
        ("in", "HIL_ACTUATOR_CONTROLS")]


def test_the_compiled_call_is_numbas_cache_and_the_reference_runs_never_load_it():
    """Compiled with cache=True (loaded, not compiled, by the next process) and nogil; `SimVehicle`
    asks for it only when the scenario flies the fast kernel."""
    answer = compiled_answer.compiled(True)
    assert answer._cache.cache_path and answer.targetoptions.get("nogil")
    fast = SimpleNamespace(fast_answer=True, realtime=False, thrusters=False, sensors=SimpleNamespace(perfect=True),
                           scenario=load_scenario("paper_bgf").updated({"controller.kernel": "fast"}))
    reference = SimpleNamespace(**{**vars(fast), "scenario": load_scenario("paper_bgf")})
    for v in (fast, reference):
        v._fast_answer_applies = lambda v=v: SimVehicle._fast_answer_applies(v)
    assert SimVehicle._compiled_answer(fast) and not SimVehicle._compiled_answer(reference)


def test_without_numba_the_bridge_says_what_to_install():
    """A fast-kernel scenario on a machine without numba: a UserError naming the fix, not an ImportError."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['numba'] = None\n"
            "try:\n    import bridge.compiled_answer\n"
            "except Exception as e:\n    print(type(e).__name__, e)")
    said = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert said.startswith("UserError [controller] kernel = 'fast' needs numba: pip install 'uuv-cosim[fast]'"), said
