"""The controller process's fast path (issue 14, the MAVLink loop's target with kernel = "fast"): from a
lockstep ODOMETRY's datagram to its HIL_ACTUATOR_CONTROLS's `sendto` in one compiled call.

Why: with the fast kernel the law costs ~24 us, but the Python around it -- splitting, decoding and
counting the frame, `state_from_odometry`, the command packed and framed -- cost ~130 us more on the
critical path (docs/SPEED.md, "Where a fast-kernel lockstep step goes"). Here the common case, a valid
lockstep ODOMETRY of the attached vehicle on its own socket, takes one numba call (`answer` below:
the frame's signature checked as `Signing.verdict` checks it, the frame's checks, its decoding from
the fixed layout, the state's checks, the fast kernel's step, the command's payload, CRC, header
and signature packed into a preallocated buffer, in place of `Signing.verdict`, `lean.decode`,
`state_from_odometry`, `Controller.update`, `lean.pack` and hashlib) and the `sendto`.
Everything else the general path does for that state -- recording the signature's timestamp,
counting and logging both frames, the controller's state, the log's `/controller/state`, the 10-Hz
reference report, the timing figures -- follows the `sendto`, in the same order, with the same
values (tests/test_controller_fast_answer.py compares both paths' counters and logs).

What it takes is a strict subset of what the general path answers: the compiled call answers only
when every check passes with a margin (the quaternion norm and the speed bounds 1e-9 inside theirs,
since `math.hypot` and a square root may differ in the last bit), and moves no state otherwise; the
datagram then goes to the general path (`Link.receive`'s `answer`), which refuses it, or answers it,
exactly as before: every counter keeps its reason. That includes a signed state of a stream the
process has not seen yet (the general path's window check for a new stream reads the wall clock) and
one whose timestamp, or the answer's, is beyond the kept replay window (`Signing.cover` must write
the window first: `Signing.prepare_compiled`). HEARTBEATs, every other message, a re-sent
state, the reference kernel, the ArduSub profile and `--wire pymavlink` never come here.

The compiled function calls the fast kernel's `step`; numba's cache does not follow a call into
another file, so the function closes over a hash of the kernel's sources (`_stamp`), which is part of
the cache's key: a changed kernel compiles this function again (~20-40 s once) instead of loading a
copy with the old kernel inside.
"""

import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uuv.mavlink import jit, lean, wire

from . import _fast_kernel, fast

numba = fast._numba()  # imported by `_fast_kernel` already, with its cache under UUV_COSIM_CACHE

from uuv.core import native  # after numba is loaded (its cache set up) by the line above
from uuv.mavlink import sha256

ODOMETRY, CONTROLS = mavlink.MAVLink_odometry_message, mavlink.MAVLink_hil_actuator_controls_message
POSITION_TARGET, ATTITUDE_TARGET = mavlink.MAVLink_position_target_local_ned_message, mavlink.MAVLink_attitude_target_message
POSITION_SIZE, ATTITUDE_SIZE = POSITION_TARGET.unpacker.size, ATTITUDE_TARGET.unpacker.size  # 51, 37 bytes
KEY_LEN = 32  # the out buffer starts with the signing key: SHA-256(key + frame) is then one call
ODOMETRY_SIZE, CONTROLS_SIZE = ODOMETRY.unpacker.size, CONTROLS.unpacker.size  # 233, 81 bytes
MARGIN = 1e-9  # how far inside the wire's bounds a state must be for the fast path (see above)
SIGNED_FLAG = mavlink.MAVLINK_IFLAG_SIGNED

# --- what the compiled call returns -------------------------------------------------------------------
ANSWERED, FINISHED, NOT_MINE, KERNEL_FAILED = 0, 1, 2, 3  # sent; stepped, the reference flown (no command);
# nothing moved (the general path's); stepped but the kernel's gain failed (`Controller.fast_failure`)

# --- io (int64): in, then out --------------------------------------------------------------------------
(IO_PEER_SYSTEM, IO_PEER_COMPONENT, IO_SYSTEM, IO_COMPONENT, IO_SIGNED, IO_LINK_ID, IO_THRUSTERS,
 IO_LAST_USEC, IO_SEQ, IO_TIME_USEC, IO_LENGTH, IO_SIGN) = range(12)  # IO_SIGN: jit.SIGN_SLOTS from there
