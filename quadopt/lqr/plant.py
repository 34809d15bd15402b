"""The simulated vehicle ("plant") with model mismatch: scaled mass and inertia, a constant wind
force, a first-order lag of the inputs. Built from the one model (`build_model` on a vehicle with
scaled parameters); the wind and the lag are terms added around its `f`, never a copy of it."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..dynamics import Model, build_model
from ..errors import QuadoptError


@dataclass(frozen=True)
class Mismatch:
    """How the flown vehicle differs from the controller's model.

    mass_scale, inertia_scale: factors (> 0) on the vehicle file's mass and inertia;
    wind_N: constant force (N) in the NED frame acting on the body;
    motor_tau_s: time constant (s) of a first-order lag from command to applied input (0: none).
    """

    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    wind_N: tuple = (0.0, 0.0, 0.0)
    motor_tau_s: float = 0.0

    def __post_init__(self):
        for name in ("mass_scale", "inertia_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise QuadoptError(f"{name.replace('_', '-')} must be a number > 0, got {v}")
        if not (np.isfinite(self.motor_tau_s) and self.motor_tau_s >= 0):
            raise QuadoptError(f"motor lag must be >= 0 s, got {self.motor_tau_s}")
        if len(self.wind_N) != 3 or not np.all(np.isfinite(self.wind_N)):
            raise QuadoptError(f"wind must be 3 finite numbers X,Y,Z (N, NED), got {self.wind_N}")


def plant_model(model: Model, mismatch: Mismatch = Mismatch()) -> Model:
    """`model` as flown with `mismatch` (scaled mass and inertia, wind force in N along NED, input lag in
    s). With a motor lag the state gains one applied-input state
    per input (named `<input>_applied`, after the model's states) and the input is the command."""
    v = model.vehicle
    flown = dataclasses.replace(v, mass_kg=v.mass_kg * mismatch.mass_scale,
                                inertia_kg_m2=v.inertia_kg_m2 * mismatch.inertia_scale)
    base = build_model(flown, model.attitude, model.inputs)
    nx, nu = model.nx, model.nu
    lag = mismatch.motor_tau_s > 0
    x = ca.SX.sym("x", nx + (nu if lag else 0))
    u = ca.SX.sym("u", nu)
    u_applied = x[nx:] if lag else u
    xdot = base.f(x[:nx], u_applied)
    wind = ca.DM(np.asarray(mismatch.wind_N, float))
    if np.any(np.asarray(mismatch.wind_N) != 0):
        xdot = xdot + ca.vertcat(ca.DM.zeros(3), ca.mtimes(model.attitude_dcm(x[:nx]), wind) / flown.mass_kg,
                                 ca.DM.zeros(nx - 6))
    if lag:
        xdot = ca.vertcat(xdot, (u - u_applied) / mismatch.motor_tau_s)
    names = model.state_names + (tuple(f"{n}_applied" for n in model.input_names) if lag else ())
    f = ca.Function("f_plant", [x, u], [xdot], ["x", "u"], ["xdot"])
    return dataclasses.replace(base, f=f, state_names=names)


def plant_state(model: Model, plant: Model, x) -> np.ndarray:
    """A model state (NED position, body velocity, attitude, body rates) extended to the plant's (applied
    inputs start at the hover input, in the model's input units)."""
    x = np.asarray(x, float).ravel()
    return np.concatenate([x, model.u_hover[: plant.nx - model.nx]]) if plant.nx > model.nx else x
