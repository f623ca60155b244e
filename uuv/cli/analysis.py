"""The `uuv` commands that read a run's logs after the fact: report, paper, animate, export.

`cli.parser` registers them with `add_commands`. A problem the user can fix (no such run, a torn
file before its first message, MP4 without ffmpeg, a paper run that failed) is printed as one line
naming the culprit, exit status 2; each stage of long work prints a line.
"""

import argparse
import functools
import sys
from datetime import datetime
from pathlib import Path

from . import checks, paths

PROCESSES = ("bridge", "controller")  # uuv.analysis.runs.PROCESSES; imported when a command runs, not to fly


def _reports_user_errors(command):
    @functools.wraps(command)
    def run(args) -> int:
        from uuv.analysis.runs import AnalysisError
        from uuv.runlog.reader import LogFileError
        try:
            return command(args)
        except (LogFileError, AnalysisError) as e:
            print(f"uuv {args.command}: error: {e}", file=sys.stderr)
            return 2
    return run


def _load(path: str):
    from uuv.analysis.report import log_status
    from uuv.analysis.runs import load_run
    print(f"reading {path}")
    run = load_run(path)
    run.check()  # a corrupt message is refused before any work (load_run decodes a topic when asked)
    print(f"  {', '.join(f'{p}.mcap' for p in run.files)}: {log_status(run)}")
    return run


@_reports_user_errors
def _report(args) -> int:
    from uuv.analysis.report import write_report
    from uuv.sweep.report import is_sweep_folder, write_sweep_report
    if len(args.runs) == 1 and is_sweep_folder(args.runs[0]):  # a `uuv sweep` folder: its results table
        print(f"reading the sweep {args.runs[0]}")
        print(f"wrote {write_sweep_report(args.runs[0], args.out)}")
        return 0
    if args.out:
        out = Path(args.out)
    elif len(args.runs) == 1:
        first = Path(args.runs[0])
        out = first / "report" if first.is_dir() else first.with_suffix("") / "report"
    else:
        out = Path("report-" + "-vs-".join(Path(p).stem if Path(p).is_file() else Path(p).name for p in args.runs))
    paths.output_dir(out, "--out", inputs=paths.run_inputs(args.runs))
    runs = [_load(path) for path in args.runs]
    print(f"wrote {write_report(runs, out)}")
    return 0


@_reports_user_errors
def _paper(args) -> int:
    from uuv.analysis.paper import claims, fly, write_paper_report
    out = Path(args.out) if args.out else Path("logs") / f"{datetime.now():%Y%m%d-%H%M%S}-paper"
    paths.output_dir(out, "--out")
    if earlier := sorted(str(p.parent.name) for p in out.glob("*/*.mcap")) + sorted(p.name for p in out.glob("paper.md")):
        raise paths.PathError(f"--out {out}: holds paper runs already ({', '.join(earlier)}); choose another folder")
    with paths.claim_run_dir(out):
        runs = fly(out, args.duration)
        checked = claims(runs)
        path = write_paper_report(runs, checked, out)
    for claim in checked:
        print(f"  {'holds        ' if claim.holds else 'does not hold'}  {claim.claim}: {claim.ours}")
    print(f"wrote {path}")
    return 0


@_reports_user_errors
def _animate(args) -> int:
    from uuv.analysis.animation import animate
    given = Path(args.path)
    out = Path(args.out) if args.out else (given if given.is_dir() else given.parent) / "animation.gif"
    paths.output_file(out, "--out", inputs=paths.run_inputs([args.path]))
    run = _load(args.path)
    frames = animate(run, out, fps=args.fps, speed=args.speed)
    print(f"wrote {out} ({frames} frames at {args.fps:g} fps)")
    return 0


@_reports_user_errors
def _export(args) -> int:
    from uuv.analysis.export import export_csv, export_tlog
    if not (args.csv or args.tlog):
        print("uuv export: error: say what to write: --csv DIR and/or --tlog FILE", file=sys.stderr)
        return 2
    inputs = paths.run_inputs([args.path])
    if args.csv:
        paths.output_dir(args.csv, "--csv", inputs=inputs)
    if args.tlog:
        paths.output_file(args.tlog, "--tlog", inputs=inputs)
    run = _load(args.path)
    if args.csv:
        print(f"wrote {len(export_csv(run, Path(args.csv)))} CSV files to {args.csv}")
    if args.tlog:
        frames = export_tlog(run, Path(args.tlog), args.process)
        print(f"wrote {args.tlog}: {frames} MAVLink frames of the {args.process}")
    return 0


