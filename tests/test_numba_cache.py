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
