"""The lockstep pair, ODOMETRY and HIL_ACTUATOR_CONTROLS, packed and parsed with precompiled layouts.

Why: pymavlink's object path costs ~10 us to build and pack a signed ODOMETRY and ~18 us to parse
one (measured here), twice a step in each process; a precompiled `struct`
payload, header and CRC cost a fraction of that. The frames are pymavlink's, byte for byte: the
same field order (pymavlink's own layout table), MAVLink 2's trimmed trailing zeros, CRC-16/MCRF4XX
with the message's CRC extra, and the signature block (link id, 48-bit timestamp, the first 6 bytes
of SHA-256(key + frame up to the timestamp)), and they advance the sender's `MAVLink` object (its
sequence number and signing timestamp) exactly as `MAVLink.send` does, so lean and pymavlink frames
mix on one link. Parsing refuses what `MAVLink.decode` refuses, with its error text (which
`link._reason` maps to the counters), and returns the message object `decode` would have made.
The controller's reference report (POSITION_TARGET_LOCAL_NED and ATTITUDE_TARGET, 10 Hz) is parsed
the same way (it is packed by pymavlink). Every other message, and MAVLink 1 frames, stay on
pymavlink's path.
"""

import hashlib
import struct
from dataclasses import dataclass

import numpy as np
from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import wire

MAGIC_V2 = 0xFD
HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sysid, compid, msgid (24 bits)
SIGNATURE_LEN = 13
LEAN = (mavlink.MAVLink_odometry_message, mavlink.MAVLink_hil_actuator_controls_message,
        # parsed here too: the controller's 10-Hz reference report (`wire.reference_report`), which cost
        # the bridge pymavlink's decode ahead of the command it came with (48-55 -> 19-32 us each, loaded)
        mavlink.MAVLink_position_target_local_ned_message, mavlink.MAVLink_attitude_target_message)
