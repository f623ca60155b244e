"""Online trajectory scaling: the reference is flown on a virtual time sigma (CONTROL.md §7, paper §IV).

The requested wrench is affine in sigma_ddot, so it stays continuous only if sigma_dot *and*
sigma_ddot do: the speed-up filter (target sigma_dot = 1) and the slow-down filter (target 0) share
the state (sigma, sigma_dot, sigma_ddot). Both are one critically damped second-order filter on
sigma_dot, its target blended by the saturation margin mu:

    sigma_dddot = rate^2 (target - sigma_dot) - 2 rate sigma_ddot,
    target = 1 (speed up) for mu <= speed_up_below, 0 (slow down) for mu >= slow_down_above,
             linear in between.

Why blend rather than switch: the wrench answers sigma_ddot at once, so a switch on mu closes a
fast relay loop (measured: the requested X chattered as a 330-440 N sawtooth at 12-16 Hz); with
the blend the loop settles (X steady at 418 N on the paper's run, peak 489 N under the 500 N limit).

Why the bounds hold: under either extreme filter c = sigma_ddot + rate (sigma_dot - target) keeps
its sign, so the wedge -rate sigma_dot <= sigma_ddot <= rate (1 - sigma_dot) is invariant; the
vector field is affine in the target, so any target in [0, 1] -- a convex combination of the two --
points into the wedge too. From sigma_dot = 1, sigma_ddot = 0 this keeps 0 <= sigma_dot <= 1: sigma
never runs backwards and never outruns the nominal trajectory, whatever the margin does.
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
    """Slows the reference down while the requested wrench nears saturation, speeds it back up when not."""

    def __init__(self, rate: float, slow_down_above: float, speed_up_below: float):
        if not rate > 0:
            raise ValueError(f"rate = {rate} must be > 0")
        if not 0.0 < speed_up_below < slow_down_above:
            raise ValueError(f"need 0 < speed_up_below ({speed_up_below}) < slow_down_above ({slow_down_above})")
        self.rate, self.slow_down_above, self.speed_up_below = rate, slow_down_above, speed_up_below
        self.sigma, self.sigma_dot, self.sigma_ddot = 0.0, 1.0, 0.0
        self.target = 1.0

    @property
    def slowing(self) -> bool:
        """Whether the slow-down filter has any weight (the margin is above the full-speed band)."""
        return self.target < 1.0

    def advance(self, h: float) -> None:
        """The exact flow of the filter over h with the target held (python-control's c2d gives the same)."""
        rate, target = self.rate, self.target
        e, c = self.sigma_dot - target, self.sigma_ddot + rate * (self.sigma_dot - target)
        decay = np.exp(-rate * h)
        self.sigma += target * h + e * (1.0 - decay) / rate + c * ((1.0 - decay) / rate**2 - h * decay / rate)
        e = (e + c * h) * decay  # e(t) = (e0 + c0 t) e^(-rate t)
        self.sigma_dot = min(max(target + e, 0.0), 1.0)  # the clip only removes round-off
        self.sigma_ddot = c * decay - rate * e

    def select(self, margin: float) -> None:
        """The target for the next period from the margin mu of this one."""
        blend = (self.slow_down_above - margin) / (self.slow_down_above - self.speed_up_below)
        self.target = min(max(blend, 0.0), 1.0)

    def filter(self):
        """The filter as a python-control state-space system: states (sigma, sigma_dot, sigma_ddot),
        input the target sigma_dot, for design checks (poles, damping, step response, c2d)."""
        import control  # only for design and checks: it costs a second to import
        rate = self.rate
        A = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -rate**2, -2.0 * rate]]
        return control.ss(A, [[0.0], [0.0], [rate**2]], np.eye(3), np.zeros((3, 1)))
