"""`uuv sweep FILE` and `uuv bench sweep`: registered on the `uuv` parser by `add_commands`."""

import argparse
import json
import os
from datetime import datetime
from pathlib import Path


def _sweep(args) -> int:
    from .runner import run_sweep
    from .spec import load_sweep
    overrides = {k: v for k, v in (("runs", args.runs), ("duration", args.duration), ("batch", args.batch),
                                   ("mode", args.mode)) if v is not None}
    sweep = load_sweep(args.file, overrides)
    if args.resume and not args.out:
        print("uuv sweep: error: --resume needs --out DIR, the folder of the sweep to finish")
        return 2
    out = Path(args.out) if args.out else Path("logs") / f"{datetime.now():%Y%m%d-%H%M%S}-sweep-{sweep.name}"
    print(f"sweep {sweep.name}: {len(sweep.runs)} runs of {sweep.base.name} ({sweep.mode}"
          + (f", {sweep.duration:g} s each" if sweep.duration else "") + f") -> {out}")
    result = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume)
    print(f"{result['flown']} runs flown ({result['skipped']} already in the table), {result['failed']} failed, "
          f"on {result['workers']} workers in {result['tasks']} tasks: {result['elapsed_s']:.1f} s "
          f"(+{result['setup_s']:.1f} s to start the cluster)")
    print(f"wrote {result['table']}; `uuv report {out}` draws it")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


def _bench_sweep(args) -> int:
    from .bench import bench_sweep
    bench_sweep(runs=args.runs, duration=args.duration, scenario=args.scenario)
    return 0


def _bench_batch(args) -> int:
    from .bench import bench_batch
    bench_batch(runs=args.runs, duration=args.duration, repeats=args.repeats)
    return 0


def add_commands(commands) -> None:
    sweep = commands.add_parser(
        "sweep", help="fly many runs of one scenario (a sweep file) on Dask and write one Parquet row per run",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Expand FILE (a sweep file, or a shipped sweep's name: monte_carlo_bgf, gain_grid) into its "
        "runs -- grid axes crossed or zipped, random draws from the sweep's seed -- check every run's scenario as "
        "`uuv simulate` would, then fly them on dask.distributed: a LocalCluster of one single-threaded worker "
        "process per core, or the scheduler at --scheduler. Each finished batch is a part of the results table, "
        "DIR/results/part-*.parquet: one row per run with its axis values, every metric of `uuv simulate "
        "--json`, status, error, wall time and seed. A failed run is a row with its error. A killed sweep keeps "
        "its finished parts; --resume flies only the runs not in the table. `uuv report DIR` draws the results.")
    sweep.add_argument("file", metavar="FILE", help="a sweep file (.toml) or a shipped sweep's name")
    sweep.add_argument("--out", metavar="DIR", help="the sweep's folder (default: logs/<timestamp>-sweep-<name>/)")
    sweep.add_argument("--workers", type=int, metavar="N", help=f"local worker processes (default: one per core, "
                       f"{os.cpu_count()} here)")
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://host:8786) "
                       "instead of a local cluster")
    sweep.add_argument("--resume", action="store_true", help="fly only the runs not yet in DIR's table")
    sweep.add_argument("--runs", type=int, metavar="N", help="random draws, instead of the file's [sweep] runs")
    sweep.add_argument("--duration", type=float, metavar="S", help="seconds of reference per run, instead of the "
                       "file's [sweep] duration")
    sweep.add_argument("--batch", type=int, metavar="N", help="runs per task (default: the file's, else chosen "
                       "from the run count and the workers)")
    sweep.add_argument("--mode", choices=("in_process", "cosim"), help="instead of the file's [sweep] mode")
    sweep.add_argument("--json", metavar="FILE", help="write the counts and timings as JSON")
    sweep.set_defaults(run=_sweep)


def add_bench(bench) -> None:
    b = bench.add_parser("sweep", help="runs per second of a small sweep with 1 and 2 workers, the speed-up, and "
                         "the scheduling overhead per run")
    b.add_argument("--runs", type=int, default=24, help="runs in the sweep (default: %(default)s)")
    b.add_argument("--duration", type=float, default=10.0, help="seconds of reference per run (default: %(default)s)")
    b.add_argument("--scenario", default="paper_bgf", help="scenario to sweep (default: %(default)s)")
    b.set_defaults(run=_bench_sweep)
    from uuv.cli import checks
    b = bench.add_parser("batch", help="CPU cost per run-step flown alone and batched (controller.batch), the x real "
                         "time per core, and the FMU's floor")
    b.add_argument("--runs", type=checks.count, default=8, help="runs per scenario (default: %(default)s)")
    b.add_argument("--duration", type=checks.duration, default=20.0, help="seconds of reference per run (default: "
                   "%(default)s)")
    b.add_argument("--repeats", type=checks.count, default=1, help="fly each batch this many times and keep the "
                   "cheapest (default: %(default)s)")
    b.set_defaults(run=_bench_batch)
