"""`Controller`: the whole control law as one object, measured state and time in, wrench out.

The in-process runner (`closed_loop.simulate`) and the MAVLink controller process both drive this
one class, so they compute the same wrench from the same measurements. It is deterministic (no wall
clock, no randomness): its only clock is the vehicle time it is given.

One call, at vehicle time t_k with the state measured at t_k:
  1. advance what integrates over [t_{k-1}, t_k]: sigma (scaler), the BGF filters and gains;
  2. reference xi_d(sigma) and its time derivatives; tracking errors, nu_r, nu_r_dot, s;
  3. tau_requested = Y(nu, nu_r, nu_r_dot) a_hat - K_D s (paper eq. 10);
  4. tau_applied = clamp(tau_requested, +-tau_max), the same clamp as the FMU's, which is what the
     BGF filter y and the next step's filters see; the margin mu selects the scaler's next filter.
     In thruster mode ([plant] input_mode = "thrusters") step 4 is the allocation instead
     (`allocation.py`): tau_applied = B f_sat, the wrench the thrusters deliver, mu on thrusters, and
     the call returns the thrusters' commands (`thrusters` holds the whole allocation).

With [controller] kernel = "fast" the same step runs as one compiled function (`fast.py`), the
allocation included, equal to this reference to round-off; the reference objects (estimate, scaler, navigation, ...) then only hold
the configuration, their state does not move, and `state` is built from the kernel's row on demand.
"""

import math
from dataclasses import dataclass
from functools import cache
from operator import attrgetter

import numpy as np

from uuv.core.quaternion import attitude_error_angle
from uuv.scenario import Scenario, load_scenario

from .adaptation import BGF, NOT_ROBUST, TEB, Estimate, Robust
from .allocation import Allocated, allocator_from
from .attitude_filter import AttitudeFilter
from .fast import FastKernelError, FastLaw
from .navigation import NavigationFilter
from .regressor import regressor
from .restoring import ExtraColumns
from .scaling import TrajectoryScaler, Unscaled, saturation_margin
from .tracking import ReferenceSign, track
from .trajectory import Spiral, StationKeeping


class ControllerInputError(ValueError):
    """A measurement the controller refuses (wrong shape, NaN/Inf, zero quaternion, time not increasing)."""


@dataclass(slots=True)
class ControllerState:
    """Everything one call computed, for logs: the requested and applied wrench and every internal.
    A new one (with new arrays) per call."""
    time: float
    sigma: float
    sigma_dot: float
    sigma_ddot: float
    margin: float  # mu = max_i |tau_requested_i| / tau_max_i (thruster mode: max_i |f_i| / f_max,i)
    slowing: bool  # the scaler's filter for the next period
    pos: np.ndarray  # what the law used: measured, or the navigation filter's (quaternion normalised; with
    quat: np.ndarray  # attitude_prediction carried to the present, with attitude_filter the filter's)
    nu: np.ndarray
    pos_desired: np.ndarray
    quat_desired: np.ndarray  # the sign the law is attracted to
    nu_desired: np.ndarray  # [R(q_d)^T p_d_dot; omega_d]
    pos_error: np.ndarray  # p - p_d
    quat_error: np.ndarray  # q - q_d (additive)
    attitude_error: float  # rotation angle between q and q_d (rad)
    nu_r: np.ndarray
    s: np.ndarray
    tau_requested: np.ndarray
    tau_applied: np.ndarray
    a_hat: np.ndarray
    P_norm: float  # ||P||_F (BGF), ||Gamma||_F (TEB), 0 (known)
    forgetting: float  # lambda (BGF), else 0
    e1: np.ndarray  # W a_hat - y (BGF), else 0
    pos_raw: np.ndarray  # the measurement as given (= pos without the navigation filter)
    nu_raw: np.ndarray
    navigation_sigma: np.ndarray  # the filter's standard deviations of p and v (6), 0 without it

    def fields(self, names: tuple) -> tuple:
        """The values of `names` (two or more) at once, as `fast.RowState.fields` gives them."""
        return _getter(names)(self)


@cache
def _getter(names: tuple) -> attrgetter:
    return attrgetter(*names)


def trajectory_from(scenario: Scenario):
    t = scenario.trajectory
    if t.kind == "spiral":
        return Spiral(t.x_m, t.y_m, t.a_omega, t.a_vz, t.b)
    return StationKeeping(t.position, np.radians(t.yaw_deg))


