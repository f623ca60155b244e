"""The bridge's fast answer in one compiled call (issue 14, the MAVLink loop's target with kernel = "fast").

Why: with the controller's answer compiled, the bridge's path from the command's read to the next
state's `sendto` was the longest of a step: 68-110 us of Python (`FastAnswer.answer`: the byte
checks, `Signing.check`, `Plant.set_wrench`, `Plant.step`, `StateFrame.pack`, the signature) around
~4 us of C. Here the same common case (`fast_answer.FastAnswer`'s docstring) takes ONE numba call
(`answer` below: the command's signature checked as `Signing.verdict` checks it, for a stream it has
seen and within the kept replay window (`Signing.prepare_compiled`), the frame's byte checks and
CRC, the controls -> requested wrench with the same float32 -> float64 products, fmi2SetReal of
the wrench -- and of the current when the ocean varies, as `SimVehicle._drive` --, fmi2DoStep,
fmi2GetReal into the plant's `outputs`, the ODOMETRY's payload, header, CRC and signature packed
into the preallocated frame `StateFrame` makes) and the `sendto`.
What follows the `sendto` is the Python answer's (`FastAnswer.read`, `FastAnswer.answered`), in its order.

A datagram the compiled call does not take (any check failed) moves no state and goes to the general
path, as with the Python answer. A failing FMU call (status > fmi2Warning) raises the `PlantError`
`Plant` raises for it, with the plant's `time` where `Plant.step` leaves it, so the run ends as it
does today. Only runs whose scenario flies `[controller] kernel = "fast"` come here: numba is then
installed and wanted, and the default runs never import it (`uuv run`'s start-up). The FMU's C entry
points are called by address (`Plant.c_step`) through `uuv.core.native.c_call`, as the batched runner calls them.
"""

import time
from pathlib import Path

import numpy as np

from uuv.mavlink import jit, lean, wire

from . import fast_answer
from .fast_answer import _MODE_AT, COMMAND, COMMAND_PAYLOAD, ODOMETRY, FastAnswer

numba = jit.load_numba()  # the controller's kernel's cache and error
from numba.core import types  # noqa: E402 -- numba is loaded (its cache set up) by the line above

from uuv.core import native
from uuv.core.native import c_call
from uuv.mavlink import sha256

KEY_LEN = 32  # the frame buffer starts with the signing key: SHA-256(key + frame) is then one call
FRAMED, NOT_MINE, FMU_FAILED, TOO_LARGE = 0, 1, 2, 3  # what the compiled call returns; TOO_LARGE: a
# finite state beyond float32, which `StateFrame.pack` (struct) refuses with an OverflowError
SET_WRENCH, SET_CURRENT, DO_STEP, GET_OUTPUTS = 0, 1, 2, 3  # which FMU call failed (io[IO_CALL])
CALL_FUNCTION = ("fmi2SetReal", "fmi2SetReal", "fmi2DoStep", "fmi2GetReal")  # its C name, as `Plant` reports it
FMI_WARNING = 1  # a status above it is a failure (`plant.WARNING`)

# --- io (int64) -----------------------------------------------------------------------------------------
(IO_PEER_SYSTEM, IO_PEER_COMPONENT, IO_T_USEC, IO_NEXT_USEC, IO_SEQ, IO_LINK_ID, IO_SIGNED, IO_VARYING,
 IO_COMPONENT, IO_SET_REAL, IO_DO_STEP, IO_GET_REAL, IO_CALL, IO_STATUS, IO_SIGN) = range(15)
N_IO = IO_SIGN + jit.SIGN_SLOTS  # IO_SIGN: the signing's slots (`jit.SIGN_*`)
# --- fio (float64) ----------------------------------------------------------------------------------------
F_FULL_SCALE, F_LIMIT, F_TIME, F_DT = 0, 6, 7, 8
N_F = 9


_crc = numba.njit(cache=True, nogil=True)(jit.crc)
_signature = numba.njit(cache=True, nogil=True)(sha256.signature)
_verified = numba.njit(cache=True, nogil=True)(jit.verified)


@numba.njit(cache=True, nogil=True)
def _bytes_at(data, at, size):
    """The little-endian unsigned number of data[at:at + size] (byte by byte: a frame's fields are not aligned)."""
    value = np.int64(0)
    for i in range(size):
        value |= np.int64(data[at + i]) << (8 * i)
    return value


@numba.njit(cache=True, nogil=True)
def _put_bytes(data, at, size, value):
    """data[at:at + size] = `value`, little endian."""
    for i in range(size):
        data[at + i] = (value >> (8 * i)) & 0xFF


@numba.njit(cache=True, nogil=True)
def _control(frame, i):
    """controls[i] of a HIL_ACTUATOR_CONTROLS frame (after time_usec and flags) as float64: the wrench / full scale."""
    return np.float64(np.uint32(_bytes_at(frame, 26 + 4 * i, 4)).view(np.float32))


