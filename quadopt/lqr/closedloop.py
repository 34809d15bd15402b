"""Closed-loop simulation: the nonlinear plant (with mismatch) under a control law at a discrete
rate with zero-order hold, through `quadopt.simulation.simulate` (the one rollout, compiled loop)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..dynamics import Model
from ..errors import QuadoptError
from ..simulation import Trajectory, simulate
from .plant import Mismatch, plant_model, plant_state


def closed_loop(model: Model, law: ca.Function, x0, duration_s: float, rate_hz: float, reference=None,
                mismatch: Mismatch = Mismatch(), substeps: int = 4, compiled: bool = True) -> Trajectory:
    """Fly `model`'s vehicle (as `mismatch` says) from x0 under `law` (x, x_ref, u_ref[, p]) -> u, for
    `duration_s` (s) at `rate_hz` (Hz); states in the model's order (NED position, body velocity).

    The law runs every 1/rate_hz s on the state at that instant; its command is held for the
    period (ZOH) while RK4 with `substeps` steps integrates the plant. `reference` rows are
    [x_ref, u_ref, p] per control step (None: hover trim). The returned trajectory's x holds the
    model's states only (a motor lag's applied inputs are dropped), u the commands.
    """
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise QuadoptError(f"the control rate must be > 0 Hz, got {rate_hz}")
    plant = plant_model(model, mismatch)
    if plant.nx > model.nx:  # the law sees the vehicle's states, not the lag's internal ones
        z = ca.SX.sym("x", plant.nx)
        args = [ca.SX.sym(law.name_in(i), law.sparsity_in(i)) for i in range(1, law.n_in())]
        xr = ca.SX.sym("x_ref", plant.nx)
        law = ca.Function(law.name(), [z, xr, *args[1:]], [law(z[:model.nx], xr[:model.nx], *args[1:])],
                          law.name_in(), law.name_out())
    if reference is None:  # the controller's hover trim, not the (mismatched) plant's
        reference = np.concatenate([model.x_hover(), model.u_hover])
    if plant.nx > model.nx:
        reference = _pad_reference(np.asarray(reference, float), model, plant)
    traj = simulate(plant, plant_state(model, plant, x0), duration_s, 1.0 / rate_hz, control_law=law,
                    reference=reference, substeps=substeps, switching=False, compiled=compiled)
    traj.x = traj.x[:, :model.nx]
    traj.state_names = model.state_names
    return traj


def _pad_reference(ref: np.ndarray, model: Model, plant: Model) -> np.ndarray:
    """Reference rows [x_ref, u_ref, p] with x_ref padded to the plant's state size (zeros: unused)."""
    ref = np.atleast_2d(ref)
    pad = np.zeros((ref.shape[0], plant.nx - model.nx))
    return np.hstack([ref[:, :model.nx], pad, ref[:, model.nx:]]).squeeze() if ref.shape[0] == 1 else \
        np.hstack([ref[:, :model.nx], pad, ref[:, model.nx:]])
