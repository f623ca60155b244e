import shutil
import subprocess
import tempfile
from pathlib import Path

import background
import pytest

from fmu_src.build import cached_fmu

BACKGROUND = pytest.StashKey[subprocess.Popen]()
COLD_RUN = pytest.StashKey[Path]()
# the test files that compile numba's kernels from a cold cache first
WARM_NUMBA_FOR = {"test_batch.py", "test_bench_speed.py", "test_bridge_compiled_answer.py", "test_fast_kernel.py",
                  "test_json_numbers.py", "test_compiled_log.py"}


@pytest.fixture(scope="session")
def built_fmu():
    """The plant FMU of the current sources (built once into the cache)."""
    return cached_fmu()


def pytest_collection_finish(session):
    """The slowest set-ups start in the background as soon as the suite knows it needs them (see
    `background`): the numba kernels, the cold fast-kernel run and the multi-platform FMUs. `cold_fast_run` and
    `cross_built` wait for them."""
    warm = any(item.path.name in WARM_NUMBA_FOR for item in session.items)
    cold = any("fast_run" in getattr(item, "fixturenames", ()) for item in session.items)
    cross = any(item.path.name == "test_fmu_platforms.py" for item in session.items)
    out = Path(tempfile.mkdtemp(prefix="uuv-cold-fast-")) if cold else None
    child = background.start(warm, out, cross)
    if child is not None:
        session.config.stash[BACKGROUND] = child
    if out is not None:
        session.config.stash[COLD_RUN] = out


def pytest_unconfigure(config):
    child = config.stash.get(BACKGROUND, None)
    if child is not None and child.poll() is None:  # the session ended first (-x, Ctrl-C)
        child.kill()
        child.wait()
    out = config.stash.get(COLD_RUN, None)
    if out is not None:
        shutil.rmtree(out, ignore_errors=True)


@pytest.fixture(scope="module")
def cold_fast_run(request):
    """The background's cold fast-kernel run: (its folder, its summary), or None if it failed."""
    out = request.config.stash.get(COLD_RUN, None)
    summary = background.cold_run_result(request.config.stash.get(BACKGROUND, None), out)
    return None if summary is None else (out, summary)


@pytest.fixture(scope="session")
def cross_built(request):
    """Waits for the background cross-build, if this session started one."""
    child = request.config.stash.get(BACKGROUND, None)
    if child is not None:
        child.wait()