_ODOMETRY_HEAD = struct.Struct("<Q13f")  # time_usec, x y z, q[4], vx vy vz, p q r
_ODOMETRY_TAIL = struct.pack("<21f21fBBBBb", *wire.NAN_COVARIANCE, *wire.NAN_COVARIANCE, mavlink.MAV_FRAME_LOCAL_NED,
                             mavlink.MAV_FRAME_BODY_FRD, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
_CONTROLS = struct.Struct("<QQ6f")  # time_usec, flags, controls[0:6]: the wrench (sim profile)
_CONTROLS_REST = bytes(10 * 4)  # controls[6:16] = 0
_THRUSTER_CONTROLS = struct.Struct("<QQ8f")  # time_usec, flags, controls[0:8]: the thruster commands
_THRUSTER_CONTROLS_REST = bytes(8 * 4)  # controls[8:16] = 0


def pack(mav: mavlink.MAVLink, cls, payload: bytes) -> bytes:
    """The frame `mav.send` would write for a message of `cls` whose full payload is `payload`;
    `mav`'s sequence number and signing timestamp advance as they do there."""
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:  # MAVLink 2 drops trailing zeros, keeping one byte
        n -= 1
    signing = mav.signing
    signed = signing.sign_outgoing
    msgid = cls.id
    frame = HEADER.pack(MAGIC_V2, n, mavlink.MAVLINK_IFLAG_SIGNED if signed else 0, 0, mav.seq, mav.srcSystem,
                        mav.srcComponent, msgid & 0xFFFF, msgid >> 16) + payload[:n]
    crc = mcrf4xx(bytes((cls.crc_extra,)), mcrf4xx(frame[1:], 0xFFFF))
    frame += crc.to_bytes(2, "little")
    if signed:
        frame += signature(signing, frame)
    advance(mav, len(frame))
    return frame


def signature(signing, head) -> bytes:
    """The 13-byte signature block of a frame whose bytes up to its CRC are `head`, under pymavlink's
    `signing` state (link id, timestamp, key) as `MAVLink.send` signs (`advance` then moves it on)."""
    block = bytes((signing.link_id,)) + signing.timestamp.to_bytes(8, "little")[:6]
    return block + hashlib.sha256(signing.secret_key + head + block).digest()[:6]


def advance(mav: mavlink.MAVLink, length: int) -> None:
    """`mav` after it sent a frame of `length` bytes (`pack`'s, or one the controller's fast path
    framed): the sequence number, the signing timestamp and the totals move as in `MAVLink.send`."""
    if mav.signing.sign_outgoing:
        mav.signing.timestamp += 1
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += length


@dataclass(frozen=True, slots=True)
class Outgoing:
    """A lockstep message whose payload is packed; `Link.send` frames it (sequence number and
    signature are the link's at that moment, so a re-send is a new frame, as with pymavlink)."""

    cls: type
    payload: bytes

    def get_type(self) -> str:
        return self.cls.msgname

    def pack(self, mav: mavlink.MAVLink) -> bytes:
        return pack(mav, self.cls, self.payload)


def odometry(time_usec: int, pos, quat, nu) -> Outgoing:
    """`wire.odometry(...)`, packed."""
    values = [*pos, *quat, *nu] if isinstance(pos, list) else [*pos.tolist(), *quat.tolist(), *nu.tolist()]
    return Outgoing(mavlink.MAVLink_odometry_message, _ODOMETRY_HEAD.pack(time_usec, *values) + _ODOMETRY_TAIL)


def actuator_controls(time_usec: int, wrench, full_scale, mode: int = mavlink.MAV_MODE_FLAG_SAFETY_ARMED) -> Outgoing:
    """`wire.actuator_controls(...)`, packed (the same IEEE divisions, element by element)."""
    controls = (np.asarray(wrench, dtype=float) / np.asarray(full_scale, dtype=float)).tolist()
    return Outgoing(mavlink.MAVLink_hil_actuator_controls_message,
                    _CONTROLS.pack(time_usec, mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP, *controls)
                    + _CONTROLS_REST + bytes((mode,)))


def thruster_actuator_controls(time_usec: int, commands, mode: int = mavlink.MAV_MODE_FLAG_SAFETY_ARMED) -> Outgoing:
    """`wire.thruster_actuator_controls(...)`, packed (thruster mode: the eight commands in controls[0:8])."""
    return Outgoing(mavlink.MAVLink_hil_actuator_controls_message,
                    _THRUSTER_CONTROLS.pack(time_usec, mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP,
                                            *np.asarray(commands, dtype=float).tolist())
                    + _THRUSTER_CONTROLS_REST + bytes((mode,)))


def _arguments_of(cls):
    """The constructor's arguments from the unpacked payload, in constructor order (arrays longer than
    one as lists, as `decode` makes them): one expression compiled per class, as pymavlink's own
    generated code reads its fields; a loop over the layout cost 1.8-2.4x as much (ODOMETRY: 3.1-3.2
    against 1.3-1.75 us, side by side)."""
    starts, at = {}, 0
    for name, length in zip(cls.ordered_fieldnames, cls.lengths):
        starts[name], at = (at, length), at + length
    parts = [f"list(v[{a}:{a + n}])" if n > 1 else f"v[{a}]" for a, n in (starts[name] for name in cls.fieldnames)]
    return eval(f"lambda v: [{', '.join(parts)}]")  # built from integers of pymavlink's tables only


_LAYOUTS = {cls.id: (cls, cls.unpacker, cls.unpacker.size, bytes((cls.crc_extra,)), _arguments_of(cls)) for cls in LEAN}


def _parsed(frame: bytes):
    """(layout, unpacked payload, CRC, signature length) of a whole MAVLink 2 frame of a class in
    LEAN, with `MAVLink.decode`'s checks (MAVError where it raises one), or None for any other frame."""
    if frame[0] != MAGIC_V2 or len(frame) < 12:
        return None
    msgid = frame[7] | frame[8] << 8 | frame[9] << 16
    layout = _LAYOUTS.get(msgid)
    if layout is None:
        return None
    cls, unpacker, size, extra, _ = layout
    mlen, flags = frame[1], frame[2]
    signature = SIGNATURE_LEN if flags & mavlink.MAVLINK_IFLAG_SIGNED else 0
    if mlen != len(frame) - (12 + signature):
        raise mavlink.MAVError(f"invalid MAVLink message length. Got {len(frame) - (12 + signature)} expected "
                               f"{mlen}, msgId={msgid} headerlen=10")
    end = 10 + mlen
    crc = frame[end] | frame[end + 1] << 8
    expected = mcrf4xx(extra, mcrf4xx(bytes(frame[1:end]), 0xFFFF))
    if crc != expected:
        raise mavlink.MAVError(f"invalid MAVLink CRC in msgID {msgid} 0x{crc:04x} should be 0x{expected:04x}")
    payload = bytes(frame[10:end])
    if mlen < size:
        payload += bytes(size - mlen)
    return layout, unpacker.unpack(payload[:size]), crc, signature


def unpacked(frame: bytes):
    """(class, field values in constructor order) of the message `decode` would return, without
    building it -- what the log's JSON copy needs (`mavlink_schema.fields_of`); MAVError where
    `decode` raises one, None for any other frame."""
    parsed = _parsed(frame)
    if parsed is None:
        return None
    (cls, _, _, _, arguments), values = parsed[:2]
    return cls, arguments(values)


def decode(frame: bytes):
    """The message `MAVLink(None).decode(bytearray(frame))` returns for a whole MAVLink 2 frame of
    a class in LEAN (MAVError where it raises one), or None for any other frame."""
    parsed = _parsed(frame)
    if parsed is None:
        return None
    (cls, _, _, _, arguments), values, crc, signature = parsed
    message = cls(*arguments(values))
    message._signed = False  # as a decoder without the key says; the link's `signed` tells
    message._msgbuf = msgbuf = bytearray(frame)
    message._payload = msgbuf[6:-(2 + signature)]
    message._crc = crc
    message._header = mavlink.MAVLink_header(cls.id, frame[2], frame[3], frame[1], frame[4], frame[5], frame[6])
    return message
