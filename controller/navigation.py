"""The navigation filter ([navigation] filter = true; docs/CONTROL.md "Navigation filter"): a linear
Kalman filter of the position p (NED) and the body velocity v = [u v w], run by the controller at the
control rate between slow, late sensor fixes, with a third block c, the ocean current (NED) the
drag acts against, as a random walk: the vehicle's own estimate of the water it flies in.

Prediction over each control period h, with the measured attitude q and rates omega and the wrench
tau the plant was commanded over it, through a nominal model (M, Dl, Dq from [navigation]):

    p_dot = R(q) v,   v_dot = M^-1 (tau_v - omega x (M v) - D (v - R(q)^T c)),   c_dot = w_c,
    D = diag(Dl + Dq |v_hat - R^T c_hat|)

linear in x = [p; v; c] for the known q, omega and the drag taken at the estimate: x+ = F x + B tau,
F = I + h A, P+ = F P F^T + Q h, Q = diag(q_p^2 I, q_a^2 I, q_c^2) (q_c one value or one per NED axis).
Without c the wrench that holds the vehicle against the current would be read as an acceleration.
With `position_step = "midpoint"` the position block of F is h R(q (x) exp(omega h / 2)), the attitude at
the middle of the step, in place of Euler's h R(q): on a turn Euler's steps are tangents, a polygon whose
centre sits V h / 2 off the circle's, and between fixes the estimate drifts outward at V omega h / 2
(0.008 m/s at 4 m/s, 0.4 rad/s, h = 10 ms); the fixes hold it there as a steady body-fixed offset (0.01 m
sideways and 0.006 m behind, current_spiral_extended). The midpoint's error is the chord's length only,
(omega h)^2 / 24 of the step.

With `acceleration_bias` the state grows by b, a body-frame acceleration bias, a random walk
(`acceleration_bias_noise`): v_dot = M^-1 (...) + b, b_dot = w_b, x = [p; v; c; b], F[v, b] = h I.
Why: with a nominal M, D off the plant's, the model's v_dot errs steadily at steady speed (x0.8 at 4
m/s: a 1.9-kN surge drag taken as 0.8 of itself, ~2 m/s2), and the filter's v follows its model
between fixes, biased by it; process noise only weighs the model less. b takes up that steady error
from the DVL's innovations, as c takes up the current's drag; it stays in the body, where c turns
with the heading, so a turning path tells the two apart.

The law's relative drag subtracts nu_c = [R^T c; 0] (`water`); with `vertical_current = false` only the
horizontal current, c = (c_N, c_E, 0): an ocean current is horizontal, and c_D is where this filter puts
the steady vertical force its model leaves out, W - B above all (0.1 m/s of vertical current holds 20
N of heave drag). The filter keeps c_D for its own prediction; the law's drag columns would otherwise
fly against a fictitious vertical current: the known law, every sensor perfect and no current, held a
0.020-rad pitch error with it, 0.0002 rad without (current_spiral_extended, 60 s).

Correction on each fix (a measurement that changed since the last step: a new sample; the same
rule over MAVLink and in process), with the fix's latency L known from [sensors]: the innovation is
z - H x(t - L), taken against the estimate of L ago (kept in a short history), and the correction
K (z - H x(t - L)), K = P H^T (H P H^T + R)^-1, R = sigma^2 I, is applied to the present estimate and to
the history (after Larsen et al.'s delayed-measurement correction, with P taken at the present).
Attitude and rates are not estimated here (`attitude_filter.py` does, before this filter). With `attitude_prediction` the held, late attitude sample is
carried to the present with the measured rates before anything uses it (the prediction above and the
law): q = q_m (x) exp(omega_m (L_q + a) / 2), L_q the attitude latency of [sensors] and a the time since
the sample arrived. Why: on the spiral (0.4 rad/s, 4 m/s) the 20-ms-late, 50-Hz attitude is 30 ms old
on average, a heading lag of 0.012 rad; p_dot = R(q) v then carries a sideways velocity error of
~0.05 m/s that turns with the heading, and the position estimate runs on a circle around the truth.
Replayed on a recorded 200-s run (no current): position error 0.062 m RMS without, 0.028 m with it
(0.026 m given the true attitude).
"""

import collections

import numpy as np

from uuv.core.quaternion import Rquat, Smtrx, rotated

_I3 = np.eye(3)
N_STATES = 9  # p, v, c; with `acceleration_bias` 12: b too
_ZERO_RATES = np.zeros(3)
SIGMA_FLOOR = 1e-6  # a perfect sensor still gets a (tiny) R: the gain stays finite


