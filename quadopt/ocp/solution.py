"""The Solution of a solve: grid, states, inputs, figures, solver statistics; saving and re-simulation.

Files written by `Solution.save(out_dir)` (each atomically: a temporary file in the same folder, then
`os.replace`, by `quadopt.fileio.atomic_write`):

- `solution.npz`: t (N+1,), X (N+1, nx), U (N, nu), rotor_thrust_N (N, n_rotors), u_lb, u_ub,
  resim_t, resim_X (the fine re-simulation), state_names, input_names, and the IPOPT history;
- `states.csv` (t and every state per node), `inputs.csv` (interval start time and every input), with
  the unit in each column name (`t_s`, `x_m`, `u_m_s`, `phi_rad`, `thrust1_N`: `quadopt.csvnames`);
- `summary.json`: the keys of `Solution.summary()`.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ..csvnames import header
from ..fileio import atomic_write
from ..simulation import simulate

RESIM_SUBSTEPS = 16  # RK4 substeps per shooting interval in the re-simulation
RESIM_WARN_M = 0.01  # a larger re-simulation error means the grid does not resolve the flight


@dataclass
class Solution:
    problem: str
    model_file: str
    attitude: str
    state_names: tuple
    input_names: tuple
    t: np.ndarray
    X: np.ndarray  # (N+1, nx)
    U: np.ndarray  # (N, nu)
    rotor_thrust_N: np.ndarray  # (N, n_rotors)
    u_lb: np.ndarray
    u_ub: np.ndarray
    thrust_limits_N: tuple
    objective: float
    objective_terms: dict
    energy_J: float
    success: bool
    return_status: str
    iterations: int
    solve_time_s: float
    build_time_s: float
    history: dict = field(default_factory=dict)  # IPOPT per-iteration obj, inf_pr, inf_du, mu
    solver: str = "ipopt"
    resim_t: np.ndarray | None = None
    resim_X: np.ndarray | None = None
    max_resimulation_error_m: float = float("nan")
    waypoints: tuple = ()
    obstacles: tuple = ()
    output_dir: str | None = None

    @property
    def final_time_s(self) -> float:
        return float(self.t[-1])

    @property
    def status(self) -> str:
        return "solved" if self.success else "failed"

    def state(self, name: str) -> np.ndarray:
        return self.X[:, self.state_names.index(name)]

    def summary(self) -> dict:
        return {
            "problem": self.problem,
            "model": self.model_file,
            "status": self.status,
            "objective": float(self.objective),
            "final_time_s": self.final_time_s,
            "energy_J": float(self.energy_J),
            "iterations": int(self.iterations),
            "solve_time_s": float(self.solve_time_s),
            "max_resimulation_error_m": float(self.max_resimulation_error_m),
            "output_dir": self.output_dir,
        }

    def details(self) -> dict:
        d = self.summary()
        d.update(solver=self.solver, return_status=self.return_status, attitude=self.attitude, intervals=len(self.U),
                 objective_terms={k: float(v) for k, v in self.objective_terms.items()},
                 build_time_s=self.build_time_s)
        return d

    # ---- saving ---------------------------------------------------------------------------------
    def save(self, out_dir) -> Path:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.output_dir = str(out)
        buf = io.BytesIO()
        np.savez(buf, t=self.t, X=self.X, U=self.U, rotor_thrust_N=self.rotor_thrust_N, u_lb=self.u_lb,
                 u_ub=self.u_ub, state_names=np.array(self.state_names), input_names=np.array(self.input_names),
                 resim_t=self.resim_t if self.resim_t is not None else np.zeros(0),
                 resim_X=self.resim_X if self.resim_X is not None else np.zeros((0, len(self.state_names))),
                 **{f"history_{k}": np.asarray(v, float) for k, v in self.history.items()})
        atomic_write(out / "solution.npz", buf.getvalue())
        atomic_write(out / "states.csv", _csv(header(["t", *self.state_names]), np.column_stack([self.t, self.X])))
        atomic_write(out / "inputs.csv", _csv(header(["t", *self.input_names]), np.column_stack([self.t[:-1], self.U])))
        details = self.details()
        atomic_write(out / "summary.json", (json.dumps(details, indent=2) + "\n").encode())
        return out


def _csv(header, rows) -> bytes:
    s = io.StringIO()
    w = csv.writer(s)
    w.writerow(header)
    for r in rows:
        w.writerow([repr(float(v)) for v in r])
    return s.getvalue().encode()


# ---- re-simulation ------------------------------------------------------------------------------
def resimulate(model, x0: np.ndarray, U: np.ndarray, h, substeps: int = RESIM_SUBSTEPS):
    """Integrate the continuous model (no quaternion renormalisation) from x0 under the
    piecewise-constant inputs U (N, nu), with RK4 and `substeps` steps per interval of length h (s;
    a scalar or one per interval), through `quadopt.simulation.simulate` (compiled loop).

    Returns (t_fine, X_fine) with N*substeps + 1 samples; X_fine[::substeps] are the nodes.
    """
    N = U.shape[0]
    steps = np.repeat(np.broadcast_to(np.asarray(h, float), (N,)) / substeps, substeps)
    traj = simulate(model, x0, None, steps, inputs=np.repeat(U, substeps, axis=0), switching=False)
    return traj.t, traj.x


def max_position_error(X_nodes: np.ndarray, X_fine: np.ndarray, substeps: int) -> float:
    return float(np.max(np.linalg.norm(X_fine[::substeps, 0:3] - X_nodes[:, 0:3], axis=1)))
