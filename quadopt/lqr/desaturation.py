"""Prioritised desaturation (in the spirit of PX4's sequential-desaturation allocator), written
once as a casadi Function so that simulation and the C export share it.

wrench [T, l, m, n] (N, N·m, body FRD) -> per-rotor thrust (N) within [thrust_min_N, thrust_max_N]:

1. roll and pitch: the rotor thrusts of (l, m) alone (allocation columns A_l l + A_m m); if their
   spread exceeds the rotor range, (l, m) are scaled down together (the moment keeps its direction);
2. thrust: the collective T is moved into the interval that keeps every rotor within its limits
   around the roll/pitch part (thrust gives way to attitude);
3. yaw: n is scaled by the largest factor in [0, 1] that keeps every rotor within limits (written
   as a clamp of n to the interval the rotors leave, the same number without a division by n).

Allocation is the mixer's pseudo-inverse, so each step changes only its own wrench component: a
roll demand beyond the limits never leaks into yaw. `unallocated = wrench - M thrust` is reported.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .. import propulsion
from ..vehicle import Vehicle

_TINY = 1e-12
_ROUND_OFF = 1e-9  # allocation entries below this times the largest are round-off (zero by symmetry)


def desaturation_function(vehicle: Vehicle) -> ca.Function:
    """casadi Function `desaturate(wrench[4]) -> (thrust_N[n_rotors], unallocated[4])`."""
    M = propulsion.mixer_matrix(vehicle)
    A = propulsion.allocation_matrix(vehicle)
    # round-off entries of the pseudo-inverse as structural zeros (the generated C skips them), before the
    # checks: a zero share whose round-off came out positive would pass them and be divided by below
    A = np.where(np.abs(A) < _ROUND_OFF * np.abs(A).max(), 0.0, A)
    if np.any(A[:, 0] <= 0):
        raise ValueError(f"vehicle {vehicle.name!r}: prioritised desaturation needs every rotor to share "
                         "the collective thrust (positive allocation of T)")
    if np.any(np.abs(A[:, 3]) <= _ROUND_OFF * np.abs(A[:, 3]).max()):
        raise ValueError(f"vehicle {vehicle.name!r}: prioritised desaturation needs every rotor to take part "
                         "in the yaw moment")
    lo, hi = vehicle.thrust_min_N, vehicle.thrust_max_N
    w = ca.SX.sym("wrench", 4)
    a_T = ca.DM(A[:, 0])
    # 1. roll and pitch first
    t_rp = ca.mtimes(ca.sparsify(ca.DM(A[:, 1:3])), w[1:3])
    spread = ca.mmax(t_rp) - ca.mmin(t_rp)
    s_rp = ca.fmin(1, (hi - lo) / ca.fmax(spread, _TINY))
    t_rp = s_rp * t_rp
    # 2. then thrust, into the interval that fits around the roll/pitch part
    T_lo = ca.mmax((lo - t_rp) * (1 / a_T))
    T_hi = ca.mmin((hi - t_rp) * (1 / a_T))
    T = ca.fmin(ca.fmax(w[0], T_lo), T_hi)
    t1 = t_rp + a_T * T
    # 3. then yaw, within what is left: rotor i allows n in [(lo - t1_i) / a_n_i, (hi - t1_i) / a_n_i]
    # (bounds swapped where a_n_i < 0); t1 is within the limits, so the interval holds 0 and clamping n
    # to it equals scaling n by the largest factor in [0, 1] that fits
    a_n = A[:, 3]
    inv = ca.DM(1 / a_n)
    b_lo, b_hi = (lo - t1) * inv, (hi - t1) * inv
    n_lo = ca.mmax(ca.vertcat(*[b_lo[i] if a_n[i] > 0 else b_hi[i] for i in range(len(a_n))]))
    n_hi = ca.mmin(ca.vertcat(*[b_hi[i] if a_n[i] > 0 else b_lo[i] for i in range(len(a_n))]))
    n = ca.fmin(ca.fmax(w[3], ca.fmin(n_lo, 0)), ca.fmax(n_hi, 0))
    thrust = ca.fmin(ca.fmax(t1 + ca.DM(a_n) * n, lo), hi)  # the clip only removes round-off
    unallocated = w - ca.mtimes(ca.sparsify(ca.DM(M)), thrust)
    return ca.Function("desaturate", [w], [thrust, unallocated], ["wrench"], ["thrust_N", "unallocated"])