def estimate_from(scenario: Scenario):
    """The parameter estimate of [controller] law: the plant's true a (known), TEB or BGF from a_hat(0)."""
    c, truth = scenario.controller, scenario.plant.parameters
    if c.restoring:  # the plant's true (W - B, z_GB W) follow the 18
        truth = truth + scenario.plant.restoring_parameters
    if c.law == "known":
        return Estimate(truth)
    robust = NOT_ROBUST
    if c.projection or c.dead_zone or c.leakage:
        bounds = tuple(np.array(b) for b in c.bounds()) if c.projection else None
        robust = Robust(c.dead_zone, c.leakage, bounds)
    if c.law == "teb":
        return TEB(c.estimate0(truth), c.gamma, robust)
    return BGF(c.estimate0(truth), c.P0, c.lambda0, c.k0, c.lambda_f, robust, c.gain_check_every)


def scaler_from(scenario: Scenario):
    s = scenario.scaling
    if not s.enabled:
        return Unscaled()
    return TrajectoryScaler(s.rate, s.slow_down_above, s.speed_up_below)


class Controller:
    """The adaptive 6-DOF tracking controller a scenario describes (name, path or `Scenario`)."""

    def __init__(self, scenario, *, allocate: bool = True, tau_max=None):
        """`allocate = False`: a wrench out even in thruster mode (an autopilot that mixes itself, the
        ardusub profile); `tau_max`: per-axis limits in place of [actuators] tau_max (the sticks' reach)."""
        self.scenario = scenario = load_scenario(scenario)
        c = scenario.controller
        self.trajectory = trajectory_from(scenario)
        self.estimate = estimate_from(scenario)
        self.scaler = scaler_from(scenario)
        self.reference_sign = ReferenceSign(c.sign_hysteresis if c.attitude == "sign_aware" else None)
        self.Lambda = np.array([c.lambda_p] * 3 + [c.lambda_q] * 4)  # diag of blockdiag(lambda_p I3, lambda_q I4)
        self.K_D = np.array(c.K_D)
        self.tau_max = np.array(scenario.actuators.tau_max if tau_max is None else tau_max, dtype=float)
        self.extra = ExtraColumns(c.restoring, c.disturbance)
        self.relative_drag = c.relative_drag  # needs the navigation filter (the scenario check)
        self.navigation = (NavigationFilter(scenario.navigation, scenario.sensors, scenario.run.dt)
                           if scenario.navigation.filter else None)
        self.attitude = (AttitudeFilter(scenario.navigation, scenario.sensors, scenario.run.dt)
                         if scenario.navigation.attitude_filter else None)
        self._no_sigma = np.zeros(6)
        self._state: ControllerState | None = None
        self._time = None
        self._tau_applied = np.zeros(6)
        self.allocator = allocator_from(scenario) if allocate else None  # None: the wrench is the output
        self.thrusters: Allocated | None = None  # the last allocation (thruster mode)
        self.kernel = c.kernel
        self._fast = None
        if c.kernel == "fast":
            self._fast = FastLaw(self)  # compiles, or loads the compiled kernel, before any step

    @property
    def state(self) -> ControllerState | None:
        """Everything the last update computed (None before the first)."""
        if self._state is None and self._fast is not None and self._time is not None:
            self._state = self._fast.state()
        return self._state

    @property
    def n_parameters(self) -> int:
        return len(self.estimate.a_hat)

    def last_step(self):
        """The last step's fields by name, the cheapest way per step: the ControllerState (reference
        kernel: built anyway), or the fast kernel's row read by name (`fast.RowState`, no state built)."""
        return self.state if self._fast is None else self._fast.last_step()

    def row(self) -> np.ndarray:
        """kernel = "fast": a copy of the last step as the kernel wrote it (`fast.row_layout` names it);
        cheaper to keep per step than a ControllerState."""
        return self._fast.row.copy()

    @property
    def sigma(self) -> float:
        """The reference time reached so far."""
        return self.scaler.sigma if self._fast is None else self._fast.sigma

    @property
    def finished(self) -> bool:
        """As of the last update: the whole reference is flown (sigma reached [run] duration) or the
        vehicle time reached [run] time_limit. The run ends there, the last wrench unapplied."""
        run, slack = self.scenario.run, 1e-9 * self.scenario.run.dt
        return self._time is not None and (self.sigma >= run.duration - slack or self._time >= run.time_limit - slack)

    def update(self, t: float, pos, quat, nu) -> np.ndarray:
        """The saturated wrench [X Y Z K M N] to apply from vehicle time t (thruster mode: one command
        in [-1, 1] per thruster), given the state measured at t (NED position, unit quaternion wxyz
        body -> NED, body velocity u v w p q r). The first call starts the reference (sigma = 0);
        later calls must come at increasing t."""
        if self._fast is not None:
            return self._fast_update(t, pos, quat, nu)
        quat_given = quat
        pos, quat, nu = self._checked(t, pos, quat, nu)
        h = 0.0 if self._time is None else t - self._time
        self._time = t
        if h > 0.0:
            self.scaler.advance(h)  # 1.
        scaler = self.scaler
        pos_raw, nu_raw, nav_sigma = pos, nu, self._no_sigma
        if self.attitude is not None:  # the law (and the navigation filter) see the fused attitude and rates
            quat, omega = self.attitude.update(h, quat, nu[3:], quat_given)
            nu = np.concatenate((nu[:3], omega))
        if self.navigation is not None:  # the law sees the filtered position and velocity
            pos, quat, nu = self.navigation.update(h, pos, quat, nu, self._tau_applied, quat_given)
            nav_sigma = self.navigation.sigma
        ref = self.trajectory.sample(scaler.sigma).time_scaled(scaler.sigma_dot, scaler.sigma_ddot)  # 2.
        if self.reference_sign(quat, ref.quat) < 0.0:
            ref = ref.negated()
        tracking = track(np.concatenate((pos, quat)), nu, ref, self.Lambda)
        water = self.navigation.water(quat) if self.relative_drag else None  # nu_c of the relative drag
        Y = regressor(nu, tracking.nu_r, tracking.nu_r_dot, water)
        extra = self.extra(quat)  # the extensions' columns, the same in Y and Y0; None without them
        if extra is not None:
            Y = np.hstack((Y, extra))
        a_hat = self.estimate.update(h, Y, tracking.s, nu, self._tau_applied, extra, water)
        tau_requested = Y @ a_hat - self.K_D * tracking.s  # 3.
        if self.allocator is None:  # 4.
            self._tau_applied = np.minimum(np.maximum(tau_requested, -self.tau_max), self.tau_max)
            margin = saturation_margin(tau_requested, self.tau_max)
            command = self._tau_applied
        else:
            self.thrusters = self.allocator(tau_requested)
            self._tau_applied, margin, command = self.thrusters.wrench, self.thrusters.margin, self.thrusters.command
        scaler.select(margin)
        self._state = ControllerState(
            t, scaler.sigma, scaler.sigma_dot, scaler.sigma_ddot, margin, scaler.slowing, pos, quat, nu,
            ref.pos, ref.quat, ref.nu, tracking.xi_error[:3], tracking.xi_error[3:],
            attitude_error_angle(quat, ref.quat), tracking.nu_r, tracking.s, tau_requested, self._tau_applied,
            a_hat, self.estimate.gain_norm, self.estimate.forgetting, self.estimate.prediction_error,
            pos_raw, nu_raw, nav_sigma)
        return command

    def _fast_update(self, t, pos, quat, nu) -> np.ndarray:
        """update() through the compiled kernel, with the same checks (the kernel's, then these messages)."""
        last = self._time
        if last is None or not t > last or not math.isfinite(t):  # the first call, or the refusals
            self._check_time(t)
        code = self._fast.step(t, 0.0 if last is None else t - last, pos, quat, nu)
        if code:
            raise self.fast_failure(t, pos, quat, nu, code)
        self.fast_stepped(t)
        return self._fast.output()

    def fast_stepped(self, t: float) -> None:
        """After the fast kernel stepped at time t (here, or in the controller process's compiled
        answer, `fast_answer.py`): the controller's own record of it."""
        self._time, self._state = t, None
        if self.allocator is not None:
            self.thrusters = self._fast.allocated()

    def fast_failure(self, t, pos, quat, nu, code: int) -> Exception:
        """The error of a fast step that returned `code`: the reference's message for a fault of the
        measurement (the kernel's checks have moved nothing), else the gain's."""
        try:
            self._checked(t, pos, quat, nu)
        except ControllerInputError as e:
            return e
        return FastKernelError(f"the fast kernel failed at t = {t!r} (code {code}: the BGF gain P^-1 is no "
                               "longer positive definite)")

    def _check_time(self, t):
        if not math.isfinite(t):
            raise ControllerInputError(f"time t = {t!r} is not finite")
        if self._time is not None and not t > self._time:
            raise ControllerInputError(f"time t = {t!r} must increase (previous call at {self._time!r})")

    def _checked(self, t, pos, quat, nu):
        """The measurement as float arrays, quaternion normalised, or ControllerInputError naming the culprit."""
        self._check_time(t)
        measured = []
        for name, value, size in (("pos", pos, 3), ("quat", quat, 4), ("nu", nu, 6)):
            array = np.array(value, dtype=float)
            if array.shape != (size,):
                raise ControllerInputError(f"{name} must have {size} values, got shape {array.shape}")
            measured.append(array)
        if not np.isfinite(np.concatenate(measured)).all():  # one check on the usual path
            name, array = next((n, a) for n, a in zip(("pos", "quat", "nu"), measured) if not np.isfinite(a).all())
            raise ControllerInputError(f"{name} = {array.tolist()} is not finite")
        norm = math.sqrt(measured[1] @ measured[1])
        if not norm > 1e-6:
            raise ControllerInputError(f"quat = {measured[1].tolist()} has no direction (norm {norm!r})")
        measured[1] /= norm
        return measured
