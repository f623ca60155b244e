"""The lean control step ([controller] kernel = "fast"; issue 14): the whole of `Controller.update` --
scaler, attitude and navigation filters, reference, tracking, regressor and extension columns, the known / TEB /
BGF laws with dead zone, leakage and projection, the clamp and the margin, or in thruster mode the allocation
(controller/allocation.py) and the margin on thrusters -- as one numba-compiled
function over flat arrays, called once per step.

Why numba (docs/CONTROL.md "The fast kernel"): the reference step costs 100-180 us and almost all of
it is the Python overhead of ~60 small numpy calls; the arithmetic is ~10k flops, about 3 us. A
compiled kernel removes the overhead wholesale while the code stays a line-by-line transliteration of
the reference modules (so it can be read against them, and tested against them to 1e-12). numba is a
standard of scientific Python, needs no C compiler at run time and caches its machine code on disk
(`cache=True`, under UUV_COSIM_CACHE/numba): a cold cache compiles once (about 10-20 s), later
processes load it in well under a second, before the controller opens its link.

What the kernel does differently from the reference (all of it exact in exact arithmetic):
  - ||P||_F and the positive definiteness of P^-1 from a Cholesky factor L of P^-1 (P = L^-T L^-1),
    not from its eigenvalues; a failed factorisation is an error, where the reference's eigenvalues
    would have gone on silently;
  - the 18x18 (to 23x23) solves by Cholesky (the matrices are symmetric positive definite), not LU;
  - every product written out as loops: sums run in a fixed sequential order, not BLAS's (where the
    loops are blocked, four sums side by side in registers, each keeps that order: the same bits);
  - products with an exact zero factor left out of W^T W (they add +-0 to a sum started at +0: no bit);
  - no array allocated a step: the temporaries live in a workspace (`work_length`);
  - with [controller] gain_check_every = k, ||P||_F measured every k-th step, as the reference does.
Results so agree with the reference to round-off (relative ~1e-15 per step), not to the bit: the
reference stays the default, and the shipped scenarios fly it bit for bit.

The reference modules stay the readable definition of the law; this file must follow them.
"""

from operator import itemgetter

import numpy as np

from uuv.core.errors import UserError
from uuv.mavlink.jit import load_numba

# --- configuration layout (ci: int64, cf: float64) ---------------------------------------------------
I_LAW, I_TRAJ, I_SCALED, I_SIGN_AWARE, I_RESTORING, I_DISTURBANCE, I_ROBUST, I_PROJECTION, I_NAV, \
    I_LAG_P, I_LAG_V, I_HIST, I_N, I_NAV_ATTITUDE, I_RELATIVE_DRAG, I_ATT, I_ATT_LAG, I_VERTICAL_WATER, \
    I_ALLOCATE, I_CHECK_EVERY, I_NAV_MIDPOINT = range(21)
N_CI = 21
LAW_KNOWN, LAW_TEB, LAW_BGF = 0, 1, 2
F_LAMBDA, F_KD, F_TAUMAX = 0, 7, 13  # 7, 6, 6 values
F_XM, F_YM, F_AOMEGA, F_AVZ, F_B, F_STATION = 19, 20, 21, 22, 23, 24  # station: x y z yaw (4)
F_RATE, F_SLOW, F_SPEED, F_HYST, F_GAMMA, F_LAMBDA0, F_K0, F_LAMBDAF, F_DEADZONE, F_LEAKAGE = range(28, 38)
F_NAV_M, F_NAV_DL, F_NAV_DQ, F_NAV_Q, F_NAV_RP, F_NAV_RV, F_NAV_IC, F_NAV_LQ = 38, 41, 44, 47, 59, 60, 61, 62
F_NAV_B0 = 63  # sigma_b(0) of the acceleration bias; F_NAV_Q: diag Q of p, v, c, b (12, b's used when on)
F_ATT_QW, F_ATT_QB, F_ATT_R, F_ATT_B0 = 64, 65, 66, 67  # the attitude filter's q_w, q_b, sigma_q^2, sigma_b(0)
F_FORWARD, F_REVERSE, F_DEADBAND = 68, 69, 70  # the thrust curve's (thruster mode)
N_CF = 71

# --- the allocation's table (thruster mode; float64, a row per thruster): its B_W^+ row and B column, and
# the last step's allocation (allocation.Allocated: f, f_sat, c) ------------------------------------------
A_PSEUDO_INVERSE, A_B, A_REQUESTED, A_THRUST, A_COMMAND = 0, 6, 12, 13, 14  # 6, 6, 1, 1, 1 values
N_A = 15