def _compile(signed_flag: int, state_length: int):
    """The compiled answer; only plain numbers are closed over (the cache's key pickles them), the stamp
    of `jit.crc`'s, `c_call`'s and the signature's files among them: a change there compiles the answer again."""
    stamp = jit.stamp(Path(native.__file__), Path(sha256.__file__))
    command_id, command_extra = COMMAND.id, COMMAND.crc_extra
    odometry_extra, magic, armed = ODOMETRY.crc_extra, lean.MAGIC_V2, fast_answer.ARMED
    payload_length, mode_at, signature_len = COMMAND_PAYLOAD, _MODE_AT, lean.SIGNATURE_LEN
    state_first = fast_answer.STATE_VALUES.start
    state_at, state_end = KEY_LEN + 10, KEY_LEN + state_length  # the state's payload; its frame's end
    vector, index, data = types.float64[::1], types.uint32[::1], types.uint8[::1]
    signature = types.int64(types.Array(types.uint8, 1, "C", readonly=True), types.int64[::1], vector, vector,
                            index, vector, index, vector, vector, index, data)

    @numba.njit(signature, cache=True, nogil=True)
    def answer(frame, io, fio, tau, vr_tau, current, vr_current, ocean, outputs, vr_out, out):
        """The answer to one command datagram (see the module's docstring); NOT_MINE before any state moves."""
        if stamp < 0:  # never: the stamp is in the cache's key only
            return NOT_MINE
        signed = io[IO_SIGNED]
        n = frame.shape[0]
        if (n != 12 + payload_length + (signature_len if signed else 0) or frame[0] != magic
                or frame[1] != payload_length or frame[2] != (signed_flag if signed else 0) or frame[3] != 0):
            return NOT_MINE
        if (frame[7] | frame[8] << 8 | frame[9] << 16) != command_id or not frame[mode_at] & armed:
            return NOT_MINE
        if frame[5] != io[IO_PEER_SYSTEM] or frame[6] != io[IO_PEER_COMPONENT]:
            return NOT_MINE
        if signed:  # `Signing.verdict`'s check, for a stream it has seen, with the kept window's bound
            digest = np.empty(6, dtype=np.uint8)
            _signature(io, IO_SIGN, out[:KEY_LEN], frame, n - 6, digest, 0)
            if not _verified(frame, n, digest, io, IO_SIGN):
                return NOT_MINE
        if _crc(frame, 1, mode_at + 1, command_extra) != (frame[mode_at + 1] | frame[mode_at + 2] << 8):
            return NOT_MINE
        if _bytes_at(frame, 10, 8) != io[IO_T_USEC]:
            return NOT_MINE
        limit = fio[F_LIMIT]
        for i in range(6):
            c = _control(frame, i)
            if not np.isfinite(c) or abs(c) > limit:
                return NOT_MINE
        # committed: the plant's inputs, its step and its outputs (`SimVehicle._drive`, `Plant.step`)
        for i in range(6):
            tau[i] = _control(frame, i) * fio[F_FULL_SCALE + i]
        component = io[IO_COMPONENT]
        status = c_call(io[IO_SET_REAL], component, vr_tau.ctypes.data, 6, tau.ctypes.data)
        if status > FMI_WARNING:
            io[IO_CALL], io[IO_STATUS] = SET_WRENCH, status
            return FMU_FAILED
        if io[IO_VARYING]:
            current[:] = ocean
            status = c_call(io[IO_SET_REAL], component, vr_current.ctypes.data, 3, current.ctypes.data)
            if status > FMI_WARNING:
                io[IO_CALL], io[IO_STATUS] = SET_CURRENT, status
                return FMU_FAILED
        status = c_call(io[IO_DO_STEP], component, fio[F_TIME], fio[F_DT], np.int32(1))
        if status > FMI_WARNING:
            io[IO_CALL], io[IO_STATUS] = DO_STEP, status
            return FMU_FAILED
        status = c_call(io[IO_GET_REAL], component, vr_out.ctypes.data, vr_out.shape[0], outputs.ctypes.data)
        if status > FMI_WARNING:
            io[IO_CALL], io[IO_STATUS] = GET_OUTPUTS, status
            return FMU_FAILED
        # the next state's ODOMETRY (`StateFrame.pack`): time_usec, then pos, quat, nu as float32
        _put_bytes(out, state_at, 8, io[IO_NEXT_USEC])
        for i in range(13):
            v = outputs[state_first + i]
            single = np.float32(v)
            if np.isinf(single) and not np.isinf(v):
                return TOO_LARGE
            _put_bytes(out, state_at + 8 + 4 * i, 4, np.int64(single.view(np.uint32)))
        out[KEY_LEN + 4] = io[IO_SEQ]
        end = state_end - (2 + (signature_len if signed else 0))  # the payload's end: the CRC's place
        value = _crc(out, KEY_LEN + 1, end, odometry_extra)
        out[end], out[end + 1] = value & 0xFF, value >> 8
        if signed:
            out[end + 2] = io[IO_LINK_ID]
            _put_bytes(out, end + 3, 6, io[IO_SIGN + jit.SIGN_OUT])
            _signature(io, IO_SIGN, out[:KEY_LEN], out[KEY_LEN:], end + 9 - KEY_LEN, out, end + 9)
        return FRAMED

    return answer


