"""The lean wire (uuv/mavlink/lean.py) against pymavlink: the same frames, the same decodes, the
same refusals, and a log that decodes to the same topics."""

import math
import os
import random
from collections import Counter

import numpy as np
import orjson
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.mavlink import lean, wire
from uuv.mavlink.link import FrameSplitter, _reason
from uuv.mavlink.signing import Signing, wall_timestamp
from uuv.runlog.mavlink_schema import message_fields
from uuv.runlog.reader import read_run
from uuv.runlog.writer import RunLog, encode_json

SEEDS = range(300)


def _mav(rng: random.Random, signed: bool) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=rng.randrange(256), srcComponent=rng.randrange(256))
    mav.seq = rng.randrange(256)
    if signed:
        mav.signing.secret_key = rng.randbytes(32)
        mav.signing.sign_outgoing = True
        mav.signing.link_id = rng.randrange(256)
        mav.signing.timestamp = rng.randrange(1, 2**48 - 10)
    return mav


def _twins(seed: int) -> tuple:
    """Two MAVLink objects in the same state (ids, sequence, key, link id, timestamp)."""
    signed = seed % 3 != 0
    return _mav(random.Random(seed), signed), _mav(random.Random(seed), signed)


def _state(rng: random.Random) -> tuple:
    scale = rng.choice([1e-3, 1.0, 1e3])
    pos = np.array([rng.uniform(-1, 1) * scale for _ in range(3)])
    quat = np.array([rng.gauss(0, 1) for _ in range(4)])
    quat /= np.linalg.norm(quat)
    nu = np.array([rng.uniform(-2, 2) for _ in range(6)])
    if rng.random() < 0.2:  # zeros, and a state at rest
        pos[rng.randrange(3)], nu[:] = 0.0, 0.0
    return pos, quat, nu


def _wrench(rng: random.Random, full_scale) -> np.ndarray:
    wrench = np.array([rng.uniform(-1, 1) * s for s in full_scale])
    if rng.random() < 0.3:
        wrench[rng.randrange(3, 6):] = 0.0  # trailing zeros: MAVLink 2 trims them
    return wrench


def _sent(mav, message) -> bytes:
    """What pymavlink's `MAVLink.send` writes for `message`."""
    written = []
    mav.file = type("Sink", (), {"write": lambda self, data: written.append(bytes(data))})()
    mav.send(message)
    return written[0]


def test_frames_are_pymavlinks_byte_for_byte_signed_or_not():
    """Random states, commands, ids, sequence numbers, keys, link ids and timestamps."""
    for seed in SEEDS:
        _compare_frames(seed)


def _compare_frames(seed: int) -> None:
    rng = random.Random(1000 + seed)
    ours, theirs = _twins(seed)
    full_scale = np.array([rng.uniform(1, 5000) for _ in range(6)])
    for _ in range(3):  # a few in a row: sequence numbers and timestamps advance alike
        t = rng.randrange(2**40)
        state = _state(rng)
        assert lean.odometry(t, *state).pack(ours) == _sent(theirs, wire.odometry(t, *state))
        wrench, mode = _wrench(rng, full_scale), rng.choice([0, mavlink.MAV_MODE_FLAG_SAFETY_ARMED])
        frame = lean.actuator_controls(t, wrench, full_scale, mode).pack(ours)
        assert frame == _sent(theirs, wire.actuator_controls(t, wrench, full_scale, mode))
        assert (ours.seq, ours.signing.timestamp, ours.total_bytes_sent) == (
            theirs.seq, theirs.signing.timestamp, theirs.total_bytes_sent)


def test_a_disarmed_zero_command_is_trimmed_to_pymavlinks_short_frame():
    ours, theirs = _twins(1)
    frame = lean.actuator_controls(0, np.zeros(6), np.ones(6), mode=0).pack(ours)
    assert frame == _sent(theirs, wire.actuator_controls(0, np.zeros(6), np.ones(6), mode=0))
    assert frame[1] == 9  # time_usec 0, flags LOCKSTEP (1), then only zeros: trimmed after the flag byte


