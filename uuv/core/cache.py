"""Where the project keeps what it can make again: the built FMUs, numba's machine code, the signing
timestamps' leases. One root, UUV_COSIM_CACHE (default: $XDG_CACHE_HOME/uuv-cosim, else
~/.cache/uuv-cosim), so a test or a sweep worker can point every cache elsewhere at once."""

import os
from pathlib import Path


def cache_root() -> Path:
    root = os.environ.get("UUV_COSIM_CACHE") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"),
                                                      "uuv-cosim")
    return Path(root)
