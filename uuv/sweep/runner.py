"""A sweep's runs on Dask's distributed scheduler, each finished batch a part of the results table.

A LocalCluster (one worker process per core, one thread each) unless a scheduler address is given;
cheap in-process runs go in batches (one task each) so the scheduling cost stays small, cosim runs
one per task, each in its own log folder with the ports the system picks. Results are written as
they arrive, so a killed sweep keeps every finished batch, and `resume` skips the runs in the table.
A run that fails is a row with its error; a task that fails as a whole (a lost worker beyond Dask's
retries) becomes one failed row per run it held. Dask reruns the tasks of a worker lost mid-sweep;
each future gives its result once, so the table has every run exactly once.
"""

import logging
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uuv.core.errors import UserError

from .spec import SCALAR_METRICS, VECTOR_METRICS, PlannedRun, Sweep
from .table import ResultsTable, read_plan, schema, write_plan

TASKS_PER_WORKER = 4  # auto batch: about this many tasks per worker, so the last ones balance
MAX_BATCH = 25


class SweepRunError(UserError):
    """A sweep folder or cluster that cannot be used (named in the message)."""


@dataclass(frozen=True)
class Task:
    """What a worker needs for one run: no file of the client's, so a remote cluster can fly it."""
    index: int
    run_id: str
    axes: dict
    scenario: object  # the resolved Scenario (pickled)


def fly_batch(tasks: list[Task], mode: str, metrics: tuple[str, ...], logs: str | None,
              diverged: dict[str, float] | None = None) -> list[dict]:
    """Fly each task's run, a row per run in this order, a failure included (never raised). In-process
    runs on the fast kernel fly together through the batched runner (the same rows, bit for bit, as
    one by one: `controller.batch`), each with its share of the batch's wall time."""
    if mode == "in_process" and len(tasks) > 1 and all(_batchable(t.scenario) for t in tasks):
        start = time.perf_counter()
        try:
            results = _simulate_batch([t.scenario for t in tasks])
        except Exception as e:  # the batch as a whole could not fly: every run's row says why
            results = [e] * len(tasks)
        steps = [0 if isinstance(r, Exception) else len(r.time) for r in results]
        wall = time.perf_counter() - start
        return [_row(task, _summarised(result), metrics, diverged, wall * (n / sum(steps) if sum(steps) else 1 / len(tasks)))
                for task, result, n in zip(tasks, results, steps)]
    return [fly_one(task, mode, metrics, logs, diverged) for task in tasks]


def _batchable(scenario) -> bool:
    """What the batched runner flies as `simulate` would: the fast kernel (wrench or thruster mode)."""
    return scenario.controller.kernel == "fast"


def fly_one(task: Task, mode: str, metrics: tuple[str, ...], logs: str | None,
            diverged: dict[str, float] | None = None) -> dict:
    start = time.perf_counter()
    try:
        summary = _simulate(task.scenario) if mode == "in_process" else _cosim(task.scenario, Path(logs) / task.run_id)
    except Exception as e:  # a run's failure is its row; the sweep goes on
        summary = e
    return _row(task, summary, metrics, diverged, time.perf_counter() - start)


def _summarised(result) -> dict | Exception:
    """A batched run's summary, or its exception (raised by the run or by its summary)."""
    try:
        return result if isinstance(result, Exception) else result.summary()
    except Exception as e:
        return e


