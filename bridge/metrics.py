"""A run's tracking figures recomputed from its logs, with the definitions of `uuv simulate`.

`tracking(run)` gives the keys of `controller.closed_loop.Run.summary()` (all but `wall_s`, which
no log holds) from `/controller/state`, the way that summary computes them from the controller's
own states: the errors are the controller's (its measurement against its reference), the applied
wrench is its request clamped to the scenario's limits, exactly what it sent. So for a finished run
they equal the run's summary.json; for a torn log they are the same figures up to the tear.
The bridge cannot import the controller (ARCHITECTURE.md), hence the definitions are restated here,
and a test holds them equal to the controller's.
"""

import numpy as np

from .runs import LoggedRun, RunLoadError, Table

STATE = "/controller/state"


def position_error(state: Table) -> np.ndarray:
    """|p - p_d| per control step, m."""
    return np.linalg.norm(state["pos_err"], axis=1)


def attitude_error(state: Table) -> np.ndarray:
    """Rotation angle between the measured and the desired attitude per control step, rad in [0, pi]:
    2 atan2(|eps~|, |eta~|) of q~ = q_d* (x) q. The logged `quat_err` is the controller's additive
    error q - q_d (its `ControllerState.quat_error`), so q = q_d + quat_err."""
    q_d = state["quat_d"]
    q = q_d + state["quat_err"]
    eta = q_d[:, 0] * q[:, 0] + np.einsum("ij,ij->i", q_d[:, 1:], q[:, 1:])
    eps = q_d[:, :1] * q[:, 1:] - q[:, :1] * q_d[:, 1:] - np.cross(q_d[:, 1:], q[:, 1:])
    return 2.0 * np.arctan2(np.linalg.norm(eps, axis=1), np.abs(eta))


def applied_wrench(run: LoggedRun) -> np.ndarray:
    """The wrench the controller sent per step: its request clamped to +-tau_max (node.Controller step 4)."""
    tau_max = np.array(_scenario(run).actuators.tau_max)
    return np.clip(run[STATE]["tau"], -tau_max, tau_max)


def tracking(run: LoggedRun) -> dict:
    """The figures of `Run.summary()` (but `wall_s`) from the controller's log."""
    scenario, state = _scenario(run), run[STATE]
    position, attitude = position_error(state), attitude_error(state)
    return {
        "scenario": scenario.name,
        "law": scenario.controller.law,
        "dt_s": scenario.run.dt,
        "steps": len(state),
        "duration_s": float(state["time"][-1]),
        "sigma_end_s": float(state["sigma"][-1]),
        "rms_position_error_m": float(np.sqrt(np.mean(position**2))),
        "rms_attitude_error_rad": float(np.sqrt(np.mean(attitude**2))),
        "max_position_error_m": float(position.max()),
        "max_attitude_error_rad": float(attitude.max()),
        "peak_requested_wrench": np.abs(state["tau"]).max(axis=0).tolist(),
        "peak_applied_wrench": np.abs(applied_wrench(run)).max(axis=0).tolist(),
        "peak_margin": float(state["margin"].max()),
        "min_sigma_dot": float(state["sigma_dot"].min()),
        "final_parameter_estimate": state["a_hat"][-1].tolist(),
    }


def _scenario(run: LoggedRun):
    if run.scenario is None:
        raise RunLoadError(f"{run.path}: no scenario record in its logs (torn before it was written?)")
    return run.scenario