# --- scalar and small-vector state (st: float64) ------------------------------------------------------
S_SIGMA, S_SIGMA_DOT, S_SIGMA_DDOT, S_TARGET, S_SIGN, S_FILTERS_STARTED, S_GAIN, S_FORGET = range(8)
S_TAU, S_Y, S_NU_PREV, S_NU_F = 8, 14, 20, 26  # 6 each
S_NAV_STARTED, S_NAV_X, S_NAV_LAST_POS, S_NAV_LAST_V, S_NAV_LAST_Q, S_NAV_LAST_W = 32, 33, 45, 48, 51, 55
S_HIST_COUNT, S_HIST_HEAD, S_NAV_RAW_Q, S_NAV_AGE = 58, 59, 60, 64  # x: p v c (b) in 12; raw q: 4 values
S_ATT_STARTED, S_ATT_Q, S_ATT_B, S_ATT_RAW, S_ATT_COUNT, S_ATT_HEAD = 65, 66, 70, 73, 77, 78  # q_hat 4, b_hat 3, raw 4
S_UNCHECKED = 79  # BGF: steps since ||P||_F was last measured
N_ST = 80

# --- one step's output row: the fields of ControllerState in order (-1: scalar; 0: n values) -----------
ROW_FIELDS = (("time", -1), ("sigma", -1), ("sigma_dot", -1), ("sigma_ddot", -1), ("margin", -1),
              ("slowing", -1), ("pos", 3), ("quat", 4), ("nu", 6), ("pos_desired", 3), ("quat_desired", 4),
              ("nu_desired", 6), ("pos_error", 3), ("quat_error", 4), ("attitude_error", -1), ("nu_r", 6),
              ("s", 6), ("tau_requested", 6), ("tau_applied", 6), ("a_hat", 0), ("P_norm", -1),
              ("forgetting", -1), ("e1", 6), ("pos_raw", 3), ("nu_raw", 6), ("navigation_sigma", 6))


def row_layout(n: int) -> dict[str, slice | int]:
    """Where each ControllerState field sits in a row, for n parameters: a slice, or an index for a scalar."""
    layout, at = {}, 0
    for name, size in ROW_FIELDS:
        size = n if size == 0 else size
        if size < 0:
            layout[name], at = at, at + 1
        else:
            layout[name], at = slice(at, at + size), at + size
    return layout


O_TIME, O_SIGMA, O_SIGMA_DOT, O_SIGMA_DDOT, O_MARGIN, O_SLOWING, O_POS, O_QUAT, O_NU, O_POS_D, O_QUAT_D, \
    O_NU_D, O_POS_ERR, O_QUAT_ERR, O_ATT_ERR, O_NU_R, O_S, O_TAU_REQ, O_TAU_APP = \
    0, 1, 2, 3, 4, 5, 6, 9, 13, 19, 22, 26, 32, 35, 39, 40, 46, 52, 58
O_A_HAT = 64  # then P_norm, forgetting, e1 (6), pos_raw (3), nu_raw (6), navigation_sigma (6) after the n


class RowState:
    """One step's row read by ControllerState's field names (scalars as numpy floats). What the
    controller process logs and sums each step: building a ControllerState from the row costs a
    dict of ~26 conversions and a dataclass a step; reading the ~9 fields used costs an index each."""

    __slots__ = ("_row", "_layout", "_getters")

    def __init__(self, row: np.ndarray, layout: dict, getters: dict | None = None):
        self._row, self._layout = row, layout
        self._getters = {} if getters is None else getters  # shared by one law's rows: made once per tuple of names

    def __getattr__(self, name: str):
        try:
            return self._row[self._layout[name]]
        except KeyError:
            raise AttributeError(name) from None

    @property
    def row(self) -> np.ndarray:
        return self._row

    @property
    def layout(self) -> dict:
        return self._layout

    def fields(self, names: tuple) -> tuple:
        """The values of `names` (two or more) at once: one `operator.itemgetter` over the row, where an
        attribute each goes through `__getattr__` (~0.9 us each: /controller/state's 17 were ~15 us)."""
        getter = self._getters.get(names)
        if getter is None:
            getter = self._getters[names] = itemgetter(*(self._layout[name] for name in names))
        return getter(self._row)


def row_length(n: int) -> int:
    return O_A_HAT + n + 2 + 6 + 3 + 6 + 6


