"""MAVLink 2 signing inside the compiled answers (uuv/mavlink/jit.py: `signature`, `verified`;
uuv/mavlink/sha256.py: `signature`, libcrypto's or numba's; `Signing.prepare_compiled`,
`Signing.accept_compiled`): SHA-256 against hashlib, the check against `Signing.verdict` case by case,
and the signing state after a compiled answer against the general path's."""

import hashlib

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.mavlink import jit
from uuv.mavlink import signing as signing_module
from uuv.mavlink.signing import LEASE, ReplayWindow, Signing

numba = pytest.importorskip("numba")

signature = numba.njit(jit.signature)
verified = numba.njit(jit.verified)
KEY = bytes(range(100, 132))
NOW = 400_000_000_000  # the signing clock (10 us units), frozen: frames comparable byte for byte


@pytest.fixture(autouse=True)
def _frozen_signing_clock(monkeypatch):
    monkeypatch.setattr(signing_module, "wall_timestamp", lambda: NOW)


def _u8(data: bytes) -> np.ndarray:
    return np.frombuffer(data, dtype=np.uint8)


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_the_signature_is_sha256s_first_six_bytes(compiled):
    """Every length across SHA-256's block boundaries (55/56 bytes: the length field's own block), keys of
    32 bytes and of others, written at an offset into a buffer that holds more."""
    rng, function = np.random.default_rng(3), signature if compiled else jit.signature
    lengths = range(300) if compiled else (0, 1, 23, 24, 55, 56, 64, 119, 120, 250)
    for n in lengths:
        key, data = rng.integers(0, 256, 32 if n % 3 else 7, dtype=np.uint8), rng.integers(0, 256, n + 9, dtype=np.uint8)
        out = np.zeros(12, dtype=np.uint8)
        function(key, data, n, out, 3)
        assert out[3:9].tobytes() == hashlib.sha256(key.tobytes() + data[:n].tobytes()).digest()[:6], n
        assert not out[:3].any() and not out[9:].any(), n


@pytest.mark.slow
@pytest.mark.parametrize("by", ["libcrypto", "numba"])
def test_the_answers_signature_by_libcrypto_or_numba_is_sha256s_first_six_bytes(by):
    """`sha256.signature`, which both compiled answers call: libcrypto's SHA256_* by address where this
    Linux has them (hashlib's own OpenSSL), `jit.signature`'s numba code where their slots are 0; the
    same lengths and keys as above, the signature written at an offset, nothing around it touched."""
    import sys

    from uuv.mavlink import sha256
    calls = sha256.calls() if by == "libcrypto" else np.zeros(3, dtype=np.int64)
    if by == "libcrypto" and sys.platform == "linux":
        assert calls.all(), "hashlib's libcrypto has SHA256_Init, _Update and _Final"
    function = numba.njit(sha256.signature)
    io = np.full(2 + jit.SIGN_SLOTS, -7, dtype=np.int64)
    io[2 + jit.SIGN_SHA256:] = calls
    rng = np.random.default_rng(5)
    for n in range(300):
        key, data = rng.integers(0, 256, 32 if n % 3 else 7, dtype=np.uint8), rng.integers(0, 256, n + 9, dtype=np.uint8)
        out = np.zeros(12, dtype=np.uint8)
        function(io, 2, key, data, n, out, 3)
        assert out[3:9].tobytes() == hashlib.sha256(key.tobytes() + data[:n].tobytes()).digest()[:6], (by, n)
        assert not out[:3].any() and not out[9:].any(), (by, n)
    assert (io[:2 + jit.SIGN_SHA256] == -7).all()  # the other slots are the caller's


def _sender(system=1, component=1, link_id=0, timestamp=NOW) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = KEY, True, link_id
    mav.signing.timestamp = timestamp
    return mav


def _frame(mav) -> bytes:
    return bytes(mavlink.MAVLink_hil_actuator_controls_message(10_000, [0.5] * 16, 1, 1).pack(mav))


@pytest.mark.slow
def test_a_pymavlink_frames_signature_is_the_compiled_one():
    frame = _frame(_sender())
    out = np.zeros(6, dtype=np.uint8)
    signature(_u8(KEY), _u8(frame), len(frame) - 6, out, 0)
    assert out.tobytes() == frame[-6:]


def _checked(signing: Signing, frame: bytes, answer_timestamp: int) -> tuple[bool, int]:
    """`jit.verified` of `frame` as a compiled answer calls it (`prepare_compiled`'s slots)."""
    io = np.zeros(3 + jit.SIGN_SLOTS, dtype=np.int64)
    mav = _sender(timestamp=answer_timestamp)
    signing.prepare_compiled(frame, mav, io, 3)
    digest = np.zeros(6, dtype=np.uint8)
    signature(_u8(KEY), _u8(frame), len(frame) - 6, digest, 0)
    return verified(_u8(frame), len(frame), digest, io, 3), int(io[3 + jit.SIGN_IN])


