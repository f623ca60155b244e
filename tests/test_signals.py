"""Signals and `uuv run` (issue 11, items 5 and 6), on real processes.

SIGTERM and SIGINT to `uuv run` reach both children, which end with their summaries and finalised
logs; children die with a SIGKILLed parent; a Ctrl-C to the whole process group gives exit 130 and
both summaries; and no signal, at any moment, leaves a log unreadable (the handlers only record
the signal, the loops act on it at safe points).
"""

import os
import random
import signal
import subprocess
import sys
import textwrap

import pytest

from robust import alive, assert_finalised, children, flown, poll, start_run, summary


def _progress(out, seconds=2.0):
    poll(lambda: flown(out / "controller.mcap") >= seconds, 90, f"the run flying {seconds} s")


def _check_interrupted(out, code):
    for who in ("bridge", "controller"):
        s = summary(out / f"{who}_summary.json")
        assert (s["exit_code"], s["outcome"]) == (code, "interrupted"), (who, s["exit_code"], s["outcome"])
        assert_finalised(out / f"{who}.mcap")


@pytest.mark.slow
def test_sigterm_to_uuv_run_is_forwarded_and_the_run_summarised(tmp_path):
    out = tmp_path / "run"
    run = start_run(out)
    _progress(out)
    run.send_signal(signal.SIGTERM)
    stdout, stderr = run.communicate(timeout=60)
    assert run.returncode == 143, stderr
    assert "run interrupted (SIGTERM)" in stdout and "Traceback" not in stderr
    _check_interrupted(out, 143)
    merged = summary(out / "summary.json")
    assert merged["exit_code"] == 143 and merged["exit_codes"] == {"bridge": 143, "controller": 143}
    assert merged["steps"] > 100  # the tracking figures of the part flown


@pytest.mark.slow
def test_children_die_with_a_killed_uuv_run(tmp_path):
    out = tmp_path / "run"
    run = start_run(out)
    _progress(out)
    pids = children(run.pid)
    assert len(pids) == 2
    run.kill()
    run.wait(10)
    poll(lambda: not any(alive(p) for p in pids), 30, "both children ending")
    _check_interrupted(out, 143)  # they got SIGTERM from the kernel (PR_SET_PDEATHSIG) and finished


def _sigint_the_group(out, delay):
    run = start_run(out)
    if delay is None:
        _progress(out, 1.0)
    else:
        import time
        time.sleep(delay)  # may land while the children start, import, open their logs
    os.killpg(run.pid, signal.SIGINT)  # a Ctrl-C: every process of the group gets it, then uuv run forwards it
    stdout, stderr = run.communicate(timeout=60)
    return run.returncode, stdout, stderr


@pytest.mark.slow
def test_a_ctrl_c_to_the_process_group_gives_both_summaries_and_exit_130(tmp_path):
    code, stdout, stderr = _sigint_the_group(tmp_path / "run", None)
    assert code == 130, stdout + stderr
    assert "Traceback" not in stderr and "no summary" not in stdout
    _check_interrupted(tmp_path / "run", 130)


@pytest.mark.slow
def test_ctrl_c_at_random_moments_always_gives_both_summaries(tmp_path):
    rng = random.Random(11)
    for trial in range(8):
        out = tmp_path / f"run{trial}"
        code, stdout, stderr = _sigint_the_group(out, rng.uniform(0.3, 3.0))
        assert "Traceback" not in stderr, stderr
        assert code == 130, (trial, stdout, stderr)
        if (out / "bridge_summary.json").exists() or (out / "controller_summary.json").exists():
            started = [w for w in ("bridge", "controller") if (out / f"{w}.mcap").exists()]
            for who in started:
                s = summary(out / f"{who}_summary.json")
                assert s["exit_code"] == 130, (trial, who, s)
                assert_finalised(out / f"{who}.mcap")


# A LinkedProcess whose loop is mostly log writing (the worst case for a signal landing inside a
# write), run once per trial in one process; it announces "ready", the test signals it at a random
# moment, and it says how each trial ended. The real lifetime, link and log, only a busier loop.
HARNESS = textwrap.dedent(r"""
    import sys
    from uuv.mavlink.lifetime import LinkedProcess
    from uuv.scenario import load_scenario
    try:
        from uuv.core.signals import reset
    except ImportError:  # before the fix: the handlers raised, there was nothing to reset
        reset = lambda: None

    class Busy(LinkedProcess):
        name, system, component, announcement = "bridge", 1, 1, "ready"
        def sim_ns(self):
            return getattr(self, "k", 0) * 1_000_000
        def _main(self):
            self.k = 0
            while True:
                for _ in range(40):
                    self.log.publish("/counters", {"n": self.k, "text": "x" * 200}, self.sim_ns())
                    self.log.text(self.sim_ns(), "info", "a line of some length " * 4)
                    self.k += 1
                self.link.receive(0.0002)  # the idle hook writes what is queued
        def timing_figures(self):
            return {}

    scenario = load_scenario("station_keeping")
    for trial in range(int(sys.argv[2])):
        code = Busy(scenario, "udpin:127.0.0.1:0", f"{sys.argv[1]}/log{trial}.mcap").run()
        reset()
        print("done", code, flush=True)
""")


@pytest.mark.slow  # 200 process lifetimes: 14 s under load
def test_200_signals_at_random_moments_never_tear_a_log(tmp_path):
    trials, rng = 200, random.Random(6)
    harness = subprocess.Popen([sys.executable, "-c", HARNESS, str(tmp_path), str(trials)], stdout=subprocess.PIPE,
                               text=True)
    codes = []
    try:
        for trial in range(trials):
            line = harness.stdout.readline()
            assert line.startswith("ready"), (trial, line)
            signum = rng.choice((signal.SIGINT, signal.SIGTERM))
            __import__("time").sleep(rng.uniform(0.0, 0.03))
            harness.send_signal(signum)
            line = harness.stdout.readline()
            assert line.split()[:1] == ["done"], (trial, line)
            codes.append((int(line.split()[1]), 128 + signum))
    finally:
        harness.kill()
        harness.wait()
    assert all(code == expected for code, expected in codes)
    for trial in range(trials):
        assert_finalised(tmp_path / f"log{trial}.mcap")
