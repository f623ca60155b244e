"""`uuv report`: PNG figures and a Markdown summary of one run, or of several overlaid and compared.

`write_report(runs, out)` draws every figure of `figures.FIGURES` that the runs' logs allow, writes
`report.md` (the runs, how their logs ended, a metrics table with a difference column per further
run, the final parameter estimates against the truth, the figures) and `metrics.json` (the same
metrics at full precision, by run). The metrics are `metrics.tracking`: the definitions of
`uuv simulate`, recomputed from the logs.
"""

import json
from collections.abc import Callable
from pathlib import Path

from . import figures, thruster_figures, thrusters, water, water_figures
from .metrics import STATE, tracking
from .runs import LoggedRun

# (label, how to read it from `metrics.tracking`): the rows of the metrics table.
METRIC_ROWS: list[tuple[str, Callable[[dict], float]]] = [
    ("simulated time (s)", lambda m: m["duration_s"]),
    ("control steps", lambda m: m["steps"]),
    ("reference time reached σ_end (s)", lambda m: m["sigma_end_s"]),
    ("RMS position error (m)", lambda m: m["rms_position_error_m"]),
    ("max position error (m)", lambda m: m["max_position_error_m"]),
    ("RMS attitude error (rad)", lambda m: m["rms_attitude_error_rad"]),
    ("max attitude error (rad)", lambda m: m["max_attitude_error_rad"]),
    ("peak saturation margin μ", lambda m: m["peak_margin"]),
    ("min σ̇", lambda m: m["min_sigma_dot"]),
    *[(f"peak requested |{axis}| ({unit})", lambda m, k=k: m["peak_requested_wrench"][k])
      for k, (axis, unit) in enumerate(zip(figures.AXES, ["N"] * 3 + ["N·m"] * 3))],
    *[(f"peak applied |{axis}| ({unit})", lambda m, k=k: m["peak_applied_wrench"][k])
      for k, (axis, unit) in enumerate(zip(figures.AXES, ["N"] * 3 + ["N·m"] * 3))],
]


def number(value) -> str:
    """How the report writes a number (the tests read the table back with the same function)."""
    return str(value) if isinstance(value, int) else f"{value:.4g}"


