"""Rotations: elementary frame rotations, Euler 123/121 DCMs, rate maps, conversions, quaternions.

Conventions (README, Conventions):

* Every DCM ``R`` returned or accepted here is ``R_v^b``: it maps components of a vector in the
  vehicle (NED) frame to components in the body (FRD) frame, ``p_b = R @ p_v``.
* Angles are in radians. Euler 123 angles are ``(phi, theta, psi)`` (roll, pitch, yaw) with
  ``R_v^b = R_x(phi) R_y(theta) R_z(psi)`` (seed eq. 2.8). Euler 121 angles are
  ``(phi1, theta1, psi1)`` with ``R_v^b = R_x(phi1) R_y(theta1) R_x(psi1)`` (seed eq. 2.13).
* Body rates ``(p, q, r)`` are the angular velocity of the body relative to the vehicle frame,
  in rad/s, in body components. For ``R = R_v^b`` they satisfy ``Rdot = -[w]x R``.
* Quaternions are ``q = (qw, qx, qy, qz)``: Hamilton product, scalar first, rotating body to
  inertial, i.e. ``p_v = R(q) p_b``; hence ``quat_to_dcm(q) = R(q)^T = R_v^b``.

One code path: every function computes with casadi operations. If any argument is a casadi
``SX``/``MX`` the result is a casadi expression (3x1 columns, 3x3 matrices); otherwise it is a
numpy array (shape ``(3,)``, ``(4,)`` or ``(3, 3)``) or a Python float.
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

__all__ = [
    "rot_x", "rot_y", "rot_z",
    "euler123_to_dcm", "euler121_to_dcm",
    "body_rates_matrix_123", "euler_rates_matrix_123",
    "body_rates_matrix_121", "euler_rates_matrix_121",
    "euler123_rates", "euler121_rates",
    "dcm_to_euler123", "dcm_to_euler121",
    "euler123_to_euler121", "euler121_to_euler123",
    "quat_multiply", "quat_to_dcm", "dcm_to_quat", "euler123_to_quat", "quat_to_euler123",
    "quat_rate", "singularity_margin", "SEQUENCES",
]

# Below this |cos theta| (123) or |sin theta1| (121) the third angle is rounding noise and
# dcm_to_euler* sets it to 0 (the first angle then takes the whole rotation about x). The first
# angle is computed from the remainder, so the result reproduces R to rounding either way.
_GIMBAL_EPS = 1e-15


# --------------------------------------------------------------------------------------------
# numeric/symbolic plumbing
# --------------------------------------------------------------------------------------------
def _is_symbolic(a) -> bool:
    if isinstance(a, (ca.SX, ca.MX)):
        return True
    if isinstance(a, (list, tuple)):
        return any(_is_symbolic(e) for e in a)
    return False


def _to_numpy(out):
    if isinstance(out, (ca.DM, ca.SX, ca.MX)):
        arr = np.array(ca.DM(out), dtype=float)
        if arr.shape == (1, 1):
            return float(arr[0, 0])
        if arr.ndim == 2 and arr.shape[1] == 1:
            return arr[:, 0]
        return arr
    return out


def _dual(fn):
    """Run the casadi implementation ``fn``; return numpy/float when no argument is symbolic."""

    @functools.wraps(fn)
    def wrapper(*args):
        out = fn(*args)
        return out if any(_is_symbolic(a) for a in args) else _to_numpy(out)

    return wrapper


def _col(a, n: int, what: str):
    """Any vector-like (casadi, numpy, sequence of scalars/symbols) -> casadi n x 1 column."""
    if isinstance(a, (ca.SX, ca.MX, ca.DM)):
        if a.numel() != n or not (a.size2() == 1 or a.size1() == 1):
            raise ValueError(f"{what} must have {n} elements, got shape {a.shape}")
        return a if a.size2() == 1 else a.T
    if isinstance(a, (list, tuple)) and _is_symbolic(a):
        if len(a) != n:
            raise ValueError(f"{what} must have {n} elements, got {len(a)}")
        return ca.vertcat(*a)
    arr = np.asarray(a, dtype=float).reshape(-1)
    if arr.size != n:
        raise ValueError(f"{what} must have {n} elements, got {arr.size}")
    return ca.DM(arr)


def _mat3(R):
    if isinstance(R, (ca.SX, ca.MX, ca.DM)):
        if R.shape != (3, 3):
            raise ValueError(f"a DCM must be 3x3, got shape {R.shape}")
        return R
    if isinstance(R, (list, tuple)) and _is_symbolic(R):
        return ca.vertcat(*[ca.horzcat(*row) for row in R])
    arr = np.asarray(R, dtype=float)
    if arr.shape != (3, 3):
        raise ValueError(f"a DCM must be 3x3, got shape {arr.shape}")
    return ca.DM(arr)


def _scalar(a):
    if isinstance(a, (ca.SX, ca.MX, ca.DM)):
        return a
    return ca.DM(float(a))


# --------------------------------------------------------------------------------------------
# elementary rotations and Euler DCMs (implementations return casadi)
# --------------------------------------------------------------------------------------------
def _rot_x(a):
    a = _scalar(a)
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, s), ca.horzcat(0, -s, c))


def _rot_y(a):
    a = _scalar(a)
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, -s), ca.horzcat(0, 1, 0), ca.horzcat(s, 0, c))


def _rot_z(a):
    a = _scalar(a)
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, s, 0), ca.horzcat(-s, c, 0), ca.horzcat(0, 0, 1))


def _euler123_to_dcm(angles):
    e = _col(angles, 3, "Euler 123 angles")
    return ca.mtimes([_rot_x(e[0]), _rot_y(e[1]), _rot_z(e[2])])


def _euler121_to_dcm(angles):
    e = _col(angles, 3, "Euler 121 angles")
    return ca.mtimes([_rot_x(e[0]), _rot_y(e[1]), _rot_x(e[2])])


# --------------------------------------------------------------------------------------------
# rate maps, derived from the elementary rotations (eq. 2.10 and its 121 analogue)
# --------------------------------------------------------------------------------------------
_E1, _E3 = ca.DM([1, 0, 0]), ca.DM([0, 0, 1])
_THIRD_AXIS = {"123": _E3, "121": _E1}


def _rate_factors(angles, seq):
    """Factor the body-rate matrix B (pqr = B @ angle_rates) as B = R_x(a1) C.

    Both sequences start with R_x(a1) R_y(a2), so (eq. 2.10)
        pqr = a1dot e1 + R_x(a1) a2dot e2 + R_x(a1) R_y(a2) a3dot e_k,
    with e_k the third rotation axis. Since R_x(a1)^T e1 = e1, B = R_x(a1) C with
    C = [e1 | e2 | v], v = R_y(a2) e_k. C is unit upper triangular except C[2,2] = v[2], so
        inv(B) = inv(C) R_x(a1)^T,  inv(C) = [[1, 0, -v0/v2], [0, 1, -v1/v2], [0, 0, 1/v2]].
    v2 = cos(theta) for 123 and sin(theta1) for 121: the singularities of the seed.
    Returns (Rx, C, Cinv).
    """
    e = _col(angles, 3, f"Euler {seq} angles")
    rx = _rot_x(e[0])
    v = ca.mtimes(_rot_y(e[1]), _THIRD_AXIS[seq])
    C = ca.horzcat(ca.DM([1, 0, 0]), ca.DM([0, 1, 0]), v)
    Cinv = ca.vertcat(ca.horzcat(1, 0, -v[0] / v[2]),
                      ca.horzcat(0, 1, -v[1] / v[2]),
                      ca.horzcat(0, 0, 1 / v[2]))
    return rx, C, Cinv


def _body_rates_matrix(angles, seq):
    rx, C, _ = _rate_factors(angles, seq)
    return ca.mtimes(rx, C)


def _euler_rates_matrix(angles, seq):
    rx, _, Cinv = _rate_factors(angles, seq)
    return ca.mtimes(Cinv, rx.T)


def _euler_rates(angles, pqr, seq):
    return ca.mtimes(_euler_rates_matrix(angles, seq), _col(pqr, 3, "body rates pqr"))


# --------------------------------------------------------------------------------------------
# DCM -> Euler angles
# --------------------------------------------------------------------------------------------
def _dcm_to_euler123(R):
    R = _mat3(R)
    cth = ca.sqrt(R[0, 0] ** 2 + R[0, 1] ** 2)          # |cos theta| >= 0
    theta = ca.atan2(-R[0, 2], cth)                     # in [-pi/2, pi/2]
    psi = ca.if_else(cth > _GIMBAL_EPS, ca.atan2(R[0, 1], R[0, 0]), 0)
    # phi from what is left, R R_z(psi)^T R_y(theta)^T = R_x(phi): any error in psi near the
    # singularity is absorbed by phi, so the angles always reproduce R to rounding.
    N = ca.mtimes([R, _rot_z(psi).T, _rot_y(theta).T])
    return ca.vertcat(ca.atan2(N[1, 2], N[1, 1]), theta, psi)


def _dcm_to_euler121(R):
    R = _mat3(R)
    sth = ca.sqrt(R[0, 1] ** 2 + R[0, 2] ** 2)          # |sin theta1| >= 0
    theta1 = ca.atan2(sth, R[0, 0])                     # in [0, pi]
    psi1 = ca.if_else(sth > _GIMBAL_EPS, ca.atan2(R[0, 1], -R[0, 2]), 0)
    N = ca.mtimes([R, _rot_x(psi1).T, _rot_y(theta1).T])   # = R_x(phi1)
    return ca.vertcat(ca.atan2(N[1, 2], N[1, 1]), theta1, psi1)


# --------------------------------------------------------------------------------------------
# quaternions
# --------------------------------------------------------------------------------------------
def _quat_multiply(a, b):
    a, b = _col(a, 4, "quaternion a"), _col(b, 4, "quaternion b")
    aw, av = a[0], a[1:4]
    bw, bv = b[0], b[1:4]
    return ca.vertcat(aw * bw - ca.dot(av, bv), aw * bv + bw * av + ca.cross(av, bv))


def _quat_to_dcm(q):
    q = _col(q, 4, "quaternion")
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2 / (w * w + x * x + y * y + z * z)             # normalises: any nonzero q
    # R(q): body -> inertial (Hamilton); return its transpose R_v^b.
    Rbv = ca.vertcat(
        ca.horzcat(1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        ca.horzcat(s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)),
        ca.horzcat(s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)),
    )
    return Rbv.T


def _dcm_to_quat(R):
    M = _mat3(R).T                                     # R(q) = R_b^v
    tr = M[0, 0] + M[1, 1] + M[2, 2]
    tiny = 1e-12                                       # keeps unselected branches finite

    def branch(k):
        if k == 0:
            s = 0.5 * ca.sqrt(ca.fmax(1 + tr, tiny))
            f = 0.25 / s
            return ca.vertcat(s, (M[2, 1] - M[1, 2]) * f, (M[0, 2] - M[2, 0]) * f,
                              (M[1, 0] - M[0, 1]) * f)
        if k == 1:
            s = 0.5 * ca.sqrt(ca.fmax(1 + M[0, 0] - M[1, 1] - M[2, 2], tiny))
            f = 0.25 / s
            return ca.vertcat((M[2, 1] - M[1, 2]) * f, s, (M[0, 1] + M[1, 0]) * f,
                              (M[0, 2] + M[2, 0]) * f)
        if k == 2:
            s = 0.5 * ca.sqrt(ca.fmax(1 - M[0, 0] + M[1, 1] - M[2, 2], tiny))
            f = 0.25 / s
            return ca.vertcat((M[0, 2] - M[2, 0]) * f, (M[0, 1] + M[1, 0]) * f, s,
                              (M[1, 2] + M[2, 1]) * f)
        s = 0.5 * ca.sqrt(ca.fmax(1 - M[0, 0] - M[1, 1] + M[2, 2], tiny))
        f = 0.25 / s
        return ca.vertcat((M[1, 0] - M[0, 1]) * f, (M[0, 2] + M[2, 0]) * f,
                          (M[1, 2] + M[2, 1]) * f, s)

    d0, d1, d2 = M[0, 0], M[1, 1], M[2, 2]
    q = ca.if_else(tr >= ca.fmax(d0, ca.fmax(d1, d2)), branch(0),
                   ca.if_else(d0 >= ca.fmax(d1, d2), branch(1),
                              ca.if_else(d1 >= d2, branch(2), branch(3))))
    return ca.if_else(q[0] < 0, -q, q)                 # canonical sign: qw >= 0


def _euler123_to_quat(angles):
    e = _col(angles, 3, "Euler 123 angles")
    # R_b^v = R_z(psi)^T R_y(theta)^T R_x(phi)^T: active rotations z, then y, then x.
    qz = ca.vertcat(ca.cos(e[2] / 2), 0, 0, ca.sin(e[2] / 2))
    qy = ca.vertcat(ca.cos(e[1] / 2), 0, ca.sin(e[1] / 2), 0)
    qx = ca.vertcat(ca.cos(e[0] / 2), ca.sin(e[0] / 2), 0, 0)
    return _quat_multiply(_quat_multiply(qz, qy), qx)


def _quat_rate(q, pqr):
    w = _col(pqr, 3, "body rates pqr")
    return 0.5 * _quat_multiply(q, ca.vertcat(0, w))


# --------------------------------------------------------------------------------------------
# singularity margin
# --------------------------------------------------------------------------------------------
def _margin_123(R):
    return ca.fmin(1, ca.sqrt(R[0, 0] ** 2 + R[0, 1] ** 2))   # |cos theta|


def _margin_121(R):
    return ca.fmin(1, ca.sqrt(R[0, 1] ** 2 + R[0, 2] ** 2))   # |sin theta1|


SEQUENCES = {"123": _margin_123, "121": _margin_121}
"""Euler sequences known to :func:`singularity_margin` (names as in the seed)."""


# --------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------
@_dual
def rot_x(a):
    """Elementary frame rotation about x by angle ``a`` [rad] (eq. 2.6): p^1 = rot_x(a) @ p^0."""
    return _rot_x(a)


@_dual
def rot_y(a):
    """Elementary frame rotation about y by angle ``a`` [rad] (eq. 2.5): p^1 = rot_y(a) @ p^0."""
    return _rot_y(a)


@_dual
def rot_z(a):
    """Elementary frame rotation about z by angle ``a`` [rad] (eq. 2.4): p^1 = rot_z(a) @ p^0."""
    return _rot_z(a)


@_dual
def euler123_to_dcm(angles):
    """DCM R_v^b (vehicle NED -> body FRD) from Euler 123 angles (phi, theta, psi) [rad].

    R_v^b = R_x(phi) R_y(theta) R_z(psi), seed eq. 2.8; its transpose R_b^v is eq. 2.9.
    """
    return _euler123_to_dcm(angles)


@_dual
def euler121_to_dcm(angles):
    """DCM R_v^b (vehicle NED -> body FRD) from Euler 121 angles (phi1, theta1, psi1) [rad].

    R_v^b = R_x(phi1) R_y(theta1) R_x(psi1), seed eq. 2.13.
    """
    return _euler121_to_dcm(angles)


@_dual
def body_rates_matrix_123(angles):
    """B with [p, q, r] = B @ [phidot, thetadot, psidot] for Euler 123 angles (phi, theta, psi).

    Angles in rad, rates in rad/s, pqr in body (FRD) components. Derived from eq. 2.10; this is
    eq. 2.11 with the (3,2) entry corrected to -sin(phi). psi does not enter.
    """
    return _body_rates_matrix(angles, "123")


@_dual
def euler_rates_matrix_123(angles):
    """inv(B) for Euler 123: [phidot, thetadot, psidot] = inv(B) @ [p, q, r] (eq. 2.18).

    Angles in rad, rates in rad/s. Contains sec(theta): singular at theta = +-pi/2.
    """
    return _euler_rates_matrix(angles, "123")


@_dual
def body_rates_matrix_121(angles):
    """B with [p, q, r] = B @ [phi1dot, theta1dot, psi1dot] for Euler 121 (phi1, theta1, psi1).

    Angles in rad, rates in rad/s, pqr in body components. Derived from
    pqr = phi1dot e1 + R_x(phi1) theta1dot e2 + R_x(phi1) R_y(theta1) psi1dot e1; this is eq. 2.15
    with its third column corrected to [cos th1, sin ph1 sin th1, cos ph1 sin th1].
    """
    return _body_rates_matrix(angles, "121")


@_dual
def euler_rates_matrix_121(angles):
    """inv(B) for Euler 121: Euler 121 angle rates = inv(B) @ [p, q, r].

    Angles in rad, rates in rad/s. Contains 1/sin(theta1): singular at theta1 = 0 and pi.
    """
    return _euler_rates_matrix(angles, "121")


@_dual
def euler123_rates(angles, pqr):
    """Euler 123 angle rates [phidot, thetadot, psidot] (rad/s) from body rates pqr (rad/s)."""
    return _euler_rates(angles, pqr, "123")


@_dual
def euler121_rates(angles, pqr):
    """Euler 121 angle rates [phi1dot, theta1dot, psi1dot] (rad/s) from body rates pqr (rad/s)."""
    return _euler_rates(angles, pqr, "121")


@_dual
def dcm_to_euler123(R):
    """Euler 123 angles (phi, theta, psi) [rad] of a DCM R = R_v^b.

    Principal branch: theta in [-pi/2, pi/2], phi and psi in (-pi, pi]. At the singularity
    (|cos theta| < 1e-15) only phi -+ psi is defined; psi is set to 0. psi is taken from the first
    row and phi from R R_z(psi)^T R_y(theta)^T, so the angles reproduce R to rounding even close
    to the singularity.
    """
    return _dcm_to_euler123(R)


@_dual
def dcm_to_euler121(R):
    """Euler 121 angles (phi1, theta1, psi1) [rad] of a DCM R = R_v^b.

    Principal branch: theta1 in [0, pi], phi1 and psi1 in (-pi, pi]. At the singularity
    (|sin theta1| < 1e-15) only phi1 +- psi1 is defined; psi1 is set to 0. As for 123, phi1 is
    taken from the remainder R R_x(psi1)^T R_y(theta1)^T, so the angles reproduce R to rounding.
    """
    return _dcm_to_euler121(R)


@_dual
def euler123_to_euler121(angles):
    """Euler 123 angles (phi, theta, psi) -> Euler 121 angles (phi1, theta1, psi1) [rad], via the DCM."""
    return _dcm_to_euler121(_euler123_to_dcm(angles))


@_dual
def euler121_to_euler123(angles):
    """Euler 121 angles (phi1, theta1, psi1) -> Euler 123 angles (phi, theta, psi) [rad], via the DCM."""
    return _dcm_to_euler123(_euler121_to_dcm(angles))


@_dual
def quat_multiply(a, b):
    """Hamilton product a ⊗ b of quaternions (w, x, y, z), scalar first (dimensionless).

    For body -> inertial quaternions the rotations compose as R_b^v(a ⊗ b) = R_b^v(a) R_b^v(b).
    """
    return _quat_multiply(a, b)


@_dual
def quat_to_dcm(q):
    """DCM R_v^b (vehicle -> body) of q = (qw, qx, qy, qz), Hamilton, body -> inertial.

    Returns R(q)^T, where R(q) maps body to vehicle components. q need not be unit: the result is
    the DCM of q/|q| (always orthonormal), which makes it robust to quaternion norm drift.
    """
    return _quat_to_dcm(q)


@_dual
def dcm_to_quat(R):
    """Unit quaternion (qw, qx, qy, qz) with quat_to_dcm(q) = R, for a DCM R = R_v^b.

    Shepperd's method: the branch with the largest of (trace, R00, R11, R22) is chosen, also for
    symbolic input (casadi.if_else), so it is accurate for every rotation. Sign: qw >= 0.
    """
    return _dcm_to_quat(R)


@_dual
def euler123_to_quat(angles):
    """Quaternion (qw, qx, qy, qz), body -> inertial, of Euler 123 angles (phi, theta, psi) [rad].

    q = q_z(psi) ⊗ q_y(theta) ⊗ q_x(phi); quat_to_dcm of it equals euler123_to_dcm(angles).
    """
    return _euler123_to_quat(angles)


@_dual
def quat_to_euler123(q):
    """Euler 123 angles (phi, theta, psi) [rad] of a quaternion (qw, qx, qy, qz), via the DCM."""
    return _dcm_to_euler123(_quat_to_dcm(q))


@_dual
def quat_rate(q, pqr):
    """Quaternion derivative qdot = 0.5 q ⊗ (0, p, q, r), pqr the body rates in rad/s (body axes)."""
    return _quat_rate(q, pqr)


@_dual
def singularity_margin(R, sequence):
    """Distance from the Euler singularity of ``sequence`` for a DCM R = R_v^b, in [0, 1].

    "123": |cos theta| (singular at theta = +-pi/2); "121": |sin theta1| (singular at theta1 = 0, pi).
    0 means singular. An unknown sequence raises ValueError listing the valid ones.
    """
    try:
        margin = SEQUENCES[sequence]
    except (KeyError, TypeError):
        raise ValueError(f"unknown Euler sequence {sequence!r}; valid: "
                         f"{', '.join(repr(s) for s in SEQUENCES)}") from None
    return margin(_mat3(R))
