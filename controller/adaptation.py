"""Parameter estimates behind one interface: known (the baseline), TEB and BGF composite (CONTROL.md §5).

Every law is stepped once per control period with `update(h, Y, s, nu, tau_applied, extra, water)` (h = 0
at the first call; `extra` the extensions' columns of Y0, `restoring.ExtraColumns`, or None; `water` nu_c
of the relative drag, or None) and returns
the estimate a_hat used in tau = Y a_hat - K_D s. They expose the same read-only internals for logs:
`a_hat`, `gain_norm` (||Gamma||_F or ||P||_F), `forgetting` (lambda) and `prediction_error`
(e1 = W a_hat - y); a law without a quantity reports 0 for it.

`Robust` holds the extensions against noise and drift (docs/CONTROL.md "Extensions"), all off by
default, and then every step is the paper's law to the bit:
  - dead zone: the tracking term Y^T s is scaled by f(s) = max(0, 1 - delta / |s|) (continuous, 0 inside);
  - sigma-modification (leakage): the gradient gets sigma (a_hat - a_hat(0));
  - projection onto [a_min, a_max] (`projection`), in the metric of each law's proof.
"""

import math
from dataclasses import dataclass

import numpy as np

from .prediction import FilteredRegressor
from .projection import clip_projection, metric_projection
from .regressor import N_PARAMETERS


@dataclass(frozen=True)
class Robust:
    dead_zone: float = 0.0  # delta on |s|
    leakage: float = 0.0  # sigma, 1/s
    bounds: tuple | None = None  # (a_min, a_max) arrays, or None: no projection

    def tracking_weight(self, s) -> float:
        """f(s) of the dead zone: 1 when off."""
        if self.dead_zone == 0.0:
            return 1.0
        norm = math.sqrt(s @ s)
        return max(0.0, 1.0 - self.dead_zone / norm) if norm > 0.0 else 0.0


NOT_ROBUST = Robust()


class Estimate:
    """An estimate held fixed. Given the true a, this is the known-parameter baseline (paper eq. 5
    written as Y a - K_D s); the adaptive laws below derive from it."""
    gain_norm = 0.0
    forgetting = 0.0

    def __init__(self, a):
        self.a_hat = np.array(a, dtype=float)
        self.prediction_error = np.zeros(6)

    def update(self, h, Y, s, nu, tau_applied, extra=None, water=None) -> np.ndarray:
        return self.a_hat


class TEB(Estimate):
    """Constant-gain tracking-error-based adaptation, a_hat_dot = -Gamma Y^T s (paper eq. 9), Gamma = gamma I.

    Explicit Euler: with gamma = 50 the loop it closes through the plant is slow next to 10 ms.
    With `robust`: a_hat+ = clip(a_hat - h gamma (f(s) Y^T s + sigma (a_hat - a_hat(0)))), the clip
    being the projection in the metric Gamma^-1 (diagonal)."""

    def __init__(self, a0, gamma: float, robust: Robust = NOT_ROBUST):
        super().__init__(a0)
        self.gamma, self.robust, self.a0 = gamma, robust, self.a_hat.copy()
        self.gain_norm = gamma * np.sqrt(len(self.a_hat))

    def update(self, h, Y, s, nu, tau_applied, extra=None, water=None) -> np.ndarray:
        if self.robust is NOT_ROBUST:
            self.a_hat = self.a_hat - h * self.gamma * (Y.T @ s)
            return self.a_hat
        r = self.robust
        gradient = r.tracking_weight(s) * (Y.T @ s) + r.leakage * (self.a_hat - self.a0)
        self.a_hat = self.a_hat - h * self.gamma * gradient
        if r.bounds is not None:
            self.a_hat = clip_projection(self.a_hat, *r.bounds)
        return self.a_hat