def write_report(runs: list[LoggedRun], out: Path, *, title: str | None = None,
                 progress: Callable[[str], None] = print) -> Path:
    """Figures, report.md and metrics.json of `runs` in `out`; returns the path of report.md."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = {run.label: tracking(run) for run in runs if STATE in run}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    lines = [f"# {title or 'Run report: ' + ', '.join(run.label for run in runs)}", "", *runs_table(runs), ""]
    if metrics:
        lines += ["## Metrics", "", ("Computed from the logs with the definitions of `uuv simulate` (`summary.json`)."
                                     " Errors are the controller's (its measurement against its reference)."), "",
                  *_metrics_table(metrics), "", "## Final parameter estimates", "",
                  *_parameter_table(runs, metrics), ""]
    lines += _water_section(runs)
    lines += _thruster_section(runs)
    lines += ["## Figures", ""]
    for i, spec in enumerate(figures.FIGURES, 1):
        drawn = [run for run in runs if all(topic in run for topic in spec.needs)]
        missing = [run.label for run in runs if run not in drawn]
        if drawn:
            figures.draw(spec, drawn).savefig(out / f"{spec.name}.png")
            lines += [f"### {spec.title}", "", f"![{spec.title}]({spec.name}.png)", ""]
            progress(f"  figure {i}/{len(figures.FIGURES)}: {out / spec.name}.png")
        if missing:
            lines += [f"Not drawn for {', '.join(missing)}: no {' or '.join(spec.needs)} in the logs.", ""]
    for spec, applies in water_figures.FIGURES:  # real water: only for the runs each figure is about
        drawn = [run for run in runs if all(topic in run for topic in spec.needs) and applies(run)]
        if drawn:
            figures.draw(spec, drawn).savefig(out / f"{spec.name}.png")
            lines += [f"### {spec.title}", "", f"![{spec.title}]({spec.name}.png)", ""]
            progress(f"  figure: {out / spec.name}.png")
    for spec in thruster_figures.FIGURES:  # thruster mode only: a wrench run has no thrusters to draw
        drawn = [run for run in runs if all(topic in run for topic in spec.needs)]
        if drawn:
            figures.draw(spec, drawn).savefig(out / f"{spec.name}.png")
            lines += [f"### {spec.title}", "", f"![{spec.title}]({spec.name}.png)", ""]
            progress(f"  figure: {out / spec.name}.png")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _water_section(runs: list[LoggedRun]) -> list[str]:
    """Truth-based errors, estimate ranges and the disturbance, for runs with sensors or extensions."""
    real = [run for run in runs if water.PLANT in run and STATE in run and (
        water_figures.MEASURED in run or run.scenario.controller.n_parameters > 18 or run.scenario.controller.projection)]
    if not real:
        return []
    results = {run.label: water.summary(water.from_log(run), run.scenario) for run in real}
    lines = ["## Real water", "", "Tracking errors from the truth (`/plant/state` against the controller's reference);"
             " each estimate's range over the end of the run (bounded or drifting) and its growth (mean |â − a|, a"
             " the truth, 0 for the disturbance, over the last quarter of the run / over the quarter before, at"
             " least 10 units).", ""]
    rows = [[label, number(r["truth_rms_position_error_m"]), number(r["truth_rms_attitude_error_rad"]),
             number(r["truth_max_position_error_m"]), number(r["window_s"]), number(max(r["estimate_range"])),
             number(max(r["estimate_growth"]))] for label, r in results.items()]
    lines += markdown_table(["run", "RMS position error, truth (m)", "RMS attitude error, truth (rad)",
                             "max position error, truth (m)", "window (s)", "largest estimate range",
                             "largest growth"], rows) + [""]
    for run in real:
        r, names = results[run.label], water.parameter_names(run.scenario)
        rows = [[name, number(span), number(growth)] for name, span, growth in
                zip(names, r["estimate_range"], r["estimate_growth"])]
        lines += [f"Estimates of {run.label} over the last {r['window_s']:.0f} s:", "",
                  *markdown_table(["parameter", "range", "growth"], rows), ""]
        if "disturbance_estimate_mean" in r:
            lines += [f"Disturbance of {run.label}, mean over the window (N; N, E, D): estimate "
                      + ", ".join(f"{x:.1f}" for x in r["disturbance_estimate_mean"]) + "; true current drag "
                      + ", ".join(f"{x:.1f}" for x in r["true_current_drag_mean"]) + " (RMS "
                      + ", ".join(f"{x:.1f}" for x in r["true_current_drag_rms"]) + ").", ""]
    return lines


def _thruster_section(runs: list[LoggedRun]) -> list[str]:
    """Per thruster of each thruster-mode run: time at full scale, peak and RMS command, peak thrust."""
    flown = [run for run in runs if thrusters.applies(run)]
    if not flown:
        return []
    lines = ["## Thrusters", "", "From the bridge's `/plant/thrusters` (each FMU step's commands as the plant got "
             "them, the thrusts after the lag). Saturated: |c| ≥ 1. μ: the controller's margin "
             "(on thrusters in the sim profile, on the sticks' reach per axis in the ardusub profile).", ""]
    for run in flown:
        r = thrusters.summary(run)
        rows = [[str(k + 1), number(r["saturated_s"][k]), number(100 * r["saturated_fraction"][k]),
                 number(r["peak_command"][k]), number(r["rms_command"][k]), number(r["peak_forward_thrust_N"][k]),
                 number(r["peak_reverse_thrust_N"][k]), number(100 * r["peak_thrust_share"][k])]
                for k in range(len(r["peak_command"]))]
        margin = (f"; μ ≥ 1 for {number(r['margin_over_1_s'])} s, peak μ {number(r['peak_margin'])}"
                  if "peak_margin" in r else "")
        lines += [f"Thrusters of {run.label} ({r['steps']} steps): some thruster at full scale for "
                  f"{number(r['any_saturated_s'])} s{margin}.", "",
                  *markdown_table(["thruster", "saturated (s)", "saturated (%)", "peak |c|", "RMS c",
                                   "peak forward thrust (N)", "peak reverse thrust (N)", "peak thrust / limit (%)"],
                                  rows), ""]
    return lines


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table; a | inside a cell is escaped."""
    def line(cells):
        return "| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |"
    return [line(header), "|" + "---|" * len(header)] + [line(row) for row in rows]


def log_status(run: LoggedRun) -> str:
    """How the run's files ended: complete, or where each torn one stops."""
    torn = run.torn
    if not torn:
        return "complete"
    return "; ".join(f"{process}.mcap torn ({tail.reason}): read up to t = {tail.last_log_time / 1e9:.2f} s"
                     if tail.last_log_time is not None else f"{process}.mcap torn before any message"
                     for process, tail in torn.items())


def runs_table(runs: list[LoggedRun]) -> list[str]:
    rows = []
    for run in runs:
        scenario, summary = run.scenario, run.summary
        outcome = (", ".join(f"{who} {what}" for who, what in summary["outcome"].items())
                   if summary and "outcome" in summary else "no summary.json")
        rows.append([run.label, scenario.name if scenario else "?", scenario.controller.law if scenario else "?",
                     outcome, log_status(run), f"`{run.path}`"])
    return markdown_table(["run", "scenario", "law", "outcome", "logs", "folder"], rows)


def _metrics_table(metrics: dict[str, dict]) -> list[str]:
    labels = list(metrics)
    first, others = labels[0], labels[1:]
    rows = []
    for name, read in METRIC_ROWS:
        values = [read(metrics[label]) for label in labels]
        rows.append([name, *map(number, values), *(number(v - values[0]) for v in values[1:])])
    return markdown_table(["metric", *labels, *(f"{other} − {first}" for other in others)], rows)


def _parameter_table(runs: list[LoggedRun], metrics: dict[str, dict]) -> list[str]:
    truths = {run.scenario.plant.parameters for run in runs if run.label in metrics}
    truth = truths.pop()
    note = [] if not truths else ["", "The runs fly plants with different parameters; the truth column is one of them."]
    rows = [[f"{name} ({unit})", number(truth[k]), *(number(m["final_parameter_estimate"][k]) for m in metrics.values())]
            for k, (name, unit) in enumerate(zip(figures.PARAMETER_NAMES, figures.PARAMETER_UNITS))]
    return markdown_table(["parameter", "truth", *metrics], rows) + note