class NavigationFilter:
    """One filter per run; `update` once per control step with the raw measurement."""

    def __init__(self, config, sensors, dt: float):
        self.M = np.array(config.inertia, dtype=float)
        self.Dl = np.array(config.linear_drag, dtype=float)
        self.Dq = np.array(config.quadratic_drag, dtype=float)
        self.acceleration_bias = config.acceleration_bias
        self.n_states = N_STATES + 3 * self.acceleration_bias
        self.H_position, self.H_velocity = (np.eye(3, self.n_states, k) for k in (0, 3))
        self.Q = np.diag(np.concatenate(([config.position_noise ** 2] * 3, [config.acceleration_noise ** 2] * 3,
                                         np.broadcast_to(config.current_noise, 3) ** 2,
                                         [config.acceleration_bias_noise ** 2] * (3 * self.acceleration_bias))))
        self.R_position = max(sensors.position.sigma, SIGMA_FLOOR) ** 2 * _I3
        self.R_velocity = max(sensors.velocity.sigma, SIGMA_FLOOR) ** 2 * _I3
        self.lag_position = round(sensors.position.latency / dt)
        self.lag_velocity = round(sensors.velocity.latency / dt)
        self.initial_current_sigma = config.initial_current
        self.initial_bias_sigma = config.initial_acceleration_bias
        self.vertical_current = config.vertical_current
        self.midpoint = config.position_step == "midpoint"
        self.attitude_latency = sensors.attitude.latency if config.attitude_prediction else None
        self.attitude_age = 0.0  # since the attitude sample in hand arrived (s)
        self._quat_raw = None
        self.x = None
        self.P = None
        self.history = collections.deque(maxlen=1 + max(self.lag_position, self.lag_velocity))
        self._last = None  # (pos_raw, v_raw, quat, omega) of the previous call

    def update(self, h: float, pos, quat, nu, tau_applied, quat_given=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pos, quat, nu) for the law: the filtered position and velocity, the attitude (carried to
        the present with `attitude_prediction`, else as measured), the measured rates. quat is
        normalised; quat_given, the attitude as it was given, tells a new sample (default quat)."""
        v_raw, omega = nu[:3], nu[3:]
        if self.attitude_latency is not None:
            quat = self._present_attitude(h, quat, omega, quat if quat_given is None else quat_given)
        if self.x is None:  # the first fix: start there, as sure as the sensors are
            self.x = np.concatenate((pos, v_raw, np.zeros(self.n_states - 6)))
            self.P = np.diag(np.concatenate((np.diag(self.R_position), np.diag(self.R_velocity),
                                             [self.initial_current_sigma ** 2] * 3,
                                             [self.initial_bias_sigma ** 2] * (self.n_states - N_STATES))))
        else:
            self._predict(h, tau_applied)
            if not np.array_equal(pos, self._last[0]):
                self._correct(pos, self.H_position, self.R_position, self.lag_position)
            if not np.array_equal(v_raw, self._last[1]):
                self._correct(v_raw, self.H_velocity, self.R_velocity, self.lag_velocity)
        self._last = (np.array(pos), np.array(v_raw), np.array(quat), np.array(omega))
        self.history.append(self.x.copy())
        return self.x[:3].copy(), quat, np.concatenate((self.x[3:6], omega))

    def _present_attitude(self, h: float, quat, omega, quat_given) -> np.ndarray:
        """q_m (x) exp(omega_m (L_q + a) / 2): the attitude sample in hand, carried to now."""
        if self._quat_raw is None or not np.array_equal(quat_given, self._quat_raw):
            self.attitude_age = 0.0  # a new sample
        else:
            self.attitude_age += h
        self._quat_raw = np.array(quat_given, dtype=float)
        return rotated(quat, (self.attitude_latency + self.attitude_age) * np.asarray(omega, dtype=float))

    @property
    def sigma(self) -> np.ndarray:
        """The standard deviations of p (3) and v (3)."""
        return np.sqrt(np.diag(self.P)[:6])

    @property
    def current(self) -> np.ndarray:
        """c, the estimated ocean current (NED, m/s)."""
        return self.x[6:9].copy()

    @property
    def bias(self) -> np.ndarray:
        """b, the estimated acceleration bias (body, m/s2): zeros without `acceleration_bias`."""
        return self.x[9:].copy() if self.acceleration_bias else np.zeros(3)

    def water(self, quat) -> np.ndarray:
        """nu_c = [R(q)^T c; 0], the estimated current in the body (the law's relative drag); without
        `vertical_current` c = (c_N, c_E, 0)."""
        c = self.x[6:9] if self.vertical_current else np.array([self.x[6], self.x[7], 0.0])
        return np.concatenate((Rquat(quat).T @ c, _ZERO_RATES))

    def _predict(self, h: float, tau_applied) -> None:
        _, _, quat, omega = self._last  # held over the period, as the wrench was
        v, R = self.x[3:6], Rquat(quat)
        drag = self.Dl + self.Dq * np.abs(v - R.T @ self.x[6:9])  # D at the estimated relative velocity
        F = np.eye(self.n_states)
        F[:3, 3:6] = h * (Rquat(rotated(quat, 0.5 * h * np.asarray(omega, dtype=float))) if self.midpoint else R)
        F[3:6, 3:6] -= h * (Smtrx(omega) * self.M + np.diag(drag)) / self.M[:, None]
        F[3:6, 6:9] = h * (drag / self.M)[:, None] * R.T
        if self.acceleration_bias:
            F[3:6, 9:] = h * _I3  # v_dot += b
        self.x = F @ self.x
        self.x[3:6] += h * np.asarray(tau_applied[:3]) / self.M
        self.P = F @ self.P @ F.T + h * self.Q

    def _correct(self, z, H, R, lag: int) -> None:
        past = self.history[-lag] if 0 < lag <= len(self.history) else self.x
        S = H @ self.P @ H.T + R
        K = np.linalg.solve(S, H @ self.P).T  # P H^T S^-1 (S, P symmetric)
        correction = K @ (z - H @ past)
        self.x = self.x + correction
        for i in range(len(self.history)):
            self.history[i] = self.history[i] + correction
        IKH = np.eye(self.n_states) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T  # Joseph form: stays symmetric positive definite
