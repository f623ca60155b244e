"""What the two processes' compiled paths share (issue 14): numba with its machine code cached under
UUV_COSIM_CACHE/numba, MAVLink's frame CRC for compiled code, and the stamp that makes a cached
caller follow a change in a file it calls into. Importing this module does not import numba.

Why a stamp: numba's cache keys a function on its own file only; a cached function that calls into
another file keeps the old callee's code after that file changes. A caller closes over `stamp(files)`
(closed-over numbers are part of the cache's key), so a change in one of them compiles it again.
"""

import hashlib
import os
from pathlib import Path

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