_ANSWERS: dict = {}


def compiled(signed: bool):
    """The compiled answer of a signed (or unsigned) link, compiled (~8 s of CPU once, here) or loaded from
    the cache on first use: `SimVehicle` asks for it before its link opens."""
    if signed not in _ANSWERS:
        state_length = 10 + fast_answer.STATE_PAYLOAD + 2 + (lean.SIGNATURE_LEN if signed else 0)
        _ANSWERS[signed] = _compile(fast_answer.SIGNED if signed else 0, state_length)
    return _ANSWERS[signed]


class CompiledAnswer(FastAnswer):
    """`FastAnswer` with its answer in one compiled call (see the module's docstring): `answer` is its
    link's `receive(..., answer)`."""

    def __init__(self, vehicle, last_step: int):
        super().__init__(vehicle, last_step)
        self._answer = compiled(self.signing is not None)
        self.buffer = bytearray(KEY_LEN) + self.state.frame  # the key, then StateFrame's frame
        self.view = memoryview(self.buffer)
        self.out = np.frombuffer(self.buffer, dtype=np.uint8)
        self.n = len(self.state.frame)
        self.frame = self.view[KEY_LEN:]
        c = vehicle.plant.c_step()
        self.plant, self.requested = vehicle.plant, c.tau  # the plant's own buffer of the wrench it was given
        self.io, self.fio = np.zeros(N_IO, dtype=np.int64), np.zeros(N_F)
        io, fio = self.io, self.fio
        io[IO_SIGNED], io[IO_VARYING] = self.signing is not None, vehicle.ocean.varying
        io[IO_COMPONENT], io[IO_SET_REAL], io[IO_DO_STEP], io[IO_GET_REAL] = (c.component, c.set_real, c.do_step,
                                                                             c.get_real)
        fio[F_FULL_SCALE:F_FULL_SCALE + 6], fio[F_LIMIT], fio[F_DT] = self.full_scale, self.limit, vehicle.dt
        if self.signing is not None:
            self.buffer[:KEY_LEN] = self.signing.key
            io[IO_LINK_ID] = self.mav.signing.link_id
            io[IO_SIGN + jit.SIGN_SHA256:IO_SIGN + jit.SIGN_SLOTS] = sha256.calls()
        self._arrays = (c.tau, c.vr_tau, c.current, c.vr_current)
        self._outputs = (c.outputs, c.vr_out, self.out)

    def answer(self, data: bytes):
        """Answer `data` if it is the common case (`vehicle.ANSWERED`), else leave it to the general path (None)."""
        v, io, mav, signing = self.vehicle, self.io, self.mav, self.signing
        if (v._waiting is None or v._answered or len(data) != self.command_length or v.k >= self.last_step
                or not self.link.from_peer(self.transport.last_sender)):
            return None
        if signing is not None:  # checked in the call: a refusal, a new stream, a window to write go to the general path
            stream = signing.prepare_compiled(data, mav, io, IO_SIGN)
        io[IO_PEER_SYSTEM], io[IO_PEER_COMPONENT] = v.peer
        io[IO_T_USEC], io[IO_NEXT_USEC], io[IO_SEQ] = v.t_usec, wire.usec((v.k + 1) * v.dt), mav.seq
        plant = self.plant
        self.fio[F_TIME], mark = plant.time, len(plant.messages)
        received = time.monotonic()
        code = self._answer(np.frombuffer(data, dtype=np.uint8), io, self.fio, *self._arrays, v.ocean.value,
                            *self._outputs)
        if code == NOT_MINE:
            return None
        try:
            if code != FRAMED:
                self._failed(code, mark)
            plant.time += v.dt  # as `Plant.step`
            self.transport.write(self.frame)
            v._state_sent = time.monotonic()
        finally:  # the command's stream recorded after the send (covered before it), also if the plant failed
            if signing is not None:
                signing.accept_compiled(stream, mav, io, IO_SIGN)
            self.read(data, received)
        lean.advance(mav, self.n)
        return self.answered(self.requested.tolist(), self.frame)

    def _failed(self, code: int, mark: int):
        """What the Python answer raises where the compiled call stopped: the plant's `PlantError` (its
        time advanced if fmi2DoStep passed), or struct's OverflowError for a state beyond float32."""
        plant = self.plant
        if code == TOO_LARGE:
            plant.time += self.vehicle.dt
            self.state.pack(int(self.io[IO_NEXT_USEC]), plant.outputs[fast_answer.STATE_VALUES].tolist())
            raise AssertionError("StateFrame.pack took a state the compiled call refused")
        call = int(self.io[IO_CALL])
        if call == GET_OUTPUTS:
            plant.time += self.vehicle.dt
        raise plant.failure(CALL_FUNCTION[call], int(self.io[IO_STATUS]), mark)
