"""The Solution of a solve: grid, states, inputs, figures, solver statistics; saving and re-simulation.

Files written by `Solution.save(out_dir)` (each atomically: a temporary file in the same folder, then
`os.replace`, by `quadopt.fileio.atomic_write`):

- `solution.npz`: t (N+1,), X (N+1, nx), U (N, nu), rotor_thrust_N (N, n_rotors), u_lb, u_ub,
  resim_t, resim_X (the fine re-simulation restarted at every node, `quadopt.ocp.acceptance`),
  interval_error_m (N,), open_loop_t, open_loop_X (the open-loop replay from x_0), state_names,
  input_names, and the IPOPT history;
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

import numpy as np

from ..csvnames import header
from ..fileio import atomic_write


@dataclass
class Solution:
    """A solved (or failed) flight. Times in s, states and inputs in the model's units (NED, body
    FRD); `max_resimulation_error_m` is the largest per-interval error of the node-restarted
    re-simulation (`resim_t`, `resim_X`, judged), `open_loop_drift_m` the largest distance of the
    open-loop replay from the nodes (`open_loop_t`, `open_loop_X`, information only). Waypoint
    flights also carry `passes`, `pass_times_s`, `lap_times_s`, `segment_nodes`."""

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
    fallback: dict | None = None  # the failed first solve this one replaces: {"from", "status", ...}
    resim_t: np.ndarray | None = None
    resim_X: np.ndarray | None = None
    max_resimulation_error_m: float = float("nan")
    waypoints: tuple = ()
    obstacles: tuple = ()
    output_dir: str | None = None
    interval_error_m: np.ndarray | None = None
    open_loop_t: np.ndarray | None = None
    open_loop_X: np.ndarray | None = None
    open_loop_drift_m: float = float("nan")
    passes: list = field(default_factory=list)
    pass_times_s: np.ndarray | None = None  # at the nodes assigned to the waypoints
    lap_times_s: list = field(default_factory=list)
    segment_nodes: np.ndarray | None = None
    stages: list = field(default_factory=list)  # waypoint strategy stages (quadopt.ocp.strategy)

    @property
    def all_passed(self) -> bool:
        """True when the flight has waypoints and the re-simulated path entered every tolerance ball (m)
        in order (`quadopt.ocp.acceptance.check_passes`)."""
        return bool(self.passes) and all(p["passed"] for p in self.passes)

    @property
    def final_time_s(self) -> float:
        """The flight duration (s): the time of the last node."""
        return float(self.t[-1])

    @property
    def status(self) -> str:
        """"solved" when the solver succeeded and the acceptance check passed, else "failed"."""
        return "solved" if self.success else "failed"

    def state(self, name: str) -> np.ndarray:
        """The node values (N+1,) of state `name` (e.g. "z": m, NED down; "p": rad/s, body FRD)."""
        return self.X[:, self.state_names.index(name)]

    def summary(self) -> dict:
        """The key figures, units in the names: final_time_s (s), energy_J (J), solve_time_s (s),
        max_resimulation_error_m and open_loop_drift_m (m), objective, iterations, status, output_dir."""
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
            "open_loop_drift_m": float(self.open_loop_drift_m),
            "output_dir": self.output_dir,
        }

    def details(self) -> dict:
        """`summary()` plus solver, return status, attitude, intervals, objective terms, build_time_s (s),
        `fallback` (the failed solve of another solver this one replaced, if any) and, for waypoint flights, the passes (closest_m, tolerance_m, time_s) and lap_times_s (s)."""
        d = self.summary()
        d.update(solver=self.solver, return_status=self.return_status, attitude=self.attitude, intervals=len(self.U),
                 objective_terms={k: float(v) for k, v in self.objective_terms.items()},
                 build_time_s=self.build_time_s)
        if self.passes:
            d.update(waypoints_passed=sum(p["passed"] for p in self.passes), waypoints_total=len(self.passes),
                     lap_times_s=[float(v) for v in self.lap_times_s], passes=self.passes,
                     segment_intervals=[int(n) for n in self.segment_nodes])
        if self.stages:
            d["stages"] = self.stages
        if self.fallback:
            d["fallback"] = self.fallback
        return d

    # ---- saving ---------------------------------------------------------------------------------
    def save(self, out_dir, as_dir=None) -> Path:
        """Write solution.npz, states.csv, inputs.csv (unit-suffixed columns: t_s, x_m, u_m_s, phi_rad,
        thrust1_N, ...) and summary.json into `out_dir` (see the module docstring); `as_dir` (default
        `out_dir`) is the folder recorded as `output_dir`: the final place when `out_dir` is a staging
        folder (`quadopt.fileio.result_set`)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.output_dir = str(as_dir if as_dir is not None else out)
        buf = io.BytesIO()
        np.savez(buf, t=self.t, X=self.X, U=self.U, rotor_thrust_N=self.rotor_thrust_N, u_lb=self.u_lb,
                 u_ub=self.u_ub, state_names=np.array(self.state_names), input_names=np.array(self.input_names),
                 resim_t=self.resim_t if self.resim_t is not None else np.zeros(0),
                 resim_X=self.resim_X if self.resim_X is not None else np.zeros((0, len(self.state_names))),
                 interval_error_m=self._array(self.interval_error_m), open_loop_t=self._array(self.open_loop_t),
                 open_loop_X=self._array(self.open_loop_X, (0, len(self.state_names))),
                 **{f"history_{k}": np.asarray(v, float) for k, v in self.history.items()})
        atomic_write(out / "solution.npz", buf.getvalue())
        atomic_write(out / "states.csv", _csv(header(["t", *self.state_names]), np.column_stack([self.t, self.X])))
        atomic_write(out / "inputs.csv", _csv(header(["t", *self.input_names]), np.column_stack([self.t[:-1], self.U])))
        details = self.details()
        atomic_write(out / "summary.json", (json.dumps(details, indent=2) + "\n").encode())
        return out


    @staticmethod
    def _array(a, empty=(0,)):
        return np.zeros(empty) if a is None else a


def _csv(header, rows) -> bytes:
    s = io.StringIO()
    w = csv.writer(s)
    w.writerow(header)
    for r in rows:
        w.writerow([repr(float(v)) for v in r])
    return s.getvalue().encode()
