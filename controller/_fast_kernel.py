"""The compiled functions of the fast kernel (`controller/fast.py` says what and why). Each function
names the reference code it transliterates; keep them in step."""

import math
from pathlib import Path

import numpy as np

from uuv.mavlink.jit import forget_stale

from . import fast
from .fast import (
    A_B,
    A_COMMAND,
    A_PSEUDO_INVERSE,
    A_REQUESTED,
    A_THRUST,
    BAD_SHAPE,
    F_AOMEGA,
    F_ATT_B0,
    F_ATT_QB,
    F_ATT_QW,
    F_ATT_R,
    F_AVZ,
    F_B,
    F_DEADBAND,
    F_DEADZONE,
    F_FORWARD,
    F_GAMMA,
    F_HYST,
    F_K0,
    F_KD,
    F_LAMBDA,
    F_LAMBDA0,
    F_LAMBDAF,
    F_LEAKAGE,
    F_NAV_B0,
    F_NAV_DL,
    F_NAV_DQ,
    F_NAV_IC,
    F_NAV_LQ,
    F_NAV_M,
    F_NAV_Q,
    F_NAV_RP,
    F_NAV_RV,
    F_RATE,
    F_REVERSE,
    F_SLOW,
    F_SPEED,
    F_STATION,
    F_TAUMAX,
    F_XM,
    F_YM,
    I_ALLOCATE,
    I_ATT,
    I_ATT_LAG,
    I_CHECK_EVERY,
    I_DISTURBANCE,
    I_LAG_P,
    I_LAG_V,
    I_LAW,
    I_N,
    I_NAV,
    I_NAV_ATTITUDE,
    I_NAV_MIDPOINT,
    I_PROJECTION,
    I_RELATIVE_DRAG,
    I_RESTORING,
    I_ROBUST,
    I_SCALED,
    I_SIGN_AWARE,
    I_TRAJ,
    I_VERTICAL_WATER,
    LAW_BGF,
    LAW_TEB,
    NO_DIRECTION,
    NOT_FINITE,
    NOT_POSITIVE_DEFINITE,
    O_A_HAT,
    O_ATT_ERR,
    O_MARGIN,
    O_NU,
    O_NU_D,
    O_NU_R,
    O_POS,
    O_POS_D,
    O_POS_ERR,
    O_QUAT,
    O_QUAT_D,
    O_QUAT_ERR,
    O_S,
    O_SIGMA,
    O_SIGMA_DDOT,
    O_SIGMA_DOT,
    O_SLOWING,
    O_TAU_APP,
    O_TAU_REQ,
    O_TIME,
    OK,
    S_ATT_B,
    S_ATT_COUNT,
    S_ATT_HEAD,
    S_ATT_Q,
    S_ATT_RAW,
    S_ATT_STARTED,
    S_FILTERS_STARTED,
    S_FORGET,
    S_GAIN,
    S_HIST_COUNT,
    S_HIST_HEAD,
    S_NAV_AGE,
    S_NAV_LAST_POS,
    S_NAV_LAST_Q,
    S_NAV_LAST_V,
    S_NAV_LAST_W,
    S_NAV_RAW_Q,
    S_NAV_STARTED,
    S_NAV_X,
    S_NU_F,
    S_NU_PREV,
    S_SIGMA,
    S_SIGMA_DDOT,
    S_SIGMA_DOT,
    S_SIGN,
    S_TARGET,
    S_TAU,
    S_UNCHECKED,
    S_Y,
    _numba,
    work_length,
)

numba = _numba()
forget_stale(__file__, Path(fast.__file__))  # the layout's constants are compiled in from fast.py
jit = numba.njit(cache=True, error_model="numpy", nogil=True)


# --- uuv.core.quaternion ---------------------------------------------------------------------------

@jit
def rquat(q0, q1, q2, q3, R):
    """Rquat: R = I + 2 (eta S(eps) + S(eps)^2), into R. S a tuple: no array allocated (~40 ns each)."""
    S = ((0.0, -q3, q2), (q3, 0.0, -q1), (-q2, q1, 0.0))
    for i in range(3):
        for j in range(3):
            SS = S[i][0] * S[0][j] + S[i][1] * S[1][j] + S[i][2] * S[2][j]
            R[i, j] = (1.0 if i == j else 0.0) + 2.0 * (q0 * S[i][j] + SS)


@jit
def tquat_t_times(q0, q1, q2, q3, x, out):
    """out (3) = 4 T(q)^T x (x: 4), T = 1/2 [-eps^T ; eta I + S(eps)] (Tquat)."""
    T = ((0.5 * -q1, 0.5 * -q2, 0.5 * -q3), (0.5 * q0, 0.5 * -q3, 0.5 * q2),  # a tuple: no allocation
         (0.5 * q3, 0.5 * q0, 0.5 * -q1), (0.5 * -q2, 0.5 * q1, 0.5 * q0))
    for j in range(3):
        out[j] = 4.0 * T[0][j] * x[0] + 4.0 * T[1][j] * x[1] + 4.0 * T[2][j] * x[2] + 4.0 * T[3][j] * x[3]


@jit
def tquat_times(q0, q1, q2, q3, w, out):
    """out (4) = T(q) w (w: 3)."""
    out[0] = 0.5 * -q1 * w[0] + 0.5 * -q2 * w[1] + 0.5 * -q3 * w[2]
    out[1] = 0.5 * q0 * w[0] + 0.5 * -q3 * w[1] + 0.5 * q2 * w[2]
    out[2] = 0.5 * q3 * w[0] + 0.5 * q0 * w[1] + 0.5 * -q1 * w[2]
    out[3] = 0.5 * -q2 * w[0] + 0.5 * q1 * w[1] + 0.5 * q0 * w[2]


@jit
def attitude_error_angle(q, d):
    """uuv.core.quaternion.attitude_error_angle: 2 atan2(|eps~|, |eta~|) of q~ = q_d* (x) q."""
    a0, a1, a2, a3 = d[0], -d[1], -d[2], -d[3]
    b0, b1, b2, b3 = q[0], q[1], q[2], q[3]
    t0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    t1 = a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2
    t2 = a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3
    t3 = a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1
    return 2.0 * math.atan2(math.hypot(math.hypot(t1, t2), t3), abs(t0))


# --- linear algebra (symmetric positive definite, n <= 23) -------------------------------------------

