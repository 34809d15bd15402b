"""Prioritised desaturation (in the spirit of PX4's sequential-desaturation allocator), written
once as a casadi Function so that simulation and the C export share it.

wrench [T, l, m, n] (N, N·m, body FRD) -> per-rotor thrust (N) within [thrust_min_N, thrust_max_N]:

1. roll and pitch: the rotor thrusts of (l, m) alone (allocation columns A_l l + A_m m); if their
   spread exceeds the rotor range, (l, m) are scaled down together (the moment keeps its direction);
2. thrust: the collective T is moved into the interval that keeps every rotor within its limits
   around the roll/pitch part (thrust gives way to attitude);
3. yaw: n is scaled by the largest factor in [0, 1] that keeps every rotor within limits.

Allocation is the mixer's pseudo-inverse, so each step changes only its own wrench component: a
roll demand beyond the limits never leaks into yaw. `unallocated = wrench - M thrust` is reported.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .. import propulsion
from ..vehicle import Vehicle

_TINY = 1e-12


def desaturation_function(vehicle: Vehicle) -> ca.Function:
    """casadi Function `desaturate(wrench[4]) -> (thrust_N[n_rotors], unallocated[4])`."""
    M = propulsion.mixer_matrix(vehicle)
    A = propulsion.allocation_matrix(vehicle)
    if np.any(A[:, 0] <= 0):
        raise ValueError(f"vehicle {vehicle.name!r}: prioritised desaturation needs every rotor to share "
                         "the collective thrust (positive allocation of T)")
    lo, hi = vehicle.thrust_min_N, vehicle.thrust_max_N
    w = ca.SX.sym("wrench", 4)
    a_T, a_n = ca.DM(A[:, 0]), ca.DM(A[:, 3])
    # 1. roll and pitch first
    t_rp = ca.mtimes(ca.DM(A[:, 1:3]), w[1:3])
    spread = ca.mmax(t_rp) - ca.mmin(t_rp)
    s_rp = ca.fmin(1, (hi - lo) / ca.fmax(spread, _TINY))
    t_rp = s_rp * t_rp
    # 2. then thrust, into the interval that fits around the roll/pitch part
    T_lo = ca.mmax((lo - t_rp) / a_T)
    T_hi = ca.mmin((hi - t_rp) / a_T)
    T = ca.fmin(ca.fmax(w[0], T_lo), T_hi)
    t1 = t_rp + a_T * T
    # 3. then yaw, scaled to what is left
    y = a_n * w[3]
    room = ca.if_else(y > _TINY, (hi - t1) / ca.fmax(y, _TINY),
                      ca.if_else(y < -_TINY, (lo - t1) / ca.fmin(y, -_TINY), 1))
    s_yaw = ca.fmin(1, ca.fmax(0, ca.mmin(room)))
    thrust = ca.fmin(ca.fmax(t1 + s_yaw * y, lo), hi)  # the clip only removes round-off
    unallocated = w - ca.mtimes(ca.DM(M), thrust)
    return ca.Function("desaturate", [w], [thrust, unallocated], ["wrench"], ["thrust_N", "unallocated"])
