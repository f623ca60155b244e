"""The bridge's fast answer: a lockstep command datagram turned into the next state datagram with
as little Python as possible in between (issue 14, the MAVLink loop's target).

Why: in lockstep the bridge's path from the command's read to the next state's `sendto` is half of
every step's critical path. The general path builds a message object, counts and queues the frame's
log entry, dispatches it, converts the wrench with numpy, steps the plant, packs the ODOMETRY through
`lean.Outgoing` and logs before it answers (168-181 us a step at a load average of ~2.5, README).

What is fast: the common case only -- a whole signed (or, without signing, unsigned) armed
HIL_ACTUATOR_CONTROLS of the latched controller, from its own queue, stamped with the step the
bridge waits for, the first datagram of its read, in the sim profile, lockstep, wrench mode, perfect
sensors, the lean wire. Its checks are made on the datagram's bytes with precompiled `struct`
layouts and are pure: any datagram that fails one goes to the general path untouched (which then
refuses it, or accepts it, as it always did). The signature is checked last (`Signing.check`, which
changes nothing on a refusal), so once it passes the answer is committed: the wrench mapping (the
same float32 -> float64 products as `wire.wrench_from_actuator_controls`), the FMU's set/step/get,
the ODOMETRY packed into a preallocated frame (pymavlink's bytes: `tests/test_lean_wire.py`),
signed, sent. Everything the answer does not need -- the counters, both frames' log entries (in
that order, at the general path's simulation times), `/plant/wrench`, `/plant/state`, the pose, the
heartbeat -- is done after the `sendto`, before the link reads another datagram. The one thing that
changes is when a datagram that came right behind the command is read: after the answer, so the
controller's 10-Hz reference report, which follows its command, is logged at the next step's time
(the general path logged it at either, as its read happened to catch it; `tests/test_bridge_fast_answer.py`).

With `[controller] kernel = "fast"` the same case is answered in one compiled call
(`compiled_answer.CompiledAnswer`, a subclass: `read` and `answered` below are shared, and so are
the layout's constants and `StateFrame`'s frame).
"""

import math
import struct
import time

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fmu_src.variables import OUT_NU, OUT_POS, OUT_QUAT
from uuv.mavlink import lean, wire

from .vehicle import ANSWERED

