"""Memory stays flat over a long lockstep run (issue 11, item 8): hardware-in-the-loop runs last hours.

Measured on real processes: the RSS of each child of `uuv run` once warmed up (10 s flown) and again
late in the flight (50 s of 60), as a ratio; the run's last moments (the summary, the log's index)
are left out: they cost ~1 MB once, not per step. tracemalloc snapshots diffed over a 100-s run
found the controller's growth: its two 20 000-sample timing reservoirs, lists growing 32 B a sample
(x1.0076 over this test's window before, 57.53 -> 57.97 MB; x1.0004 now, 57.43 -> 57.45 MB).
The bridge still grows until 200 s by design: its /scene path (at most 2000 points) and the /scene
message built from it (0.43 KB a point while it is encoded, 870 KB at 2000 points): x1.0047 now,
x1.0076 before.

The run is flown with every allocation traced (PYTHONTRACEMALLOC=1, one frame), which slows the
allocation-heavy log writing more than the loop: the controller's log then falls behind its idle
time, as it did by chance on a loaded machine (x1.0001-x1.028 between runs, with the lean wire). Its
queue used to take up to 4096 entries (~1 KB each) and the pages they held stayed resident: with the
tracing, x1.06-x1.12 over the window and backlogs of 985-4096 entries (3 runs); now the caller writes
one entry for each one it queues beyond IDLE_MAX_QUEUE (x1.000x, see README "Link safety").
"""

import os

import pytest

from cosim import Processes
from robust import rss_kb
from uuv.runlog.reader import read_run
from uuv.runlog.writer import IDLE_MAX_QUEUE

WARM_S, LATE_S, DURATION_S = 8.0, 34.0, 40.0  # 4000 steps at dt = 10 ms
BOUNDS = {"controller": 1.003, "bridge": 1.008}  # from WARM_S to LATE_S; before: see the docstring


def _rss(pid):
    try:
        return rss_kb(pid)
    except (OSError, AssertionError):  # ended: no /proc entry, or a zombie's without VmRSS
        return None


@pytest.mark.slow
def test_rss_stays_flat_over_a_long_lockstep_run(tmp_path):
    run = Processes(tmp_path, "paper_bgf", DURATION_S, controller_env=os.environ | {"PYTHONTRACEMALLOC": "1"})
    pids = {"bridge": run.bridge.pid, "controller": run.controller.pid}
    run.wait_for_progress(WARM_S, timeout=120)
    start = {who: rss_kb(pid) for who, pid in pids.items()}
    run.wait_for_progress(LATE_S, timeout=300)
    late = {who: _rss(pid) for who, pid in pids.items()}
    assert None not in late.values(), f"the run ended before it was measured late in its flight: {late}"
    assert run.wait(300) == (0, 0)
    ratios = {who: late[who] / start[who] for who in pids}
    backlog = {who: int(read_run(tmp_path / f"{who}.mcap").metadata["log_stats"]["max_backlog"]) for who in pids}
    print(f"\nRSS after {WARM_S:g} s -> {LATE_S:g} s of {DURATION_S:g} s: " + ", ".join(
        f"{who} {start[who] / 1024:.2f} -> {late[who] / 1024:.2f} MB (x{ratios[who]:.4f}, max backlog "
        f"{backlog[who]})" for who in pids))
    assert all(ratio < BOUNDS[who] for who, ratio in ratios.items()), ratios
    assert all(depth <= IDLE_MAX_QUEUE for depth in backlog.values()), backlog
