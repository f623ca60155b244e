"""The fast kernels' machine code goes to UUV_COSIM_CACHE/numba in every process, numba imported first
or not: the sweep's fresh worker processes look there, so a parent that cached elsewhere (numba's
in-tree __pycache__) left them compiling the batched loop again, each one (tests/test_batch.py's
sweep took 448 s that way under load)."""

import os
import subprocess
import sys

import pytest

pytest.importorskip("numba")

PROBE = "import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n"


@pytest.mark.slow
@pytest.mark.parametrize("numba_first", [True, False])
def test_cached_code_goes_to_the_projects_cache_whoever_imported_numba_first(tmp_path, numba_first):
    (tmp_path / "probe.py").write_text(PROBE)
    code = ("import sys\n" + ("import numba\n" if numba_first else "") +
            "from controller.fast import _numba\n_numba()\nimport probe\nassert probe.twice(21) == 42\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(UUV_COSIM_CACHE=str(tmp_path / "cache"), PYTHONPATH=os.pathsep.join([str(tmp_path), os.getcwd()]))
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    cached = [f for _, _, files in os.walk(tmp_path / "cache" / "numba") for f in files]
    assert any(f.startswith("probe.twice") and f.endswith(".nbi") for f in cached), cached
    in_tree = tmp_path / "__pycache__"  # where numba caches without NUMBA_CACHE_DIR
    assert not any(f.suffix in (".nbi", ".nbc") for f in in_tree.iterdir()) if in_tree.exists() else True


KERNEL = """import os
from pathlib import Path

from uuv.mavlink.jit import forget_stale, load_numba

numba = load_numba()
import layout
from layout import SLOT

if os.environ.get("FORGET") == "1":
    forget_stale(__file__, Path(layout.__file__))


@numba.njit(cache=True)
def slot():
    return SLOT
"""


@pytest.mark.slow
def test_a_module_forgets_its_cache_when_a_file_it_compiles_in_changes(tmp_path):
    """numba keys a cached function on its own file and bytecode, not on a constant it imports from
    another file: changed there, the cached copy keeps the old value. `forget_stale` (the fast kernel's
    and the batched runner's) notices the change and numba compiles again; unchanged, the cache stays."""
    (tmp_path / "layout.py").write_text("SLOT = 1\n")
    (tmp_path / "kernel.py").write_text(KERNEL)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(UUV_COSIM_CACHE=str(tmp_path / "cache"), PYTHONPATH=os.pathsep.join([str(tmp_path), os.getcwd()]))

    def slot(forget: bool) -> int:
        done = subprocess.run([sys.executable, "-c", "import kernel; print(kernel.slot())"], capture_output=True,
                              text=True, timeout=120, env=env | {"FORGET": "1" if forget else "0"})
        assert done.returncode == 0, done.stderr
        return int(done.stdout)

    def index():
        (found,) = (tmp_path / "cache" / "numba").glob("*/kernel.slot-*.nbi")
        return found.stat().st_mtime_ns

    assert slot(forget=True) == 1
    (tmp_path / "layout.py").write_text("SLOT = 2\n")
    assert slot(forget=False) == 1  # numba's own cache: stale
    assert slot(forget=True) == 2
    written = index()
    assert slot(forget=True) == 2 and index() == written  # nothing changed: loaded, not compiled again


@pytest.mark.slow
def test_the_kernels_record_the_files_they_compile_in():
    """The fast kernel forgets its cache on a change of `fast.py` (its layout); the batched runner on a
    change of `fast.py`, the kernel or `c_call` (the markers `forget_stale` keeps, for this checkout)."""
    from pathlib import Path

    from controller import _batch_kernel, _fast_kernel, fast
    from uuv.core import native
    from uuv.mavlink.jit import sources_marker, stamp
    kernel, batch = Path(_fast_kernel.__file__), Path(_batch_kernel.__file__)
    assert sources_marker(kernel).read_text() == str(stamp(Path(fast.__file__)))
    assert sources_marker(batch).read_text() == str(stamp(Path(fast.__file__), kernel, Path(native.__file__)))