def _pymavlink_decode(frame: bytes):
    try:
        return mavlink.MAVLink(None).decode(bytearray(frame)), None
    except mavlink.MAVError as e:
        return None, _reason(e)


def _lean_decode(frame: bytes):
    try:
        return lean.decode(frame), None
    except mavlink.MAVError as e:
        return None, _reason(e)


def _same_message(a, b) -> None:
    assert type(a) is type(b)
    assert a.to_dict().keys() == b.to_dict().keys()
    for name, value in a.to_dict().items():
        other = b.to_dict()[name]
        assert value == other or (isinstance(value, float) and math.isnan(value) and math.isnan(other)) or (
            isinstance(value, list) and np.array_equal(value, other, equal_nan=True)), name
    assert vars(a.get_header()) == vars(b.get_header())
    assert (a.get_msgbuf(), a.get_payload(), a.get_crc(), a.get_signed()) == (
        b.get_msgbuf(), b.get_payload(), b.get_crc(), b.get_signed())


def _frames(seed: int) -> list[bytes]:
    rng = random.Random(seed)
    mav, _ = _twins(seed)
    state, full_scale = _state(rng), np.ones(6) * 100
    report = wire.reference_report(rng.randrange(2**32) * 1000, state[0], state[2][:3], state[1], state[2][3:])
    return [lean.odometry(rng.randrange(2**40), *state).pack(mav),
            lean.actuator_controls(rng.randrange(2**40), _wrench(rng, full_scale), full_scale).pack(mav),
            *(_sent(mav, message) for message in report)]  # the reference report, packed by pymavlink


def _damaged(frame: bytes, rng: random.Random) -> bytes:
    """One of the ways a datagram arrives broken: a flipped bit (payload, CRC, length byte, ids,
    flags), cut short, a byte too many, a wrong message id."""
    data = bytearray(frame)
    kind = rng.randrange(5)
    if kind == 0:
        i = rng.randrange(1, len(data))
        data[i] ^= 1 << rng.randrange(8)
    elif kind == 1:
        data = data[:rng.randrange(1, len(data))]
    elif kind == 2:
        data += bytes([rng.randrange(256)])
    elif kind == 3:
        data[1] = rng.randrange(256)  # the length byte
    else:
        data[7] = rng.choice([mavlink.MAVLINK_MSG_ID_ODOMETRY & 0xFF, mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS,
                              rng.randrange(256)])
    return bytes(data)


@pytest.mark.slow
def test_decode_is_pymavlinks_for_good_and_damaged_frames():
    outcomes = Counter()
    for seed in SEEDS:
        rng = random.Random(seed)
        for frame in _frames(seed):
            for data in [frame] + [_damaged(frame, rng) for _ in range(20)]:
                if data[0] != lean.MAGIC_V2 or len(data) < 12:
                    continue  # never handed to lean.decode as a frame (the splitter cuts at magic bytes)
                ours, refused = _lean_decode(data)
                if ours is None and refused is None:
                    outcomes["other id"] += 1  # not the lockstep pair: pymavlink's path decodes it
                    continue
                theirs, their_refusal = _pymavlink_decode(data)
                assert refused == their_refusal
                if theirs is not None:
                    _same_message(ours, theirs)
                outcomes[refused or "decoded"] += 1
    assert {"decoded", "bad_crc", "bad_length", "other id"} <= set(outcomes), outcomes