def _row(task: Task, summary: dict | Exception, metrics: tuple[str, ...], diverged: dict[str, float] | None,
         wall_s: float) -> dict:
    """The table's row of a run: its summary's metrics and status, or its error."""
    scenario = task.scenario
    row = {"run_id": task.run_id, "index": task.index, "seed": scenario.sensors.seed,
           "current_seed": scenario.current.seed, "law": scenario.controller.law,
           **{f"axis:{k}": v for k, v in task.axes.items()}}
    try:
        if isinstance(summary, Exception):
            raise summary
        values = {m: _metric(summary.get(m), m) for m in metrics}
        row.update(values)
        row.update(status="ok", error=None)
        bad = [f"{m} = {summary[m]!r}" for m in SCALAR_METRICS
               if isinstance(summary.get(m), float) and not math.isfinite(summary[m])]
        bad += [f"{m} = {summary[m]:.6g} > {bound:g}" for m, bound in (diverged or {}).items()
                if m in summary and summary[m] > bound]
        if bad:
            row.update(status="failed", error=f"diverged: {', '.join(bad)}")
    except Exception as e:  # a run's failure is its row; the sweep goes on
        row.update(status="failed", error=f"{type(e).__name__}: {e}".strip()[:2000])
    row["wall_s"] = wall_s
    return row


def _metric(value, name):
    if value is None:
        return None
    if name in VECTOR_METRICS:
        return [float(v) for v in value]
    return value if isinstance(value, int) and not isinstance(value, bool) else float(value)


def warm_up() -> None:
    """Import the runners and build (or find) the plant FMU on a worker before its first task."""
    from fmu_src.build import cached_fmu
    from uuv.cli.plugins import load
    load("bridge", "plant"), load("controller", "closed_loop"), load("controller", "batch")
    cached_fmu()


def _simulate(scenario) -> dict:
    from uuv.cli.plugins import simulate
    return simulate(scenario).summary()


def _simulate_batch(scenarios) -> list:
    from uuv.cli.plugins import simulate_batch
    return simulate_batch(scenarios)


def _cosim(scenario, out: Path) -> dict:
    """The full two-process run over MAVLink (`uuv run`), its MCAP logs in `out`; the truth figures
    from the bridge's log, as `uuv simulate` computes them in process."""
    from uuv.analysis import water
    from uuv.analysis.runs import load_run
    from uuv.cli.launcher import launch
    summary = launch(scenario, out)
    if summary["exit_code"] != 0:
        raise RuntimeError(f"cosim run failed: exit codes {summary['exit_codes']}, outcome {summary['outcome']}")
    truth = water.summary(water.from_log(load_run(out)), scenario)
    return {**summary, **{k: v for k, v in truth.items() if k.startswith("truth_")}}


def batches(runs: list[PlannedRun], mode: str, workers: int, batch: int = 0) -> list[list[Task]]:
    if mode == "cosim":
        size = 1
    elif batch:
        size = batch
    else:
        size = max(1, min(MAX_BATCH, math.ceil(len(runs) / (max(1, workers) * TASKS_PER_WORKER))))
    tasks = [Task(r.index, r.run_id, r.axes, r.scenario) for r in runs]
    return [tasks[i:i + size] for i in range(0, len(tasks), size)]


class Progress:
    """Runs done / failed / ETA: a bar redrawn in place on a TTY, else a line every tenth."""

    def __init__(self, total: int, already: int, stream=None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.total, self.already, self.done, self.failed = total, already, 0, 0
        self.start = time.perf_counter()
        self._next_line = 0.1

    def update(self, rows: list[dict]) -> None:
        self.done += len(rows)
        self.failed += sum(row["status"] != "ok" for row in rows)
        todo = self.total - self.already
        fraction = self.done / todo if todo else 1.0
        elapsed = time.perf_counter() - self.start
        eta = elapsed / fraction * (1 - fraction) if fraction else float("nan")
        text = (f"{self.already + self.done}/{self.total} runs, {self.failed} failed, "
                f"{elapsed:.0f} s, ETA {_duration(eta)}")
        if self.tty:
            width = 30
            filled = int(width * (self.already + self.done) / self.total) if self.total else width
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {text}   ")
            if self.done >= todo:
                self.stream.write("\n")
            self.stream.flush()
        elif fraction >= self._next_line or self.done >= todo:
            self.stream.write(text + "\n")
            self.stream.flush()
            while self._next_line <= fraction:
                self._next_line += 0.1


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    minutes, s = divmod(int(round(seconds)), 60)
    return f"{minutes}m{s:02d}s" if minutes else f"{s}s"


def local_cluster(workers: int):
    from dask.distributed import LocalCluster
    # Every port the system's pick (the scheduler's HTTP server always runs; no dashboard on it).
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                        scheduler_kwargs={"dashboard": False}, scheduler_port=0, silence_logs=logging.ERROR)