COMMAND = mavlink.MAVLink_hil_actuator_controls_message
ODOMETRY = mavlink.MAVLink_odometry_message
COMMAND_PAYLOAD = 81  # time_usec, flags, controls[16], mode: an armed command (mode != 0) is never trimmed
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sysid, compid, msgid (24 bits)
_COMMAND = struct.Struct("<Q8x6f")  # time_usec, (flags), controls[0:6]: the wrench / full scale
_STATE = struct.Struct("<Q13f")  # time_usec, x y z, q[4], vx vy vz, p q r: the head of lean's ODOMETRY
_MODE_AT = 10 + 8 + 8 + 16 * 4  # the command's mode byte
ARMED, SIGNED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED, mavlink.MAVLINK_IFLAG_SIGNED
STATE_VALUES = slice(OUT_POS.start, OUT_NU.stop)  # the plant's outputs an ODOMETRY carries
STATE_PAYLOAD = len(lean.odometry(0, [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 6).payload)  # never trimmed: StateFrame
assert OUT_POS.stop == OUT_QUAT.start and OUT_QUAT.stop == OUT_NU.start, "pos, quat, nu: one block of outputs"


class FastAnswer:
    """The fast path of one `SimVehicle`'s lockstep loop: `answer` is its link's `receive(..., answer)`."""

    def __init__(self, vehicle, last_step: int):
        self.vehicle, self.link, self.last_step = vehicle, vehicle.link, last_step
        self.mav, self.signing, self.transport = self.link.mav, vehicle.signing, self.link.transport
        flags = SIGNED if self.signing is not None else 0
        signature = lean.SIGNATURE_LEN if flags else 0
        # the header bytes every fast command has: magic, length, flags, compat; msgid at [7:10]
        self.command_length = 10 + COMMAND_PAYLOAD + 2 + signature
        self.command_head = bytes((lean.MAGIC_V2, COMMAND_PAYLOAD, flags, 0))
        self.command_id = COMMAND.id.to_bytes(3, "little")
        self.command_extra = bytes((COMMAND.crc_extra,))
        self.full_scale = [float(s) for s in vehicle.full_scale]
        self.limit = 1.0 + wire.CONTROL_SLACK
        self.state = StateFrame(self.mav, self.signing)

    def answer(self, data: bytes):
        """Answer `data` if it is the common case (ANSWERED), else leave it to the general path (None)."""
        v = self.vehicle
        if (v._waiting is None or v._answered or len(data) != self.command_length or data[:4] != self.command_head
                or data[7:10] != self.command_id or (data[5], data[6]) != v.peer or v.k >= self.last_step
                or not data[_MODE_AT] & ARMED):
            return None
        time_usec, *controls = _COMMAND.unpack_from(data, 10)
        if (time_usec != v.t_usec or not math.isfinite(sum(controls)) or max(map(abs, controls)) > self.limit
                or data[_MODE_AT + 1] | data[_MODE_AT + 2] << 8 != mcrf4xx(self.command_extra,
                                                                          mcrf4xx(data[1:_MODE_AT + 1], 0xFFFF))
                or not self.link.from_peer(self.transport.last_sender)):
            return None
        if self.signing is not None and self.signing.check(data) is not None:
            return None  # refused: the general path refuses it again (a refusal changes nothing) and counts it
        received = time.monotonic()
        try:
            requested = [c * s for c, s in zip(controls, self.full_scale)]
            v._drive(requested)
            v.plant.step(v.dt)
            self.transport.write(self.state.pack(wire.usec((v.k + 1) * v.dt),
                                                 v.plant.outputs[STATE_VALUES].tolist()))
            v._state_sent = time.monotonic()
        finally:
            self.read(data, received)
        return self.answered(requested, self.state.frame)

    def read(self, data: bytes, received: float) -> None:
        """What the general path had done on reading the command `data` (at `received`, wall): also if
        the plant failed."""
        v = self.vehicle
        self.link.last_receive_wall = received
        self.link.count_in(COMMAND.msgname, v.peer, data[4], frame=data)
        sent, retries = v._waiting
        v._last_command_wall = received
        v._accepted(v.t_usec, received, sent, retries)

    def answered(self, requested: list, frame) -> str:
        """After the next state's `frame` is sent: the step under `requested` done, the frame counted,
        the state logged (ANSWERED)."""
        v = self.vehicle
        v._answered = True
        v._stepped(requested)  # the step is k + 1's from here on: the state's log entries are stamped with it
        self.link.count_out(ODOMETRY.msgname, frame)
        v._log_state()
        return ANSWERED


class StateFrame:
    """The ODOMETRY of a state, framed as `lean.pack` frames it, into one preallocated frame: lean's
    payload (its tail is constant and ends in a non-zero byte, so the payload is never trimmed), the
    header, the CRC and the signature filled per state, with the sequence number and signing
    timestamp of `mav` advanced as `Link.send` advances them (`tests/test_lean_wire.py`)."""

    def __init__(self, mav: mavlink.MAVLink, signing=None):
        self.mav, self.signing = mav, signing
        payload = lean.odometry(0, [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 6).payload
        assert payload[-1] != 0 and len(payload) == STATE_PAYLOAD
        self.end = 10 + len(payload)
        flags = SIGNED if signing is not None else 0
        self.frame = bytearray(_HEADER.pack(lean.MAGIC_V2, len(payload), flags, 0, 0, mav.srcSystem,
                                            mav.srcComponent, ODOMETRY.id & 0xFFFF, ODOMETRY.id >> 16)
                               + payload + bytes(2 + (lean.SIGNATURE_LEN if flags else 0)))
        self.extra = bytes((ODOMETRY.crc_extra,))

    def pack(self, time_usec: int, state: list) -> bytearray:
        """The frame of `state` (pos, quat w x y z, nu: 13 floats) at `time_usec`; valid until the next call."""
        mav, frame, end = self.mav, self.frame, self.end
        _STATE.pack_into(frame, 10, time_usec, *state)
        frame[4] = mav.seq
        frame[end:end + 2] = mcrf4xx(self.extra, mcrf4xx(frame[1:end], 0xFFFF)).to_bytes(2, "little")
        if self.signing is not None:
            self.signing.keep_near_wall_clock(mav)
            self.signing.cover_outgoing(mav)
            frame[end + 2:] = lean.signature(mav.signing, frame[:end + 2])
        lean.advance(mav, len(frame))
        return frame
