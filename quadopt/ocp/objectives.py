"""Objective terms. Each takes a transcription (or fatrop's stage-wise form of one: anything with
`model`, `U`, `N`, `h_row` (1 x N interval lengths) and `T` (the total time)) and returns an SX
expression; the problem's [objective] table weights them into one sum. Written once, for every grid
and both backends.

- `time`: the final time T (s).
- `energy`: rotor shaft energy divided by the electrical efficiency of the vehicle file (J):
  sum over intervals of h * sum_i Q_i omega_i / eta, with Q_i omega_i = kappa T_i^1.5 / sqrt(c)
  (`quadopt.propulsion.shaft_power_W`). Inputs are piecewise constant, so the integral is exact for
  the model. T^1.5 has an unbounded second derivative at T = 0; the NLP uses
  (T^2 + eps^2)^0.75 with eps = ENERGY_SMOOTHING_N, which changes the energy by < 1e-4 W per rotor.
  The reported energy (`energy_J`) is evaluated without smoothing.
- `effort`: sum over intervals of h * sum_i (u_i / (u_ub_i - u_lb_i))^2, the integral of the
  squared, range-normalised inputs. It is the usual smooth *surrogate* for energy, not a physical
  energy.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..propulsion import shaft_power_W

ENERGY_SMOOTHING_N = 1e-3


def rotor_power(model, u, smoothing: float = 0.0):
    """Electrical power (W) drawn by all rotors at input u (SX column or numpy vector)."""
    veh = model.vehicle
    n = u.shape[1] if len(getattr(u, "shape", ())) == 2 else 1
    thrust = model.rotor_thrust.map(n)(u) if n > 1 else model.rotor_thrust(u)
    if smoothing > 0:
        thrust = ca.sqrt(thrust**2 + smoothing**2)
    p = ca.sum1(shaft_power_W(veh, thrust)) / veh.electrical_efficiency
    return p


def time_term(tr):
    """The final time T (s) of the transcription."""
    return ca.SX(tr.T)


def energy_term(tr):
    """Electrical energy (J) of the rotors: sum over intervals of h (s) times `rotor_power` (W), with
    the thrust smoothed by ENERGY_SMOOTHING_N (N) so its second derivative is bounded at zero thrust."""
    P = rotor_power(tr.model, tr.U, ENERGY_SMOOTHING_N)  # (1, N) via broadcasting of the Function
    return ca.sum2(tr.h_row * P)


def effort_term(tr):
    """Sum over intervals of h (s) times the squared range-normalised inputs (dimensionless): a smooth
    surrogate for energy, in s."""
    m = tr.model
    scale = ca.DM(1.0 / np.maximum(m.u_ub - m.u_lb, 1e-12))
    return ca.sum2(tr.h_row * ca.sum1((tr.U * ca.repmat(scale, 1, tr.N)) ** 2))


TERMS = {"time": time_term, "energy": energy_term, "effort": effort_term}


def spec_terms(tr, spec) -> list:
    """[(name, expr, weight)] of the spec's objective (weights > 0): time (s), energy (J), effort (s)."""
    return [(name, TERMS[name](tr), weight) for name, weight in spec.objective if weight > 0]


def add_objectives(tr, spec) -> None:
    """Add every term of `spec_terms(tr, spec)` (s for time, J for energy) to the transcription with
    its weight."""
    for name, expr, weight in spec_terms(tr, spec):
        tr.add_objective(name, expr, weight)


def energy_J(model, U: np.ndarray, h) -> float:
    """Exact (unsmoothed) energy (J) of inputs U (N, nu) held over intervals of length h (s; a scalar
    or one per interval). Inputs are clipped to their bounds first: IPOPT may return a thrust of
    -1e-9 N, whose T^1.5 is NaN."""
    u = ca.SX.sym("u", model.nu)
    power = ca.Function("power", [u], [rotor_power(model, u)])
    P = np.array(power.map(U.shape[0])(np.clip(U, model.u_lb, model.u_ub).T)).ravel()
    return float(np.sum(np.broadcast_to(np.asarray(h, float), P.shape) * P))
