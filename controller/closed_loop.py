"""The closed loop in one process: `Controller` and a plant stepped in lockstep at the control period.

The plant is anything with `set_wrench(tau6)`, `step(h)` and `outputs` (the 28 values of the FMU:
pos[0:3], quat[3:7], nu[7:13], ...), so this module never touches fmpy; the bridge builds the
`Plant` from the scenario and reaches `simulate` through the entry point `uuv.controller:closed_loop`.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from bridge.scenario import load_scenario

from .node import Controller, ControllerState

_POS, _QUAT, _NU = slice(0, 3), slice(3, 7), slice(7, 13)


@dataclass(frozen=True)
class Run:
    """A closed-loop run: the scenario, the wall time it took, and one array per `ControllerState`
    field with a row per control step (`run.time`, `run.pos_error`, `run.tau_requested`, ...)."""
    scenario: str
    law: str
    dt: float
    wall_s: float
    series: dict[str, np.ndarray]

    def __getattr__(self, name):
        try:
            return self.__dict__["series"][name]
        except KeyError:
            raise AttributeError(name) from None

    def summary(self) -> dict:
        """The figures `uuv simulate` prints and writes with --json."""
        position_error = np.linalg.norm(self.pos_error, axis=1)
        return {
            "scenario": self.scenario,
            "law": self.law,
            "dt_s": self.dt,
            "steps": len(self.time),
            "duration_s": float(self.time[-1]),
            "wall_s": self.wall_s,
            "sigma_end_s": float(self.sigma[-1]),
            "rms_position_error_m": float(np.sqrt(np.mean(position_error**2))),
            "rms_attitude_error_rad": float(np.sqrt(np.mean(self.attitude_error**2))),
            "max_position_error_m": float(position_error.max()),
            "max_attitude_error_rad": float(self.attitude_error.max()),
            "peak_requested_wrench": np.abs(self.tau_requested).max(axis=0).tolist(),
            "peak_applied_wrench": np.abs(self.tau_applied).max(axis=0).tolist(),
            "peak_margin": float(self.margin.max()),
            "min_sigma_dot": float(self.sigma_dot.min()),
            "final_parameter_estimate": self.a_hat[-1].tolist(),
        }


def simulate(scenario, plant, duration: float | None = None,
             on_step: Callable[[Controller], None] | None = None) -> Run:
    """Fly `scenario` (name, path or Scenario) with `plant`, which must already be at the
    scenario's initial state. The loop ends once sigma reaches the scenario's duration (or
    `duration`, seconds of reference), or at its time_limit; the last sample is recorded but not
    applied. `on_step(controller)` is called after every control step (for checks or live views)."""
    scenario = load_scenario(scenario, {"run.duration": duration} if duration is not None else None)
    controller = Controller(scenario)
    states: list[ControllerState] = []
    outputs, k = plant.outputs, 0
    start = time.perf_counter()
    while True:
        wrench = controller.update(k * scenario.run.dt, outputs[_POS], outputs[_QUAT], outputs[_NU])
        states.append(controller.state)
        if on_step is not None:
            on_step(controller)
        if controller.finished:
            break
        plant.set_wrench(wrench)
        outputs = plant.step(scenario.run.dt)
        k += 1
    return run_from_states(scenario, states, time.perf_counter() - start)


def run_from_states(scenario, states: list[ControllerState], wall_s: float) -> Run:
    """A `Run` of the states a `Controller` went through (in process here, or over MAVLink)."""
    series = {f.name: np.array([getattr(s, f.name) for s in states]) for f in fields(ControllerState)}
    return Run(scenario.name, scenario.controller.law, scenario.run.dt, wall_s, series)