@jit
def cholesky(A, L, n) -> bool:
    """L L^T = A[:n, :n] (lower L); False if A is not (numerically) positive definite. Below the
    diagonal four rows at a time, their sums in registers side by side (each over k ascending, as one
    at a time: the same bits; ~1.2x faster at n = 18)."""
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        ljj = math.sqrt(d)
        L[j, j] = ljj
        i = j + 1
        while i + 3 < n:
            v0, v1, v2, v3 = A[i, j], A[i + 1, j], A[i + 2, j], A[i + 3, j]
            for k in range(j):
                ljk = L[j, k]
                v0 -= L[i, k] * ljk
                v1 -= L[i + 1, k] * ljk
                v2 -= L[i + 2, k] * ljk
                v3 -= L[i + 3, k] * ljk
            L[i, j], L[i + 1, j], L[i + 2, j], L[i + 3, j] = v0 / ljj, v1 / ljj, v2 / ljj, v3 / ljj
            i += 4
        for r in range(i, n):  # the rows left over
            v = A[r, j]
            for k in range(j):
                v -= L[r, k] * L[j, k]
            L[r, j] = v / ljj
        for i in range(j):
            L[i, j] = 0.0
    return True


@jit
def cholesky_solve(L, b, x, n):
    """x = A^-1 b from A's Cholesky factor L."""
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= L[i, k] * x[k]
        x[i] = v / L[i, i]
    for i in range(n - 1, -1, -1):
        v = x[i]
        for k in range(i + 1, n):
            v -= L[k, i] * x[k]
        x[i] = v / L[i, i]


@jit
def frobenius_of_inverse(L, n, M):
    """||A^-1||_F from A's Cholesky factor: A^-1 = L^-T L^-1, so (A^-1)_ij = sum_k>=max(i,j) M_ki M_kj, M = L^-1.
    Every entry is summed over k in ascending order, as one loop per entry would, but four entries of
    a row at a time in registers (independent sums overlap; M's row is read four columns at once):
    the same bits as one sum at a time. M (n x (n + 3): the block's columns past n are read, not
    used) is the caller's; its upper triangle is kept zero, so a block's sums all start at its first
    column (0 - l * 0 adds nothing: l is finite). 1.4x faster at n = 18 than carrying the sums in
    an array (2.1 -> 1.4 us, measured in a compiled loop)."""
    for i in range(n):  # row i of L^-1 by forward substitution: M_ij = -sum_{k=j}^{i-1} L_ik M_kj / L_ii
        lii = L[i, i]
        for j0 in range(0, i, 4):
            v0 = v1 = v2 = v3 = 0.0
            for k in range(j0, i):
                lik = L[i, k]
                v0 -= lik * M[k, j0]
                v1 -= lik * M[k, j0 + 1]
                v2 -= lik * M[k, j0 + 2]
                v3 -= lik * M[k, j0 + 3]
            M[i, j0] = v0 / lii
            if j0 + 1 < i:
                M[i, j0 + 1] = v1 / lii
            if j0 + 2 < i:
                M[i, j0 + 2] = v2 / lii
            if j0 + 3 < i:
                M[i, j0 + 3] = v3 / lii
        M[i, i] = 1.0 / lii
        for j in range(i + 1, n):
            M[i, j] = 0.0
    total = 0.0
    for i in range(n):
        for j0 in range(0, i + 1, 4):
            v0 = v1 = v2 = v3 = 0.0
            for k in range(i, n):
                mki = M[k, i]
                v0 += mki * M[k, j0]
                v1 += mki * M[k, j0 + 1]
                v2 += mki * M[k, j0 + 2]
                v3 += mki * M[k, j0 + 3]
            for a, v in enumerate((v0, v1, v2, v3)):  # in column order, as one sum at a time
                if j0 + a < i:
                    total += 2.0 * v * v
                elif j0 + a == i:
                    total += v * v
    return math.sqrt(total)


@jit
def measure_gain(cf, st, P_inverse) -> int:
    """BGF._measure_gain: ||P||_F and lambda, and the proof that P is positive definite -- by a Cholesky
    factor of P^-1, not its eigenvalues."""
    n = P_inverse.shape[0]
    return measure_gain_into(cf, st, P_inverse, np.empty((n, n)), np.empty((n, n + 3)))


@jit
def measure_gain_into(cf, st, P_inverse, L, M) -> int:
    """measure_gain in the caller's buffers (L: n x n, M: n x (n + 3)), as the step calls it."""
    n = P_inverse.shape[0]
    if not cholesky(P_inverse, L, n):
        return NOT_POSITIVE_DEFINITE
    norm = frobenius_of_inverse(L, n, M)
    st[S_GAIN] = norm
    st[S_FORGET] = max(0.0, cf[F_LAMBDA0] * (1.0 - norm / cf[F_K0]))
    return OK


@jit
def metric_projection(u, G, lower, upper, x, n, iterations=60):
    """projection.metric_projection: argmin over the box of (x - u)^T G (x - u), primal-dual active
    sets, into x."""
    inside = True
    for i in range(n):
        if not (u[i] >= lower[i] and u[i] <= upper[i]):
            inside = False
    if inside:
        for i in range(n):
            x[i] = u[i]
        return
    at_lower = np.empty(n, dtype=np.bool_)
    at_upper = np.empty(n, dtype=np.bool_)
    free = np.empty(n, dtype=np.bool_)
    new_lower = np.empty(n, dtype=np.bool_)
    new_upper = np.empty(n, dtype=np.bool_)
    index_free = np.empty(n, dtype=np.int64)
    index_active = np.empty(n, dtype=np.int64)
    gradient = np.empty(n)
    for i in range(n):
        at_lower[i], at_upper[i] = u[i] < lower[i], u[i] > upper[i]
    for _ in range(iterations):
        nf, na = 0, 0
        for i in range(n):
            free[i] = not (at_lower[i] or at_upper[i])
            x[i] = lower[i] if at_lower[i] else (upper[i] if at_upper[i] else u[i])
            if free[i]:
                index_free[nf] = i
                nf += 1
            else:
                index_active[na] = i
                na += 1
        if nf > 0 and na > 0:
            Gff = np.empty((nf, nf))
            rhs = np.empty(nf)
            for a in range(nf):
                i = index_free[a]
                for b in range(nf):
                    Gff[a, b] = G[i, index_free[b]]
                v = 0.0
                for b in range(na):
                    j = index_active[b]
                    v += G[i, j] * (x[j] - u[j])
                rhs[a] = v
            Lff = np.empty((nf, nf))
            cholesky(Gff, Lff, nf)
            step = np.empty(nf)
            cholesky_solve(Lff, rhs, step, nf)
            for a in range(nf):
                i = index_free[a]
                x[i] = u[i] - step[a]
        same = True
        for i in range(n):
            v = 0.0
            for j in range(n):
                v += G[i, j] * (x[j] - u[j])
            gradient[i] = v
        for i in range(n):
            new_lower[i] = (free[i] and x[i] < lower[i]) or (at_lower[i] and gradient[i] >= 0.0)
            new_upper[i] = (free[i] and x[i] > upper[i]) or (at_upper[i] and gradient[i] <= 0.0)
            if new_lower[i] != at_lower[i] or new_upper[i] != at_upper[i]:
                same = False
        if same:
            break
        for i in range(n):
            at_lower[i], at_upper[i] = new_lower[i], new_upper[i]
    for i in range(n):
        x[i] = min(max(x[i], lower[i]), upper[i])


