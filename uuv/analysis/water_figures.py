"""The real-water figures of `uuv report` (README "Real water"): true against measured (and filtered)
state, the disturbance estimate against the true current drag, every estimate with its bounds. Each
is drawn for the runs it applies to (sensors not perfect, disturbance on, extensions on) and left out
of a report of none.
"""

import numpy as np
from matplotlib.figure import Figure

from uuv.core.metrics import attitude_error_angles

from . import water
from .figures import TALL, TIME_LABEL, FigureSpec, _colour, _grid, _legend
from .metrics import STATE
from .runs import LoggedRun

MEASURED, PLANT = "/sensors/measured", "/plant/state"
ZOOM_S = 20.0  # the last seconds shown sample by sample


def roll(quat: np.ndarray) -> np.ndarray:
    """Roll angle phi (rad) of each quaternion row (w, x, y, z, body to NED): atan2(R_32, R_33), as the FMU's."""
    w, x, y, z = quat.T
    return np.arctan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def law_state(state) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The position, attitude and body velocity the law used at each step (the measurement, or its
    filters' estimate where on), from what /controller/state logs: p = p_d + p_err, q = q_d + q_err
    (additive), nu = s + nu_r."""
    return state["pos_d"] + state["pos_err"], state["quat_d"] + state["quat_err"], state["s"] + state["nu_r"]


def _on_truth(truth, other) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the tables `truth` and `other` logged at the same simulation time."""
    _, a, b = np.intersect1d(truth.log_time, other.log_time, return_indices=True)
    return a, b


def _true_vs_measured(fig: Figure, runs: list[LoggedRun]) -> None:
    """Left the position, right the attitude: the last ZOOM_S seconds sample by sample (truth, the held
    measurement, what the law used), then the whole run's error against the truth."""
    axes = fig.subplots(3, 2, squeeze=False)
    (north, roll_axis), (surge, rate), (error, attitude_error) = axes
    for i, run in enumerate(runs):
        plant, measured, state = run[PLANT], run[MEASURED], run[STATE]
        law_pos, law_quat, law_nu = law_state(state)
        end = plant.t[-1] - ZOOM_S
        keep, kept, held = plant.t >= end, measured.t >= end, state.t >= end
        for ax, true, seen, used in ((north, plant["pos"][:, 0], measured["pos"][:, 0], law_pos[:, 0]),
                                     (surge, plant["nu"][:, 0], measured["nu"][:, 0], law_nu[:, 0]),
                                     (roll_axis, plant["euler"][:, 0], roll(measured["quat"]), roll(law_quat)),
                                     (rate, plant["nu"][:, 5], measured["nu"][:, 5], law_nu[:, 5])):
            ax.plot(plant.t[keep], true[keep], color="k", lw=1.2)
            ax.step(measured.t[kept], seen[kept], where="post", color=_colour(i), lw=1.0, alpha=0.8)
            ax.plot(state.t[held], used[held], color=_colour(i), ls="--", lw=1.4)
        for table, pos, quat, style in ((measured, measured["pos"], measured["quat"], {"lw": 0.6, "alpha": 0.6}),
                                        (state, law_pos, law_quat, {"ls": "--", "lw": 1.0})):
            a, b = _on_truth(plant, table)
            error.plot(table.t[b], np.linalg.norm(pos[b] - plant["pos"][a], axis=1), color=_colour(i), **style)
            attitude_error.plot(table.t[b], attitude_error_angles(quat[b], plant["quat"][a]), color=_colour(i),
                                **style)
    for ax, label in ((north, "N (m)"), (surge, "u (m/s)"), (roll_axis, "roll φ (rad)"), (rate, "yaw rate r (rad/s)")):
        ax.set_ylabel(f"{label}, last {ZOOM_S:g} s")
    error.set_ylabel("‖p − p_true‖ (m)")
    attitude_error.set_ylabel("angle between q and q_true (rad)")
    for ax in (error, attitude_error):
        ax.set_yscale("log")
        ax.set_xlabel(TIME_LABEL)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    _legend(fig, runs, (("truth", {"color": "k", "lw": 1.2}), ("measured (held)", {"lw": 1.0}),
                        ("what the law used (navigation / attitude filter)", {"ls": "--", "lw": 1.4})))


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
    _legend(fig, runs, (("true current drag R[D(ν)ν − D(ν_rel)ν_rel]", {"color": "k", "lw": 0.8}),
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
    (FigureSpec("true_vs_measured", "True against measured and filtered state: N, u, roll, yaw rate and the errors "
                "against the truth", (PLANT, MEASURED, STATE), _true_vs_measured, (14.0, 9.0)), _imperfect),
    (FigureSpec("disturbance", "Disturbance estimate d̂ against the true current drag (NED)", (PLANT, STATE),
                _disturbance, TALL), _with_disturbance),
    (FigureSpec("estimate_bounds", "Every parameter estimate with its bounds and the truth", (STATE,), _bounds,
                (14.0, 9.0)), _extended),
)