N_IO = IO_SIGN + jit.SIGN_SLOTS
# --- fio (float64): the limits of `Controller.finished`, the full scale, the measurement -------------
F_LAST_TIME, F_DURATION_END, F_TIME_LIMIT_END, F_FULL_SCALE, F_POS, F_QUAT, F_NU = 0, 1, 2, 3, 9, 12, 16
N_F = 22


def _stamp() -> int:
    """A hash of the sources the compiled function calls into, which it closes over (see above)."""
    here = Path(__file__).parent
    return jit.stamp(here / "fast.py", here / "_fast_kernel.py", Path(native.__file__), Path(sha256.__file__))


_crc = numba.njit(cache=True, nogil=True)(jit.crc)
_signature = numba.njit(cache=True, nogil=True)(sha256.signature)
_verified = numba.njit(cache=True, nogil=True)(jit.verified)


def _compile():
    """The compiled answer (compiled, or loaded from UUV_COSIM_CACHE/numba). Only plain numbers are
    closed over (the cache's key pickles them); the kernel's step, `_crc` and `_framed` are module globals."""
    types = numba.types
    vector, matrix = types.float64[::1], types.float64[:, ::1]
    signature = types.int64(types.Array(types.uint8, 1, "C", readonly=True), types.int64[::1], vector,
                            types.uint8[::1], types.uint8[::1], types.int64[::1], vector, vector, vector, vector,
                            vector, vector, matrix, matrix, matrix, matrix, matrix, matrix, matrix, matrix, vector, vector)
    stamp = _stamp()
    odometry_id, odometry_extra, odometry_size = ODOMETRY.id, ODOMETRY.crc_extra, ODOMETRY_SIZE
    controls_id, controls_extra, controls_size = CONTROLS.id, CONTROLS.crc_extra, CONTROLS_SIZE
    local_ned, body_frd = mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD
    armed, lockstep = mavlink.MAV_MODE_FLAG_SAFETY_ARMED, mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    max_jump = wire.usec(wire.MAX_TIME_JUMP_S)
    quaternion_slack, max_position = wire.QUATERNION_SLACK - MARGIN, wire.MAX_POSITION_M
    max_speed, max_rate = wire.MAX_SPEED_M_S - MARGIN, wire.MAX_RATE_RAD_S - MARGIN
    ok, not_positive_definite = fast.OK, fast.NOT_POSITIVE_DEFINITE
    magic, signature_len = lean.MAGIC_V2, lean.SIGNATURE_LEN
    o_tau_applied, a_command, s_sigma = fast.O_TAU_APP, fast.A_COMMAND, fast.S_SIGMA

    @numba.njit(signature, cache=True, error_model="numpy", nogil=True)
    def answer(frame, io, fio, payload, out, ci, cf, st, a_hat, a0, lower, upper, P_inverse, W_velocity,
               Y_velocity, nav_P, history, att_P, att_history, allocation, row, work):
        """The answer to one datagram (see the module's docstring); NOT_MINE before any state moves."""
        if stamp < 0:  # never: the stamp is in the cache's key only
            return NOT_MINE
        # the frame: one whole signed (or, unsigned link, unsigned) ODOMETRY of the attached vehicle, its CRC
        n, signed = frame.shape[0], io[IO_SIGNED]
        if n < 12 or frame[0] != magic or frame[2] != (SIGNED_FLAG if signed else 0):
            return NOT_MINE
        length = frame[1]
        if n != 12 + length + (signature_len if signed else 0) or length < 1 or length > odometry_size:
            return NOT_MINE
        if (frame[7] | frame[8] << 8 | frame[9] << 16) != odometry_id:
            return NOT_MINE
        if frame[5] != io[IO_PEER_SYSTEM] or frame[6] != io[IO_PEER_COMPONENT]:
            return NOT_MINE
        if signed:  # `Signing.verdict`'s check, for a stream it has seen, with the kept window's bound
            _signature(io, IO_SIGN, out[:KEY_LEN], frame, n - 6, payload, odometry_size)
            if not _verified(frame, n, payload[odometry_size:], io, IO_SIGN):
                return NOT_MINE
        if _crc(frame, 1, 10 + length, odometry_extra) != (frame[10 + length] | frame[11 + length] << 8):
            return NOT_MINE
        # decoded from the fixed layout (MAVLink 2's trimmed trailing zeros restored)
        for i in range(odometry_size):
            payload[i] = frame[10 + i] if i < length else 0
        time_usec = payload[0:8].view(np.int64)[0]
        values = payload[8:60].view(np.float32)  # x y z, q[4], vx vy vz, p q r
        if payload[228] != local_ned or payload[229] != body_frd:
            return NOT_MINE
        squares, speed, rate, position = 0.0, 0.0, 0.0, 0.0
        for i in range(13):
            v = np.float64(values[i])
            if not np.isfinite(v):
                return NOT_MINE
            fio[F_POS + i] = v
            if i < 3:
                position = max(position, abs(v))
            elif i < 7:
                squares += v * v
            elif i < 10:
                speed += v * v
            else:
                rate += v * v
        if (abs(np.sqrt(squares) - 1.0) > quaternion_slack or position > max_position
                or np.sqrt(speed) > max_speed or np.sqrt(rate) > max_rate):
            return NOT_MINE
        # the time: a new state, not a leap (the first state: any time)
        last_usec = io[IO_LAST_USEC]
        if time_usec < 0 or (last_usec >= 0 and (time_usec <= last_usec or time_usec > last_usec + max_jump)):
            return NOT_MINE
        t = time_usec * 1e-6
        last = fio[F_LAST_TIME]
        if not np.isnan(last) and not t > last:
            return NOT_MINE
        # the law
        io[IO_TIME_USEC] = time_usec  # what the step was at, whatever it returns
        code = _fast_kernel.step(t, 0.0 if np.isnan(last) else t - last, fio[F_POS:F_POS + 3], fio[F_QUAT:F_QUAT + 4],
                    fio[F_NU:F_NU + 6], ci, cf, st, a_hat, a0, lower, upper, P_inverse, W_velocity, Y_velocity, nav_P,
                    history, att_P, att_history, allocation, row, work)
        if code != ok:
            return KERNEL_FAILED if code == not_positive_definite else NOT_MINE
        fio[F_LAST_TIME] = t
        io[IO_LAST_USEC] = time_usec
        if st[s_sigma] >= fio[F_DURATION_END] or t >= fio[F_TIME_LIMIT_END]:
            return FINISHED
        # the command's payload: time_usec, flags, controls[16], mode (lean.actuator_controls' values)
        for i in range(controls_size):
            payload[i] = 0
        payload[0:8].view(np.int64)[0] = time_usec
        payload[8:16].view(np.int64)[0] = lockstep
        controls = payload[16:80].view(np.float32)
        if io[IO_THRUSTERS]:
            for i in range(allocation.shape[0]):
                controls[i] = np.float32(allocation[i, a_command])
        else:
            for i in range(6):
                controls[i] = np.float32(row[o_tau_applied + i] / fio[F_FULL_SCALE + i])
        payload[80] = armed
        io[IO_LENGTH] = _framed(out, KEY_LEN, payload, controls_size, controls_id, controls_extra, io[IO_SEQ], io,
                                io[IO_SIGN + jit.SIGN_OUT]) - KEY_LEN
        return ANSWERED

    return answer