# --- controller.trajectory --------------------------------------------------------------------------

@jit
def sample(ci, cf, sigma, xi, xi1, xi2):
    """Spiral.sample / StationKeeping.sample: xi_d and its sigma-derivatives."""
    if ci[I_TRAJ] == 1:
        yaw = cf[F_STATION + 3]
        xi[0], xi[1], xi[2] = cf[F_STATION], cf[F_STATION + 1], cf[F_STATION + 2]
        xi[3], xi[4], xi[5], xi[6] = math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)
        for i in range(7):
            xi1[i] = 0.0
            xi2[i] = 0.0
        return
    b, x_m, y_m, a_omega, a_vz = cf[F_B], cf[F_XM], cf[F_YM], cf[F_AOMEGA], cf[F_AVZ]
    if sigma <= 0.0:  # smooth_ramp
        ramp_int, ramp, ramp_dot = 0.0, 0.0, 0.0
    elif sigma >= b:
        ramp_int, ramp, ramp_dot = sigma - 0.5 * b, 1.0, 0.0
    else:
        x = sigma / b
        ramp_int = b * x**4 * (2.5 - 3.0 * x + x * x)
        ramp = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
        ramp_dot = 30.0 * x * x * (1.0 - x) ** 2 / b
    phi, phi1, phi2 = a_omega * ramp_int, a_omega * ramp, a_omega * ramp_dot
    climb, v_z, v_z_dot = a_vz * ramp_int, a_vz * ramp, a_vz * ramp_dot
    c, s = math.cos(phi), math.sin(phi)
    half = 0.5 * phi + 0.25 * math.pi
    qc, qs = math.cos(half), math.sin(half)
    xi[0], xi[1], xi[2], xi[3], xi[4], xi[5], xi[6] = x_m * c, y_m * s, -climb, qc, 0.0, 0.0, qs
    xi1[0], xi1[1], xi1[2] = -x_m * s * phi1, y_m * c * phi1, -v_z
    xi1[3], xi1[4], xi1[5], xi1[6] = -0.5 * phi1 * qs, 0.0, 0.0, 0.5 * phi1 * qc
    xi2[0], xi2[1], xi2[2] = -x_m * (c * phi1**2 + s * phi2), y_m * (c * phi2 - s * phi1**2), -v_z_dot
    xi2[3], xi2[4], xi2[5] = -0.5 * phi2 * qs - 0.25 * phi1**2 * qc, 0.0, 0.0
    xi2[6] = 0.5 * phi2 * qc - 0.25 * phi1**2 * qs


# --- controller.regressor, controller.restoring ------------------------------------------------------

@jit
def regressor(nu, nr, nd, water, Y):
    """regressor.regressor into the first 18 columns of Y (the rest untouched); water = nu_c (zeros
    without the relative drag: subtracting 0.0 changes no bit)."""
    u, v, w, p, q, r = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    ur, vr, wr, pr, qr, rr = nr[0], nr[1], nr[2], nr[3], nr[4], nr[5]
    for i in range(6):
        for j in range(18):
            Y[i, j] = 0.0
    Y[0, 0], Y[0, 1], Y[0, 2] = nd[0], -v * rr, w * qr
    Y[1, 0], Y[1, 1], Y[1, 2] = u * rr, nd[1], -w * pr
    Y[2, 0], Y[2, 1], Y[2, 2] = -u * qr, v * pr, nd[2]
    Y[3, 1], Y[3, 2], Y[3, 3], Y[3, 4], Y[3, 5] = -v * wr, w * vr, nd[3], -q * rr, r * qr
    Y[4, 0], Y[4, 2], Y[4, 3], Y[4, 4], Y[4, 5] = u * wr, -w * ur, p * rr, nd[4], -r * pr
    Y[5, 0], Y[5, 1], Y[5, 3], Y[5, 4], Y[5, 5] = -u * vr, v * ur, -p * qr, q * pr, nd[5]
    for i in range(6):
        relative_r = nr[i] - water[i]
        Y[i, 6 + i] = relative_r
        Y[i, 12 + i] = abs(nu[i] - water[i]) * relative_r


@jit
def extra_columns(ci, R, Y):
    """restoring.ExtraColumns: columns 18.. of Y (and of Y0) from R(q)."""
    col = 18
    if ci[I_RESTORING]:
        kx, ky, kz = R[2, 0], R[2, 1], R[2, 2]
        for i in range(6):
            Y[i, col] = 0.0
            Y[i, col + 1] = 0.0
        Y[0, col], Y[1, col], Y[2, col] = -kx, -ky, -kz
        Y[3, col + 1], Y[4, col + 1] = ky, -kx
        col += 2
    if ci[I_DISTURBANCE]:
        for j in range(2 if ci[I_RESTORING] else 3):  # no d_D beside W - B (restoring.ExtraColumns)
            for i in range(3):
                Y[i, col + j] = -R[j, i]
            for i in range(3, 6):
                Y[i, col + j] = 0.0


# --- controller.navigation --------------------------------------------------------------------------

@jit
def sandwich(F, P):
    """P <- F P F^T, in place."""
    n = P.shape[0]
    FP = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            v = 0.0
            for m in range(n):
                v += F[i, m] * P[m, j]
            FP[i, j] = v
    for i in range(n):
        for j in range(n):
            v = 0.0
            for m in range(n):
                v += FP[i, m] * F[j, m]
            P[i, j] = v


@jit
def propagate_covariance(F, P, h, noise):
    """P <- F P F^T + h diag(noise), in place (both filters' _predict)."""
    sandwich(F, P)
    for i in range(P.shape[0]):
        P[i, i] = P[i, i] + h * noise[i]


