"""Real-water figures of a run (README "Real water"): tracking errors from the truth, how the
estimates behave over the end of the run, and the disturbance estimate against the true current drag.

With imperfect sensors the controller's own errors (`metrics.tracking`) are its measurement against
its reference; these are the true state's. They work on arrays, so a logged run (`from_log`) and an
in-process `Run` (`from_simulation`) are measured by the same code.
"""

from dataclasses import dataclass

import numpy as np

from uuv.core.disturbance import current_drag
from uuv.core.metrics import attitude_error_angles
from uuv.core.quaternion import Rquat

from .metrics import STATE
from .runs import LoggedRun

PLANT = "/plant/state"
WINDOW_S = 300.0  # the end of the run over which an estimate's range is measured
GROWTH_FLOOR = 10.0  # kg, N.s/m, N, ...: an estimate hovering below this does not "grow" by its ratio
DRIFT_WINDOWS = 10  # of the last half: 30 s each in a 600-s run, about two turns of the spiral


@dataclass(frozen=True)
class Truth:
    """Per control step: time, the true pose and twist, the current, the reference and the estimate."""
    time: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    nu: np.ndarray
    current: np.ndarray
    pos_desired: np.ndarray
    quat_desired: np.ndarray
    a_hat: np.ndarray


def from_simulation(run) -> Truth:
    return Truth(run.time, run.true_pos, run.true_quat, run.true_nu, run.current, run.pos_desired, run.quat_desired,
                 run.a_hat)


def from_log(run: LoggedRun) -> Truth:
    """The bridge's truth and the controller's reference, on the steps both logged."""
    plant, state = run[PLANT], run[STATE]
    common, i, j = np.intersect1d(plant.log_time, state.log_time, return_indices=True)
    return Truth(common / 1e9, plant["pos"][i], plant["quat"][i], plant["nu"][i], plant["current"][i],
                 state["pos_d"][j], state["quat_d"][j], state["a_hat"][j])


def window(truth: Truth, seconds: float = WINDOW_S) -> np.ndarray:
    """Rows of the last `seconds` (at most the last half of the run)."""
    span = min(seconds, 0.5 * (truth.time[-1] - truth.time[0]))
    return truth.time >= truth.time[-1] - span


def true_drag(truth: Truth, scenario) -> np.ndarray:
    """The force the current exerts on the vehicle, NED (N), per row (`disturbance.current_drag`)."""
    Dl = [scenario.plant.value(f"Dl_{a}") for a in "XYZ"]
    Dq = [scenario.plant.value(f"Dq_{a}") for a in "XYZ"]
    return np.array([current_drag(nu, Rquat(q), c, Dl, Dq) for nu, q, c in zip(truth.nu, truth.quat, truth.current)])


def summary(truth: Truth, scenario) -> dict:
    """Truth errors, each estimate's range over the window, its growth and whether it drifts, the
    disturbance estimate and the drag.

    Both growth figures measure |a_hat - a|, the distance from the truth a (from 0 for the disturbance,
    which has none): an estimate converging to its truth from below is bounded (the Lyapunov argument
    bounds a_hat - a), though |a_hat| grows.
      - growth: its mean over the last quarter of the run / max(its mean over the quarter before,
        GROWTH_FLOOR); > 1 grows. A rate, weak as a test: a linear drift from 0 gives 7/5, and z_GB W's
        drift to -1218 before its bounds 1.13 (it started from -990 at half time).
      - drifting: its means over DRIFT_WINDOWS equal windows of the last half rise from each window to
        the next (the issue's "monotone growth over the last half") by more than 1 % of
        max(|a|, GROWTH_FLOOR) in all (the clean paper_bgf's errors creep up by < 0.05 in m2, m5, m6,
        dl1, dq1), unless the estimate ends held at a bound (within the same 1 %), where the
        projection stops it. z_GB W's drift before its bounds is one (10 windows of 30 s); a
        stationary estimate rises 9 times in a row with probability 1/10!."""
    position = np.linalg.norm(truth.pos - truth.pos_desired, axis=1)
    attitude = attitude_error_angles(truth.quat, truth.quat_desired)
    end = window(truth)
    n = len(truth.time)
    a = np.nan_to_num(np.array(truths(scenario)), nan=0.0)
    off = np.abs(truth.a_hat - a)
    third, last = off[n // 2: 3 * n // 4].mean(axis=0), off[3 * n // 4:].mean(axis=0)
    means = np.array([chunk.mean(axis=0) for chunk in np.array_split(off[n // 2:], DRIFT_WINDOWS)])
    scale = 0.01 * np.maximum(np.abs(a), GROWTH_FLOOR)  # below it a change is not growth
    rising = np.all(np.diff(means, axis=0) > 0.0, axis=0) & (means[-1] - means[0] > scale)
    figures = {
        "truth_rms_position_error_m": float(np.sqrt(np.mean(position ** 2))),
        "truth_rms_attitude_error_rad": float(np.sqrt(np.mean(attitude ** 2))),
        "truth_max_position_error_m": float(position.max()),
        "truth_max_attitude_error_rad": float(attitude.max()),
        "window_s": float(truth.time[-1] - truth.time[end][0]),
        "final_estimate": truth.a_hat[-1].tolist(),
        "estimate_range": np.ptp(truth.a_hat[end], axis=0).tolist(),
        "estimate_growth": (last / np.maximum(third, GROWTH_FLOOR)).tolist(),
        "estimate_drifting": (rising & ~held_at_bound(truth.a_hat[-1], a, scenario)).tolist(),
    }
    c = scenario.controller
    if c.disturbance:
        drag = true_drag(truth, scenario)[end]
        axes = c.disturbance_axes  # N, E (, D)
        figures["disturbance_estimate_mean"] = truth.a_hat[end][:, -axes:].mean(axis=0).tolist()
        figures["true_current_drag_mean"] = drag.mean(axis=0)[:axes].tolist()
        figures["true_current_drag_rms"] = np.sqrt(np.mean(drag ** 2, axis=0))[:axes].tolist()
    return figures


def held_at_bound(a_hat, a, scenario) -> np.ndarray:
    """Per parameter: a_hat within 1 % of max(|a|, GROWTH_FLOOR) of one of its projection bounds."""
    c = scenario.controller
    if not c.projection:
        return np.zeros(len(a_hat), dtype=bool)
    near = 0.01 * np.maximum(np.abs(a), GROWTH_FLOOR)
    return np.any([np.abs(a_hat - np.array(b)) <= near for b in c.bounds()], axis=0)


def parameter_names(scenario) -> list[str]:
    """Names of the scenario's parameters in a_hat's order."""
    c = scenario.controller
    names = [f"{group}{i}" for group in ("m", "dl", "dq") for i in range(1, 7)]
    names += ["W−B", "z_GB·W"] if c.restoring else []
    names += ["d_N", "d_E", "d_D"][:c.disturbance_axes]
    return names


def truths(scenario) -> list[float]:
    """The true value of each parameter (NaN for the disturbance, which has none: the drag varies)."""
    c = scenario.controller
    values = list(scenario.plant.parameters)
    values += list(scenario.plant.restoring_parameters) if c.restoring else []
    values += [float("nan")] * c.disturbance_axes
    return values
