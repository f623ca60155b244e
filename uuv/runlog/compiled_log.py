"""The lockstep processes' per-step log messages written by compiled calls (numba), with the fast kernel
(`RunLog(compiled=True)`): `json_template.Template`s rendered, the numbers as orjson writes them
(`json_numbers.py`), straight into the open chunk as MCAP Message records (`mcap_append.OpenChunk`).

Why (issue 14, the fast-kernel loop): a lockstep step logs its two frames, their JSON copies and a state
topic or two. In Python each message was a handler, a dict or a template, orjson, a record packed and
appended, its mark: ~5-15 us a message where the loop runs (its caches cold). Here a frame's two
records are one call (`frame_records`, which also checks the frame as `lean.unpacked` does) and a
state's record another (`rendered_record`); a step's first messages, its two frames and its one or two
state topics, are one call of those (`step_records`, `RunLog._write_step`). What they write is checked, not assumed: each template's
first message is compared with the general path's encoding (`RunLog.publish_rendered`, `LeanCopies`),
and tests/test_compiled_log.py holds the renderer and the records to it.

Importing this module compiles these calls (cold: ~16 s of CPU once) or loads them from numba's cache
under UUV_COSIM_CACHE/numba; a log opened with `compiled=True` imports it at open, before the link.
"""

from pathlib import Path

import numpy as np

from uuv.mavlink import jit

from . import json_template as T
from . import mcap_append

numba = jit.load_numba()
from numba import types  # noqa: E402 -- numba is loaded (its cache set up) by the line above

from . import json_numbers  # noqa: E402
from .json_numbers import write_double, write_int  # noqa: E402

_EMPTY = np.empty(0)
_NO_FRAME = b""
WRITTEN, FULL, NOT_WHOLE = 0, 1, 2  # `frame_records`' answers
_crc = numba.njit(cache=True, nogil=True)(jit.crc)


@numba.njit(cache=True, nogil=True)
def _field(frame, at, size, end):
    """The little-endian unsigned number of frame[at:at + size], bytes from `end` on read as zero."""
    value = np.uint64(0)
    for i in range(size):
        if at + i < end:
            value |= np.uint64(frame[at + i]) << np.uint64(8 * i)
    return value


@numba.njit(cache=True, nogil=True)
def _write_uint(out, at, value):
    """An unsigned 64-bit integer's decimal digits (a uint64_t field: orjson's bytes of the int). Its own
    digits, not `write_int`'s: a module-level function cached on this file alone must call nothing of
    another file's, or a change there would leave it stale (the stamp covers `_compile_render` only)."""
    digits, rest = 1, value // np.uint64(10)
    while rest:
        rest //= np.uint64(10)
        digits += 1
    for i in range(digits - 1, -1, -1):
        out[at + i] = 48 + np.uint8(value % np.uint64(10))
        value //= np.uint64(10)
    return at + digits


@numba.njit(cache=True, nogil=True)
def _signed(value, bits):
    """A `bits`-bit two's-complement field read as unsigned (`_field`), as a signed number."""
    number = np.int64(value)
    return number - (np.int64(1) << bits) if number >> (bits - 1) else number


@numba.njit(cache=True, nogil=True)
def _put(data, at, size, value):
    """data[at:at + size] = `value` (an unsigned number), little endian."""
    for i in range(size):
        data[at + i] = (value >> np.uint64(8 * i)) & np.uint64(0xFF)


_OPS, _BYTES, _FRAME = types.int64[:, ::1], types.uint8[::1], types.Bytes(types.uint8, 1, "C", readonly=True)
_VECTOR, _META = types.float64[::1], types.int64[::1]


def _stamp() -> int:
    """What the compiled calls close over (`jit.stamp`): the files whose numbers and functions they
    compile in (`json_template`'s ops, `json_numbers`, `mcap_append`'s layouts), so a change there
    compiles them again. Only numbers are closed over: a closed-over function makes numba's cache miss
    every time (it cannot key it), so the calls between them go through this module's globals."""
    return jit.stamp(Path(T.__file__), Path(json_numbers.__file__), Path(mcap_append.__file__))


