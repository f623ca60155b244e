"""A run's tracking figures from its per-step arrays: the one definition that `uuv simulate`,
the controller's summary of `uuv run` and the analysis of logs share, so they cannot drift apart."""

import numpy as np


def attitude_error_angles(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """Rotation angle from q_d to q per row (rad, in [0, pi]), the same for q and -q: 2 atan2(|eps~|,
    |eta~|) of q~ = q_d* (x) q, accurate at small angles (the array form of
    `quaternion.attitude_error_angle`)."""
    eta = q_d[:, 0] * q[:, 0] + np.einsum("ij,ij->i", q_d[:, 1:], q[:, 1:])
    eps = q_d[:, :1] * q[:, 1:] - q[:, :1] * q_d[:, 1:] - np.cross(q_d[:, 1:], q[:, 1:])
    return 2.0 * np.arctan2(np.linalg.norm(eps, axis=1), np.abs(eta))


def tracking_summary(*, time, pos_error, attitude_error, tau_requested, tau_applied, margin, sigma, sigma_dot,
                     a_hat) -> dict:
    """The figures of a run, one row per control step: `pos_error` p - p_d (m, 3 per row),
    `attitude_error` (rad), the requested and applied wrench, the saturation margin mu, the
    reference time sigma and its rate, the parameter estimate."""
    position = np.linalg.norm(pos_error, axis=1)
    return {
        "steps": len(time),
        "duration_s": float(time[-1]),
        "sigma_end_s": float(sigma[-1]),
        "rms_position_error_m": float(np.sqrt(np.mean(position**2))),
        "rms_attitude_error_rad": float(np.sqrt(np.mean(attitude_error**2))),
        "max_position_error_m": float(position.max()),
        "max_attitude_error_rad": float(np.max(attitude_error)),
        "peak_requested_wrench": np.abs(tau_requested).max(axis=0).tolist(),
        "peak_applied_wrench": np.abs(tau_applied).max(axis=0).tolist(),
        "peak_margin": float(np.max(margin)),
        "min_sigma_dot": float(np.min(sigma_dot)),
        "final_parameter_estimate": np.asarray(a_hat)[-1].tolist(),
    }


class TrackingFigures:
    """`tracking_summary` of a run fed one step at a time, in memory that does not grow with the run.

    A step is one row of a block buffer, and each full block is reduced at once: `add` only copies
    the step in (3.7-4.7 us a step against 10.7-16 us with running maxima per step, side by side at
    a load average of 6).
    Maxima and minima are exact whatever the blocking (max and min do not depend on the order, and
    np.max / np.min propagate NaN over a block as over the whole run), and a row's norm is the same
    row's norm in any block. The two root-mean-squares need numpy's own summation order to come out
    bit for bit the same, so the per-step position and attitude errors (16 bytes a step) go to an
    anonymous temporary file and are summed with `np.mean` at the end: the summary equals
    `tracking_summary` of the whole arrays exactly.
    """

    _POS, _ATT, _REQUESTED, _APPLIED, _MARGIN, _SIGMA_DOT = slice(0, 3), 3, slice(4, 10), slice(10, 16), 16, 17

    def __init__(self, block: int = 4096):
        self.steps = 0
        # per step: p - p_d, attitude error, tau requested, applied, mu, sigma_dot. Written through now: a
        # buffer left to be paged in as it fills grew the controller's RSS for the first `block` steps
        # (590 KB at 4096 rows, tests/test_memory.py's x1.004), which is not growth with the run.
        self._rows = np.full((block, 18), np.nan)
        self._filled = 0
        self._file = None
        self._last = None
        self._peaks = None  # (peak |requested|, peak |applied|, peak margin, min sigma_dot) of the blocks reduced

    def add(self, time, pos_error, attitude_error, tau_requested, tau_applied, margin, sigma, sigma_dot,
            a_hat) -> None:
        """One control step (the fields of one ControllerState, in this order or by name). `a_hat` is
        kept as given, not copied, until the next step: do not change it in place (a step's state is
        new each step); copying it each step was ~1 us of the lockstep loop's."""
        row = self._rows[self._filled]
        row[self._POS], row[self._ATT], row[self._REQUESTED] = pos_error, attitude_error, tau_requested
        row[self._APPLIED], row[self._MARGIN], row[self._SIGMA_DOT] = tau_applied, margin, sigma_dot
        self._filled += 1
        if self._filled == len(self._rows):
            self._reduce()
        self._last = (time, sigma, a_hat)
        self.steps += 1

    def _reduce(self) -> None:
        """The block's rows into the running peaks and the error file; the block is empty after."""
        rows = self._rows[:self._filled]
        if not len(rows):
            return
        peaks = (np.abs(rows[:, self._REQUESTED]).max(axis=0), np.abs(rows[:, self._APPLIED]).max(axis=0),
                 np.max(rows[:, self._MARGIN]), np.min(rows[:, self._SIGMA_DOT]))
        if self._peaks is not None:
            combine = (np.maximum, np.maximum, np.maximum, np.minimum)
            peaks = tuple(f(before, now) for f, before, now in zip(combine, self._peaks, peaks))
        self._peaks = peaks
        errors = np.column_stack((np.linalg.norm(rows[:, self._POS], axis=1), rows[:, self._ATT]))
        if self._file is None:
            import tempfile
            self._file = tempfile.TemporaryFile(prefix="uuv-tracking-")
        self._file.write(errors.tobytes())
        self._filled = 0

    def _errors(self) -> np.ndarray:
        """Every step's (position error, attitude error), in order (the block so far reduced first)."""
        self._reduce()
        self._file.seek(0)
        errors = np.frombuffer(self._file.read(), dtype=float).reshape(-1, 2)
        self._file.seek(0, 2)
        return errors

    def summary(self) -> dict:
        """The figures of `tracking_summary`, in its order."""
        if not self.steps:
            raise ValueError("no steps")
        errors = self._errors()
        position, attitude = np.ascontiguousarray(errors[:, 0]), np.ascontiguousarray(errors[:, 1])
        time, sigma, a_hat = self._last
        return {
            "steps": self.steps,
            "duration_s": float(time),
            "sigma_end_s": float(sigma),
            "rms_position_error_m": float(np.sqrt(np.mean(position**2))),
            "rms_attitude_error_rad": float(np.sqrt(np.mean(attitude**2))),
            "max_position_error_m": float(position.max()),
            "max_attitude_error_rad": float(np.max(attitude)),
            "peak_requested_wrench": self._peaks[0].tolist(),
            "peak_applied_wrench": self._peaks[1].tolist(),
            "peak_margin": float(self._peaks[2]),
            "min_sigma_dot": float(self._peaks[3]),
            "final_parameter_estimate": np.array(a_hat, dtype=float).tolist(),
        }

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
