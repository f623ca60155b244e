"""Memory stays flat over a long lockstep run (issue 11, item 8): hardware-in-the-loop runs last hours.

Measured on real processes (`uuv bridge` and `uuv controller` over UDP): the RSS of each once warmed
up (8 s flown) and again late in the flight (64 s of 70), as a ratio, each while the run waits at that
step (`cosim.Relay` holds the controller's commands: reading the growing log could find 64 s after the end); the run's last moments (the
summary, the log's index) are left out: they cost ~1 MB once, not per step. Earlier tracemalloc diffs
found the controller's timing reservoirs growing 32 B a sample (x1.0076 from 10 s to 50 s, bounded
since) and the bridge's /scene path, which still grows until 200 s by design (at most 2000 points;
the /scene message built from it takes 0.43 KB a point while it is encoded): x1.0016-x1.0018 here.

The controller flies with its allocations traced (PYTHONTRACEMALLOC=1, one frame), which slows its
allocation-heavy log writing more than its loop: its log falls behind its idle time every time, as it
did by chance on a loaded machine (x1.0001-x1.028 between runs). Its queue used to take up to 4096
entries (~1 KB each) and the pages they held stayed resident: here x1.046, x1.022, x1.115 with backlogs
of 1089, 2259, 1390 (load 10-12 on 2 cores); now the caller writes one entry for each one it queues
beyond IDLE_MAX_QUEUE: x1.0003, x1.0007, x1.0003, backlog 64.
"""

import os

import numpy as np
import pytest

from cosim import Processes, Relay
from robust import rss_kb
from uuv.runlog.reader import read_run
from uuv.runlog.writer import IDLE_MAX_QUEUE, LOCKSTEP_WRITE_EVERY, STEP_MESSAGES
from uuv.scenario import load_scenario

WARM_S, LATE_S, DURATION_S = 8.0, 64.0, 70.0  # 7000 steps at dt = 10 ms
HOLDS = 5  # RSS read at 5 held steps, WARM_S to LATE_S evenly: the growth is their Theil-Sen slope (`growth`)
# From WARM_S to LATE_S; before: see the docstring. With coverage measuring the children
# (`pytest --cov`) the new code grew x1.0032-1.0060 (controller) and up to x1.0082 (bridge), x1.0006-1.0015 and
# x1.0015-1.0024 without; the old code's controller x1.022-1.115 fails either way. A leak grows every
# increment alike; one jump (an arena of Python's allocator, ~1 MB once: the bridge's 49.34 -> 49.98 MB,
# x1.013, in one full suite of three, x1.0017-1.0019 in seven runs alone) moves one increment only, and
# the allocator's ups and downs (the controller's 70.75 -> 70.69 -> 71.19 -> 70.72 -> 71.24 MB in one full suite:
# x1.0125 as 4 x the median increment, x1.0042 as the slope) move few of the ten slopes between pairs of reads.
# But a jump in mid-run moves 6 of the 10 slopes: the bridge's 49.39 -> 49.70 -> 49.45 -> 49.71 -> 50.13 MB
# read x1.0133 in one full suite of four against the 1.012 it had over 8-34 s (x1.0016-1.0024 alone, the
# same code). So the window is 8-64 s and the bounds were scaled with it (x 56 / 26): a leak of a given
# size a step reads as before, and one jump of up to ~1.2 MB (the bridge) fits.
WINDOW_SCALE = (LATE_S - WARM_S) / 26.0
BOUNDS = {"controller": 1 + 0.010 * WINDOW_SCALE, "bridge": 1 + 0.012 * WINDOW_SCALE}


def growth(kb: list) -> float:
    """RSS at the last read over the first, of a straight line through the reads: (HOLDS - 1) times the
    median slope between every pair of them (Theil-Sen), over the first read. A leak moves every slope."""
    n = len(kb)
    slopes = [(kb[j] - kb[i]) / (j - i) for i in range(n) for j in range(i + 1, n)]
    return 1 + (n - 1) * float(np.median(slopes)) / kb[0]


def _rss(pid):
    try:
        return rss_kb(pid)
    except (OSError, AssertionError):  # ended: no /proc entry, or a zombie's without VmRSS
        return None


def test_the_growth_sees_a_leak_not_the_allocators_ups_and_downs():
    """A steady leak of 0.5 MB between reads reads as its whole 2 MB; the series that failed a full suite
    as 4 x the median increment (x1.0125) reads within the controller's bound, and the bridge's jump within its."""
    assert growth([1000.0, 1500.0, 2000.0, 2500.0, 3000.0]) == pytest.approx(3.0)
    assert growth([70.75, 70.69, 71.19, 70.72, 71.24]) < BOUNDS["controller"]
    assert growth([70.75, 70.69, 71.19, 71.72, 72.24]) > BOUNDS["controller"]  # the same, then growing
    assert growth([49.39, 49.70, 49.45, 49.71, 50.13]) < BOUNDS["bridge"]  # the jump that failed at 8-34 s


@pytest.mark.slow
@pytest.mark.parametrize("kernel", ["reference", "fast"])
def test_rss_stays_flat_over_a_long_lockstep_run(tmp_path, kernel):
    """Both kernels: the fast one's logs are written every LOCKSTEP_WRITE_EVERY steps, their queue
    bounded by that many steps' messages (`RunLog`'s `write_every`), the reference one's by IDLE_MAX_QUEUE."""
    scenario = tmp_path / "paper_bgf.toml"
    scenario.write_text(load_scenario("paper_bgf").updated({"controller.kernel": kernel}).toml())
    relays = []
    run = Processes(tmp_path, str(scenario), DURATION_S, controller_env=os.environ | {"PYTHONTRACEMALLOC": "1"},
                    via=Relay.via(relays))
    pids = {"bridge": run.bridge.pid, "controller": run.controller.pid}
    series = {who: [] for who in pids}
    for k, at_s in enumerate(np.linspace(WARM_S, LATE_S, HOLDS)):
        relays[0].hold_after(round(at_s / 0.01), 120 if k == 0 else 300)  # the run waits while it is measured
        for who, pid in pids.items():
            series[who].append(_rss(pid))
        relays[0].release()
    assert None not in [kb for values in series.values() for kb in values], f"a process ended early: {series}"
    assert run.wait(300) == (0, 0)
    relays[0].stop()
    ratios = {who: growth(kb) for who, kb in series.items()}
    backlog = {who: int(read_run(tmp_path / f"{who}.mcap").metadata["log_stats"]["max_backlog"]) for who in pids}
    print(f"\nRSS from {WARM_S:g} s to {LATE_S:g} s of {DURATION_S:g} s: " + ", ".join(
        f"{who} {' -> '.join(f'{kb / 1024:.2f}' for kb in series[who])} MB (x{ratios[who]:.4f}, max backlog "
        f"{backlog[who]})" for who in pids))
    assert all(ratio < BOUNDS[who] for who, ratio in ratios.items()), ratios
    bound = IDLE_MAX_QUEUE if kernel == "reference" else LOCKSTEP_WRITE_EVERY * STEP_MESSAGES
    assert all(depth <= bound for depth in backlog.values()), backlog