@jit
def kalman_correct(P, offset, variance, innovation, correction):
    """The correction K innovation (into correction) and P by Joseph's form, for H selecting
    x[offset:offset + 3] and R = variance I (both filters' _correct)."""
    n = P.shape[0]
    S = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            S[i, j] = P[offset + i, offset + j] + (variance if i == j else 0.0)
    L = np.empty((3, 3))
    cholesky(S, L, 3)
    K = np.empty((n, 3))  # K = P H^T S^-1, row i solves S k = (H P)[:, i]
    col, k = np.empty(3), np.empty(3)
    for i in range(n):
        for a in range(3):
            col[a] = P[offset + a, i]
        cholesky_solve(L, col, k, 3)
        K[i, 0], K[i, 1], K[i, 2] = k[0], k[1], k[2]
    for i in range(n):
        correction[i] = K[i, 0] * innovation[0] + K[i, 1] * innovation[1] + K[i, 2] * innovation[2]
    IKH = np.zeros((n, n))  # Joseph form
    for i in range(n):
        IKH[i, i] = 1.0
        for a in range(3):
            IKH[i, offset + a] -= K[i, a]
    sandwich(IKH, P)
    for i in range(n):
        for j in range(n):
            w = 0.0
            for a in range(3):
                w += (K[i, a] * variance) * K[j, a]
            P[i, j] = P[i, j] + w


@jit
def _nav_correct(ci, cf, st, P, history, z, offset, variance, lag):
    """NavigationFilter._correct for H selecting x[offset:offset + 3]."""
    nx = P.shape[0]
    x = st[S_NAV_X:S_NAV_X + nx]
    count, head, cap = int(st[S_HIST_COUNT]), int(st[S_HIST_HEAD]), history.shape[0]
    past = x.copy()
    if 0 < lag <= count:
        past[:] = history[(head - lag) % cap]
    innovation = np.empty(3)
    for a in range(3):
        innovation[a] = z[a] - past[offset + a]
    correction = np.empty(nx)
    kalman_correct(P, offset, variance, innovation, correction)
    for i in range(nx):
        x[i] = x[i] + correction[i]
    for m in range(count):
        row = (head - 1 - m) % cap
        for i in range(nx):
            history[row, i] = history[row, i] + correction[i]


@jit
def rotate(quat, d0, d1, d2):
    """uuv.core.quaternion.rotated in place: quat <- quat (x) exp(delta / 2), normalised."""
    angle = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if angle == 0.0:
        return
    half = 0.5 * angle
    c, k = math.cos(half), math.sin(half) / angle
    b1, b2, b3 = k * d0, k * d1, k * d2
    a0, a1, a2, a3 = quat[0], quat[1], quat[2], quat[3]
    q0 = a0 * c - a1 * b1 - a2 * b2 - a3 * b3  # uuv.core.quaternion.quat_product
    q1 = a0 * b1 + c * a1 + a2 * b3 - a3 * b2
    q2 = a0 * b2 + c * a2 + a3 * b1 - a1 * b3
    q3 = a0 * b3 + c * a3 + a1 * b2 - a2 * b1
    norm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    quat[0], quat[1], quat[2], quat[3] = q0 / norm, q1 / norm, q2 / norm, q3 / norm


@jit
def present_attitude(cf, st, h, quat, nu, quat_in):
    """NavigationFilter._present_attitude, in place on quat (normalised; quat_in as given tells a new
    sample): q_m (x) exp(omega_m (L_q + a) / 2)."""
    raw = st[S_NAV_RAW_Q:S_NAV_RAW_Q + 4]
    if quat_in[0] == raw[0] and quat_in[1] == raw[1] and quat_in[2] == raw[2] and quat_in[3] == raw[3]:
        st[S_NAV_AGE] += h
    else:  # a new sample (before the first, raw = 0: never equal to a quaternion with a direction)
        st[S_NAV_AGE] = 0.0
    raw[:] = quat_in
    t = cf[F_NAV_LQ] + st[S_NAV_AGE]
    rotate(quat, t * nu[3], t * nu[4], t * nu[5])


# --- controller.attitude_filter ---------------------------------------------------------------------

@jit
def _att_correct(ci, cf, st, P, history, quat):
    """AttitudeFilter._correct: the AHRS sample quat against q_hat of its latency ago."""
    q_hat, b_hat = st[S_ATT_Q:S_ATT_Q + 4], st[S_ATT_B:S_ATT_B + 3]
    count, head, cap, lag = int(st[S_ATT_COUNT]), int(st[S_ATT_HEAD]), history.shape[0], ci[I_ATT_LAG]
    past = q_hat.copy()
    if 0 < lag <= count:
        past[:] = history[(head - lag) % cap]
    p0, p1, p2, p3 = past[0], -past[1], -past[2], -past[3]  # past* (x) quat
    a0, a1, a2, a3 = quat[0], quat[1], quat[2], quat[3]
    e0 = p0 * a0 - p1 * a1 - p2 * a2 - p3 * a3
    z = np.empty(3)
    z[0] = p0 * a1 + a0 * p1 + p2 * a3 - p3 * a2
    z[1] = p0 * a2 + a0 * p2 + p3 * a1 - p1 * a3
    z[2] = p0 * a3 + a0 * p3 + p1 * a2 - p2 * a1
    sign = 2.0 if e0 >= 0.0 else -2.0
    for i in range(3):
        z[i] = sign * z[i]
    dx = np.empty(6)
    kalman_correct(P, 0, cf[F_ATT_R], z, dx)
    rotate(q_hat, dx[0], dx[1], dx[2])
    for i in range(3):
        b_hat[i] = b_hat[i] + dx[3 + i]
    for m in range(count):
        rotate(history[(head - 1 - m) % cap], dx[0], dx[1], dx[2])


