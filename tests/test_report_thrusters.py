"""`uuv report`'s thruster evidence (issue 13, part 5): its Thrusters section and three figures appear
for a thruster-mode run and not for a wrench one, and its numbers equal a computation written here
from the bridge's MCAP records read directly (not through `uuv.analysis`). Real processes over real
UDP, the real FMU: the Heavy's spiral unscaled, whose first seconds ask more than its thrusters have."""

import numpy as np
import pytest

from uuv.analysis.report import markdown_table, number, write_report
from uuv.analysis.runs import load_run
from uuv.api import fly
from uuv.runlog.reader import read_run
from uuv.scenario import load_scenario

FIGURES = ("thruster_commands", "thruster_thrust", "wrench_delivered")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A thruster-mode run that saturates (the Heavy's scaling scenario without its scaler, 3 s: mu
    peaks near 1.24 at 1.7 s) and a wrench-mode one."""
    out = tmp_path_factory.mktemp("runs")
    heavy = load_scenario("bluerov2_heavy_scaling", {"scaling.enabled": False, "run.duration": 3.0})
    assert fly(heavy, out / "heavy", signing=False)["exit_code"] == 0
    assert fly("paper_bgf", out / "wrench", duration=1.0, signing=False)["exit_code"] == 0
    return out


def _section(text: str) -> str:
    return text.split("## Thrusters", 1)[1].split("\n## ", 1)[0]


@pytest.fixture(scope="module")
def reports(runs, tmp_path_factory):
    """The reports of the heavy run, of the wrench run and of both, each written once for the tests
    below (the heavy one was written twice)."""
    out = tmp_path_factory.mktemp("reports")
    heavy, wrench = load_run(runs / "heavy"), load_run(runs / "wrench")
    for label, logged in (("heavy", [heavy]), ("wrench", [wrench]), ("both", [heavy, wrench])):
        write_report(logged, out / label, progress=lambda _: None)
    return out


@pytest.mark.slow
def test_the_thruster_section_and_figures_appear_for_a_thruster_run_only(reports):
    assert "## Thrusters" in (reports / "heavy" / "report.md").read_text()
    assert "## Thrusters" not in (reports / "wrench" / "report.md").read_text()
    both = _section((reports / "both" / "report.md").read_text())
    assert "Thrusters of heavy" in both and "Thrusters of wrench" not in both
    for name in FIGURES:
        assert (reports / "heavy" / f"{name}.png").stat().st_size > 10_000
        assert not (reports / "wrench" / f"{name}.png").exists()


@pytest.mark.slow
def test_the_thruster_numbers_equal_a_computation_from_the_raw_log(runs, reports):
    records = read_run(runs / "heavy" / "bridge.mcap").topics["/plant/thrusters"]
    commands = np.array([r.message["commands"] for r in records])
    thrust = np.array([r.message["thrust"] for r in records])
    times = np.array([r.log_time for r in records]) / 1e9
    assert np.allclose(np.diff(times), 0.01)  # lockstep: one row per 10-ms step, so each counts 10 ms
    at_stop = np.abs(commands) >= 1.0 - 1e-6
    assert at_stop.any(), "the run never saturated a thruster: the test would check nothing"
    forward, reverse = [max(0.0, f) for f in thrust.max(axis=0)], [max(0.0, -f) for f in thrust.min(axis=0)]
    rows = [[str(k + 1), number(0.01 * at_stop[:, k].sum()), number(100 * at_stop[:, k].mean()),
             number(np.abs(commands[:, k]).max()), number(np.sqrt(np.mean(commands[:, k] ** 2))),
             number(forward[k]), number(reverse[k]),
             number(100 * max(forward[k] / (5.25 * 9.80665), reverse[k] / (4.1 * 9.80665)))] for k in range(8)]
    section = _section((reports / "heavy" / "report.md").read_text())
    for line in markdown_table(["x"] * 8, rows)[2:]:
        assert line in section, line
    margin = [r.message["margin"] for r in read_run(runs / "heavy" / "controller.mcap").topics["/controller/state"]]
    assert f"μ ≥ 1 for {number(0.01 * sum(m >= 1.0 for m in margin))} s" in section
    assert f"full scale for {number(0.01 * at_stop.any(axis=1).sum())} s" in section
