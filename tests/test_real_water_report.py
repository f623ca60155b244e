"""`uuv report` on a real-water run: its "Real water" section is `uuv.analysis.water` of the same
logs, and the truth there is the in-process run's."""

import subprocess

import numpy as np
import pytest

from uuv.analysis import water
from uuv.analysis.report import number
from uuv.analysis.runs import load_run
from uuv.cli.main import main
from uuv.cli.plugins import simulate
from uuv.scenario import load_scenario

from cosim import uuv

EXTENDED = "current_spiral_extended"


def _section(text: str, title: str) -> list[str]:
    """The lines of the report's `## title` section, up to the next `## `."""
    lines = text.splitlines()
    start = lines.index(f"## {title}") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
    return lines[start:end]


def _tables(lines: list[str]) -> list[list[list[str]]]:
    """Each Markdown table of `lines` as rows of cells, header and rule left out."""
    tables, rows = [], None
    for line in lines + [""]:
        if line.startswith("|"):
            rows = [] if rows is None else rows
            rows.append([cell.strip() for cell in line.strip("|").split(" | ")])
        elif rows is not None:
            tables.append(rows[2:])
            rows = None
    return tables


def test_uuv_report_help_says_real_water_runs_get_their_section(capsys):
    with pytest.raises(SystemExit) as done:
        main(["report", "--help"])
    assert done.value.code == 0
    assert "real-water run (imperfect sensors or the law's extensions) also gets a Real-water section" in \
        " ".join(capsys.readouterr().out.split())


@pytest.mark.slow
def test_uuv_report_on_a_real_water_run_writes_the_truth_of_its_logs(tmp_path):
    """A 4-s `uuv run current_spiral_extended` (two processes over MAVLink), then `uuv report`: the
    section's cells are `number()` of water.summary(water.from_log(...)) of those logs, and its truth
    RMS errors are the in-process run's to the plant's float32 wire (1e-3 m, 1e-3 rad, as
    tests/test_real_water.py compares the two runners' states)."""
    duration, run_dir, out = 4.0, tmp_path / "run", tmp_path / "report"
    done = subprocess.run(uuv("run", EXTENDED, "--duration", duration, "--out", run_dir),
                          check=False, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert main(["report", str(run_dir), "--out", str(out)]) == 0
    logged = load_run(run_dir)
    expected = water.summary(water.from_log(logged), logged.scenario)
    summary_table, estimates = _tables(_section((out / "report.md").read_text(), "Real water"))[:2]
    assert len(summary_table) == 1
    label, *cells = summary_table[0]
    assert label == logged.label
    assert cells == [number(expected[key]) for key in ("truth_rms_position_error_m", "truth_rms_attitude_error_rad",
                                                       "truth_max_position_error_m", "window_s")] + [
        number(max(expected["estimate_range"])), number(max(expected["estimate_growth"]))]
    names = water.parameter_names(logged.scenario)
    assert estimates == [[name, number(span), number(growth)] for name, span, growth in
                         zip(names, expected["estimate_range"], expected["estimate_growth"])]
    assert len(names) == 22
    text = (out / "report.md").read_text()
    assert ", ".join(f"{x:.1f}" for x in expected["disturbance_estimate_mean"]) in text

    scenario = load_scenario(EXTENDED, {"run.duration": duration})
    run = simulate(scenario)
    in_process = water.summary(water.from_simulation(run), scenario)  # 0.2228 m, 0.06802 rad; logged the same
    for key in ("truth_rms_position_error_m", "truth_rms_attitude_error_rad"):
        assert expected[key] == pytest.approx(in_process[key], abs=1e-3)
        assert float(cells[0 if key.endswith("_m") else 1]) == pytest.approx(in_process[key], rel=1e-3, abs=1e-4)
    measured = np.sqrt(np.mean(np.sum((run.pos - run.pos_desired) ** 2, axis=1)))
    assert abs(measured - in_process["truth_rms_position_error_m"]) > 1e-3  # the truth (the law saw 0.2312 m)