@jit
def attitude_filter(ci, cf, st, P, history, h, quat, rates, quat_in):
    """AttitudeFilter.update: q_hat into quat, omega_m - b_hat into rates (3), in place."""
    q_hat, b_hat = st[S_ATT_Q:S_ATT_Q + 4], st[S_ATT_B:S_ATT_B + 3]
    raw = st[S_ATT_RAW:S_ATT_RAW + 4]
    if st[S_ATT_STARTED] == 0.0:
        st[S_ATT_STARTED] = 1.0
        q_hat[:] = quat
        for i in range(6):
            for j in range(6):
                P[i, j] = 0.0
        for i in range(3):
            P[i, i], P[3 + i, 3 + i] = cf[F_ATT_R], cf[F_ATT_B0] ** 2
    else:
        # _predict
        w = np.empty(3)
        for i in range(3):
            w[i] = rates[i] - b_hat[i]
        rotate(q_hat, h * w[0], h * w[1], h * w[2])
        F = np.zeros((6, 6))
        for i in range(6):
            F[i, i] = 1.0
        F[0, 1], F[0, 2], F[1, 0] = h * w[2], -h * w[1], -h * w[2]  # I - h S(w)
        F[1, 2], F[2, 0], F[2, 1] = h * w[0], h * w[1], -h * w[0]
        for i in range(3):
            F[i, 3 + i] = -h
        noise = np.empty(6)
        noise[:3], noise[3:] = cf[F_ATT_QW], cf[F_ATT_QB]
        propagate_covariance(F, P, h, noise)
        if not (quat_in[0] == raw[0] and quat_in[1] == raw[1] and quat_in[2] == raw[2] and quat_in[3] == raw[3]):
            _att_correct(ci, cf, st, P, history, quat)
    raw[:] = quat_in
    cap, head = history.shape[0], int(st[S_ATT_HEAD])  # history.append(q_hat.copy()), a ring
    history[head] = q_hat
    st[S_ATT_HEAD] = (head + 1) % cap
    st[S_ATT_COUNT] = min(st[S_ATT_COUNT] + 1.0, float(cap))
    quat[:] = q_hat
    for i in range(3):
        rates[i] = rates[i] - b_hat[i]


@jit
def navigation(ci, cf, st, P, history, h, pos, quat, nu, pos_law, nu_law, quat_in):
    """NavigationFilter.update: the filtered position and velocity for the law (into pos_law, nu_law);
    with the attitude prediction, quat carried to the present in place. P's size is the filter's
    states: 9 (p, v, c), 12 with the acceleration bias b."""
    if ci[I_NAV_ATTITUDE]:
        present_attitude(cf, st, h, quat, nu, quat_in)
    nx = P.shape[0]
    x = st[S_NAV_X:S_NAV_X + nx]
    if st[S_NAV_STARTED] == 0.0:
        st[S_NAV_STARTED] = 1.0
        for i in range(3):
            x[i], x[3 + i], x[6 + i] = pos[i], nu[i], 0.0
        for i in range(nx):
            for j in range(nx):
                P[i, j] = 0.0
        ic = cf[F_NAV_IC]
        for i in range(3):
            P[i, i], P[3 + i, 3 + i], P[6 + i, 6 + i] = cf[F_NAV_RP], cf[F_NAV_RV], ic ** 2
        for i in range(9, nx):
            x[i], P[i, i] = 0.0, cf[F_NAV_B0] ** 2
    else:
        # _predict, with the attitude, rates and wrench held over the period
        lq, lw = st[S_NAV_LAST_Q:S_NAV_LAST_Q + 4], st[S_NAV_LAST_W:S_NAV_LAST_W + 3]
        M, Dl, Dq = cf[F_NAV_M:F_NAV_M + 3], cf[F_NAV_DL:F_NAV_DL + 3], cf[F_NAV_DQ:F_NAV_DQ + 3]
        R = np.empty((3, 3))
        rquat(lq[0], lq[1], lq[2], lq[3], R)
        R_step = R  # the attitude p_dot = R v is integrated with: the step's start, or its middle
        if ci[I_NAV_MIDPOINT]:
            mid = lq.copy()
            rotate(mid, 0.5 * h * lw[0], 0.5 * h * lw[1], 0.5 * h * lw[2])
            R_step = np.empty((3, 3))
            rquat(mid[0], mid[1], mid[2], mid[3], R_step)
        drag = np.empty(3)
        for i in range(3):
            relative = x[3 + i] - (R[0, i] * x[6] + R[1, i] * x[7] + R[2, i] * x[8])
            drag[i] = Dl[i] + Dq[i] * abs(relative)
        S = np.empty((3, 3))
        S[0, 0], S[0, 1], S[0, 2] = 0.0, -lw[2], lw[1]
        S[1, 0], S[1, 1], S[1, 2] = lw[2], 0.0, -lw[0]
        S[2, 0], S[2, 1], S[2, 2] = -lw[1], lw[0], 0.0
        F = np.zeros((nx, nx))
        for i in range(nx):
            F[i, i] = 1.0
        for i in range(3):
            for j in range(3):
                F[i, 3 + j] = h * R_step[i, j]
                F[3 + i, 3 + j] -= h * (S[i, j] * M[j] + (drag[i] if i == j else 0.0)) / M[i]
                F[3 + i, 6 + j] = h * (drag[i] / M[i]) * R[j, i]
            if nx > 9:
                F[3 + i, 9 + i] = h  # v_dot += b
        x_new = np.empty(nx)
        for i in range(nx):
            v = 0.0
            for j in range(nx):
                v += F[i, j] * x[j]
            x_new[i] = v
        x[:] = x_new
        tau = st[S_TAU:S_TAU + 3]
        for i in range(3):
            x[3 + i] += h * tau[i] / M[i]
        propagate_covariance(F, P, h, cf[F_NAV_Q:F_NAV_Q + nx])
        lp, lv = st[S_NAV_LAST_POS:S_NAV_LAST_POS + 3], st[S_NAV_LAST_V:S_NAV_LAST_V + 3]
        if pos[0] != lp[0] or pos[1] != lp[1] or pos[2] != lp[2]:
            _nav_correct(ci, cf, st, P, history, pos, 0, cf[F_NAV_RP], ci[I_LAG_P])
        if nu[0] != lv[0] or nu[1] != lv[1] or nu[2] != lv[2]:
            _nav_correct(ci, cf, st, P, history, nu, 3, cf[F_NAV_RV], ci[I_LAG_V])
    for i in range(3):
        st[S_NAV_LAST_POS + i], st[S_NAV_LAST_V + i], st[S_NAV_LAST_W + i] = pos[i], nu[i], nu[3 + i]
    for i in range(4):
        st[S_NAV_LAST_Q + i] = quat[i]
    cap, head = history.shape[0], int(st[S_HIST_HEAD])  # history.append(x.copy()), a ring
    history[head] = x
    st[S_HIST_HEAD] = (head + 1) % cap
    st[S_HIST_COUNT] = min(st[S_HIST_COUNT] + 1.0, float(cap))
    for i in range(3):
        pos_law[i], nu_law[i], nu_law[3 + i] = x[i], x[3 + i], nu[3 + i]


