"""Thrust allocation: the law's wrench to per-thruster thrusts and commands (docs/CONTROL.md "Thrusters").

In thruster mode ([plant] input_mode = "thrusters") the law still computes the paper's wrench tau;
this module turns it into what a real vehicle takes, one normalised command per thruster:

    f = B_W^+ tau,  B_W^+ = W^-1 B^T (B W^-1 B^T)^-1       (weighted pseudo-inverse: least sum w_i f_i^2)
    mu = max_i |f_i| / f_max,i(sign f_i)                   (the saturation margin, on thrusters)
    f_sat = f / max(1, mu),  tau_applied = B f_sat = tau / max(1, mu),  c = T^-1(f_sat)

Why one common scale: B f_sat = tau / mu exactly, so a saturated wrench keeps its direction and only
loses magnitude, and the margin the scaler reads is that very scale. ArduSub's AP_Motors6DOF (and
our `uuv.core.mixer.Frame.ardusub_motor_outputs`) normalises the vertical and the horizontal group
each by its own largest |output|, symmetric in sign, then clamps: a surge + heave demand that
saturates one group loses that axis against the other (the direction turns), and a thruster asked
for its full reverse gives the reverse limit, 40.2 N instead of 51.5 N on the T200 (the direction
turns again). Here the limit f_max,i is the curve's in each thrust's own direction (forward or
reverse), so mu <= 1 means every thrust is reachable and the wrench is delivered as asked.
"""

from dataclasses import dataclass

import numpy as np

from uuv.core.errors import UserError
from uuv.core.mixer import FRAMES, Frame
from uuv.core.thruster import CURVES, ThrustCurve

AXIS_NAMES = ("X (surge force)", "Y (sway force)", "Z (heave force)", "K (roll moment)", "M (pitch moment)",
              "N (yaw moment)")
RANK_TOLERANCE = 1e-9  # relative to B's largest singular value


class AllocationError(UserError, ValueError):
    """A frame the law cannot allocate to (B without full rank), or bad weights."""


@dataclass(frozen=True)
class Allocated:
    """One allocation: what was asked of each thruster, what it is given, and the wrench that makes."""
    thrust_requested: np.ndarray  # f = B_W^+ tau (N), before saturation
    thrust: np.ndarray  # f_sat (N)
    command: np.ndarray  # c = T^-1(f_sat), in [-1, 1]
    margin: float  # mu = max_i |f_i| / f_max,i
    wrench: np.ndarray  # B f_sat: the wrench the thrusters deliver (BGF's y filters it)


def check_rank(B, frame: str) -> None:
    """AllocationError unless B (6 x n) reaches every one of the six axes the 6-DOF law commands,
    naming the rank and the axis the thrusters cannot push on."""
    U, singular, _ = np.linalg.svd(B)
    rank = int(np.sum(singular > RANK_TOLERANCE * singular[0])) if singular.size and singular[0] > 0 else 0
    if rank == 6:
        return
    reach = np.linalg.norm(U[:, rank:], axis=1)  # how much of each axis lies where no thrust combination gives
    # Every axis as far out of reach as the farthest, in axis order: with several at once (a planar frame
    # misses Z, K and M alike) one of them picked by argmax would depend on round-off in the SVD.
    axes = [AXIS_NAMES[i] for i in range(6) if reach[i] >= reach.max() - 1e-9]
    named = axes[0] if len(axes) == 1 else ", ".join(axes[:-1]) + " or " + axes[-1]
    raise AllocationError(f"frame {frame!r}: its configuration matrix B has rank {rank} < 6, so no thrust "
                          f"combination gives a pure {named}; the 6-DOF law needs all six axes: "
                          "add or re-aim a thruster (or use [plant] input_mode = 'wrench')")


class Allocator:
    """The weighted pseudo-inverse of a frame's B and the direction-preserving saturation on a thrust curve."""

    def __init__(self, frame: Frame, curve: ThrustCurve, weights=None):
        B = np.array(frame.allocation, dtype=float)
        if B.shape[0] != 6:
            raise AllocationError(f"frame {frame.name!r}: B must have 6 rows (X Y Z K M N), got {B.shape}")
        w = np.ones(B.shape[1]) if weights is None else np.array(weights, dtype=float)
        if w.shape != (B.shape[1],) or not np.all(np.isfinite(w)) or not np.all(w > 0.0):
            raise AllocationError(f"frame {frame.name!r}: thruster weights {np.asarray(weights).tolist()} must be "
                                  f"{B.shape[1]} finite numbers > 0, one per thruster")
        check_rank(B, frame.name)
        self.B, self.curve, self.weights = B, curve, w
        B_over_w = B / w  # B W^-1
        self.pseudo_inverse = np.linalg.solve(B_over_w @ B.T, B_over_w).T  # W^-1 B^T (B W^-1 B^T)^-1

    @property
    def thrusters(self) -> int:
        return self.B.shape[1]

    def __call__(self, tau) -> Allocated:
        f = self.pseudo_inverse @ np.asarray(tau, dtype=float)
        margin = float(np.max(np.abs(f) / self.curve.limit(f)))
        thrust = f / max(1.0, margin)
        return Allocated(f, thrust, self.curve.command(thrust), margin, self.B @ thrust)


def allocator_from(scenario) -> Allocator | None:
    """The scenario's allocator in thruster mode ([plant] frame, thrust_curve; [controller]
    thruster_weights), None in wrench mode."""
    plant = scenario.plant
    if plant.input_mode != "thrusters":
        return None
    return Allocator(FRAMES[plant.frame], CURVES[plant.thrust_curve], scenario.controller.thruster_weights)
