"""Error coordinates for LQR: a 12-component deviation of a state from a reference, any attitude kind.

delta = [dx dy dz  du dv dw  a1 a2 a3  dp dq dr] (m, m/s body, rad, rad/s body).

- Euler models: delta = x - x_ref, with each angle difference wrapped to [-pi, pi).
- Quaternion model: the attitude part is the rotation vector of the body-frame attitude error
  q_e = conj(q_ref) (x) q (Hamilton, scalar first), to first order a = 2 sign(q_e,w) vec(q_e) (rad,
  body axes of the reference; the sign picks the shorter of the two rotations q and -q describe).
  Its inverse (`retract`) is q = q_ref (x) [1, a/2] / |[1, a/2]|. Both maps have identity Jacobians
  at delta = 0, so the 4 quaternion components become 3 attitude errors without a constraint, and the
  unit norm is never linearised.
"""

from __future__ import annotations

import functools

import casadi as ca

from .. import rotations
from ..attitude import attitude_kind
from ..dynamics import Model

N_ERROR = 12
ERROR_NAMES = ("x", "y", "z", "u", "v", "w", "att_x", "att_y", "att_z", "p", "q", "r")


def _wrap(a):
    # a - 2 pi round(a / 2 pi): one floor instead of sin, cos and atan2 (a third of the exported
    # hover law's instructions on the STM32 otherwise); exact for the angle differences of a flight
    return a - 2 * ca.pi * ca.floor((a + ca.pi) / (2 * ca.pi))


def _local(attitude: str, x, x_ref):
    if not attitude_kind(attitude).unit_norm:
        d = x - x_ref
        return ca.vertcat(d[0:6], _wrap(d[6:9]), d[9:12])
    q, qr = x[6:10], x_ref[6:10]
    qe = rotations.quat_multiply(ca.vertcat(qr[0], -qr[1], -qr[2], -qr[3]), q)
    sign = ca.if_else(qe[0] < 0, -1, 1)
    return ca.vertcat(x[0:6] - x_ref[0:6], 2 * sign * qe[1:4], x[10:13] - x_ref[10:13])


def _retract(attitude: str, x_ref, delta):
    if not attitude_kind(attitude).unit_norm:
        return x_ref + delta
    half = ca.vertcat(1, delta[6:9] / 2)
    q = rotations.quat_multiply(x_ref[6:10], half / ca.norm_2(half))
    return ca.vertcat(x_ref[0:6] + delta[0:6], q, x_ref[10:13] + delta[9:12])


@functools.lru_cache(maxsize=8)
def _error_functions(attitude: str, nx: int) -> tuple[ca.Function, ca.Function]:
    model = type("_M", (), {"attitude": attitude, "nx": nx})
    x, xr, d = ca.SX.sym("x", model.nx), ca.SX.sym("x_ref", model.nx), ca.SX.sym("delta", N_ERROR)
    local = ca.Function("error_local", [x, xr], [_local(model.attitude, x, xr)], ["x", "x_ref"], ["delta"])
    retract = ca.Function("error_retract", [xr, d], [_retract(model.attitude, xr, d)], ["x_ref", "delta"], ["x"])
    return local, retract


def error_functions(model: Model) -> tuple[ca.Function, ca.Function]:
    """(local, retract): `local(x, x_ref) -> delta` and `retract(x_ref, delta) -> x` as casadi
    Functions for `model`'s attitude kind (see the module docstring): delta (12) = position (m, NED),
    body velocity (m/s), attitude error (rad, body axes of the reference), body rates (rad/s)."""
    return _error_functions(model.attitude, model.nx)
