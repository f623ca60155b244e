import subprocess
import sys

import pytest

from fmu_src.build import cached_fmu

CROSS_BUILD = pytest.StashKey[subprocess.Popen]()


@pytest.fixture(scope="session")
def built_fmu():
    """The plant FMU of the current sources (built once into the cache)."""
    return cached_fmu()


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long runs (many signals, long flights); deselect with -m 'not slow'")


def pytest_collection_finish(session):
    """The multi-platform FMUs start building in the background as soon as the suite knows it needs
    them: on a fresh machine Zig first builds MinGW's C runtime for win64 (121 s of a cold build, the
    other targets 5-7 s each, measured), and the tests before test_fmu_platforms leave a core mostly
    idle (load average ~1.1 on 2 cores during the suite). `cross_built` waits for it; a failed
    background build changes nothing: the fixtures build again and raise as they would have."""
    if any(item.path.name == "test_fmu_platforms.py" for item in session.items):
        session.config.stash[CROSS_BUILD] = subprocess.Popen(
            [sys.executable, "-c", "from fmu_src.build import PLATFORMS, cached_fmu\n"
                                   "for fmi in (2, 3):\n    cached_fmu(fmi, tuple(PLATFORMS))\n"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def pytest_unconfigure(config):
    build = config.stash.get(CROSS_BUILD, None)
    if build is not None and build.poll() is None:  # the session ended first (-x, Ctrl-C)
        build.kill()
        build.wait()


@pytest.fixture(scope="session")
def cross_built(request):
    """Waits for the background cross-build, if this session started one."""
    build = request.config.stash.get(CROSS_BUILD, None)
    if build is not None:
        build.wait()
