"""What the two processes' compiled paths share (issue 14): numba with its machine code cached under
UUV_COSIM_CACHE/numba, MAVLink's frame CRC for compiled code, and the stamp that makes a cached
caller follow a change in a file it calls into (or, for a module of plain functions, `forget_stale`).
Importing this module does not import numba.

Why a stamp: numba's cache keys a function on its own file only; a cached function that calls into
another file keeps the old callee's code after that file changes. A caller closes over `stamp(files)`
(closed-over numbers are part of the cache's key), so a change in one of them compiles it again.
"""

import hashlib
import os
from pathlib import Path

import numpy as np

from uuv.core.cache import cache_root
from uuv.core.errors import UserError

MISSING = "[controller] kernel = 'fast' needs numba: pip install 'uuv-cosim[fast]' (or use kernel = 'reference')"


def load_numba(missing: type[UserError] = UserError):
    """numba, its on-disk cache under UUV_COSIM_CACHE/numba (unless NUMBA_CACHE_DIR says otherwise), even
    when numba was imported before (its config re-read here); `missing(MISSING)` raised without it. Why:
    numba reads NUMBA_CACHE_DIR once at import; a process that imported it first (a notebook, or a test's
    `importorskip`) cached its kernels next to the sources while the sweep's worker processes, started
    fresh, looked in UUV_COSIM_CACHE/numba and each compiled the batched loop again (measured: a 12-run
    sweep test took 296 s with the workers' cache cold, 30 s warm, at a load average of 7-10)."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_root() / "numba"))
    try:
        import numba
    except ImportError:
        raise missing(MISSING) from None
    numba.core.config.reload_config()  # a no-op unless a NUMBA_ variable changed since numba read them
    return numba


def stamp(*files: Path) -> int:
    """A hash of `files`' sources (this module's own included), for a cached caller to close over."""
    digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in (__file__, *files)))
    return int.from_bytes(digest.digest()[:7], "little")


def forget_stale(module_file: str | Path, *files: Path) -> None:
    """Before a module's cached numba functions load (call it at the module's top, numba loaded): when
    `files`, the other files whose code or constants they compile in, changed since the last time, the
    module's cache index is removed, and numba compiles its functions again. Why: numba keys a cached
    function on its own file's time and size and on its bytecode, never on the globals it reads from
    another file, so a `git checkout` or `git pull` that changed only `fast.py`'s layout (or only the
    kernel, for the batched runner) kept the cached copies, the old slots inside. For a module of plain
    functions; a function made by a factory closes over `stamp(files)` instead. The stamp is recorded
    beside the index, `<module>.sources`; a cache that cannot be written is left as numba leaves it."""
    marker, current = sources_marker(module_file), str(stamp(*files))
    cache_dir, module = marker.parent, Path(module_file).stem
    try:
        if marker.read_text() == current:
            return
    except OSError:
        pass  # none recorded yet: the cache may be from before the stamp, so it goes too
    try:
        for index in cache_dir.glob(f"{module}.*.nbi"):
            index.unlink(missing_ok=True)
        cache_dir.mkdir(parents=True, exist_ok=True)
        marker.write_text(current)
    except OSError:
        pass


def sources_marker(module_file: str | Path) -> Path:
    """Where `forget_stale` records the stamp of a module's other files: beside the module's cache index,
    in numba's cache directory for its folder (numba's own naming of that directory)."""
    import numba  # loaded by the caller, with the project's cache (`load_numba`)
    from numba.core.caching import _CacheLocator

    module_file = Path(module_file)
    cache_dir = (Path(numba.config.CACHE_DIR) / _CacheLocator.get_suitable_cache_subpath(str(module_file))
                 if numba.config.CACHE_DIR else module_file.parent / "__pycache__")
    return cache_dir / f"{module_file.stem}.sources"


def crc(data, start, end, extra):
    """CRC-16/MCRF4XX of data[start:end] then `extra` (MAVLink's X.25 `crc_accumulate`; `lean` uses
    fastcrc's). Plain Python: each compiled caller wraps it, `numba.njit(cache=True, nogil=True)(crc)`,
    and closes over `stamp()`."""
    value = 0xFFFF
    for i in range(start, end + 1):
        byte = data[i] if i < end else extra
        tmp = (byte ^ (value & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        value = ((value >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return value


def _root_bits(p: int, k: int) -> int:
    """The first 32 bits of the fractional part of p ** (1 / k), exactly (FIPS 180-4's constants)."""
    scaled = p << (32 * k)
    x = int(p ** (1 / k) * 2 ** 32)  # within a few units of the k-th root of `scaled`
    while x ** k > scaled:
        x -= 1
    while (x + 1) ** k <= scaled:
        x += 1
    return x & 0xFFFFFFFF


_PRIMES = [p for p in range(2, 312) if all(p % d for d in range(2, int(p ** 0.5) + 1))]  # the first 64
SHA256_K = np.array([_root_bits(p, 3) for p in _PRIMES], dtype=np.int64)
SHA256_H = np.array([_root_bits(p, 2) for p in _PRIMES[:8]], dtype=np.int64)


def signature(key, data, end, out, at):
    """out[at:at + 6] = the first 6 bytes of SHA-256(key + data[:end]): a MAVLink 2 frame's signature
    (the key, then the frame up to its timestamp's end). SHA-256 (FIPS 180-4) in 64-bit integers
    masked to 32 bits, the message read in place through its padding: no copy of key + frame. Why here:
    both processes' compiled answers check a frame's signature and sign their own inside their one
    call (hashlib from Python cost ~11-16 us of each critical path, measured in place); they call it
    through `uuv.mavlink.sha256.signature`, which uses libcrypto's SHA-256 where the process has it
    (~6x faster) and this where it has not. Plain Python like `crc`: each compiled caller wraps it.
    `out` may be `data`'s buffer, past `end`."""
    mask, length = 0xFFFFFFFF, key.shape[0] + end
    blocks = (length + 72) // 64  # the message, the 0x80 byte and its 64-bit length
    h = SHA256_H.copy()
    w = np.empty(64, dtype=np.int64)
    for block in range(blocks):
        for t in range(16):
            word = 0
            for j in range(4):
                i = block * 64 + 4 * t + j
                if i < key.shape[0]:
                    byte = np.int64(key[i])
                elif i < length:
                    byte = np.int64(data[i - key.shape[0]])
                elif i == length:
                    byte = 0x80
                elif i >= blocks * 64 - 8:
                    byte = ((8 * length) >> (8 * (blocks * 64 - 1 - i))) & 0xFF
                else:
                    byte = 0
                word = (word << 8) | byte
            w[t] = word
        for t in range(16, 64):
            x, y = w[t - 15], w[t - 2]
            s0 = (((x >> 7) | (x << 25)) ^ ((x >> 18) | (x << 14))) & mask ^ (x >> 3)
            s1 = (((y >> 17) | (y << 15)) ^ ((y >> 19) | (y << 13))) & mask ^ (y >> 10)
            w[t] = (w[t - 16] + s0 + w[t - 7] + s1) & mask
        a, b, c, d, e, f, g, hh = h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7]
        for t in range(64):
            s1 = (((e >> 6) | (e << 26)) ^ ((e >> 11) | (e << 21)) ^ ((e >> 25) | (e << 7))) & mask
            choice = (e & f) ^ (~e & g)
            t1 = (hh + s1 + choice + SHA256_K[t] + w[t]) & mask
            s0 = (((a >> 2) | (a << 30)) ^ ((a >> 13) | (a << 19)) ^ ((a >> 22) | (a << 10))) & mask
            t2 = (s0 + ((a & b) ^ (a & c) ^ (b & c))) & mask
            hh, g, f, e, d, c, b, a = g, f, e, (d + t1) & mask, c, b, a, (t1 + t2) & mask
        for i, v in enumerate((a, b, c, d, e, f, g, hh)):
            h[i] = (h[i] + v) & mask
    for i in range(6):
        out[at + i] = (h[i // 4] >> (24 - 8 * (i % 4))) & 0xFF


# io slots of a compiled path that checks and signs (`Signing.prepare_compiled` fills the first four,
# `verified` the fifth): the stream's last timestamp (-1: not seen yet), the floor, the kept window's
# limit, the answer's timestamp, the frame's timestamp; then, from SIGN_SHA256, the three addresses of
# `uuv.mavlink.sha256.calls()`, set once by the path's owner
SIGN_LAST, SIGN_FLOOR, SIGN_LIMIT, SIGN_OUT, SIGN_IN, SIGN_SHA256 = range(6)
SIGN_SLOTS = SIGN_SHA256 + 3


def verified(frame, n, digest, io, at):
    """Whether the signed frame[:n], whose signature `digest` should be (`signature` of it), passes as
    `Signing.verdict` passes the next frame of a stream it has seen, with its timestamp and the answer's
    within the kept window (`Signing.cover` would not write first): then io[at + SIGN_IN] = its
    timestamp. False leaves the frame to the general path (a new stream, a refusal, a window to write),
    nothing moved. Plain Python like `crc`."""
    differ = 0
    timestamp = np.int64(0)
    for i in range(6):
        differ |= digest[i] ^ frame[n - 6 + i]
        timestamp |= np.int64(frame[n - 12 + i]) << (8 * i)
    last, limit = io[at + SIGN_LAST], io[at + SIGN_LIMIT]
    if (differ or last < 0 or timestamp <= last or timestamp <= io[at + SIGN_FLOOR] or timestamp > limit
            or io[at + SIGN_OUT] > limit):
        return False
    io[at + SIGN_IN] = timestamp
    return True
