"""The real-water figures of `uuv report` (README "Real water"): true against measured (and filtered)
state, the disturbance estimate against the true current drag, every estimate with its bounds. Each
is drawn for the runs it applies to (sensors not perfect, disturbance on, extensions on) and left out
of a report of none.
"""

import numpy as np
from matplotlib.figure import Figure

from . import water
from .figures import TALL, FigureSpec, _colour, _grid, _legend
from .metrics import STATE
from .runs import LoggedRun

MEASURED, NAVIGATION, PLANT = "/sensors/measured", "/controller/navigation", "/plant/state"
ZOOM_S = 20.0  # the last seconds shown sample by sample


def _true_vs_measured(fig: Figure, runs: list[LoggedRun]) -> None:
    north, surge, error = _grid(fig, 3)[:, 0]
    for i, run in enumerate(runs):
        plant, measured = run[PLANT], run[MEASURED]
        end = plant.t[-1] - ZOOM_S
        keep, kept = plant.t >= end, measured.t >= end
        north.plot(plant.t[keep], plant["pos"][keep, 0], color="k", lw=1.2)
        north.step(measured.t[kept], measured["pos"][kept, 0], where="post", color=_colour(i), lw=1.0, alpha=0.8)
        surge.plot(plant.t[keep], plant["nu"][keep, 0], color="k", lw=1.2)
        surge.step(measured.t[kept], measured["nu"][kept, 0], where="post", color=_colour(i), lw=1.0, alpha=0.8)
        _, a, b = np.intersect1d(plant.log_time, measured.log_time, return_indices=True)
        error.plot(measured.t[b], np.linalg.norm(measured["pos"][b] - plant["pos"][a], axis=1), color=_colour(i),
                   lw=0.6, alpha=0.6)
        if NAVIGATION in run:
            nav = run[NAVIGATION]
            shown = nav.t >= end
            north.plot(nav.t[shown], nav["pos"][shown, 0], color=_colour(i), ls="--", lw=1.4)
            surge.plot(nav.t[shown], nav["nu"][shown, 0], color=_colour(i), ls="--", lw=1.4)
            _, a, b = np.intersect1d(plant.log_time, nav.log_time, return_indices=True)
            error.plot(nav.t[b], np.linalg.norm(nav["pos"][b] - plant["pos"][a], axis=1), color=_colour(i),
                       ls="--", lw=1.0)
    north.set_ylabel(f"N (m), last {ZOOM_S:g} s")
    surge.set_ylabel(f"u (m/s), last {ZOOM_S:g} s")
    error.set_ylabel("‖p − p_true‖ (m)")
    error.set_yscale("log")
    _legend(fig, runs, (("truth", {"color": "k", "lw": 1.2}), ("measured (held)", {"lw": 1.0}),
                        ("navigation filter", {"ls": "--", "lw": 1.4})))


def _disturbance(fig: Figure, runs: list[LoggedRun]) -> None:
    axes = _grid(fig, 3)[:, 0]
    for i, run in enumerate(runs):
        truth = water.from_log(run)
        drag = water.true_drag(truth, run.scenario)
        estimated = run.scenario.controller.disturbance_axes  # N, E (, D: not beside W - B)
        for k, ax in enumerate(axes):
            ax.plot(truth.time, drag[:, k], color="k", lw=0.8, alpha=0.6)
            if k < estimated:
                ax.plot(truth.time, truth.a_hat[:, k - estimated], color=_colour(i), lw=1.6)
    for ax, axis in zip(axes, "NED"):
        ax.set_ylabel(f"force {axis} (N)")
    _legend(fig, runs, (("true current drag R[D(ν)ν − D(ν_r)ν_r]", {"color": "k", "lw": 0.8}),
                        ("estimate d̂", {"lw": 1.6})))


def _bounds(fig: Figure, runs: list[LoggedRun]) -> None:
    n = max(run[STATE]["a_hat"].shape[1] for run in runs)
    rows = (n + 4) // 5
    axes = fig.subplots(rows, 5, sharex=True, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for i, run in enumerate(runs):
        state, c = run[STATE], run.scenario.controller
        names, truths = water.parameter_names(run.scenario), water.truths(run.scenario)
        lower, upper = c.bounds() if c.projection else ([np.nan] * len(names),) * 2
        for k, ax in enumerate(axes.flat[:len(names)]):
            values = state["a_hat"][:, k]
            ax.plot(state.t, values, color=_colour(i), lw=1.0)
            ax.axhline(truths[k], color="k", lw=0.8, ls=":")
            seen = [values.min(), values.max()] + ([truths[k]] if np.isfinite(truths[k]) else [])
            span = max(max(seen) - min(seen), 1.0)
            for bound in (lower[k], upper[k]):  # a bound far off the data would flatten it: drawn only near
                if np.isfinite(bound):
                    ax.axhline(bound, color=_colour(i), lw=0.8, ls="--")
                    if abs(bound - np.clip(bound, min(seen), max(seen))) <= span:
                        seen.append(bound)
            ax.set_ylim(min(seen) - 0.1 * span, max(seen) + 0.1 * span)
            ax.set_title(names[k], fontsize="small")
            ax.tick_params(labelsize="x-small")
            ax.grid(True, alpha=0.3)
    _legend(fig, runs, (("truth", {"ls": ":", "lw": 0.8, "color": "k"}),
                        ("bounds a_min, a_max (shown where near the estimate)", {"ls": "--", "lw": 0.8})))


def _imperfect(run) -> bool:
    return MEASURED in run


def _with_disturbance(run) -> bool:
    return run.scenario.controller.disturbance


def _extended(run) -> bool:
    c = run.scenario.controller
    return c.projection or c.restoring or c.disturbance


# (figure, which runs it applies to)
FIGURES = (
    (FigureSpec("true_vs_measured", "True against measured and filtered state: N, u and the position error",
                (PLANT, MEASURED), _true_vs_measured, TALL), _imperfect),
    (FigureSpec("disturbance", "Disturbance estimate d̂ against the true current drag (NED)", (PLANT, STATE),
                _disturbance, TALL), _with_disturbance),
    (FigureSpec("estimate_bounds", "Every parameter estimate with its bounds and the truth", (STATE,), _bounds,
                (14.0, 9.0)), _extended),
)