def add_commands(commands) -> None:
    """Add report, paper, animate and export to the `uuv` sub-command parser."""
    run_help = "a run folder (holding bridge.mcap and/or controller.mcap) or one .mcap file"
    report = commands.add_parser(
        "report", help="figures and a Markdown summary of one run, or of several overlaid and compared",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Read the MCAP logs of each RUN (a torn file, from a killed process, is read up to its tear "
        "and the report says so) and write PNG figures -- 3D path, position vs desired, attitude error, forces, "
        "torques, parameter estimates vs truth (the panels of the paper's Fig. 5), ||P||_F and lambda, e1, "
        "sigma_dot and mu, requested vs applied X with the limit (Fig. 6) -- and report.md with a metrics table "
        "(the definitions of `uuv simulate`), plus metrics.json. Several runs are overlaid, and the table gets a "
        "difference column per run after the first. A real-water run (imperfect sensors or the law's extensions) also "
        "gets a Real-water section: tracking errors from the truth, each estimate's range and growth, the disturbance "
        "estimate against the true current drag. Given a `uuv sweep` folder instead: ECDFs and histograms of the "
        "metrics, each metric against each axis, heat maps of the grid axes, and the worst runs, each written out "
        "as a scenario that `uuv run` flies alone.")
    report.add_argument("runs", metavar="RUN", nargs="+", help=run_help + ", or one sweep folder")
    report.add_argument("--out", metavar="DIR", help="folder to write (default: RUN/report for one run, "
                        "./report-<run>-vs-<run>... for several)")
    report.set_defaults(run=_report)

    paper = commands.add_parser(
        "paper", help="fly the paper's runs and check each of its claims: holds / does not hold",
        description="Fly paper_teb, paper_bgf, paper_scaling and paper_scaling without its limit and scaling "
        "(the X the unscaled trajectory needs) as `uuv run` does, then write DIR/paper.md: each claim of the "
        "paper (BGF tracks better, requests smaller and smoother wrenches, converges faster; scaling keeps X near "
        "the 500 N limit where 6000 N was needed) with our numbers and a verdict, and the Fig. 5 and Fig. 6 "
        "reports in DIR/fig5 and DIR/fig6. The four full runs take about 1.5 minutes.")
    paper.add_argument("--out", metavar="DIR", help="folder for the runs and the report (default: "
                       "logs/<timestamp>-paper/)")
    paper.add_argument("--duration", type=checks.duration, metavar="S", help="reference seconds to fly in each run, "
                       "instead of the scenarios' 100 s (shorter runs do not reproduce the paper's figures)")
    paper.set_defaults(run=_paper)

    animate = commands.add_parser(
        "animate", help="a 3D animation (GIF, or MP4 with ffmpeg) of the vehicle flying its reference",
        description="Draw the hull and body axes at the plant's true pose, the desired pose's axes, the "
        "reference path and the trail flown, z-up (x = E, y = N, z = -D), frame by frame.")
    animate.add_argument("path", metavar="RUN", help=run_help)
    animate.add_argument("--out", metavar="FILE", help="a .gif, or an .mp4 where ffmpeg is installed "
                         "(default: RUN/animation.gif)")
    animate.add_argument("--fps", type=checks.fps, default=15.0, help="frames per second (default: %(default)s)")
    animate.add_argument("--speed", type=checks.speed, metavar="X", help="simulated seconds per second of animation "
                         "(default: 1, or faster so that the animation lasts at most 20 s)")
    animate.set_defaults(run=_animate)

    export = commands.add_parser(
        "export", help="a run's logs as CSV tables and/or a MAVLink tlog",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="--csv DIR: one CSV per topic, both processes merged on simulation time, a column per field "
        "(vectors as pos[0], pos[1], ...). --tlog FILE: one process's MAVLink frames (/mavlink/raw, sent and "
        "received, in its log's order) in MAVLink's telemetry-log format, each frame after an 8-byte big-endian "
        "timestamp in microseconds: the wall clock when the frame was sent or received (MAVLink tools expect "
        "Unix time there). Open it with MAVProxy, MAVExplorer, QGroundControl or pymavlink.")
    export.add_argument("path", metavar="RUN", help=run_help)
    export.add_argument("--csv", metavar="DIR", help="write the CSV tables into DIR")
    export.add_argument("--tlog", metavar="FILE", help="write the tlog to FILE")
    export.add_argument("--process", choices=PROCESSES, default="bridge",
                        help="whose frames go into the tlog (default: %(default)s)")
    export.set_defaults(run=_export)
