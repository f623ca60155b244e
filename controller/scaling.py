"""Online trajectory scaling: the reference is flown on a virtual time sigma (CONTROL.md §7, paper §IV).

The requested wrench is affine in sigma_ddot, so it stays continuous only if sigma_dot *and*
sigma_ddot do: the speed-up and slow-down filters share the state (sigma, sigma_dot, sigma_ddot)
and differ only in target and rate. Each is a critically damped second-order filter on sigma_dot,

    sigma_dddot = rate^2 (target - sigma_dot) - 2 rate sigma_ddot,   target 1 (speed up) or 0 (slow down).

Under such a filter c = sigma_ddot + rate (sigma_dot - target) keeps its sign (it decays as
e^(-rate t)), so the wedge -rate_down sigma_dot <= sigma_ddot <= rate_up (1 - sigma_dot) is
invariant under either filter and any switching between them as long as
rate_up / 2 <= rate_down <= 2 rate_up; starting at sigma_dot = 1, sigma_ddot = 0, this keeps
0 <= sigma_dot <= 1: sigma never runs backwards and never outruns the nominal trajectory.
"""

import numpy as np


def saturation_margin(tau_requested, tau_max) -> float:
    """mu = max_i |tau_i| / tau_max_i over the requested wrench (> 1: saturated)."""
    return float((np.abs(tau_requested) / tau_max).max())


class Unscaled:
    """sigma = t: the reference at its nominal speed."""
    sigma_dot, sigma_ddot, slowing = 1.0, 0.0, False

    def __init__(self):
        self.sigma = 0.0

    def advance(self, h: float) -> None:
        self.sigma += h

    def select(self, margin: float) -> None:
        """Nothing to choose: the margin is only logged."""


class TrajectoryScaler:
    """Slows the reference down while the requested wrench saturates, speeds it back up when not.

    Hysteresis on the margin mu: slow down when mu > slow_down_above, speed up again when
    mu < speed_up_below (speed_up_below <= slow_down_above <= 1 stops before the limit is reached).
    """

    def __init__(self, speed_up_rate: float, slow_down_rate: float, slow_down_above: float,
                 speed_up_below: float):
        if not 0.5 * speed_up_rate <= slow_down_rate <= 2.0 * speed_up_rate:
            raise ValueError(f"slow_down_rate = {slow_down_rate} must lie in [speed_up_rate / 2, 2 speed_up_rate] "
                             f"= [{0.5 * speed_up_rate}, {2.0 * speed_up_rate}] to keep 0 <= sigma_dot <= 1")
        if not 0.0 < speed_up_below <= slow_down_above:
            raise ValueError(f"need 0 < speed_up_below ({speed_up_below}) <= slow_down_above ({slow_down_above})")
        self.rates = {False: speed_up_rate, True: slow_down_rate}
        self.slow_down_above, self.speed_up_below = slow_down_above, speed_up_below
        self.sigma, self.sigma_dot, self.sigma_ddot, self.slowing = 0.0, 1.0, 0.0, False

    def advance(self, h: float) -> None:
        """The exact flow of the selected filter over h (python-control's c2d gives the same)."""
        rate, target = self.rates[self.slowing], 0.0 if self.slowing else 1.0
        e, c = self.sigma_dot - target, self.sigma_ddot + rate * (self.sigma_dot - target)
        decay = np.exp(-rate * h)
        self.sigma += target * h + e * (1.0 - decay) / rate + c * ((1.0 - decay) / rate**2 - h * decay / rate)
        e = (e + c * h) * decay  # e(t) = (e0 + c0 t) e^(-rate t)
        self.sigma_dot = min(max(target + e, 0.0), 1.0)  # the clip only removes round-off
        self.sigma_ddot = c * decay - rate * e

    def select(self, margin: float) -> None:
        if margin > self.slow_down_above:
            self.slowing = True
        elif margin < self.speed_up_below:
            self.slowing = False

    def filter(self, slowing: bool):
        """The filter as a python-control state-space system: states (sigma, sigma_dot, sigma_ddot),
        input the target sigma_dot, for design checks (poles, damping, step response, c2d)."""
        import control  # only for design and checks: it costs a second to import
        rate = self.rates[slowing]
        A = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -rate**2, -2.0 * rate]]
        return control.ss(A, [[0.0], [0.0], [rate**2]], np.eye(3), np.zeros((3, 1)))
