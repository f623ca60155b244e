"""Quaternion and kinematics helpers in Fossen's convention (CONTROL.md §1).

q = [eta, eps1, eps2, eps3]: scalar first, Hamilton product, rotating body (FRD) into NED.
Names follow Fossen's MSS toolbox (`Smtrx`, `Rquat`, `Tquat`) so the equations read the same.
"""

import math

import numpy as np

_I3 = np.eye(3)
_I3.setflags(write=False)


def Smtrx(a) -> np.ndarray:
    """Cross-product matrix: S(a) b = a x b."""
    a1, a2, a3 = np.asarray(a, dtype=float).tolist()  # Python floats build the matrix fastest
    return np.array([[0.0, -a3, a2], [a3, 0.0, -a1], [-a2, a1, 0.0]])


def Rquat(q) -> np.ndarray:
    """Rotation body -> NED of a unit quaternion: R = I + 2 eta S(eps) + 2 S(eps)^2."""
    S = Smtrx(q[1:])
    return _I3 + 2.0 * (q[0] * S + S @ S)


def Rquat_times(q, v) -> list:
    """R(q) v, the body vector `v` in NED, as v + 2 eta (eps x v) + 2 eps x (eps x v) in floats: the
    same rotation as `Rquat(q) @ v` (the law's R = I + 2 eta S + 2 S^2, CONTROL.md), ~1 us where the
    matrix costs ~6 us of small numpy calls, and within 6 ulps of max |v_i| of it (rounding only;
    tests/test_lean_log.py bounds it at 8): `/controller/state`'s pos_dot_d."""
    eta, e1, e2, e3 = q
    x, y, z = v
    c1, c2, c3 = e2 * z - e3 * y, e3 * x - e1 * z, e1 * y - e2 * x
    return [x + 2.0 * (eta * c1 + e2 * c3 - e3 * c2), y + 2.0 * (eta * c2 + e3 * c1 - e1 * c3),
            z + 2.0 * (eta * c3 + e1 * c2 - e2 * c1)]


def Tquat(q) -> np.ndarray:
    """Quaternion rate matrix, q_dot = T(q) omega, T = 1/2 [-eps^T ; eta I + S(eps)] (4x3).

    Linear in q, so d/dt T(q) = T(q_dot); and 4 T^T T = I for a unit q, which makes
    4 T(q)^T the exact inverse used in the tracking law (CONTROL.md §4).
    """
    eta, e1, e2, e3 = np.asarray(q, dtype=float).tolist()
    return 0.5 * np.array([[-e1, -e2, -e3], [eta, -e3, e2], [e3, eta, -e1], [-e2, e1, eta]])


def blockdiag(a, b) -> np.ndarray:
    out = np.zeros((a.shape[0] + b.shape[0], a.shape[1] + b.shape[1]))
    out[:a.shape[0], :a.shape[1]], out[a.shape[0]:, a.shape[1]:] = a, b
    return out


def Jq_pinv(q) -> np.ndarray:
    """J+(q) = blockdiag(R^T, 4 T^T) (6x7) for the pose xi = [p; q], whose kinematics are
    xi_dot = J(q) nu with J = blockdiag(R, T): the exact left inverse, J+ J = I6, for a unit q."""
    return blockdiag(Rquat(q).T, 4.0 * Tquat(q).T)


def quat_product(a, b) -> np.ndarray:
    """Hamilton product a (x) b."""
    a0, a1, a2, a3 = np.asarray(a, dtype=float).tolist()
    b0, b1, b2, b3 = np.asarray(b, dtype=float).tolist()
    return np.array([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                     a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2,
                     a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3,
                     a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1])


def norm(v) -> float:
    """|v| summed left to right in plain floats: `v @ v` goes to BLAS, whose order (and FMA) depends on
    the machine, so the batched runner's compiled twin of the sensors could not give the same bits."""
    total = 0.0
    for x in v.tolist():
        total += x * x
    return math.sqrt(total)


def rotated(q, delta) -> np.ndarray:
    """q (x) exp(delta / 2), normalised: q turned by the small body rotation vector delta (rad)."""
    angle = norm(delta)
    if angle == 0.0:
        return q.copy()
    half = 0.5 * angle
    q_m = quat_product(q, np.concatenate(([math.cos(half)], math.sin(half) / angle * delta)))
    return q_m / norm(q_m)


def quat_conj(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_yaw(psi: float) -> np.ndarray:
    """Rotation by psi about NED down. Built from the unwrapped heading, so psi + 2 pi gives -q."""
    return np.array([np.cos(psi / 2.0), 0.0, 0.0, np.sin(psi / 2.0)])


def attitude_error_angle(q, q_d) -> float:
    """Angle (rad, in [0, pi]) of the rotation from q_d to q, the same for q and -q.

    2 atan2(|eps~|, |eta~|) of q~ = q_d* (x) q: accurate at small angles, where acos is not.
    """
    q_tilde = quat_product(quat_conj(q_d), q)
    return 2.0 * math.atan2(math.hypot(*q_tilde[1:]), abs(q_tilde[0]))