# --- controller.allocation -------------------------------------------------------------------------

@jit
def allocate(cf, table, tau, wrench) -> float:
    """Allocator.__call__: f = B_W^+ tau, mu = max_i |f_i| / f_max,i(sign f_i), f_sat = f / max(1, mu),
    c = T^-1(f_sat) (ThrustCurve.command) into the table's columns, B f_sat into wrench; returns mu."""
    forward, reverse, deadband = cf[F_FORWARD], cf[F_REVERSE], cf[F_DEADBAND]
    m = table.shape[0]
    margin = 0.0
    for i in range(m):
        f = 0.0
        for a in range(6):
            f += table[i, A_PSEUDO_INVERSE + a] * tau[a]
        table[i, A_REQUESTED] = f
        ratio = abs(f) / (reverse if f < 0.0 else forward)
        margin = ratio if i == 0 else max(margin, ratio)
    scale = max(1.0, margin)
    for a in range(6):
        wrench[a] = 0.0
    for i in range(m):
        f = table[i, A_REQUESTED] / scale
        table[i, A_THRUST] = f
        magnitude = min(abs(f) / (reverse if f < 0.0 else forward), 1.0)
        table[i, A_COMMAND] = 0.0 if f == 0.0 else math.copysign(deadband + (1.0 - deadband) * magnitude, f)
        for a in range(6):
            wrench[a] += table[i, A_B + a] * f
    return margin


# --- the step: Controller.update ---------------------------------------------------------------------

_V, _M = "float64[::1]", "float64[:, ::1]"
STEP_SIGNATURE = (f"int64(float64, float64, {_V}, {_V}, {_V}, int64[::1], {_V}, {_V}, {_V}, {_V}, {_V}, {_V}, "
                  f"{_M}, {_M}, {_M}, {_M}, {_M}, {_M}, {_M}, {_M}, {_V}, {_V})")
_work_length = jit(work_length)


@jit
def _vector(work, at, size):
    """The next `size` values of the step's workspace, and where the one after starts."""
    return work[at:at + size], at + size


@jit
def _matrix(work, at, rows, cols):
    """The next rows x cols values of the workspace as a C-ordered matrix, and where the one after starts."""
    return work[at:at + rows * cols].reshape((rows, cols)), at + rows * cols


