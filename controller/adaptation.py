"""Parameter estimates behind one interface: known (the baseline), TEB and BGF composite (CONTROL.md §5).

Every law is stepped once per control period with `update(h, Y, s, nu, tau_applied)` (h = 0 at the
first call) and returns the estimate a_hat used in tau = Y a_hat - K_D s. They expose the same
read-only internals for logs: `a_hat`, `gain_norm` (||Gamma||_F or ||P||_F), `forgetting` (lambda)
and `prediction_error` (e1 = W a_hat - y); a law without a quantity reports 0 for it.
"""

import math

import numpy as np

from .prediction import FilteredRegressor
from .regressor import N_PARAMETERS


class Estimate:
    """An estimate held fixed. Given the true a, this is the known-parameter baseline (paper eq. 5
    written as Y a - K_D s); the adaptive laws below derive from it."""
    gain_norm = 0.0
    forgetting = 0.0

    def __init__(self, a):
        self.a_hat = np.array(a, dtype=float)
        self.prediction_error = np.zeros(6)

    def update(self, h, Y, s, nu, tau_applied) -> np.ndarray:
        return self.a_hat


class TEB(Estimate):
    """Constant-gain tracking-error-based adaptation, a_hat_dot = -Gamma Y^T s (paper eq. 9), Gamma = gamma I.

    Explicit Euler: with gamma = 50 the loop it closes through the plant is slow next to 10 ms."""

    def __init__(self, a0, gamma: float):
        super().__init__(a0)
        self.gamma = gamma
        self.gain_norm = gamma * np.sqrt(N_PARAMETERS)

    def update(self, h, Y, s, nu, tau_applied) -> np.ndarray:
        self.a_hat = self.a_hat - h * self.gamma * (Y.T @ s)
        return self.a_hat


class BGF(Estimate):
    """Bounded-gain-forgetting composite adaptation (paper eqs. 13, 14, 17, 18):

        a_hat_dot = -P (Y^T s + W^T e1),  d/dt P^-1 = -lambda P^-1 + W^T W,  lambda = lambda0 (1 - ||P||_F / k0)+

    The state is P^-1, stepped exactly over h with W held (it is linear with rates <= lambda0) and
    kept exactly symmetric. The update of a_hat is implicit in its stiff W^T W a_hat term (gains of
    P ~ 1e4), which makes it stable at any period; it solves with P^-1, never inverts it. A step can
    grow P by e^(lambda h) at most, and x e^(lambda0 h (1 - x)) <= 1 for x = ||P||_F / k0 <= 1 when
    lambda0 h <= 1: so ||P||_F <= k0 holds at every step, not only in the limit h -> 0.
    """

    def __init__(self, a0, P0: float, lambda0: float, k0: float, lambda_f: float):
        super().__init__(a0)
        self.lambda0, self.k0 = lambda0, k0
        self.P_inverse = np.eye(N_PARAMETERS) / P0
        self.filters = FilteredRegressor(lambda_f)
        self._measure_gain()

    def _measure_gain(self):
        """||P||_F and lambda from the eigenvalues of P^-1 (also the proof that P is positive definite)."""
        self.P_eigenvalues = 1.0 / np.linalg.eigvalsh(self.P_inverse)
        self.gain_norm = math.sqrt(self.P_eigenvalues @ self.P_eigenvalues)
        self.forgetting = max(0.0, self.lambda0 * (1.0 - self.gain_norm / self.k0))

    def update(self, h, Y, s, nu, tau_applied) -> np.ndarray:
        W, y = self.filters.update(h, nu, tau_applied)
        if h > 0.0:
            WtW = W.T @ W
            lam = self.forgetting
            decay = math.exp(-lam * h)
            held = -math.expm1(-lam * h) / lam if lam > 0.0 else h  # int_0^h e^(-lam t) dt
            P_inverse = decay * self.P_inverse + held * WtW  # eq. 13, exact over h
            self.P_inverse = 0.5 * (P_inverse + P_inverse.T)
            # backward Euler in a_hat: (P^-1 + h W^T W)(a+ - a) = -h (Y^T s + W^T (W a - y))
            gradient = Y.T @ s + W.T @ (W @ self.a_hat - y)
            self.a_hat = self.a_hat - h * np.linalg.solve(self.P_inverse + h * WtW, gradient)
            self._measure_gain()
        self.prediction_error = W @ self.a_hat - y  # eq. 18
        return self.a_hat