def work_length(n: int) -> int:
    """The size of the step's workspace (its temporaries, carved in `_fast_kernel.step` in order): 157
    values of fixed-size vectors and 3x3 matrices, Y, Y(nu, nu, 0) and W (6 x n), G and its Cholesky
    factor (n x n), L^-1 (n x (n + 3)), three n-vectors."""
    return 157 + 18 * n + 2 * n * n + n * (n + 3) + 3 * n


# --- error codes of the kernel ----------------------------------------------------------------------
OK, NOT_FINITE, NO_DIRECTION, NOT_POSITIVE_DEFINITE, BAD_SHAPE = 0, 1, 2, 3, 4


class FastKernelError(UserError):
    """The fast kernel cannot run (numba missing) or its gain lost positive definiteness."""


def _numba():
    """numba, its cache under UUV_COSIM_CACHE/numba (`uuv.mavlink.jit.load_numba`); FastKernelError without it."""
    return load_numba(FastKernelError)


_KERNEL = None


def kernel():
    """The compiled step (compiled or loaded from the cache on first use)."""
    global _KERNEL
    if _KERNEL is None:
        from . import _fast_kernel  # imports numba, defines the jitted functions
        _KERNEL = _fast_kernel.step
    return _KERNEL


class FastLaw:
    """The state and configuration of one Controller's law in flat arrays, and its compiled step."""

    def __init__(self, controller):
        _numba()
        self._step = kernel()
        sc, c = controller.scenario, controller.scenario.controller
        n = c.n_parameters
        self.n = n
        ci = np.zeros(N_CI, dtype=np.int64)
        cf = np.zeros(N_CF)
        ci[I_LAW] = {"known": LAW_KNOWN, "teb": LAW_TEB, "bgf": LAW_BGF}[c.law]
        ci[I_N] = n
        cf[F_LAMBDA:F_LAMBDA + 7] = controller.Lambda
        cf[F_KD:F_KD + 6] = controller.K_D
        cf[F_TAUMAX:F_TAUMAX + 6] = controller.tau_max
        t = controller.trajectory
        if sc.trajectory.kind == "spiral":
            ci[I_TRAJ] = 0
            cf[F_XM], cf[F_YM], cf[F_AOMEGA], cf[F_AVZ], cf[F_B] = t.x_m, t.y_m, t.a_omega, t.a_vz, t.b
        else:
            ci[I_TRAJ] = 1
            cf[F_STATION:F_STATION + 3] = t.position
            cf[F_STATION + 3] = t.yaw
        scaler = controller.scaler
        if sc.scaling.enabled:
            ci[I_SCALED] = 1
            cf[F_RATE], cf[F_SLOW], cf[F_SPEED] = scaler.rate, scaler.slow_down_above, scaler.speed_up_below
        hysteresis = controller.reference_sign.hysteresis
        ci[I_SIGN_AWARE] = hysteresis is not None
        cf[F_HYST] = hysteresis if hysteresis is not None else 0.0
        ci[I_RESTORING], ci[I_DISTURBANCE] = controller.extra.restoring, controller.extra.disturbance
        ci[I_RELATIVE_DRAG] = controller.relative_drag
        estimate = controller.estimate
        self.a_hat = estimate.a_hat.copy()
        self.a0 = estimate.a_hat.copy()
        self.lower = np.full(n, -np.inf)
        self.upper = np.full(n, np.inf)
        self.P_inverse = np.zeros((n, n))
        st = np.zeros(N_ST)
        st[S_SIGMA], st[S_SIGMA_DOT], st[S_SIGMA_DDOT] = scaler.sigma, scaler.sigma_dot, scaler.sigma_ddot
        st[S_TARGET] = getattr(scaler, "target", 1.0)
        if c.law != "known":
            from .adaptation import NOT_ROBUST
            r = estimate.robust
            ci[I_ROBUST] = r is not NOT_ROBUST
            cf[F_DEADZONE], cf[F_LEAKAGE] = r.dead_zone, r.leakage
            if r.bounds is not None:
                ci[I_PROJECTION] = 1
                self.lower[:], self.upper[:] = r.bounds
        if c.law == "teb":
            ci[I_LAW] = LAW_TEB
            cf[F_GAMMA] = estimate.gamma
            st[S_GAIN] = estimate.gain_norm
        elif c.law == "bgf":
            cf[F_LAMBDA0], cf[F_K0], cf[F_LAMBDAF] = estimate.lambda0, estimate.k0, estimate.filters.lambda_f
            ci[I_CHECK_EVERY] = estimate.check_every
            self.P_inverse[:] = estimate.P_inverse
        nav = controller.navigation
        hist, nav_states = 1, 9
        if nav is not None:
            ci[I_NAV] = 1
            ci[I_LAG_P], ci[I_LAG_V] = nav.lag_position, nav.lag_velocity
            hist, nav_states = nav.history.maxlen, nav.n_states
            cf[F_NAV_M:F_NAV_M + 3], cf[F_NAV_DL:F_NAV_DL + 3], cf[F_NAV_DQ:F_NAV_DQ + 3] = nav.M, nav.Dl, nav.Dq
            cf[F_NAV_Q:F_NAV_Q + nav_states] = np.diag(nav.Q)
            cf[F_NAV_RP], cf[F_NAV_RV] = nav.R_position[0, 0], nav.R_velocity[0, 0]
            cf[F_NAV_IC], cf[F_NAV_B0] = nav.initial_current_sigma, nav.initial_bias_sigma
            ci[I_NAV_ATTITUDE] = nav.attitude_latency is not None
            ci[I_VERTICAL_WATER] = nav.vertical_current
            ci[I_NAV_MIDPOINT] = nav.midpoint
            cf[F_NAV_LQ] = nav.attitude_latency or 0.0
        ci[I_HIST] = hist
        attitude = controller.attitude
        att_hist = 1
        if attitude is not None:
            ci[I_ATT], ci[I_ATT_LAG] = 1, attitude.lag
            att_hist = attitude.history.maxlen
            cf[F_ATT_QW], cf[F_ATT_QB], cf[F_ATT_R] = attitude.q_rate, attitude.q_bias, attitude.variance
            cf[F_ATT_B0] = attitude.initial_bias_sigma
        allocator = controller.allocator
        self.allocation = np.zeros((1 if allocator is None else allocator.thrusters, N_A))
        if allocator is not None:
            ci[I_ALLOCATE] = 1
            cf[F_FORWARD], cf[F_REVERSE] = allocator.curve.forward, allocator.curve.reverse
            cf[F_DEADBAND] = allocator.curve.deadband
            self.allocation[:, A_PSEUDO_INVERSE:A_PSEUDO_INVERSE + 6] = allocator.pseudo_inverse
            self.allocation[:, A_B:A_B + 6] = allocator.B.T
        self.ci, self.cf, self.st = ci, cf, st
        self.W_velocity = np.zeros((6, n))
        self.Y_velocity = np.zeros((6, n))
        self.nav_P = np.zeros((nav_states, nav_states))  # its size tells the kernel the filter's states
        self.history = np.zeros((hist, nav_states))
        self.att_P = np.zeros((6, 6))
        self.att_history = np.zeros((att_hist, 4))
        self.row = np.zeros(row_length(n))
        self.work = np.zeros(work_length(n))
        self.layout = row_layout(n)
        self._getters = {}  # RowState.fields' getters over this layout
        self._arrays = (self.ci, self.cf, self.st, self.a_hat, self.a0, self.lower, self.upper, self.P_inverse,
                        self.W_velocity, self.Y_velocity, self.nav_P, self.history, self.att_P, self.att_history,
                        self.allocation, self.row, self.work)  # the kernel's, in order
        if c.law == "bgf":  # ||P(0)||_F and lambda(0) the kernel's way
            code = _fast_gain(self)
            if code != OK:
                raise FastKernelError("P(0) is not positive definite")

    @property
    def sigma(self) -> float:
        return float(self.st[S_SIGMA])

    def tau_applied(self) -> np.ndarray:
        return self.row[O_TAU_APP:O_TAU_APP + 6].copy()

    def last_step(self) -> "RowState":
        """The last step's fields by name over a copy of the row, without building a ControllerState."""
        return RowState(self.row.copy(), self.layout, self._getters)

    def output(self) -> np.ndarray:
        """What `Controller.update` returns: the applied wrench, or in thruster mode the commands."""
        if self.ci[I_ALLOCATE]:
            return self.allocation[:, A_COMMAND].copy()
        return self.tau_applied()

    def allocated(self):
        """The last step's allocation as `allocation.Allocated` (thruster mode), new arrays."""
        from .allocation import Allocated
        table = self.allocation
        return Allocated(table[:, A_REQUESTED].copy(), table[:, A_THRUST].copy(), table[:, A_COMMAND].copy(),
                         float(self.row[O_MARGIN]), self.tau_applied())

    def state(self):
        """The last step as a ControllerState (new arrays: views of a copy of the row)."""
        from .node import ControllerState
        row = self.row.copy()
        values = {name: (float(row[at]) if isinstance(at, int) else row[at]) for name, at in self.layout.items()}
        values["slowing"] = bool(row[self.layout["slowing"]])
        return ControllerState(**values)

    def copy_state_of(self, controller) -> None:
        """Take over the whole state of a reference-kernel controller of the same scenario (for the
        equivalence tests: one step of each from the very same state)."""
        st, scaler = self.st, controller.scaler
        st[S_SIGMA], st[S_SIGMA_DOT], st[S_SIGMA_DDOT] = scaler.sigma, scaler.sigma_dot, scaler.sigma_ddot
        st[S_TARGET] = getattr(scaler, "target", 1.0)
        st[S_SIGN] = controller.reference_sign.sign or 0.0
        st[S_TAU:S_TAU + 6] = controller._tau_applied
        estimate = controller.estimate
        self.a_hat[:] = estimate.a_hat
        st[S_GAIN], st[S_FORGET] = estimate.gain_norm, estimate.forgetting
        if hasattr(estimate, "P_inverse"):
            self.P_inverse[:] = estimate.P_inverse
            st[S_UNCHECKED] = estimate.unchecked
            f = estimate.filters
            self.W_velocity[:] = f._W_velocity
            st[S_Y:S_Y + 6] = f.y
            st[S_FILTERS_STARTED] = f._nu is not None
            if f._nu is not None:
                st[S_NU_PREV:S_NU_PREV + 6], st[S_NU_F:S_NU_F + 6] = f._nu, f._nu_f
                self.Y_velocity[:] = f._Y_velocity
        nav = controller.navigation
        if nav is not None:
            st[S_NAV_STARTED] = nav.x is not None
            if nav.x is not None:
                st[S_NAV_X:S_NAV_X + nav.n_states] = nav.x
                self.nav_P[:] = nav.P
                pos, v, quat, omega = nav._last
                st[S_NAV_LAST_POS:S_NAV_LAST_POS + 3], st[S_NAV_LAST_V:S_NAV_LAST_V + 3] = pos, v
                st[S_NAV_LAST_Q:S_NAV_LAST_Q + 4], st[S_NAV_LAST_W:S_NAV_LAST_W + 3] = quat, omega
            st[S_NAV_AGE] = nav.attitude_age
            st[S_NAV_RAW_Q:S_NAV_RAW_Q + 4] = nav._quat_raw if nav._quat_raw is not None else 0.0  # 0: none yet
            count = len(nav.history)
            self.history[:count] = list(nav.history) if count else 0.0
            st[S_HIST_COUNT], st[S_HIST_HEAD] = count, count % self.history.shape[0]
        attitude = controller.attitude
        if attitude is not None:
            st[S_ATT_STARTED] = attitude.quat is not None
            if attitude.quat is not None:
                st[S_ATT_Q:S_ATT_Q + 4], st[S_ATT_B:S_ATT_B + 3] = attitude.quat, attitude.bias
                self.att_P[:] = attitude.P
                st[S_ATT_RAW:S_ATT_RAW + 4] = attitude._quat_raw
            count = len(attitude.history)
            self.att_history[:count] = list(attitude.history) if count else 0.0
            st[S_ATT_COUNT], st[S_ATT_HEAD] = count, count % self.att_history.shape[0]

    def step(self, t: float, h: float, pos, quat, nu) -> int:
        """One control step into self.row; an error code (OK = 0) from the checks of the measurement
        (done before any state moves) or of the gain. pos, quat, nu: anything numpy makes vectors of."""
        try:
            return self._step(t, h, pos, quat, nu, *self._arrays)
        except TypeError:  # not C-contiguous float64 vectors: the kernel's one signature refuses them
            vectors = [np.ascontiguousarray(v, dtype=float) for v in (pos, quat, nu)]
            if any(v.ndim != 1 for v in vectors):
                return BAD_SHAPE
            return self._step(t, h, *vectors, *self._arrays)


def series_from_rows(rows, n: int) -> dict[str, np.ndarray]:
    """The series of `closed_loop.run_from_states` from the kernel's rows, the same names, shapes and dtypes."""
    table = np.array(rows).reshape(len(rows), row_length(n))
    series = {name: table[:, at].copy() for name, at in row_layout(n).items()}
    series["slowing"] = series["slowing"] != 0.0
    return series


def _fast_gain(law: FastLaw) -> int:
    from . import _fast_kernel
    return _fast_kernel.measure_gain(law.cf, law.st, law.P_inverse)