def _compile_render():
    """The renderer (see `Renderer`)."""
    stamp = _stamp()
    signature = types.int64(_OPS, _BYTES, _VECTOR, _VECTOR, _FRAME, _BYTES, types.int64)

    @numba.njit(signature, cache=True, nogil=True)
    def render(ops, literals, main, extra, frame, out, at):
        """The template `ops` / `literals` into out[at:], reading main, extra and a MAVLink 2 `frame`; the end."""
        if stamp < 0:  # never: the stamp is in the cache's key only
            return at
        end = T.PAYLOAD + frame[1] if len(frame) > 1 else 0
        for k in range(ops.shape[0]):
            op, a, b = ops[k, 0], ops[k, 1], ops[k, 2]
            if op == T.LIT:
                out[at:at + b] = literals[a:a + b]
                at += b
            elif op == T.F64:
                at = write_double(out, at, main[a])
            elif op == T.EXTRA:
                at = write_double(out, at, extra[a])
            elif op == T.EXTRA_INT:
                at = write_int(out, at, np.int64(extra[a]))
            elif op == T.ROT:  # R(q) v's component b, as `Rquat_times` computes it
                eta, e1, e2, e3 = main[a], main[a + 1], main[a + 2], main[a + 3]
                x, y, z = main[a + 4], main[a + 5], main[a + 6]
                c1, c2, c3 = e2 * z - e3 * y, e3 * x - e1 * z, e1 * y - e2 * x
                if b == 0:
                    value = x + 2.0 * (eta * c1 + e2 * c3 - e3 * c2)
                elif b == 1:
                    value = y + 2.0 * (eta * c2 + e3 * c1 - e1 * c3)
                else:
                    value = z + 2.0 * (eta * c3 + e1 * c2 - e2 * c1)
                at = write_double(out, at, value)
            else:
                limit = end if a >= T.PAYLOAD else len(frame)
                if op == T.U8:
                    at = write_int(out, at, np.int64(_field(frame, a, 1, limit)))
                elif op == T.U16:
                    at = write_int(out, at, np.int64(_field(frame, a, 2, limit)))
                elif op == T.U32:
                    at = write_int(out, at, np.int64(_field(frame, a, 4, limit)))
                elif op == T.U64:
                    at = _write_uint(out, at, _field(frame, a, 8, limit))
                elif op == T.I8:
                    at = write_int(out, at, _signed(_field(frame, a, 1, limit), 8))
                elif op == T.I16:
                    at = write_int(out, at, _signed(_field(frame, a, 2, limit), 16))
                elif op == T.I32:
                    at = write_int(out, at, _signed(_field(frame, a, 4, limit), 32))
                elif op == T.I64:
                    at = write_int(out, at, np.uint64(_field(frame, a, 8, limit)).view(np.int64))
                elif op == T.F32:
                    at = write_double(out, at, np.float64(np.uint32(_field(frame, a, 4, limit)).view(np.float32)))
                else:  # F64_AT
                    at = write_double(out, at, np.uint64(_field(frame, a, 8, limit)).view(np.float64))
        return at

    return render


render = _compile_render()


@numba.njit(cache=True, nogil=True)
def _record(data, meta, marks, channel, log_time, publish_time, at, end, layout):
    """The Message record whose data is data[at + head:end] (written): its head and its mark, `layout` =
    (head, fixed, opcode, fill, marks): mcap_append's record layout and OpenChunk's meta slots."""
    head, fixed, opcode, fill_at, marks_at = layout
    _put(data, at, 1, np.uint64(opcode))
    _put(data, at + 1, 8, np.uint64(end - at - head + fixed))
    _put(data, at + 9, 2, np.uint64(channel))
    _put(data, at + 11, 4, np.uint64(0))
    _put(data, at + 15, 8, np.uint64(log_time))
    _put(data, at + 23, 8, np.uint64(publish_time))
    k = meta[marks_at]
    marks[3 * k], marks[3 * k + 1], marks[3 * k + 2] = channel, log_time, at
    meta[marks_at], meta[fill_at] = k + 1, end


@numba.njit(cache=True, nogil=True)
def _room(data, meta, marks, size, messages, fill_at, marks_at):
    return meta[fill_at] + size <= data.shape[0] and 3 * (meta[marks_at] + messages) <= marks.shape[0]


