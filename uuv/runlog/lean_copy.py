"""The lockstep pair's decoded JSON copies (`/mavlink/<in|out>/ODOMETRY`, `.../HIL_ACTUATOR_CONTROLS`)
made straight from the frame's fixed layout, byte for byte what the general path writes.

Why: the general path unpacks the frame into the constructor's field list (`lean.unpacked`), makes a
dict of it (`mavlink_schema.fields_of`) and encodes the dict, ~10 us for an ODOMETRY; each lockstep
process writes two such copies a step. Here the frame's checks are `lean`'s (length, CRC), the
numbers that vary (the time, the state or the controls) are one `struct` unpack and one `orjson`
call, and they are put between prebuilt keys; ODOMETRY's rest (frame ids, the two NaN covariances,
the estimator's fields: constant in lockstep) is kept encoded, once per distinct byte string.

Why it is the same bytes: orjson writes a dict as `{"key":value,...}` with each value encoded as on
its own, which is what the templates put together. That is checked, not assumed: the first frame
of each template (of each ODOMETRY tail) is also encoded the general way, and on any difference the
template is dropped for good and every copy takes the general path (`tests/test_lean_log.py`
compares both on recorded runs).
"""

import struct

import orjson
from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .mavlink_schema import fields_of

ODOMETRY, CONTROLS = mavlink.MAVLink_odometry_message, mavlink.MAVLink_hil_actuator_controls_message
_HEADER = b'{"header":{"seq":%d,"sysid":%d,"compid":%d},"time_usec":%d'
_ODOMETRY_HEAD = struct.Struct("<Q13f")  # time_usec, x y z, q[4], vx vy vz, rollspeed pitchspeed yawspeed
_ODOMETRY_STATE = (b',"x":%b,"y":%b,"z":%b,"q":[%b,%b,%b,%b],"vx":%b,"vy":%b,"vz":%b,"rollspeed":%b,'
                   b'"pitchspeed":%b,"yawspeed":%b')
_ODOMETRY_TAIL = struct.Struct("<21f21fBBBBb")  # covariances; frame_id, child_frame_id, reset_counter, estimator, quality
_CONTROLS = struct.Struct("<QQ16fB")  # time_usec, flags, controls[16], mode
_CONTROLS_BODY = b',"controls":%b,"mode":%d,"flags":%d}'
_TAILS_KEPT = 16  # distinct ODOMETRY tails kept encoded (lockstep has one)


def _encoded(cls, frame: bytes, values) -> bytes:
    """The general path's copy (`fields_of`, then orjson as `writer.encode_json`: no arrays here)."""
    return orjson.dumps(fields_of(cls, frame, values))


class LeanCopies:
    """`copy(frame)`: (class, JSON bytes) of a whole, valid MAVLink 2 ODOMETRY or HIL_ACTUATOR_CONTROLS
    frame, else None (any other frame, a bad length or CRC, a template found wrong: the general path's)."""

    def __init__(self):
        self._tails: dict[bytes, tuple[bytes, bytes]] = {}
        self._checked = {CONTROLS: False}  # the controls' template compared with the general path once
        self.on = True

    def copy(self, frame: bytes):
        if not self.on or len(frame) < 12 or frame[0] != 0xFD or frame[9]:
            return None
        msgid = frame[7] | frame[8] << 8
        if msgid == ODOMETRY.id:
            return self._odometry(frame)
        if msgid == CONTROLS.id:
            return self._controls(frame)
        return None

    @staticmethod
    def _payload(message_class, frame: bytes) -> bytes | None:
        """The frame's full payload (MAVLink 2's trimmed zeros restored) if its length and CRC are right."""
        length, size = frame[1], message_class.unpacker.size
        if length != len(frame) - (25 if frame[2] & mavlink.MAVLINK_IFLAG_SIGNED else 12) or length > size:
            return None
        end = 10 + length
        if frame[end] | frame[end + 1] << 8 != mcrf4xx(bytes((message_class.crc_extra,)), mcrf4xx(bytes(frame[1:end]), 0xFFFF)):
            return None
        payload = bytes(frame[10:end])
        return payload + bytes(size - length) if length < size else payload

    def _odometry(self, frame: bytes):
        payload = self._payload(ODOMETRY, frame)
        if payload is None:
            return None
        time_usec, *state = _ODOMETRY_HEAD.unpack_from(payload)
        tail = payload[_ODOMETRY_HEAD.size:]
        numbers = orjson.dumps(state)[1:-1].split(b",")
        kept = self._tails.get(tail)
        head = _HEADER % (frame[4], frame[5], frame[6], time_usec)
        if kept is not None:
            return ODOMETRY, b"".join((head, kept[0], _ODOMETRY_STATE % tuple(numbers), kept[1]))
        # a new tail: its parts encoded, the whole checked against the general path's copy
        *pose, frame_id, child, reset, estimator, quality = _ODOMETRY_TAIL.unpack(tail)
        kept = (b',"frame_id":%d,"child_frame_id":%d' % (frame_id, child),
                b',"pose_covariance":%b,"velocity_covariance":%b,"reset_counter":%d,"estimator_type":%d,"quality":%d}'
                % (orjson.dumps(pose[:21]), orjson.dumps(pose[21:]), reset, estimator, quality))
        data = b"".join((head, kept[0], _ODOMETRY_STATE % tuple(numbers), kept[1]))
        general = _encoded(ODOMETRY, frame, [time_usec, frame_id, child, *state[:3], state[3:7], *state[7:],
                                             pose[:21], pose[21:], reset, estimator, quality])
        if data != general:
            self.on = False
            return ODOMETRY, general
        if len(self._tails) >= _TAILS_KEPT:
            self._tails.clear()
        self._tails[tail] = kept
        return ODOMETRY, data

    def _controls(self, frame: bytes):
        payload = self._payload(CONTROLS, frame)
        if payload is None:
            return None
        time_usec, flags, *controls, mode = _CONTROLS.unpack(payload)
        data = b"".join((_HEADER % (frame[4], frame[5], frame[6], time_usec),
                         _CONTROLS_BODY % (orjson.dumps(controls), mode, flags)))
        if not self._checked[CONTROLS]:
            general = _encoded(CONTROLS, frame, [time_usec, controls, mode, flags])
            if data != general:
                self.on = False
                return CONTROLS, general
            self._checked[CONTROLS] = True
        return CONTROLS, data