class BGF(Estimate):
    """Bounded-gain-forgetting composite adaptation (paper eqs. 13, 14, 17, 18):

        a_hat_dot = -P (Y^T s + W^T e1),  d/dt P^-1 = -lambda P^-1 + W^T W,  lambda = lambda0 (1 - ||P||_F / k0)+

    The state is P^-1, stepped exactly over h with W held (it is linear with rates <= lambda0) and
    kept exactly symmetric. The update of a_hat is implicit in its stiff W^T W a_hat term (gains of
    P ~ 1e4), which makes it stable at any period; it solves with P^-1, never inverts it. A step can
    grow P by e^(lambda h) at most, and x e^(lambda0 h (1 - x)) <= 1 for x = ||P||_F / k0 <= 1 when
    lambda0 h <= 1: so ||P||_F <= k0 holds at every step, not only in the limit h -> 0.

    `check_every` = m > 1 measures ||P||_F only every m-th step (it is the step's costliest part in the
    fast kernel: a Cholesky factor of P^-1 and its inverse, 4.1 of ~15 us at n = 22) and carries an
    upper bound b between measurements: b+ = b e^(lambda h), lambda = lambda0 (1 - b / k0)+ from b.
    It is a bound: P^-1+ = e^(-lambda h) P^-1 + (held) W^T W >= e^(-lambda h) P^-1 (W^T W >= 0), so
    P+ <= e^(lambda h) P in the order of symmetric matrices, and ||.||_F is monotone on positive
    semi-definite matrices: ||P+||_F <= e^(lambda h) ||P||_F <= e^(lambda h) b = b+. It stays <= k0 by
    the argument above, now in b: x e^(lambda0 h (1 - x)) is increasing on [0, 1] when lambda0 h <= 1,
    so b <= k0 gives b+ <= k0. And P^-1 stays positive definite between measurements (a positive
    multiple of a positive definite matrix plus a semi-definite one). The law changes only in that
    lambda, taken from b >= ||P||_F, forgets a little less; `gain_norm` is the bound between
    measurements. m = 1 (the default) is the measured law, bit for bit.
    """

    def __init__(self, a0, P0: float, lambda0: float, k0: float, lambda_f: float, robust: Robust = NOT_ROBUST,
                 check_every: int = 1):
        super().__init__(a0)
        self.lambda0, self.k0, self.robust, self.a0 = lambda0, k0, robust, self.a_hat.copy()
        self.check_every, self.unchecked = check_every, 0  # steps since ||P||_F was last measured
        self.P_inverse = np.eye(len(self.a_hat)) / P0
        self.filters = FilteredRegressor(lambda_f, len(self.a_hat) - N_PARAMETERS)
        self._measure_gain()

    def _measure_gain(self):
        """||P||_F and lambda from the eigenvalues of P^-1 (also the proof that P is positive definite)."""
        self.P_eigenvalues = 1.0 / np.linalg.eigvalsh(self.P_inverse)
        self.gain_norm = math.sqrt(self.P_eigenvalues @ self.P_eigenvalues)
        self.forgetting = max(0.0, self.lambda0 * (1.0 - self.gain_norm / self.k0))

    def _advance_gain(self, lam: float, h: float):
        """After a step with forgetting rate lam: ||P||_F measured, or every check_every-th step only and
        the bound b e^(lam h) between (the class docstring proves it)."""
        self.unchecked += 1
        if self.unchecked >= self.check_every:
            self.unchecked = 0
            self._measure_gain()
        else:
            self.gain_norm = self.gain_norm * math.exp(lam * h)
            self.forgetting = max(0.0, self.lambda0 * (1.0 - self.gain_norm / self.k0))

    def update(self, h, Y, s, nu, tau_applied, extra=None, water=None) -> np.ndarray:
        W, y = self.filters.update(h, nu, tau_applied, extra, water)
        if h > 0.0 and self.robust is not NOT_ROBUST:
            self._robust_step(h, Y, s, W, y)
        elif h > 0.0:
            WtW = W.T @ W
            lam = self.forgetting
            decay = math.exp(-lam * h)
            held = -math.expm1(-lam * h) / lam if lam > 0.0 else h  # int_0^h e^(-lam t) dt
            P_inverse = decay * self.P_inverse + held * WtW  # eq. 13, exact over h
            self.P_inverse = 0.5 * (P_inverse + P_inverse.T)
            # backward Euler in a_hat: (P^-1 + h W^T W)(a+ - a) = -h (Y^T s + W^T (W a - y))
            gradient = Y.T @ s + W.T @ (W @ self.a_hat - y)
            self.a_hat = self.a_hat - h * np.linalg.solve(self.P_inverse + h * WtW, gradient)
            self._advance_gain(lam, h)
        self.prediction_error = W @ self.a_hat - y  # eq. 18
        return self.a_hat

    def _robust_step(self, h, Y, s, W, y) -> None:
        """The same step with the extensions: with G = P^-1 + h (W^T W + sigma I),
        G (u - a) = -h (f(s) Y^T s + W^T (W a - y) + sigma (a - a_hat(0))), then a+ = the projection of u
        onto the bounds in the metric G (projection.metric_projection)."""
        r = self.robust
        WtW = W.T @ W
        lam = self.forgetting
        decay = math.exp(-lam * h)
        held = -math.expm1(-lam * h) / lam if lam > 0.0 else h
        P_inverse = decay * self.P_inverse + held * WtW  # eq. 13, exact over h
        self.P_inverse = 0.5 * (P_inverse + P_inverse.T)
        G = self.P_inverse + h * WtW
        if r.leakage:
            G = G + h * r.leakage * np.eye(len(self.a_hat))
        gradient = (r.tracking_weight(s) * (Y.T @ s) + W.T @ (W @ self.a_hat - y)
                    + r.leakage * (self.a_hat - self.a0))
        u = self.a_hat - h * np.linalg.solve(G, gradient)
        self.a_hat = u if r.bounds is None else metric_projection(u, G, *r.bounds)
        self._advance_gain(lam, h)