def test_the_check_passes_what_verdict_passes_of_a_known_stream_within_the_kept_window(tmp_path):
    """Case by case against `Signing.verdict`: the compiled check passes a frame only where verdict does,
    its stream was seen before and the kept window covers its timestamp and the answer's; everything else
    is left to the general path (which refuses it, or takes a new stream, or writes the window first)."""
    window = ReplayWindow(KEY, tmp_path)
    window.save(NOW + 1000)  # the kept window reaches NOW + 1000
    signing = Signing(KEY, window=window)
    stream = (0, 1, 1)
    signing.streams[stream] = NOW + 10
    frame = lambda timestamp, **source: _frame(_sender(timestamp=timestamp, **source))
    good = frame(NOW + 11)
    cases = {  # name: (frame, the answer's timestamp, what the compiled check says)
        "the next frame": (good, NOW + 5, True),
        "far ahead, within the window": (frame(NOW + 1000), NOW + 5, True),
        "a bad signature": (good[:-1] + bytes((good[-1] ^ 1,)), NOW + 5, False),
        "a damaged frame": (good[:20] + bytes((good[20] ^ 1,)) + good[21:], NOW + 5, False),
        "a replay of the last": (frame(NOW + 10), NOW + 5, False),
        "older": (frame(NOW + 2), NOW + 5, False),
        "a new stream (another link id)": (frame(NOW + 11, link_id=3), NOW + 5, False),
        "a new stream (another system)": (frame(NOW + 11, system=9), NOW + 5, False),
        "beyond the kept window": (frame(NOW + 1001), NOW + 5, False),
        "the answer beyond the kept window": (good, NOW + 1001, False),
        "another key": (good[:-6] + hashlib.sha256(bytes(32) + good[:-6]).digest()[:6], NOW + 5, False),
    }
    for name, (data, answer_timestamp, expected) in cases.items():
        passed, timestamp = _checked(signing, data, answer_timestamp)
        assert passed is expected, name
        verdict = signing.verdict(data)
        if passed:  # verdict passes it too, at the same timestamp
            assert verdict == (stream, timestamp), name
        elif name.startswith(("a new stream", "beyond", "the answer", "far")):
            assert type(verdict) is tuple, name  # verdict takes it: the general path answers it
        else:
            assert type(verdict) is str, name  # verdict refuses it: the general path counts the refusal
    floor = Signing(KEY, window=ReplayWindow(KEY, tmp_path))  # a process started after the window's write
    floor.streams[stream] = 0
    assert floor.floor == NOW + 1000 and _checked(floor, frame(NOW + 999), NOW + 5)[0] is False
    unkept = Signing(KEY)  # no window: nothing to write, no bound
    unkept.streams[stream] = NOW
    assert _checked(unkept, frame(NOW + 10**9), NOW + 10**9) == (True, NOW + 10**9)


def test_after_a_compiled_answer_the_signing_state_is_the_general_paths(tmp_path):
    """`accept_compiled` leaves the streams, the outgoing timestamp and the kept window's renewal (asked
    of its writer's thread) as the general path's `verdict`, `cover`, `keep_near_wall_clock`,
    `cover_outgoing` and `accept` do."""
    states = []
    for kind in ("compiled", "general"):
        window = ReplayWindow(KEY, tmp_path / kind)
        window.save(NOW + LEASE // 4)  # within half a lease of the frames: both renew it ahead
        signing, mav = Signing(KEY, window=window), _sender(system=2, timestamp=NOW - 50)
        signing.streams[(0, 1, 1)] = NOW - 1
        data = _frame(_sender(timestamp=NOW + 3))
        if kind == "compiled":
            io = np.zeros(jit.SIGN_SLOTS, dtype=np.int64)
            stream = signing.prepare_compiled(data, mav, io, 0)
            digest = np.zeros(6, dtype=np.uint8)
            signature(_u8(KEY), _u8(data), len(data) - 6, digest, 0)
            assert verified(_u8(data), len(data), digest, io, 0)
            signing.accept_compiled(stream, mav, io, 0)
        else:
            verdict = signing.verdict(data)
            signing.cover(verdict[1])
            signing.keep_near_wall_clock(mav)
            signing.cover_outgoing(mav)
            signing.accept(*verdict)
        states.append((signing.streams, mav.signing.timestamp, window._asked))
    assert states[0] == states[1]
    assert states[0][:2] == ({(0, 1, 1): NOW + 3}, NOW) and states[0][2] == NOW + 3 + LEASE