def _compile_records():
    """The two record writers: a frame's (`frame_records`), a rendered state's (`rendered_record`)."""
    stamp = _stamp()
    head, fixed, opcode = mcap_append.MESSAGE_HEAD.size, mcap_append.FIXED, int(mcap_append.Opcode.MESSAGE)
    fill_at, marks_at, number = mcap_append.FILL, mcap_append.MARKS, T.MAX_NUMBER
    layout = (head, fixed, opcode, fill_at, marks_at)
    magic, signed, signature_len = 0xFD, 1, 13  # MAVLink 2's start byte, incompat flag "signed", signature length
    bytes_t, meta_t = _BYTES, _META

    @numba.njit(types.int64(bytes_t, meta_t, meta_t, _FRAME, types.int64, types.int64, types.int64, types.int64,
                            types.int64, _OPS, bytes_t, types.int64, types.int64), cache=True, nogil=True)
    def frame_records(data, meta, marks, frame, msgid, size, extra, raw, copy, ops, literals, log_time, publish_time):
        """A frame's two messages: its bytes on channel `raw`, its JSON copy (the template) on `copy`,
        WRITTEN; FULL, nothing written, if the open chunk has no room (`OpenChunk.grow`); NOT_WHOLE if it
        is not a whole MAVLink 2 frame of message `msgid` (payload `size`, CRC `extra`) whose CRC is right
        (the checks of `lean.unpacked`: its copy is then the general path's business)."""
        if stamp < 0:  # never: the stamp is in the cache's key only
            return NOT_WHOLE
        n = len(frame)
        if n < 12 or frame[0] != magic or (frame[7] | frame[8] << 8 | frame[9] << 16) != msgid:
            return NOT_WHOLE
        length = frame[1]
        if length != n - (12 + signature_len if frame[2] & signed else 12) or length > size:
            return NOT_WHOLE
        if _crc(frame, 1, 10 + length, extra) != (frame[10 + length] | frame[11 + length] << 8):
            return NOT_WHOLE
        if not _room(data, meta, marks, 2 * head + n + literals.shape[0] + number * ops.shape[0], 2, fill_at, marks_at):
            return FULL
        at = meta[fill_at]
        for i in range(n):
            data[at + head + i] = frame[i]
        _record(data, meta, marks, raw, log_time, publish_time, at, at + head + n, layout)
        at = meta[fill_at]
        _record(data, meta, marks, copy, log_time, publish_time, at,
                render(ops, literals, np.empty(0), np.empty(0), frame, data, at + head), layout)
        return WRITTEN

    @numba.njit(types.boolean(bytes_t, meta_t, meta_t, types.int64, _OPS, bytes_t, _VECTOR, _VECTOR, types.int64,
                              types.int64), cache=True, nogil=True)
    def rendered_record(data, meta, marks, channel, ops, literals, main, extra, log_time, publish_time):
        """A message on `channel` whose JSON is the template's over `main` and `extra`; False as above."""
        if stamp < 0:  # never: the stamp is in the cache's key only
            return False
        if not _room(data, meta, marks, head + literals.shape[0] + number * ops.shape[0], 1, fill_at, marks_at):
            return False
        at = meta[fill_at]
        _record(data, meta, marks, channel, log_time, publish_time, at,
                render(ops, literals, main, extra, _NO_FRAME, data, at + head), layout)
        return True

    return frame_records, rendered_record


class Renderer:
    """A template ready for the compiled call: `renderer(main, extra, frame)` is `template.render(...)`'s
    bytes (the arguments as numpy float64 arrays and bytes). `on` and `checked` are its user's: whether
    it is still used, and whether its output was found equal to the general path's."""

    __slots__ = ("ops", "literals", "size", "_out", "on", "checked")

    def __init__(self, template: T.Template):
        self.ops, self.literals, self.size = template.ops, template.literals, template.size
        self._out = np.empty(template.size, dtype=np.uint8)
        self.on, self.checked = True, False

    def __call__(self, main=_EMPTY, extra=_EMPTY, frame: bytes = b"") -> bytes:
        return self._out[:render(self.ops, self.literals, main, extra, frame, self._out, 0)].tobytes()


frame_records, rendered_record = _compile_records()


def _compile_step():
    """`step_records` (calls the two record writers above through this module's globals)."""
    stamp = _stamp()
    bytes_t, meta_t = _BYTES, _META

    @numba.njit(types.int64(bytes_t, meta_t, meta_t, _FRAME, meta_t, _OPS, bytes_t, _FRAME, meta_t, _OPS, bytes_t,
                            meta_t, _OPS, bytes_t, _VECTOR, _VECTOR, _OPS, bytes_t, _VECTOR, _VECTOR, meta_t),
                cache=True, nogil=True)
    def step_records(data, meta, marks, frame_a, a, ops_a, literals_a, frame_b, b, ops_b, literals_b, channels,
                     ops_c, literals_c, main_c, extra_c, ops_d, literals_d, main_d, extra_d, times):
        """A lockstep step's messages in their order, as its calls would write them one by one: frame a's
        two (`frame_records` with a = msgid, size, extra, raw, copy), frame b's, the rendered message c
        on channels[0] and, if ops_d is not empty, d on channels[1], at log times times[0:4], published
        at times[4]. Returns how many of the four calls were written: the rest is the caller's, in order
        (a frame not whole, a chunk without room)."""
        if stamp < 0:  # never: the stamp is in the cache's key only
            return 0
        publish = times[4]
        if frame_records(data, meta, marks, frame_a, a[0], a[1], a[2], a[3], a[4], ops_a, literals_a, times[0],
                         publish) != WRITTEN:
            return 0
        if frame_records(data, meta, marks, frame_b, b[0], b[1], b[2], b[3], b[4], ops_b, literals_b, times[1],
                         publish) != WRITTEN:
            return 1
        if not rendered_record(data, meta, marks, channels[0], ops_c, literals_c, main_c, extra_c, times[2], publish):
            return 2
        if ops_d.shape[0] and not rendered_record(data, meta, marks, channels[1], ops_d, literals_d, main_d, extra_d,
                                                  times[3], publish):
            return 3
        return 4

    return step_records


step_records = _compile_step()