def _compile_framed():
    """`_framed`, closed over `_stamp()` as its callers are: it calls `sha256.signature`, and a cached
    function keyed on this file alone would keep an old copy of it after its files changed."""
    stamp = _stamp()

    @numba.njit(cache=True, nogil=True)
    def framed(out, at, payload, size, message_id, crc_extra, seq, io, timestamp):
        """payload[:size] framed into out[at:] as `lean.pack` frames it: MAVLink 2's trailing zeros dropped
        (one byte kept), the header of the link's ids (io), the CRC, and on a signed link the signature
        block under `timestamp` (out[:KEY_LEN] is the key). Returns the frame's end."""
        if stamp < 0:  # never: the stamp is in the cache's key only
            return at
        signed = io[IO_SIGNED]
        kept = size
        while kept > 1 and payload[kept - 1] == 0:
            kept -= 1
        out[at], out[at + 1], out[at + 2], out[at + 3] = lean.MAGIC_V2, kept, SIGNED_FLAG if signed else 0, 0
        out[at + 4], out[at + 5], out[at + 6] = seq, io[IO_SYSTEM], io[IO_COMPONENT]
        out[at + 7], out[at + 8], out[at + 9] = message_id & 0xFF, (message_id >> 8) & 0xFF, message_id >> 16
        for i in range(kept):
            out[at + 10 + i] = payload[i]
        end = at + 10 + kept
        value = _crc(out, at + 1, end, crc_extra)
        out[end], out[end + 1] = value & 0xFF, value >> 8
        end += 2
        if signed:
            out[end] = io[IO_LINK_ID]
            for i in range(6):
                out[end + 1 + i] = (timestamp >> (8 * i)) & 0xFF
            end += 7
            _signature(io, IO_SIGN, out[:KEY_LEN], out[at:], end - at, out, end)
            end += 6
        return end

    return framed


