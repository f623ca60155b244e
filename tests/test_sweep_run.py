"""Sweeps flown on dask.distributed (issue 15): one row per run, identical whatever the workers,
a lost worker or a killed sweep (resumed); a failed run is a row; `uuv report` on a sweep folder."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.compute as pc
import pytest

from uuv.sweep.runner import local_cluster, run_sweep
from uuv.sweep.spec import load_sweep
from uuv.sweep.table import NOT_COMPARED, ResultsTable

# 16 short runs of TEB: two gammas (the second makes the run diverge) x 8 initial estimates.
SWEEP = """
[sweep]
scenario = "paper_teb"
runs = 8
seed = 5
duration = 3.0
batch = 2
diverged = { max_position_error_m = 2.0 }

[[axis]]
key = "controller.gamma"
values = [50.0, 1e9]

[[axis]]
key = "controller.initial_estimate"
draw = "uniform"
low = 0.0
high = 2.0
size = 18
scale = "truth"

[[axis]]
key = "sensors.seed"
draw = "index"
"""


def _compared(folder):
    table = ResultsTable(folder).read()
    return table.drop_columns(list(NOT_COMPARED))


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweep") / "small.toml"
    path.write_text(SWEEP)
    return path


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client
    with local_cluster(2) as cluster, Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def reference(sweep_file, tmp_path_factory):
    """The sweep on one worker: what every other way of flying it must give."""
    out = tmp_path_factory.mktemp("one-worker")
    result = run_sweep(load_sweep(sweep_file), out, workers=1, progress=False)
    assert result["workers"] == 1 and result["flown"] == 16
    return out


@pytest.mark.slow
def test_one_row_per_run_failures_included(reference, sweep_file):
    table = ResultsTable(reference).read()
    sweep = load_sweep(sweep_file)
    assert table.num_rows == 16 and sorted(table.column("run_id").to_pylist()) == sorted(r.run_id for r in sweep.runs)
    assert len(ResultsTable(reference).part_files()) == 8  # one part per batch of 2
    rows = {r["run_id"]: r for r in table.to_pylist()}
    for run in sweep.runs:
        row = rows[run.run_id]
        assert row["axis:controller.gamma"] == run.axes["controller.gamma"] and row["seed"] == run.seed
        assert row["axis:controller.initial_estimate"] == run.axes["controller.initial_estimate"]
        assert row["wall_s"] > 0 and row["law"] == "teb"
        if run.axes["controller.gamma"] == 50.0:
            assert row["status"] == "ok" and row["error"] is None and row["max_position_error_m"] < 2.0
            assert row["truth_rms_position_error_m"] == row["rms_position_error_m"]  # perfect sensors
            assert len(row["final_parameter_estimate"]) == 18 and len(row["peak_requested_wrench"]) == 6
        else:
            assert row["status"] == "failed" and row["error"].startswith("diverged: max_position_error_m = ")
            assert row["max_position_error_m"] > 2.0  # its metrics are kept all the same


@pytest.mark.slow
def test_two_workers_give_the_same_table(reference, sweep_file, client, tmp_path):
    result = run_sweep(load_sweep(sweep_file), tmp_path, client=client, progress=False)
    assert result["workers"] == 2 and result["tasks"] == 8
    assert _compared(tmp_path).equals(_compared(reference))


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_is_survived(reference, sweep_file, client, tmp_path):
    killed = []

    def kill_a_busy_worker(path, rows, c):
        if killed:
            return
        pids = c.run(os.getpid)
        busy = [w for w, keys in c.processing().items() if keys and w in pids]
        assert busy, "no worker was running a task"
        killed.append(pids[busy[0]])
        os.kill(pids[busy[0]], signal.SIGKILL)

    result = run_sweep(load_sweep(sweep_file), tmp_path, client=client, progress=False, on_part=kill_a_busy_worker)
    assert killed and result["flown"] == 16
    table = ResultsTable(tmp_path).read()
    assert table.num_rows == 16 and len(set(table.column("run_id").to_pylist())) == 16
    assert _compared(tmp_path).equals(_compared(reference))
    assert not any("task lost" in (e or "") for e in table.column("error").to_pylist())


@pytest.mark.slow
def test_a_killed_sweep_resumes_to_the_same_table(reference, sweep_file, tmp_path):
    out = tmp_path / "sweep"
    command = [sys.executable, "-m", "uuv", "sweep", str(sweep_file), "--out", str(out), "--workers", "2"]
    process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not list((out / "results").glob("part-*.parquet")) and time.monotonic() < deadline:
        assert process.poll() is None, "the sweep ended before its first part"
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)  # the sweep and its cluster's processes, mid-sweep
    process.wait()
    before = ResultsTable(out).read().num_rows
    assert 0 < before < 16
    assert not list((out / "results").glob("*.tmp")) or all(p.name.startswith(".") for p in (out / "results").glob("*.tmp"))
    refused = subprocess.run(command, capture_output=True, text=True)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    resumed = subprocess.run(command + ["--resume"], capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert f"({before} already in the table)" in resumed.stdout
    table = ResultsTable(out).read()
    assert table.num_rows == 16 and len(set(table.column("run_id").to_pylist())) == 16
    assert _compared(out).equals(_compared(reference))


@pytest.mark.slow
def test_report_of_a_sweep_folder(reference):
    from uuv.cli.main import main
    assert main(["report", str(reference)]) == 0
    folder = Path(reference) / "report"
    text = (folder / "report.md").read_text()
    assert "16 runs of `paper_teb` (in_process), 8 failed" in text and "- diverged: 8 runs" in text
    for name in ("ecdf.png", "histograms.png", "scatter.png"):
        assert (folder / name).stat().st_size > 1000
    worst = sorted((folder / "worst").glob("*.toml"))
    assert len(worst) == 10 and all(f"`uuv run {path}`" in text for path in worst)
    # a worst run flown alone from its written scenario gives its row's figures
    from uuv.cli.plugins import simulate
    from uuv.scenario import load_scenario
    table = ResultsTable(reference).read()
    run_id = worst[0].stem
    row = table.filter(pc.equal(table.column("run_id"), run_id)).to_pylist()[0]
    alone = simulate(load_scenario(worst[0])).summary()
    assert alone["rms_position_error_m"] == row["rms_position_error_m"]


@pytest.mark.slow
def test_cosim_runs_each_fly_two_processes_with_their_own_logs(client, tmp_path):
    """mode = "cosim": `uuv run` per run, its MCAP logs in DIR/runs/<run id>/, the truth from the bridge's
    log; the figures agree with the same run in process."""
    sweep_file = tmp_path / "cosim.toml"
    sweep_file.write_text('[sweep]\nscenario = "paper_bgf"\nmode = "cosim"\nduration = 1.0\n'
                          'metrics = ["rms_position_error_m", "truth_rms_position_error_m", "steps"]\n'
                          '[[axis]]\nkey = "controller.gamma"\nvalues = [50.0, 60.0]\n'
                          '[[axis]]\nkey = "controller.law"\nvalues = ["teb"]\n')
    sweep = load_sweep(sweep_file)
    result = run_sweep(sweep, tmp_path / "out", client=client, progress=False)
    assert result["tasks"] == 2
    rows = ResultsTable(tmp_path / "out").read().to_pylist()
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]
    from uuv.cli.plugins import simulate
    for row in rows:
        logs = tmp_path / "out" / "runs" / row["run_id"]
        assert (logs / "bridge.mcap").stat().st_size > 0 and (logs / "controller.mcap").stat().st_size > 0
        run = next(r for r in sweep.runs if r.run_id == row["run_id"])
        alone = simulate(run.scenario).summary()
        assert row["rms_position_error_m"] == pytest.approx(alone["rms_position_error_m"], abs=1e-6)
        assert row["truth_rms_position_error_m"] == pytest.approx(alone["truth_rms_position_error_m"], abs=1e-6)


@pytest.mark.slow
def test_a_running_scheduler_by_address(reference, sweep_file, client, tmp_path):
    """--scheduler ADDRESS: the same code against a scheduler that was already running."""
    from uuv.cli.main import main
    assert main(["sweep", str(sweep_file), "--out", str(tmp_path), "--scheduler", client.scheduler.address]) == 0
    assert _compared(tmp_path).equals(_compared(reference))