@pytest.mark.parametrize("signed", [False, True])
def test_the_splitter_refuses_and_counts_exactly_as_on_pymavlinks_path(signed):
    """Datagrams of good, damaged, replayed and forged frames, through a lean and a pymavlink
    splitter (each with its own signing state): the same messages and the same reasons."""
    rng = random.Random(7 + signed)
    key = os.urandom(32)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    if signed:
        Signing(key).sign_outgoing(mav)
    checks = {kind: FrameSplitter(False, Signing(key) if signed else None, lean=kind == "lean")
              for kind in ("lean", "pymavlink")}
    forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    Signing(os.urandom(32)).sign_outgoing(forger)
    good, seen = [], Counter()
    for k in range(400):
        state = _state(rng)
        frame = lean.odometry(k, *state).pack(mav) if k % 2 else lean.actuator_controls(
            k, _wrench(rng, [10.0] * 6), [10.0] * 6).pack(mav)
        good.append(frame)
        choice = rng.random()
        if choice < 0.5:
            datagram = frame
        elif choice < 0.7:
            datagram = _damaged(frame, rng)
        elif choice < 0.8:
            datagram = rng.choice(good)  # a replay (signed) or a duplicate (unsigned)
        elif choice < 0.9:
            datagram = lean.odometry(k, *state).pack(forger)  # signed with another key
        else:
            datagram = frame + _damaged(rng.choice(good), rng)  # two in one datagram
        results = {}
        for kind, splitter in checks.items():
            messages, reasons = splitter.feed(datagram)
            results[kind] = ([(m.get_type(), m.to_dict(), bytes(m.get_msgbuf()), m.signed) for m in messages],
                             reasons)
        assert _nan_safe(results["lean"]) == _nan_safe(results["pymavlink"])
        seen.update(results["lean"][1] or ["passed"])
    assert {"passed", "truncated"} | ({"replayed", "bad_signature"} if signed else {"bad_crc"}) <= set(seen), seen
    assert checks["lean"].signing is None or checks["lean"].signing.streams == checks["pymavlink"].signing.streams


def _nan_safe(value):
    """NaN != NaN; the covariances carry one: compare their text."""
    return repr(value)


def test_the_log_decodes_a_frame_sent_without_its_message_to_the_same_copy(tmp_path):
    """What the lean link hands the log (a frame, no message) and what pymavlink's path hands it
    (the frame and its message): the same topics, the same JSON, the same raw bytes."""
    rng = random.Random(3)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    Signing(os.urandom(32)).sign_outgoing(mav)
    frames = []
    for k in range(50):
        frames.append(lean.odometry(k * 10_000, *_state(rng)).pack(mav))
        frames.append(lean.actuator_controls(k * 10_000, _wrench(rng, [50.0] * 6), [50.0] * 6).pack(mav))
    for name, with_message in (("lean", False), ("pymavlink", True)):
        with RunLog(tmp_path / f"{name}.mcap", "bridge", background=False) as log:
            for k, frame in enumerate(frames):
                message = mavlink.MAVLink(None).decode(bytearray(frame)) if with_message else None
                log.mavlink("out" if k % 2 == 0 else "in", message, k * 5_000_000, frame)
    runs = {name: read_run(tmp_path / f"{name}.mcap") for name in ("lean", "pymavlink")}
    topics = {name: {t: [(r.log_time, r.message) for r in records] for t, records in run.topics.items()
                     if t.startswith("/mavlink/")} for name, run in runs.items()}
    assert topics["lean"] == topics["pymavlink"]
    assert len(topics["lean"]["/mavlink/out/ODOMETRY"]) == 50
    assert len(topics["lean"]["/mavlink/in/HIL_ACTUATOR_CONTROLS"]) == 50
    assert [m for _, m in topics["lean"]["/mavlink/raw"]] == frames


