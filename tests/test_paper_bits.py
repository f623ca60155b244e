"""The paper's four runs, bit for bit (issue 12: "`uuv paper`'s four runs are unchanged bit for bit"; the
project's rule that every extension is a switch whose default keeps them).

The digests below are of every series `uuv.simulate` returns for each run (sorted by name: name, dtype,
shape, bytes), recorded from 8f7e5bb's runs, which every later head has reproduced (README: "bit for bit").
A change that moves any series by one bit in any of the four runs fails here.

Bits depend on the machine's kernels as well as on the code: numpy and OpenBLAS pick their vector kernels
from the CPU at run time, and a kernel of another width sums in another order (measured: with
OpenBLAS's Prescott kernels, `OPENBLAS_CORETYPE=Prescott`, all four runs' digests differ). So the runs are flown in a
child process with the kernels pinned to the recording machine's (numpy's AVX2 dispatch, OpenBLAS's Haswell
kernels), which any x86-64 CPU with AVX2 and FMA can run; on one without them the test is skipped, saying
why. What else the bits rest on is pinned by constraints.txt (numpy above all) and the FMU's flags
(`fmu_src/build.py`: no FP contraction, no fast-math)."""
import hashlib
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PAPER_RUNS = {
    "paper_teb": "77125b63c6eafb93282045d891a463c87db23b43514f3d78937b0d6718c7a85c",
    "paper_bgf": "753c5f12aea2638c11fc58b1b3fc8d0da836ac42c9ec441e82a657cf308986bc",
    "paper_scaling": "846221d88e3e27ba3312b2145ee0a0fce12e218d1bf55ec3e0995e286f08a8ea",
    "station_keeping": "0978fdc86fc96ecda4de5c1eb8fe69236a3b3287d1f94f614cc8d7ea7382a2e5",
}
# The recording machine's kernels, named for any x86-64: numpy without its AVX-512 groups, OpenBLAS's Haswell.
PINNED_KERNELS = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR", "OPENBLAS_CORETYPE": "Haswell"}

FLY = ("import json, sys; sys.path.insert(0, sys.argv[1]); import uuv; from test_paper_bits import digest_of; "
       "print(json.dumps({name: digest_of(uuv.simulate(name).series) for name in sys.argv[2:]}))")


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as info:
            return next((set(line.split(":", 1)[1].split()) for line in info if line.startswith("flags")), set())
    except OSError:
        return set()


def digest_of(series) -> str:
    """SHA-256 of every series (sorted by name: name, dtype, shape, bytes): what FLY prints per run in the child,
    and what the digests above were recorded from (8f7e5bb's saved .npz)."""
    h = hashlib.sha256()
    for name in sorted(series):
        a = np.ascontiguousarray(series[name])
        h.update(f"{name} {a.dtype.str} {a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


@pytest.mark.slow
def test_the_paper_runs_are_bit_for_bit_the_recorded_ones():
    if platform.machine() != "x86_64" or not {"avx2", "fma"} <= _cpu_flags():
        pytest.skip(f"the recorded kernels need x86-64 with AVX2 and FMA; this is {platform.machine()} "
                    "without them: the bits of another kernel are not the recorded ones")
    env = {**os.environ, **PINNED_KERNELS}
    flown = subprocess.run([sys.executable, "-c", FLY, str(Path(__file__).parent), *PAPER_RUNS], env=env, capture_output=True, text=True,
                           timeout=600)
    assert flown.returncode == 0, flown.stderr[-2000:]
    digests = json.loads(flown.stdout.splitlines()[-1])
    moved = [name for name, recorded in PAPER_RUNS.items() if digests[name] != recorded]
    assert not moved, f"not bit for bit any more: {moved} (a default changed; an extension must be a switch)"


def test_the_digest_sees_one_bit():
    """The digest is of every bit: one ulp in one sample of one series changes it."""
    series = {"pos": np.linspace(0.0, 1.0, 30).reshape(10, 3), "t": np.arange(10) * 0.01}
    moved = {**series, "pos": series["pos"].copy()}
    moved["pos"][7, 1] = np.nextafter(moved["pos"][7, 1], 2.0)
    assert digest_of(series) != digest_of(moved) and digest_of(series) == digest_of(dict(reversed(series.items())))