_framed = _compile_framed()


def _compile_report():
    """The compiled 10-Hz reference report (`FastAnswer.report`); plain numbers closed over, as `_compile`."""
    types = numba.types
    signature = types.int64(types.float64[::1], types.int64[::1], types.uint8[::1], types.uint8[::1])
    stamp = _stamp()
    o_pos, o_quat, o_nu = fast.O_POS_D, fast.O_QUAT_D, fast.O_NU_D
    position_id, position_extra, position_size = POSITION_TARGET.id, POSITION_TARGET.crc_extra, POSITION_SIZE
    attitude_id, attitude_extra, attitude_size = ATTITUDE_TARGET.id, ATTITUDE_TARGET.crc_extra, ATTITUDE_SIZE
    position_only, local_ned = wire._POSITION_ONLY, mavlink.MAV_FRAME_LOCAL_NED
    throttle_ignore = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE

    @numba.njit(signature, cache=True, nogil=True)
    def report(row, io, payload, out):
        """POSITION_TARGET_LOCAL_NED and ATTITUDE_TARGET of the step's row at io[IO_TIME_USEC] framed back to
        back after the key, at sequence numbers io[IO_SEQ] and the next and signing timestamps
        io[IO_SIGN + SIGN_OUT] and the next: returns the first's end (io[IO_LENGTH], the second's), or -1,
        nothing framed, when the second's timestamp is beyond the kept window."""
        timestamp = io[IO_SIGN + jit.SIGN_OUT]
        if stamp < 0 or (io[IO_SIGNED] and timestamp + 1 > io[IO_SIGN + jit.SIGN_LIMIT]):
            return -1
        ms = io[IO_TIME_USEC] // 1000
        # time_boot_ms, x y z, vx vy vz, afx afy afz yaw yaw_rate, type_mask, coordinate_frame
        for i in range(position_size):
            payload[i] = 0
        payload[0:4].view(np.uint32)[0] = ms
        values = payload[4:48].view(np.float32)
        eta, e1, e2, e3 = row[o_quat], row[o_quat + 1], row[o_quat + 2], row[o_quat + 3]
        x, y, z = row[o_nu], row[o_nu + 1], row[o_nu + 2]
        c1, c2, c3 = e2 * z - e3 * y, e3 * x - e1 * z, e1 * y - e2 * x  # Rquat_times, term for term
        for i in range(3):
            values[i] = np.float32(row[o_pos + i])
        values[3] = np.float32(x + 2.0 * (eta * c1 + e2 * c3 - e3 * c2))
        values[4] = np.float32(y + 2.0 * (eta * c2 + e3 * c1 - e1 * c3))
        values[5] = np.float32(z + 2.0 * (eta * c3 + e1 * c2 - e2 * c1))
        payload[48], payload[49], payload[50] = position_only & 0xFF, position_only >> 8, local_ned
        first = _framed(out, KEY_LEN, payload, position_size, position_id, position_extra, io[IO_SEQ], io, timestamp)
        # time_boot_ms, q[4], body_roll_rate body_pitch_rate body_yaw_rate, thrust, type_mask
        for i in range(attitude_size):
            payload[i] = 0
        payload[0:4].view(np.uint32)[0] = ms
        values = payload[4:36].view(np.float32)
        for i in range(4):
            values[i] = np.float32(row[o_quat + i])
        for i in range(3):
            values[4 + i] = np.float32(row[o_nu + 3 + i])
        payload[36] = throttle_ignore
        io[IO_LENGTH] = _framed(out, first, payload, attitude_size, attitude_id, attitude_extra, (io[IO_SEQ] + 1) % 256,
                                io, timestamp + 1)
        return first

    return report


