"""Linearisation of the one model Function: A, B as casadi Jacobians, in error coordinates, the
controllability check and the exact zero-order-hold discretisation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg

from ..dynamics import Model
from ..errors import QuadoptError
from .errorstate import ERROR_NAMES, N_ERROR, error_functions


def jacobians(model: Model) -> ca.Function:
    """casadi Function `(x, u) -> (A, B)` with A = df/dx, B = df/du of `model.f` (state order and
    input kind of the model; continuous time: A in (1/s), B in state unit per input unit per s)."""
    x, u = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu)
    xdot = model.f(x, u)
    return ca.Function("jacobians", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)], ["x", "u"], ["A", "B"])


def error_dynamics(model: Model) -> ca.Function:
    """casadi Function `(x_ref, u_ref) -> (A, B)`: the continuous-time linearisation of the error
    delta = local(x, x_ref) (quadopt.lqr.errorstate) about a reference that itself obeys the model,
    d(x_ref)/dt = f(x_ref, u_ref): d(delta)/dt = A delta + B du to first order (delta: 12 errors in m,
    m/s body, rad, rad/s body; du in the model's input units)."""
    local, retract = error_functions(model)
    xr, ur = ca.SX.sym("x_ref", model.nx), ca.SX.sym("u_ref", model.nu)
    d, du = ca.SX.sym("delta", N_ERROR), ca.SX.sym("du", model.nu)
    xs = ca.SX.sym("x", model.nx)
    e = local(xs, xr)
    # d(delta)/dt along both flows: the state's and the reference's
    e_dot = ca.Function("e_dot", [xs, xr, ur, du], [ca.jtimes(e, xs, model.f(xs, ur + du))
                                                 + ca.jtimes(e, xr, model.f(xr, ur))])
    rate = e_dot(retract(xr, d), xr, ur, du)
    zero = ca.DM.zeros(N_ERROR + model.nu)
    A = ca.substitute(ca.jacobian(rate, d), ca.vertcat(d, du), zero)
    B = ca.substitute(ca.jacobian(rate, du), ca.vertcat(d, du), zero)
    return ca.Function("error_dynamics", [xr, ur], [A, B], ["x_ref", "u_ref"], ["A", "B"])


def zoh(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation over dt_s seconds: expm([[A, B], [0, 0]] dt) =
    [[Ad, Bd], [0, I]], so x_{k+1} = Ad x_k + Bd u_k for u held over the step."""
    if not dt_s > 0:
        raise QuadoptError(f"the control period must be > 0 s, got {dt_s}")
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


def check_controllable(A: np.ndarray, B: np.ndarray, discrete: bool = False, names=ERROR_NAMES) -> None:
    """Raise QuadoptError naming the mode unless every mode of (A, B) is controllable (PBH test:
    rank [A - lambda I, B] = n for each eigenvalue lambda of A)."""
    n = A.shape[0]
    scale = max(np.linalg.norm(A, 2), np.linalg.norm(B, 2), 1.0)
    for lam, vec in zip(*np.linalg.eig(A)):
        M = np.hstack([A - lam * np.eye(n), B])
        s = np.linalg.svd(M, compute_uv=False)
        if s[n - 1] <= 1e-9 * scale:
            # the left null vector names the states of the uncontrollable mode
            _, _, vh = np.linalg.svd(M.conj().T)
            w = np.abs(vh[-1])
            states = [names[i] for i in np.argsort(-w)[:3] if w[i] > 0.1 * w.max()]
            kind = "discrete" if discrete else "continuous"
            raise QuadoptError(f"uncontrollable: the {kind}-time mode with eigenvalue {lam:.4g} (states "
                               f"{', '.join(states)}) cannot be moved by the inputs (PBH rank test), so no "
                               "LQR gain can place it")


def discrete_error_dynamics(model: Model, dt_s: float, substeps: int = 4) -> ca.Function:
    """casadi Function `(x_ref, u_ref) -> (Ad, Bd)`: the linearisation of one control period
    (RK4 with `substeps` steps over dt_s s, the input held: zero-order hold) in error coordinates,
    delta_{k+1} = Ad delta_k + Bd du_k, the error taken against the reference propagated over the
    same period. At a trim point it agrees with `zoh(*error_dynamics(...))` to the RK4 error; along
    a moving reference it also follows the reference's change within the period (which frozen A, B
    do not). It costs no matrix exponential, so a whole gain schedule is one mapped call."""
    from ..integrators import discretise

    local, retract = error_functions(model)
    F = discretise(model.f, "rk4", substeps)
    xr, ur = ca.SX.sym("x_ref", model.nx), ca.SX.sym("u_ref", model.nu)
    d, du = ca.SX.sym("delta", N_ERROR), ca.SX.sym("du", model.nu)
    e_next = local(F(retract(xr, d), ur + du, dt_s), F(xr, ur, dt_s))
    zero = ca.DM.zeros(N_ERROR + model.nu)
    Ad = ca.substitute(ca.jacobian(e_next, d), ca.vertcat(d, du), zero)
    Bd = ca.substitute(ca.jacobian(e_next, du), ca.vertcat(d, du), zero)
    return ca.Function("discrete_error_dynamics", [xr, ur], [Ad, Bd], ["x_ref", "u_ref"], ["Ad", "Bd"])
