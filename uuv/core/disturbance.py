"""The ocean current both runners feed into the FMU's current_* inputs (README "Real water").

Per NED axis a first-order Gauss-Markov process about a mean, v_c' = -(v_c - mean) / T + w, stepped
exactly over each control period dt (the FMU holds its input over the step):

    v_c[k+1] = mean + phi (v_c[k] - mean) + sigma sqrt(1 - phi^2) n_k,   phi = exp(-dt / T),  n_k ~ N(0, I)

so sigma is the stationary standard deviation whatever dt is. It starts at the mean. The sequence is
a function of the seed and dt only: `uuv simulate` and the bridge of `uuv run` fly the same one.
"""

import math

import numpy as np


class OceanCurrent:
    """The current over step k (`value`), advanced once per step (`advance`). `config` has `sigma`
    (3), `time_constant` and `seed`; `mean` is the NED mean (m/s)."""

    def __init__(self, mean, config, dt: float):
        self.mean = np.array(mean, dtype=float)
        self.sigma = np.array(config.sigma, dtype=float)
        self.phi = math.exp(-dt / config.time_constant)
        self.drive = self.sigma * math.sqrt(1.0 - self.phi ** 2)
        self.rng = np.random.default_rng(config.seed)
        self.value = self.mean.copy()
        # False for a constant current: then nobody needs to set the FMU's input after its start. Kept, not
        # worked out: `bool(sigma.any())` cost 3.0 us a call (warm), asked every step by the bridge and
        # twice a step by the in-process loop
        self.varying = bool(self.sigma.any())

    def advance(self) -> np.ndarray:
        """The current over the next step."""
        self.value = self.mean + self.phi * (self.value - self.mean) + self.drive * self.rng.standard_normal(3)
        return self.value


def current_from(scenario) -> OceanCurrent:
    """The scenario's [current] (its mean defaults to the [plant] current_* values)."""
    return OceanCurrent(scenario.current_mean, scenario.current, scenario.run.dt)


def current_drag(nu, quat_R, current, linear_drag, quadratic_drag) -> np.ndarray:
    """The force the current exerts on the vehicle, NED (N): R [D(nu) nu - D(nu_rel) nu_rel]_{X,Y,Z}
    with the plant's diagonal drag and nu_rel = nu - [R^T v_c; 0] (README "The plant FMU"). `quat_R`
    is R(q) body -> NED; the drag vectors are the X, Y, Z entries of Dl and Dq."""
    v = np.asarray(nu, dtype=float)[:3]
    v_rel = v - quat_R.T @ np.asarray(current, dtype=float)
    Dl, Dq = np.asarray(linear_drag, dtype=float), np.asarray(quadratic_drag, dtype=float)
    body = (Dl + Dq * np.abs(v)) * v - (Dl + Dq * np.abs(v_rel)) * v_rel
    return quat_R @ body