_COMPILED: dict = {}


def compiled(report: bool = False):
    """The compiled answer (or, `report`, the compiled reference report), compiled (~20-40 s once) or
    loaded from the cache (~0.1 s) on first use."""
    if report not in _COMPILED:
        _COMPILED[report] = _compile_report() if report else _compile()
    return _COMPILED[report]


class Answered:
    """What `FastAnswer` puts in `Link.receive`'s list for a datagram it handled: `result()` is what
    the process's loop takes from `_handle` for the message ("state", or the end of the flight)."""

    __slots__ = ("result",)

    def __init__(self, result):
        self.result = result


STATE = Answered(lambda: "state")


class FastAnswer:
    """The fast path of one `ControllerProcess` (see the module's docstring): `Link.receive`'s `answer`."""

    answered = Answered

    @staticmethod
    def applies(process) -> bool:
        """Whether `process` (fast kernel) can take the fast path: the sim profile, the lean wire, a
        UDP link, a little-endian machine (the layouts are read in place), eight thrusters in
        thruster mode (HIL_ACTUATOR_CONTROLS' eight)."""
        allocator = process.controller.allocator
        return (type(process).profile == "sim" and process.link.lean and not process.link.transport.stream
                and sys.byteorder == "little" and (allocator is None or allocator.thrusters == 8))

    def __init__(self, process):
        self.process, self.link, self.controller = process, process.link, process.controller
        self.law = self.controller._fast
        self._answer, self._report = compiled(), compiled(report=True)
        self.signing = process.link.signing
        self.io = np.zeros(N_IO, dtype=np.int64)
        self.fio = np.zeros(N_F)
        self.payload = np.zeros(ODOMETRY_SIZE + 7, dtype=np.uint8)  # the state's, then the command's
        self.buffer = bytearray(KEY_LEN + 2 * (12 + POSITION_SIZE + lean.SIGNATURE_LEN))  # the report's two frames, or the command
        self.out = np.frombuffer(self.buffer, dtype=np.uint8)
        self.view = memoryview(self.buffer)
        io, fio, mav = self.io, self.fio, self.link.mav
        io[IO_SYSTEM], io[IO_COMPONENT] = mav.srcSystem, mav.srcComponent
        io[IO_SIGNED] = self.signing is not None
        if self.signing is not None:
            self.buffer[:KEY_LEN] = self.signing.key
            io[IO_LINK_ID] = mav.signing.link_id
            io[IO_SIGN + jit.SIGN_SHA256:IO_SIGN + jit.SIGN_SLOTS] = sha256.calls()
        io[IO_THRUSTERS] = self.controller.allocator is not None
        run, slack = process.scenario.run, 1e-9 * process.scenario.run.dt  # as `Controller.finished`
        fio[F_DURATION_END], fio[F_TIME_LIMIT_END] = run.duration - slack, run.time_limit - slack
        fio[F_FULL_SCALE:F_FULL_SCALE + 6] = process.full_scale
        self._arrays = self.law._arrays
        self.row = self._arrays[-2]  # the kernel's row of the step (`answer`'s `row`)

    def __call__(self, data: bytes) -> Answered | None:
        """The datagram `data` of the attached peer answered (an `Answered`), or None: the general
        path's, nothing moved."""
        received = time.monotonic()
        process, link, io, mav = self.process, self.link, self.io, self.link.mav
        if len(data) < 12 or data[7] != 0x4B or data[8] != 1 or data[9] or process.peer is None:
            return None  # not an ODOMETRY (0x14B): no hashing for it
        signing = self.signing
        if signing is not None:
            if len(data) < 12 + 1 + lean.SIGNATURE_LEN:
                return None
            stream = signing.prepare_compiled(data, mav, io, IO_SIGN)
        io[IO_PEER_SYSTEM], io[IO_PEER_COMPONENT] = process.peer
        io[IO_LAST_USEC] = -1 if process._last_usec is None else process._last_usec
        self.fio[F_LAST_TIME] = np.nan if self.controller._time is None else self.controller._time
        io[IO_SEQ] = mav.seq
        code = self._answer(np.frombuffer(data, dtype=np.uint8), io, self.fio, self.payload, self.out, *self._arrays)
        if code == NOT_MINE:
            return None
        if code == ANSWERED:
            n = int(io[IO_LENGTH])
            link.transport.write(self.view[KEY_LEN:KEY_LEN + n])
            sent = time.monotonic()
        # -- after the answer: what the general path does for this state, in its order ---------------
        if signing is not None:
            signing.accept_compiled(stream, mav, io, IO_SIGN)
        link.last_receive_wall = received
        link.count_in("ODOMETRY", process.peer, data[4], frame=data)  # logged at the last step's time, as there
        t_usec = int(io[IO_TIME_USEC])
        process.t_usec = t_usec
        if code == KERNEL_FAILED:
            return Answered(lambda: self._failed(t_usec))
        process._last_usec = t_usec
        self.controller.fast_stepped(t_usec * 1e-6)
        if code == FINISHED:
            return Answered(process._flown)
        frame = bytes(self.view[KEY_LEN:KEY_LEN + n])
        lean.advance(mav, len(frame))
        kept = frame[1]
        process._last_command = lean.Outgoing(CONTROLS, frame[10:10 + kept] + bytes(CONTROLS_SIZE - kept))
        link.count_out(CONTROLS.msgname, frame)
        process.last_command_wall = sent
        self.logged(t_usec)
        process.compute_s.append(sent - received)
        process.state_wall.append(received)
        return STATE

    def logged(self, t_usec: int) -> None:
        """After the command's `sendto`: the step's log and, when due, the reference report
        (`ControllerProcess._logged_step`'s, the report compiled)."""
        step = self.controller.last_step()
        self.process._log_state(step)
        if t_usec >= self.process._next_report_usec:
            self.report(t_usec, step)

    def report(self, t_usec: int, step) -> None:
        """The 10-Hz reference report of step `step` (`ControllerProcess._report_reference`'s two frames,
        sent, advanced and counted as `Link.send` sends each) framed in one compiled call; the general
        path's when the kept signing window must be written first. Why: in Python it cost ~200 us every
        tenth step in place (`Rquat` 34, the packing 20, two `Link.send`s 55 each), on the controller's
        work between its command and the next state."""
        process, link, io, mav, signing = self.process, self.link, self.io, self.link.mav, self.signing
        io[IO_SEQ] = mav.seq
        if signing is not None:
            signing.prepare_outgoing(mav, io, IO_SIGN)
        first = self._report(self.row, io, self.payload, self.out)
        if first < 0:
            process._report_reference(t_usec, step)
            return
        if signing is not None:
            signing.signed_compiled(mav, io, IO_SIGN)
        for start, end, cls in ((KEY_LEN, first, POSITION_TARGET), (first, int(io[IO_LENGTH]), ATTITUDE_TARGET)):
            frame = bytes(self.view[start:end])
            link.transport.write(frame)
            lean.advance(mav, len(frame))
            link.count_out(cls.msgname, frame)
        process._next_report_usec = t_usec + wire.usec(wire.TARGET_PERIOD_S)

    def _failed(self, t_usec: int):
        """The kernel's gain failed: what `_handle` makes of the error `Controller.update` raises there."""
        try:
            raise self.controller.fast_failure(t_usec * 1e-6, *np.split(self.fio[F_POS:F_NU + 6], (3, 7)),
                                                fast.NOT_POSITIVE_DEFINITE)
        except Exception:
            return self.process._handler_error("ODOMETRY")
