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

from .json_template import frame_template
from .mavlink_schema import fields_of

ODOMETRY, CONTROLS = mavlink.MAVLink_odometry_message, mavlink.MAVLink_hil_actuator_controls_message
_ODOMETRY_HEAD = struct.Struct("<Q13f")  # time_usec, x y z, q[4], vx vy vz, rollspeed pitchspeed yawspeed
_ODOMETRY_TAIL = struct.Struct("<21f21fBBBBb")  # covariances; frame_id, child_frame_id, reset_counter, estimator, quality
_ODOMETRY_IDS = slice(_ODOMETRY_HEAD.size + 168, _ODOMETRY_HEAD.size + 170)  # frame_id, child_frame_id
_CONTROLS = struct.Struct("<QQ16fB")  # time_usec, flags, controls[16], mode
_TAILS_KEPT = 16  # distinct ODOMETRY tails kept encoded (lockstep has one)
# the controller's 10-Hz reference report (`controller.process.reference_report`): its copies compiled too
REPORT = (mavlink.MAVLink_position_target_local_ned_message, mavlink.MAVLink_attitude_target_message)
_LAYOUTS = {cls.id: (cls, cls.unpacker.size, bytes((cls.crc_extra,))) for cls in (ODOMETRY, CONTROLS)}  # by msgid
_COMPILED_LAYOUTS = {**_LAYOUTS, **{cls.id: (cls, cls.unpacker.size, bytes((cls.crc_extra,))) for cls in REPORT}}


def _encoded(cls, frame: bytes, values) -> bytes:
    """The general path's copy (`fields_of`, then orjson as `writer.encode_json`: no arrays here)."""
    return orjson.dumps(fields_of(cls, frame, values))


class LeanCopies:
    """`copy(frame)`: (class, JSON bytes) of a whole, valid MAVLink 2 ODOMETRY or HIL_ACTUATOR_CONTROLS
    frame, else None (any other frame, a bad length or CRC, a template found wrong: the general path's).
    `compiled`: each copy rendered in one compiled call (`compiled_log`, a `json_template.frame_template`
    of the class), the first of each class compared with the copy made here, which is compared with the
    general path's: a renderer found different is dropped, and the copies are made here again. Compiled,
    the reference report's two messages (`REPORT`) are rendered too, their first copies compared with
    the general path's encoding (in place of ~20 us each in Python, every tenth step in each process)."""

    def __init__(self, compiled: bool = False):
        self._tails: dict[bytes, bytes] = {}  # an ODOMETRY tail (the payload from the covariances on) encoded
        self._checked = False  # the controls' copy compared with the general path's once
        self.on = True
        self._renderers, self._layouts = None, _LAYOUTS
        if compiled:
            from .compiled_log import Renderer
            self._renderers = {cls: Renderer(frame_template(cls)) for cls in (ODOMETRY, CONTROLS, *REPORT)}
            self._layouts = _COMPILED_LAYOUTS

    def _class(self, frame: bytes):
        """The class of a whole, valid lockstep frame (its length and CRC as `lean.unpacked` checks them), else None."""
        if not self.on or len(frame) < 12 or frame[0] != 0xFD or frame[9]:
            return None
        layout = self._layouts.get(frame[7] | frame[8] << 8)
        if layout is None:
            return None
        cls, size, extra = layout
        length = frame[1]
        if length != len(frame) - (25 if frame[2] & mavlink.MAVLINK_IFLAG_SIGNED else 12) or length > size:
            return None
        end = 10 + length
        if frame[end] | frame[end + 1] << 8 != mcrf4xx(extra, mcrf4xx(frame[1:end], 0xFFFF)):
            return None
        return cls

    def renderer(self, frame: bytes):
        """(class, its compiled renderer) for a frame whose header names a lockstep message once that
        renderer is checked, else None: the log's compiled record writing then checks the frame and
        renders its copy itself (`compiled_log.frame_records`)."""
        if self._renderers is None or len(frame) < 10 or (layout := self._layouts.get(frame[7] | frame[8] << 8)) is None:
            return None
        renderer = self._renderers[layout[0]]
        return (layout[0], renderer) if renderer.checked else None

    def copy(self, frame: bytes):
        cls = self._class(frame)
        if cls is None:
            return None
        if self._renderers is not None:
            renderer = self._renderers[cls]
            if renderer.checked:
                return cls, renderer(frame=frame)
        if cls in REPORT:  # compiled only: its first copy, the general path's
            from uuv.mavlink import lean
            copy = cls, _encoded(cls, frame, lean.unpacked(frame)[1])
        else:
            size, length = cls.unpacker.size, frame[1]
            payload = frame[10:10 + length] if length == size else frame[10:10 + length] + bytes(size - length)
            header = {"seq": frame[4], "sysid": frame[5], "compid": frame[6]}
            copy = (self._odometry if cls is ODOMETRY else self._controls)(frame, payload, header)
        if self._renderers is not None:  # the class's first frame: the renderer's copy compared
            renderer.checked = self.on and renderer(frame=frame) == copy[1]
            if not renderer.checked:
                self._renderers = None
        return copy

    def _odometry(self, frame: bytes, payload: bytes, header: dict):
        """ODOMETRY: the varying fields encoded by orjson, the rest (from the covariances on) as kept."""
        time_usec, *s = _ODOMETRY_HEAD.unpack_from(payload)
        frame_id, child = payload[_ODOMETRY_IDS]
        head = orjson.dumps({"header": header, "time_usec": time_usec, "frame_id": frame_id, "child_frame_id": child,
                             "x": s[0], "y": s[1], "z": s[2], "q": s[3:7], "vx": s[7], "vy": s[8], "vz": s[9],
                             "rollspeed": s[10], "pitchspeed": s[11], "yawspeed": s[12]})[:-1]
        tail = payload[_ODOMETRY_HEAD.size:]
        kept = self._tails.get(tail)
        if kept is not None:
            return ODOMETRY, head + kept
        # a new tail: encoded once, the whole checked against the general path's copy
        *covariances, _, _, reset, estimator, quality = _ODOMETRY_TAIL.unpack(tail)
        kept = b',"pose_covariance":%b,"velocity_covariance":%b,"reset_counter":%d,"estimator_type":%d,"quality":%d}' % (
            orjson.dumps(covariances[:21]), orjson.dumps(covariances[21:]), reset, estimator, quality)
        general = _encoded(ODOMETRY, frame, [time_usec, frame_id, child, *s[:3], s[3:7], *s[7:], covariances[:21],
                                             covariances[21:], reset, estimator, quality])
        if head + kept != general:
            self.on = False
            return ODOMETRY, general
        if len(self._tails) >= _TAILS_KEPT:
            self._tails.clear()
        self._tails[tail] = kept
        return ODOMETRY, general

    def _controls(self, frame: bytes, payload: bytes, header: dict):
        """HIL_ACTUATOR_CONTROLS: its four fields in the message's order (not the payload's)."""
        time_usec, flags, *controls, mode = _CONTROLS.unpack(payload)
        data = orjson.dumps({"header": header, "time_usec": time_usec, "controls": controls, "mode": mode, "flags": flags})
        if not self._checked:
            if data != _encoded(CONTROLS, frame, [time_usec, controls, mode, flags]):
                self.on = False
            self._checked = True
        return CONTROLS, data