def run_sweep(sweep: Sweep, out: Path, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, client=None, on_part=None, progress: bool = True) -> dict:
    """Fly every run of `sweep` not yet in `out`'s table; returns counts and timings. `client`: a
    dask Client to use as it is (else one is made and closed here); `on_part(path, rows, client)`
    is called after each part is written (tests kill a worker from it)."""
    from dask.distributed import Client, as_completed
    out = Path(out)
    table = ResultsTable(out, schema(sweep))
    if table.part_files() and not resume:
        raise SweepRunError(f"{out} already holds results ({len(table.part_files())} parts): add --resume to "
                            "fly only the missing runs, or give another --out")
    if resume and (out / "plan.json").is_file():
        planned = {r["run_id"] for r in read_plan(out)["runs"]}
        if planned != {r.run_id for r in sweep.runs}:
            raise SweepRunError(f"{out} holds another sweep's runs (its plan.json differs from this sweep file's "
                                "runs): resume with the same sweep file, or give another --out")
    write_plan(sweep, out)
    done = table.done() if resume else set()
    todo = [r for r in sweep.runs if r.run_id not in done]
    workers = workers or os.cpu_count() or 1
    own_cluster = own_client = None
    started = time.perf_counter()
    if client is None:
        if scheduler:
            own_client = client = Client(scheduler)
        else:
            own_cluster = local_cluster(workers)
            own_client = client = Client(own_cluster)
    try:
        n_workers = sum(client.nthreads().values()) or workers
        client.run(warm_up)  # each worker's imports and FMU, in the set-up time
        tasks = batches(todo, sweep.mode, n_workers, sweep.batch)
        setup = time.perf_counter() - started
        bar = Progress(len(sweep.runs), len(sweep.runs) - len(todo)) if progress else None
        logs = str((out / "runs").resolve()) if sweep.mode == "cosim" else None
        start = time.perf_counter()
        futures = [client.submit(fly_batch, batch, sweep.mode, sweep.metrics, logs, sweep.diverged, pure=False) for batch in tasks]
        owner = {f.key: batch for f, batch in zip(futures, tasks)}
        run_wall, failed = 0.0, 0
        for future in as_completed(futures):
            try:
                rows = future.result()
            except Exception as e:  # the task itself was lost (KilledWorker, ...): its runs' rows say so
                text = "".join(traceback.format_exception_only(type(e), e)).strip()
                rows = [{"run_id": t.run_id, "index": t.index, "seed": t.scenario.sensors.seed,
                         "current_seed": t.scenario.current.seed, "law": t.scenario.controller.law,
                         **{f"axis:{k}": v for k, v in t.axes.items()}, "status": "failed",
                         "error": f"task lost: {text}"[:2000], "wall_s": float("nan")} for t in owner[future.key]]
            path = table.write_part(rows)
            run_wall += sum(r["wall_s"] for r in rows if np.isfinite(r["wall_s"]))
            failed += sum(r["status"] != "ok" for r in rows)
            if bar:
                bar.update(rows)
            if on_part:
                on_part(path, rows, client)
            future.release()
        elapsed = time.perf_counter() - start
    finally:
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
    return {"runs": len(sweep.runs), "flown": len(todo), "skipped": len(sweep.runs) - len(todo), "failed": failed,
            "workers": n_workers, "tasks": len(tasks), "setup_s": setup, "elapsed_s": elapsed,
            "run_wall_s": run_wall, "table": str(table.parts)}
