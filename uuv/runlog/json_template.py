"""JSON messages of a fixed shape as templates: literal bytes between numbers read from a frame or an
array, rendered by one compiled call (`compiled_log.py`) or, as its reference, by `render` below.

Why (issue 14, the per-step log): each lockstep process writes a few JSON messages a step whose keys
never change -- the lockstep pair's decoded copies, `/controller/state`, `/plant/state`,
`/plant/wrench` -- and building their dicts and encoding them in Python was ~40 % of its log work. A
template is built once from the message's shape; only its numbers are formatted each step.

What a template is: rows of (op, a, b) and the literal bytes they point into. `LIT` copies b literal
bytes from a; `F64` formats main[a], `EXTRA` extra[a], `EXTRA_INT` extra[a] as an integer (exact to
2**53: an error code, a counter); `ROT` is component b of R(q) v with q = main[a:a + 4], v =
main[a + 4:a + 7] (`Rquat_times`, the same operations in the same order); the frame ops read a
little-endian field at byte a of a MAVLink 2 frame (bytes past its payload are zero, as MAVLink 2's
trimmed trailing zeros are). Numbers are written as orjson writes them (`writer.encode_json`: NaN and
infinities as `null`), so a template's bytes are the general path's. That is checked, not assumed:
the log compares a template's first message with the general path's encoding and drops a template
that differs (`writer.RunLog.publish_rendered`, `lean_copy.py`).
"""

import struct

import numpy as np
import orjson

from uuv.core.quaternion import Rquat_times

LIT, F64, EXTRA, EXTRA_INT, ROT, U8, U16, U32, U64, I8, I16, I32, I64, F32, F64_AT = range(15)
_FRAME_OPS = {"uint8_t": (U8, "<B"), "uint16_t": (U16, "<H"), "uint32_t": (U32, "<I"), "uint64_t": (U64, "<Q"),
              "int8_t": (I8, "<b"), "int16_t": (I16, "<h"), "int32_t": (I32, "<i"), "int64_t": (I64, "<q"),
              "float": (F32, "<f"), "double": (F64_AT, "<d")}
_FORMATS = {op: fmt for op, fmt in _FRAME_OPS.values()}
PAYLOAD = 10  # a MAVLink 2 frame's payload starts after its 10-byte header
MAX_NUMBER = 32  # bytes a number takes at most (orjson's longest double is 24)


class Template:
    """A fixed-shape JSON message under construction (`key`, `number`, `array`, ...), then `ops` and
    `literals` (numpy arrays for the compiled renderer) and `size`, the most bytes it can render to."""

    def __init__(self):
        self._ops: list[tuple[int, int, int]] = []
        self._literals = bytearray()
        self._open = True  # before the first member of an object or array: no comma

    # -- building ----------------------------------------------------------------------------------------
    def literal(self, text: bytes) -> None:
        if self._ops and self._ops[-1][0] == LIT and self._ops[-1][1] + self._ops[-1][2] == len(self._literals):
            op, at, size = self._ops.pop()
            self._ops.append((LIT, at, size + len(text)))
        else:
            self._ops.append((LIT, len(self._literals), len(text)))
        self._literals += text

    def _member(self) -> None:
        if not self._open:
            self.literal(b",")
        self._open = False

    def key(self, name: str) -> None:
        self._member()
        self.literal(orjson.dumps(name) + b":")
        self._open = True  # the value follows without a comma

    def value(self, op: int, a: int, b: int = 0) -> None:
        self._member()
        self._ops.append((op, a, b))

    def sliced(self, name: str, op: int, part: slice | int) -> None:
        """`field` of an array's element (an int) or its slice (a list)."""
        if isinstance(part, slice):
            self.field(name, op, part.start, part.stop - part.start)
        else:
            self.field(name, op, part)

    def begin(self, bracket: bytes) -> None:
        self._member()
        self.literal(bracket)
        self._open = True

    def end(self, bracket: bytes) -> None:
        self.literal(bracket)
        self._open = False

    def field(self, name: str, op: int, a: int, length: int | None = None, step: int = 1) -> None:
        """`"name": number`, or with a length `"name": [number, ...]` (a + i * step for the i-th)."""
        self.key(name)
        if length is None:
            self.value(op, a)
            return
        self.begin(b"[")
        for i in range(length):
            self.value(op, a + i * step)
        self.end(b"]")

    # -- built -------------------------------------------------------------------------------------------
    @property
    def ops(self) -> np.ndarray:
        return np.array(self._ops, dtype=np.int64).reshape(-1, 3)

    @property
    def literals(self) -> np.ndarray:
        return np.frombuffer(bytes(self._literals) or b"\0", dtype=np.uint8).copy()

    @property
    def size(self) -> int:
        return len(self._literals) + MAX_NUMBER * sum(op != LIT for op, _, _ in self._ops)

    def render(self, main=(), extra=(), frame: bytes = b"") -> bytes:
        """The message in Python, each number through orjson: the compiled renderer's reference."""
        out = bytearray()
        payload_end = PAYLOAD + frame[1] if len(frame) > 1 else 0
        for op, a, b in self._ops:
            if op == LIT:
                out += self._literals[a:a + b]
            elif op == F64:
                out += orjson.dumps(float(main[a]))
            elif op == EXTRA:
                out += orjson.dumps(float(extra[a]))
            elif op == EXTRA_INT:
                out += b"%d" % int(extra[a])
            elif op == ROT:
                q, v = [float(x) for x in main[a:a + 4]], [float(x) for x in main[a + 4:a + 7]]
                out += orjson.dumps(Rquat_times(q, v)[b])
            else:
                fmt = _FORMATS[op]
                size = struct.calcsize(fmt)
                field = bytes(frame[a:min(a + size, payload_end)] if a >= PAYLOAD else frame[a:a + size])
                number = struct.unpack(fmt, field.ljust(size, b"\0"))[0]
                out += orjson.dumps(number if op in (F32, F64_AT) else int(number))
        return bytes(out)


def frame_template(cls) -> Template | None:
    """The JSON copy of a MAVLink 2 frame of pymavlink message class `cls` (`mavlink_schema.fields_of`:
    the header, then each field in the message's declared order), or None for a class with char or
    byte arrays (their copies are strings or the frame's bytes, left to the general path)."""
    ctypes = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    offsets, at = {}, PAYLOAD
    for name in cls.ordered_fieldnames:  # the wire's order: by type size, extensions last
        if ctypes[name] == "char" or (lengths[name] and ctypes[name] in ("uint8_t", "int8_t")):
            return None
        offsets[name] = at
        at += struct.calcsize(_FRAME_OPS[ctypes[name]][1]) * max(1, lengths[name])
    assert at - PAYLOAD == cls.unpacker.size, f"{cls.msgname}: the field table's layout is not the unpacker's"
    template = Template()
    template.begin(b"{")
    template.key("header")
    template.begin(b"{")
    for name, byte in (("seq", 4), ("sysid", 5), ("compid", 6)):
        template.field(name, U8, byte)
    template.end(b"}")
    for name in cls.fieldnames:
        op, fmt = _FRAME_OPS[ctypes[name]]
        template.field(name, op, offsets[name], lengths[name] or None, struct.calcsize(fmt))
    template.end(b"}")
    return template