@numba.njit(STEP_SIGNATURE, cache=True, error_model="numpy", nogil=True)  # the one signature: compiled (or
def step(t, h, pos_in, quat_in, nu_in, ci, cf, st, a_hat, a0, lower, upper, P_inverse, W_velocity, Y_velocity_prev,
         nav_P, history, att_P, att_history, allocation, row, work):
    """Controller.update (node.py) from _checked on, into row; OK or an error code (the state then
    unchanged but for a failed gain check). work: scratch of `fast.work_length(n)` values, where the
    step's temporaries live (no arrays allocated a step: ~40 ns each, ~40 of them were ~1.7 us)."""
    # _checked: sizes, finite, a direction, normalised
    if pos_in.shape[0] != 3 or quat_in.shape[0] != 4 or nu_in.shape[0] != 6:
        return BAD_SHAPE
    for i in range(3):
        if not math.isfinite(pos_in[i]):
            return NOT_FINITE
    for i in range(4):
        if not math.isfinite(quat_in[i]):
            return NOT_FINITE
    for i in range(6):
        if not math.isfinite(nu_in[i]):
            return NOT_FINITE
    norm = math.sqrt(quat_in[0] * quat_in[0] + quat_in[1] * quat_in[1] + quat_in[2] * quat_in[2]
                     + quat_in[3] * quat_in[3])
    if not norm > 1e-6:
        return NO_DIRECTION
    n = ci[I_N]
    if work.shape[0] < _work_length(n):
        return BAD_SHAPE
    quat, at = _vector(work, 0, 4)
    for i in range(4):
        quat[i] = quat_in[i] / norm
    # 1. the scaler (scaling.TrajectoryScaler.advance / Unscaled.advance)
    if h > 0.0:
        if ci[I_SCALED]:
            rate, target = cf[F_RATE], st[S_TARGET]
            e = st[S_SIGMA_DOT] - target
            c = st[S_SIGMA_DDOT] + rate * (st[S_SIGMA_DOT] - target)
            decay = math.exp(-rate * h)
            st[S_SIGMA] += target * h + e * (1.0 - decay) / rate + c * ((1.0 - decay) / rate**2 - h * decay / rate)
            e = (e + c * h) * decay
            st[S_SIGMA_DOT] = min(max(target + e, 0.0), 1.0)
            st[S_SIGMA_DDOT] = c * decay - rate * e
        else:
            st[S_SIGMA] += h
    sigma, sigma_dot, sigma_ddot = st[S_SIGMA], st[S_SIGMA_DOT], st[S_SIGMA_DDOT]
    pos, at = _vector(work, at, 3)
    nu, at = _vector(work, at, 6)
    nu_m = nu_in
    if ci[I_ATT]:  # the fused attitude and the bias-corrected rates
        nu_m, at = _vector(work, at, 6)
        nu_m[:] = nu_in
        attitude_filter(ci, cf, st, att_P, att_history, h, quat, nu_m[3:], quat_in)
    if ci[I_NAV]:
        navigation(ci, cf, st, nav_P, history, h, pos_in, quat, nu_m, pos, nu, quat_in)
    else:
        pos[:] = pos_in
        nu[:] = nu_m
    # 2. the reference, time-scaled, its sign (tracking.ReferenceSign)
    xi_d, at = _vector(work, at, 7)
    xi1, at = _vector(work, at, 7)
    xi2, at = _vector(work, at, 7)
    sample(ci, cf, sigma, xi_d, xi1, xi2)
    xi_d_dot, at = _vector(work, at, 7)
    xi_d_ddot, at = _vector(work, at, 7)
    for i in range(7):
        xi_d_dot[i] = xi1[i] * sigma_dot
        xi_d_ddot[i] = xi2[i] * sigma_dot**2 + xi1[i] * sigma_ddot
    alignment = quat[0] * xi_d[3] + quat[1] * xi_d[4] + quat[2] * xi_d[5] + quat[3] * xi_d[6]
    if st[S_SIGN] == 0.0:
        st[S_SIGN] = -1.0 if alignment < 0.0 else 1.0
    elif ci[I_SIGN_AWARE] and st[S_SIGN] * alignment < -cf[F_HYST]:
        st[S_SIGN] = -st[S_SIGN]
    if st[S_SIGN] < 0.0:
        for i in range(3, 7):
            xi_d[i], xi_d_dot[i], xi_d_ddot[i] = -xi_d[i], -xi_d_dot[i], -xi_d_ddot[i]
    # tracking.track
    Lam = cf[F_LAMBDA:F_LAMBDA + 7]
    R, at = _matrix(work, at, 3, 3)
    rquat(quat[0], quat[1], quat[2], quat[3], R)
    xi_error, at = _vector(work, at, 7)
    command, at = _vector(work, at, 7)
    for i in range(3):
        xi_error[i] = pos[i] - xi_d[i]
    for i in range(4):
        xi_error[3 + i] = quat[i] - xi_d[3 + i]
    for i in range(7):
        command[i] = xi_d_dot[i] - Lam[i] * xi_error[i]
    nu_r, at = _vector(work, at, 6)
    for i in range(3):
        nu_r[i] = R[0, i] * command[0] + R[1, i] * command[1] + R[2, i] * command[2]
    tquat_t_times(quat[0], quat[1], quat[2], quat[3], command[3:], nu_r[3:])
    xi_dot, at = _vector(work, at, 7)
    for i in range(3):
        xi_dot[i] = R[i, 0] * nu[0] + R[i, 1] * nu[1] + R[i, 2] * nu[2]
    tquat_times(quat[0], quat[1], quat[2], quat[3], nu[3:], xi_dot[3:])
    w0, w1, w2 = nu[3], nu[4], nu[5]
    SRt, at = _matrix(work, at, 3, 3)  # -S(omega) R^T
    for i in range(3):
        for j in range(3):
            Si0 = (0.0, w2, -w1)[i]
            Si1 = (-w2, 0.0, w0)[i]
            Si2 = (w1, -w0, 0.0)[i]
            SRt[i, j] = -Si0 * R[j, 0] + -Si1 * R[j, 1] + -Si2 * R[j, 2]
    inner, at = _vector(work, at, 7)  # xi_d_ddot - Lambda (xi_dot - xi_d_dot)
    for i in range(7):
        inner[i] = xi_d_ddot[i] - Lam[i] * (xi_dot[i] - xi_d_dot[i])
    nu_r_dot, at = _vector(work, at, 6)
    a3, at = _vector(work, at, 3)
    b3, at = _vector(work, at, 3)
    for i in range(3):
        nu_r_dot[i] = (SRt[i, 0] * command[0] + SRt[i, 1] * command[1] + SRt[i, 2] * command[2]) + \
            (R[0, i] * inner[0] + R[1, i] * inner[1] + R[2, i] * inner[2])
    tquat_t_times(xi_dot[3], xi_dot[4], xi_dot[5], xi_dot[6], command[3:], a3)
    tquat_t_times(quat[0], quat[1], quat[2], quat[3], inner[3:], b3)
    for i in range(3):
        nu_r_dot[3 + i] = a3[i] + b3[i]
    s, at = _vector(work, at, 6)
    for i in range(6):
        s[i] = nu[i] - nu_r[i]
    # the regressor with the extensions' columns
    water, at = _vector(work, at, 6)
    water[:] = 0.0  # navigation.NavigationFilter.water: [R^T c; 0] (c_D = 0 without vertical_current)
    if ci[I_RELATIVE_DRAG]:
        c_down = st[S_NAV_X + 8] if ci[I_VERTICAL_WATER] else 0.0
        for i in range(3):
            water[i] = R[0, i] * st[S_NAV_X + 6] + R[1, i] * st[S_NAV_X + 7] + R[2, i] * c_down
    Y, at = _matrix(work, at, 6, n)
    regressor(nu, nu_r, nu_r_dot, water, Y)
    extra_columns(ci, R, Y)
    # the law (adaptation.py)
    law = ci[I_LAW]
    tau_prev = st[S_TAU:S_TAU + 6]
    e1, at = _vector(work, at, 6)
    e1[:] = 0.0
    weight = 1.0  # Robust.tracking_weight
    if ci[I_ROBUST] and cf[F_DEADZONE] != 0.0:
        snorm = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + s[3] * s[3] + s[4] * s[4] + s[5] * s[5])
        weight = max(0.0, 1.0 - cf[F_DEADZONE] / snorm) if snorm > 0.0 else 0.0
    leakage = cf[F_LEAKAGE]
    if law == LAW_TEB:
        hg = h * cf[F_GAMMA]  # TEB.update, also at h = 0 (where it changes nothing)
        for j in range(n):
            g = 0.0
            for i in range(6):
                g += Y[i, j] * s[i]
            if ci[I_ROBUST]:
                g = weight * g + leakage * (a_hat[j] - a0[j])
            a_hat[j] = a_hat[j] - hg * g
        if ci[I_PROJECTION]:
            for j in range(n):
                a_hat[j] = min(max(a_hat[j], lower[j]), upper[j])
    elif law == LAW_BGF:
        # prediction.FilteredRegressor.update
        lf = cf[F_LAMBDAF]
        Yv, at = _matrix(work, at, 6, n)
        zero, at = _vector(work, at, 6)
        zero[:] = 0.0
        regressor(nu, nu, zero, water, Yv)
        extra_columns(ci, R, Yv)
        nu_prev, nu_f, y = st[S_NU_PREV:S_NU_PREV + 6], st[S_NU_F:S_NU_F + 6], st[S_Y:S_Y + 6]
        if st[S_FILTERS_STARTED] == 0.0:
            st[S_FILTERS_STARTED] = 1.0
            nu_f[:] = nu
        else:
            decay = math.exp(-lf * h)
            ramp = 1.0 - (1.0 - decay) / (lf * h)
            b0, b1 = 1.0 - decay - ramp, ramp
            for i in range(6):
                nu_f[i] = decay * nu_f[i] + b0 * nu_prev[i] + b1 * nu[i]
                for j in range(n):
                    W_velocity[i, j] = decay * W_velocity[i, j] + b0 * Y_velocity_prev[i, j] + b1 * Yv[i, j]
                y[i] = decay * y[i] + (1.0 - decay) * tau_prev[i]
        nu_prev[:] = nu
        Y_velocity_prev[:, :] = Yv
        W, at = _matrix(work, at, 6, n)
        W[:, :] = W_velocity
        for i in range(6):
            W[i, i] += lf * (nu[i] - nu_f[i])
        if h > 0.0:
            lam = st[S_FORGET]
            decay = math.exp(-lam * h)
            held = -math.expm1(-lam * h) / lam if lam > 0.0 else h
            G, at = _matrix(work, at, n, n)
            rows_of = np.empty(n, dtype=np.int64)  # column j's nonzero rows of W, a bit each
            for j in range(n):
                m = 0
                for k in range(6):
                    if W[k, j] != 0.0:
                        m |= 1 << k
                rows_of[j] = m
            hl = h * leakage
            for i in range(n):  # (W^T W)_ij, then eq. 13 exact over h (kept symmetric) and G, in one pass
                for j in range(i + 1):
                    # the products of an exact zero are left out: they add +-0 to a sum started at +0,
                    # which changes no bit (the sum is never -0); most of the regressor's columns have
                    # one nonzero row, so many entries are none (paper_bgf: 87 of 171 have one; measured)
                    both = rows_of[i] & rows_of[j]
                    w = 0.0
                    if both:
                        for k in range(6):
                            if both >> k & 1:
                                w += W[k, i] * W[k, j]
                    v = 0.5 * ((decay * P_inverse[i, j] + held * w) + (decay * P_inverse[j, i] + held * w))
                    P_inverse[i, j] = v
                    P_inverse[j, i] = v
                    g = v + h * w
                    G[i, j] = g
                    G[j, i] = g
                if ci[I_ROBUST] and leakage != 0.0:
                    G[i, i] = G[i, i] + hl
            prediction, at = _vector(work, at, 6)  # W a - y
            for i in range(6):
                v = 0.0
                for j in range(n):
                    v += W[i, j] * a_hat[j]
                prediction[i] = v - y[i]
            gradient, at = _vector(work, at, n)
            for j in range(n):
                ys, we = 0.0, 0.0
                for i in range(6):
                    ys += Y[i, j] * s[i]
                    we += W[i, j] * prediction[i]
                if ci[I_ROBUST]:
                    gradient[j] = weight * ys + we + leakage * (a_hat[j] - a0[j])
                else:
                    gradient[j] = ys + we
            L, at = _matrix(work, at, n, n)
            if not cholesky(G, L, n):
                return NOT_POSITIVE_DEFINITE
            delta, at = _vector(work, at, n)
            cholesky_solve(L, gradient, delta, n)
            u, at = _vector(work, at, n)
            for j in range(n):
                u[j] = a_hat[j] - h * delta[j]
            if ci[I_PROJECTION]:
                metric_projection(u, G, lower, upper, a_hat, n)
            else:
                a_hat[:] = u
            st[S_UNCHECKED] += 1.0  # BGF._advance_gain
            if st[S_UNCHECKED] >= ci[I_CHECK_EVERY]:
                st[S_UNCHECKED] = 0.0
                M, at = _matrix(work, at, n, n + 3)
                code = measure_gain_into(cf, st, P_inverse, L, M)  # L: G's factor, used
                if code != OK:
                    return code
            else:
                st[S_GAIN] = st[S_GAIN] * math.exp(lam * h)
                st[S_FORGET] = max(0.0, cf[F_LAMBDA0] * (1.0 - st[S_GAIN] / cf[F_K0]))
        for i in range(6):  # eq. 18
            v = 0.0
            for j in range(n):
                v += W[i, j] * a_hat[j]
            e1[i] = v - y[i]
    # 3. and 4.: the wrench, the clamp (or the allocation), the margin, the scaler's next target
    tau_max, K_D = cf[F_TAUMAX:F_TAUMAX + 6], cf[F_KD:F_KD + 6]
    margin = 0.0
    for i in range(6):
        v = 0.0
        for j in range(n):
            v += Y[i, j] * a_hat[j]
        tau = v - K_D[i] * s[i]
        row[O_TAU_REQ + i] = tau
        if not ci[I_ALLOCATE]:
            applied = min(max(tau, -tau_max[i]), tau_max[i])
            row[O_TAU_APP + i] = applied
            tau_prev[i] = applied
            ratio = abs(tau) / tau_max[i]
            margin = ratio if i == 0 else max(margin, ratio)
    if ci[I_ALLOCATE]:
        margin = allocate(cf, allocation, row[O_TAU_REQ:O_TAU_REQ + 6], tau_prev)
        for i in range(6):
            row[O_TAU_APP + i] = tau_prev[i]
    slowing = False
    if ci[I_SCALED]:
        blend = (cf[F_SLOW] - margin) / (cf[F_SLOW] - cf[F_SPEED])
        st[S_TARGET] = min(max(blend, 0.0), 1.0)
        slowing = st[S_TARGET] < 1.0
    # the row (ControllerState)
    row[O_TIME], row[O_SIGMA], row[O_SIGMA_DOT], row[O_SIGMA_DDOT] = t, sigma, sigma_dot, sigma_ddot
    row[O_MARGIN], row[O_SLOWING] = margin, 1.0 if slowing else 0.0
    for i in range(3):
        row[O_POS + i], row[O_POS_D + i], row[O_POS_ERR + i] = pos[i], xi_d[i], xi_error[i]
    for i in range(4):
        row[O_QUAT + i], row[O_QUAT_D + i], row[O_QUAT_ERR + i] = quat[i], xi_d[3 + i], xi_error[3 + i]
    Rd, at = _matrix(work, at, 3, 3)  # Reference.nu = J+(q_d) xi_d_dot
    rquat(xi_d[3], xi_d[4], xi_d[5], xi_d[6], Rd)
    for i in range(3):
        row[O_NU_D + i] = Rd[0, i] * xi_d_dot[0] + Rd[1, i] * xi_d_dot[1] + Rd[2, i] * xi_d_dot[2]
    tquat_t_times(xi_d[3], xi_d[4], xi_d[5], xi_d[6], xi_d_dot[3:], row[O_NU_D + 3:O_NU_D + 6])
    for i in range(6):
        row[O_NU + i], row[O_NU_R + i], row[O_S + i] = nu[i], nu_r[i], s[i]
    row[O_ATT_ERR] = attitude_error_angle(quat, xi_d[3:])
    for j in range(n):
        row[O_A_HAT + j] = a_hat[j]
    at = O_A_HAT + n
    row[at], row[at + 1] = st[S_GAIN], st[S_FORGET]
    for i in range(6):
        row[at + 2 + i] = e1[i]
    for i in range(3):
        row[at + 8 + i] = pos_in[i]
    for i in range(6):
        row[at + 11 + i] = nu_in[i]
    for i in range(6):
        row[at + 17 + i] = math.sqrt(nav_P[i, i]) if ci[I_NAV] else 0.0
    return OK
