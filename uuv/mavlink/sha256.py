"""The SHA-256 of the compiled answers' MAVLink 2 signatures, by the libcrypto that Python's hashlib
loaded, called by address from numba (`uuv.core.native.c_call`); numba's own `jit.signature` where
there is none.

Why: each lockstep step signs two frames and checks two, one of each on each process's critical
path. `jit.signature` (SHA-256 in 64-bit integers, a byte at a time) costs ~2.3 us a 122-byte message
(key + HIL_ACTUATOR_CONTROLS) and ~3 us a 272-byte one (key + ODOMETRY); OpenSSL's SHA256_Init /
Update / Final, which use the CPU's SHA instructions where it has them, ~0.35 and ~0.45 us, called
from a compiled loop on this machine (OpenSSL 3's one-shot `SHA256` fetches its algorithm on each
call: ~1.2-1.6 us). The bytes are the same: `tests/test_compiled_signing.py` holds both to hashlib.

Where: Linux, the library mapped into the process once `_hashlib` is imported (no second OpenSSL is
ever loaded: on macOS a bare `libcrypto` may abort the process). Elsewhere, or if that OpenSSL has
dropped the three deprecated calls, `calls()` gives zeros and `signature` is `jit.signature`'s.
Import this module once numba is loaded with the project's cache (`jit.load_numba`); a cached caller
follows this file, `native.py` and `jit.py` (`jit.stamp` in its closure).
"""

import ctypes
import sys

import numpy as np

from uuv.core.native import c_call

from . import jit

numba = jit.load_numba()

CTX_BYTES = 128  # OpenSSL's SHA256_CTX is 112 bytes (8 + 2 + 16 + 2 unsigned ints), with room to spare
NAMES = ("SHA256_Init", "SHA256_Update", "SHA256_Final")

_numba_signature = numba.njit(cache=True, nogil=True)(jit.signature)


def calls() -> np.ndarray:
    """The addresses of libcrypto's SHA256_Init, SHA256_Update and SHA256_Final (int64), zeros where
    there are none to call (see the module's docstring): what `signature` reads from io."""
    found = np.zeros(len(NAMES), dtype=np.int64)
    if sys.platform != "linux":
        return found
    try:
        import _hashlib  # noqa: F401 -- maps hashlib's libcrypto into the process
        with open("/proc/self/maps") as maps:
            path = next(line.split()[-1] for line in maps if "/libcrypto.so" in line)
        library = ctypes.CDLL(path)
        found[:] = [ctypes.cast(getattr(library, name), ctypes.c_void_p).value for name in NAMES]
    except (ImportError, OSError, StopIteration, AttributeError):
        found[:] = 0
    return found


def signature(io, at, key, data, end, out, out_at):
    """`jit.signature(key, data, end, out, out_at)`'s bytes (out[out_at:out_at + 6] = the first 6 bytes
    of SHA-256(key + data[:end])) by libcrypto's calls at io[at + jit.SIGN_SHA256:] (`calls()`), or by
    `jit.signature` where they are 0. Plain Python like `jit.crc`: each compiled caller wraps it."""
    init = io[at + jit.SIGN_SHA256]
    if init == 0:
        _numba_signature(key, data, end, out, out_at)
        return
    update, final = io[at + jit.SIGN_SHA256 + 1], io[at + jit.SIGN_SHA256 + 2]
    context, digest = np.empty(CTX_BYTES, dtype=np.uint8), np.empty(32, dtype=np.uint8)
    # c_call passes four arguments: those a call does not take are ignored (they go in registers on the
    # x86-64 and AArch64 calling conventions)
    c_call(init, context.ctypes.data, 0, 0, 0)
    c_call(update, context.ctypes.data, key.ctypes.data, key.shape[0], 0)
    c_call(update, context.ctypes.data, data.ctypes.data, end, 0)
    c_call(final, digest.ctypes.data, context.ctypes.data, 0, 0)
    for i in range(6):
        out[out_at + i] = digest[i]
