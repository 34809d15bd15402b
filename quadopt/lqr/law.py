"""LQR control laws in the one convention `control_law(x, x_ref, u_ref[, p]) -> u` (docs/CONTRACTS.md):

    delta = local(x, x_ref)                       (12 errors, quadopt.lqr.errorstate)
    wrench = wrench(u_ref) - K delta               (the mixer path of the model: any input kind)
    thrust, unallocated = desaturate(wrench)       (quadopt.lqr.desaturation)
    u = thrust expressed in the model's input kind (thrust, squared speed, pwm or wrench)

K (4 x 12, wrench per error) is baked in (`hover_law`), or the 4th input p = K_k flattened
column-major (`scheduled_law`, for TVLQR). Both are casadi Functions: simulation runs them in the
compiled loop and the C export can take them as they are.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .. import propulsion
from ..dynamics import Model
from .desaturation import desaturation_function
from .errorstate import N_ERROR, error_functions


def thrust_to_input(model: Model, thrust):
    """Per-rotor thrust (N, casadi) -> `model`'s input kind (pwm through eq. 2.38 and the rpm map)."""
    v = model.vehicle
    return {
        "thrust": lambda: thrust,
        "omega_sq": lambda: thrust / propulsion.thrust_coeff_N_per_rad2(v),
        "pwm": lambda: propulsion.thrust_to_pwm(v, thrust),
        "wrench": lambda: ca.mtimes(ca.DM(propulsion.mixer_matrix(v)), thrust),
    }[model.inputs]()


def _law(model: Model, K, extra: list, name: str) -> ca.Function:
    local, _ = error_functions(model)
    x, xr, ur = ca.SX.sym("x", model.nx), ca.SX.sym("x_ref", model.nx), ca.SX.sym("u_ref", model.nu)
    wrench = model.wrench(ur) - ca.mtimes(K, local(x, xr))
    thrust, _ = desaturation_function(model.vehicle)(wrench)
    u = thrust_to_input(model, thrust)
    return ca.Function(name, [x, xr, ur, *extra], [u], ["x", "x_ref", "u_ref", *(["K"] if extra else [])], ["u"])


def hover_law(model: Model, K: np.ndarray) -> ca.Function:
    """`control_law(x, x_ref, u_ref) -> u` with the constant gain K (4 x 12, wrench per error: N and
    N·m per m, m/s, rad, rad/s); x, x_ref in the model's state order, u and u_ref in its input kind."""
    return _law(model, ca.DM(np.asarray(K, float)), [], "lqr_law")


def scheduled_law(model: Model) -> ca.Function:
    """`control_law(x, x_ref, u_ref, K) -> u` with K (48 = 4 x 12, column-major; wrench per error: N and
    N·m per m, m/s, rad, rad/s) given per step; u and u_ref in the model's input kind."""
    k = ca.SX.sym("K", 4 * N_ERROR)
    return _law(model, ca.reshape(k, 4, N_ERROR), [k], "tvlqr_law")


def flatten_gains(K: np.ndarray) -> np.ndarray:
    """Gains (S, 4, 12) -> rows (S, 48) in the column-major order `scheduled_law` reads (units unchanged:
    N and N·m per error unit)."""
    K = np.asarray(K, float)
    return K.transpose(0, 2, 1).reshape(K.shape[0], -1)
