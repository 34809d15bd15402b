"""Trim: inputs and states with f(x, u) = 0 (hover, steady flight), solved on the one model.

`trim(model, fixed, velocity_ned_m_s)` solves for the states not fixed and every input so that the
model is in steady flight: every derivative is zero except the position's, which equals the given
inertial velocity (zero: hover). Where that leaves freedom (more unknowns than equations), the
solution is the least-squares one nearest the hover guess (scipy.optimize.least_squares).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize

from ..dynamics import Model
from ..errors import QuadoptError


@dataclass(frozen=True)
class Trim:
    """A trim point: state x (model order), input u (model input kind), and the residual
    max |f(x, u) - [v_ned, 0]| (SI units of each derivative)."""

    x: np.ndarray
    u: np.ndarray
    residual: float


def trim(model: Model, fixed: dict | None = None, velocity_ned_m_s=(0.0, 0.0, 0.0), tol: float = 1e-10) -> Trim:
    """Steady flight of `model` with the states in `fixed` (name -> value, SI) held, moving at
    `velocity_ned_m_s` (m/s, NED). Raises QuadoptError if no trim within the input limits exists."""
    fixed = dict(fixed or {})
    for name in fixed:
        model.index(name)
    free = [i for i, n in enumerate(model.state_names) if n not in fixed]
    x_guess = model.x_hover()
    for name, value in fixed.items():
        x_guess[model.index(name)] = float(value)
    for i, n in enumerate(("u", "v", "w")):  # a level guess: body axes along NED up to yaw
        if n not in fixed:
            x_guess[3 + i] = float(np.asarray(velocity_ned_m_s, float)[i])
    z = ca.SX.sym("z", len(free) + model.nu)  # the unknowns: free states, then inputs
    x = ca.SX(ca.DM(x_guess))
    for j, i in enumerate(free):
        x[i] = z[j]
    u = z[len(free):]
    target = np.concatenate([np.asarray(velocity_ned_m_s, float), np.zeros(model.nx - 3)])
    r = [model.f(x, u) - ca.DM(target)]
    kind = model.attitude_kind
    if kind.unit_norm:  # the attitude states live on the unit sphere
        i = model.index(kind.state_names[0])
        r.append(ca.sumsqr(x[i:i + kind.size]) - 1)
    r = ca.vertcat(*r)
    fun = ca.Function("trim_residual", [z], [r, ca.jacobian(r, z)])
    lb = np.concatenate([np.full(len(free), -np.inf), model.u_lb])
    ub = np.concatenate([np.full(len(free), np.inf), model.u_ub])
    z0 = np.clip(np.concatenate([x_guess[free], model.u_hover]), lb, ub)
    # the system is overdetermined but consistent (e.g. hover: 12 equations, 10 unknowns): least squares
    sol = scipy.optimize.least_squares(lambda v: np.array(fun(v)[0]).ravel(), z0,
                                       jac=lambda v: np.array(fun(v)[1]), bounds=(lb, ub),
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    xs = np.array(ca.Function("x_of_z", [z], [x])(sol.x)).ravel()
    us = sol.x[len(free):]
    residual = float(np.max(np.abs(np.array(model.f(xs, us)).ravel() - target)))
    if residual > tol * max(1.0, np.abs(target).max(), model.vehicle.gravity_m_s2):
        raise QuadoptError(f"no trim of '{model.vehicle.name}' within the input limits for states {fixed} at "
                           f"velocity {list(velocity_ned_m_s)} m/s (residual {residual:.3g})")
    return Trim(xs, us, residual)


def hover_trim(model: Model, position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> Trim:
    """Hover at `position` (m, NED) with heading `yaw` (rad) for any input kind of `model`."""
    x_hover = model.x_hover(position, yaw)
    fixed = {n: float(x_hover[model.index(n)]) for n in ("x", "y", "z", *model.attitude_kind.state_names)}
    return trim(model, fixed)


def forward_flight_trim(model: Model, speed_m_s: float, yaw: float = 0.0, altitude_z_m: float = 0.0) -> Trim:
    """Steady level flight at `speed_m_s` (m/s) along heading `yaw` (rad, from north), rates zero."""
    velocity = (speed_m_s * np.cos(yaw), speed_m_s * np.sin(yaw), 0.0)
    fixed = {"x": 0.0, "y": 0.0, "z": altitude_z_m, "p": 0.0, "q": 0.0, "r": 0.0}
    kind = model.attitude_kind
    if kind.sequence == "123":  # its third angle is the heading; other kinds leave it to the solve
        fixed[kind.state_names[2]] = yaw
    return trim(model, fixed, velocity)