def test_the_logs_copy_of_a_lockstep_frame_is_message_fields_of_pymavlinks_decode(tmp_path):
    """The writer reads the lockstep pair's JSON copy straight from the frame (`lean.unpacked`,
    `mavlink_schema.fields_of`): for good frames, with or without their message, it is
    `message_fields` of what pymavlink decodes, NaN covariances and trimmed zeros included; a frame
    pymavlink refuses (damaged) gets the raw copy only; other messages keep pymavlink's path."""
    rng = random.Random(11)
    frames = [frame for seed in range(60) for frame in _frames(seed)]
    frames += [_damaged(frame, rng) for frame in frames[:80]]
    frames.append(_sent(_twins(5)[0], wire.heartbeat(vehicle=True, active=True)))
    expected = {"in": [], "out": []}
    with RunLog(tmp_path / "copy.mcap", "bridge", background=False) as log:
        for k, frame in enumerate(frames):
            theirs, _ = _pymavlink_decode(frame)
            log.mavlink("out", None, k, frame)
            if theirs is not None and type(theirs).msgname:  # BAD_DATA and unknown ids: raw only
                log.mavlink("in", theirs, k, frame)
                for direction in ("out", "in"):
                    expected[direction].append((f"/mavlink/{direction}/{theirs.get_type()}", k,
                                                orjson.loads(encode_json(message_fields(theirs)))))
    run = read_run(tmp_path / "copy.mcap")
    for direction in ("out", "in"):
        logged = sorted((topic, r.log_time, r.message) for topic, records in run.topics.items()
                        if topic.startswith(f"/mavlink/{direction}/") for r in records)
        assert logged == sorted(expected[direction], key=lambda e: (e[0], e[1]))
    assert len(expected["out"]) > 120 and len(run.topics["/mavlink/raw"]) == 2 * len(frames) - (
        len(frames) - len(expected["out"]))  # every frame raw "out", the decodable ones raw "in" too
    assert "/mavlink/out/HEARTBEAT" in run.topics


def test_timestamps_stay_near_the_wall_clock_on_the_lean_path():
    """A lean frame is signed with the link's timestamp, kept near the wall clock as `send` keeps it."""
    from uuv.mavlink.link import Link
    link = Link("udpout:127.0.0.1:9", system=1, component=1, signing=Signing(os.urandom(32)))
    try:
        before = wall_timestamp()
        frame = link.send(lean.odometry(0, [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 6))
        assert int.from_bytes(frame[-12:-6], "little") >= before
        assert link.sent["ODOMETRY"] == 1 and link.mav.seq == 1
    finally:
        link.close()


def test_the_fast_answers_odometry_frame_is_pymavlinks_signed_or_not():
    """The bridge's fast answer packs the state into one preallocated frame (`StateFrame`): the frames
    and the sender's bookkeeping (sequence, signing timestamp, byte count) are `Link.send`'s of
    pymavlink's message, signed (timestamps ahead of and behind the wall clock) or not."""
    from bridge.fast_answer import StateFrame

    for seed in range(60):
        rng = random.Random(2000 + seed)
        signed = seed % 3 != 0
        ours, theirs = _twins(seed)
        signing = Signing(ours.signing.secret_key) if signed else None
        if signed and seed % 2:  # behind the wall clock: both are moved up to it before signing
            ours.signing.timestamp = theirs.signing.timestamp = wall_timestamp() - 10 ** rng.randrange(1, 8)
        frames = StateFrame(ours, signing)
        for _ in range(4):  # in a row, into the same buffer: sequence numbers and timestamps advance alike
            t, (pos, quat, nu) = rng.randrange(2**40), _state(rng)
            before, was = wall_timestamp(), ours.signing.timestamp
            frame = bytes(frames.pack(t, [*pos, *quat, *nu]))
            if signed:  # signed at max(its timestamp, the wall clock then); pymavlink's twin is given the same
                assert ours.signing.timestamp - 1 >= max(was, before)
                theirs.signing.timestamp = ours.signing.timestamp - 1
            assert frame == _sent(theirs, wire.odometry(t, pos, quat, nu))
            assert (ours.seq, ours.signing.timestamp, ours.total_packets_sent, ours.total_bytes_sent) == (
                theirs.seq, theirs.signing.timestamp, theirs.total_packets_sent, theirs.total_bytes_sent)
            assert Signing(ours.signing.secret_key).check(frame) is None if signed else frame[2] == 0
