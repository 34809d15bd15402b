"""quadopt.sweep.task.run_task's row, without a solve: the build and the solver are stand-ins that
return what a Problem and a Solution would, so every field the row documents (key, parameters,
status, outputs, error, warm start, worker, timings, the solution vector) is checked against what
the stand-ins were told; `_solution_vector` against a real transcription's layout. The rows of
real solves: tests/test_sweep_task.py and tests/test_sweep_dask.py."""

import math
import os
import socket
from types import SimpleNamespace

import numpy as np
import pytest

import quadopt.ocp
from quadopt.sweep import overlay, task as task_mod
from quadopt.sweep.task import _solution_vector, run_task


class Clock:
    """perf_counter and thread_time advanced by the stand-in solve (wall and CPU time of the task)."""

    def __init__(self):
        self.wall, self.cpu = 1000.0, 50.0

    def perf_counter(self):
        return self.wall

    def thread_time(self):
        return self.cpu


class Stand:
    """The build and solve stand-ins, recording what they were given."""

    def __init__(self, monkeypatch, clock, *, success=True, fail_with=None, fail_in="solve", outputs=None):
        self.calls, self.clock = [], clock
        self.success, self.fail_with, self.fail_in = success, fail_with, fail_in
        self.outputs = outputs or {"objective": 2, "final_time_s": 1.25}
        self.sol = SimpleNamespace(success=success, return_status="Solve_Succeeded" if success else "Infeasible_Problem_Detected",
                                   iterations=np.int64(17), solve_time_s=np.float32(0.5),
                                   X=np.arange(6.0).reshape(3, 2), U=np.ones((2, 1)), t=np.array([0.0, 0.25, 0.75]),
                                   **self.outputs)
        monkeypatch.setattr(overlay, "materialise", self.materialise)
        monkeypatch.setattr(quadopt.ocp, "build_problem", self.build_problem)
        monkeypatch.setattr(task_mod, "time", clock)

    def _maybe_fail(self, where):
        if self.fail_in == where and self.fail_with is not None:
            raise self.fail_with

    def materialise(self, *args):
        self.calls.append(("materialise", args))
        self._maybe_fail("materialise")
        return "SPEC", "VEHICLE"

    def build_problem(self, spec, **kwargs):
        self.calls.append(("build", spec, kwargs))
        self._maybe_fail("build")
        stand = self

        class Problem:
            tr = SimpleNamespace(pack=lambda X, U, h: np.concatenate([np.ravel(X), np.ravel(U), np.ravel(h) * 10]))

            def solve(self, *w0):
                stand.calls.append(("solve", w0))
                stand.clock.wall += 3.5  # the task's wall time: 3.5 s, of which 2 s CPU
                stand.clock.cpu += 2.0
                stand._maybe_fail("solve")
                return stand.sol
        return Problem()


def _task(**extra):
    return {"key": "k123", "params": {"vehicle.mass_kg": 0.3, "problem.x": 2}, "outputs": ["objective", "final_time_s"],
            "vehicle_data": {"v": 1}, "vehicle_path": "/v.toml", "problem_data": {"p": 2}, "problem_path": "/p.toml",
            "intervals": 40, "solver": "ipopt", "compiled": "vehicle-parameters", **extra}


def test_a_solved_task_is_a_row_of_its_key_parameters_outputs_and_times(monkeypatch):
    stand = Stand(monkeypatch, Clock())
    row = run_task(_task())
    assert stand.calls[0] == ("materialise", ({"v": 1}, "/v.toml", {"p": 2}, "/p.toml",
                                              {"vehicle.mass_kg": 0.3, "problem.x": 2}))
    # the sweep's grid, solver and code path; no cache: a worker builds many distinct problems
    assert stand.calls[1] == ("build", "SPEC", {"intervals": 40, "solver": "ipopt", "compiled": "vehicle-parameters",
                                                "cache": False})
    assert stand.calls[2] == ("solve", ())  # no w0: the problem's own initial guess
    assert row == {"key": "k123", "vehicle.mass_kg": 0.3, "problem.x": 2, "status": "solved",
                   "return_status": "Solve_Succeeded", "error": "", "warm_from": "",
                   "worker": f"{socket.gethostname()}:{os.getpid()}", "objective": 2.0, "final_time_s": 1.25,
                   "iterations": 17, "solve_time_s": 0.5, "wall_time_s": 3.5, "cpu_time_s": 2.0}
    for name in ("objective", "final_time_s", "solve_time_s", "wall_time_s", "cpu_time_s"):
        assert type(row[name]) is float, name  # JSON-able Python numbers, not numpy's
    assert type(row["iterations"]) is int and "w" not in row


def test_a_failed_solve_is_a_failed_row_naming_the_solver_status(monkeypatch):
    Stand(monkeypatch, Clock(), success=False)
    row = run_task(_task(keep_solution=True))
    assert row["status"] == "failed" and row["return_status"] == "Infeasible_Problem_Detected"
    assert row["error"] == "solver: Infeasible_Problem_Detected"
    assert row["objective"] == 2.0 and row["iterations"] == 17  # the outputs of the last iterate
    assert "w" not in row  # a failed solution is no warm start


def test_a_warm_start_passes_w0_and_keeps_the_solution(monkeypatch):
    stand = Stand(monkeypatch, Clock())
    row = run_task(_task(w0=[9.0, 8.0], warm_from="k000", keep_solution=True))
    assert stand.calls[2] == ("solve", ([9.0, 8.0],))
    assert row["warm_from"] == "k000"
    # the stand-in pack: X, U, then the interval lengths (t's differences) times 10
    assert row["w"] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 1.0, 1.0, 2.5, 5.0]
    assert all(type(v) is float for v in row["w"])
    no_keep = run_task(_task(w0=[9.0]))
    assert "w" not in no_keep and no_keep["status"] == "solved"
    assert "w" not in run_task(_task(keep_solution=False))


@pytest.mark.parametrize("where", ["materialise", "build", "solve"])
def test_an_exception_is_an_error_row_with_its_first_line(monkeypatch, where):
    clock = Clock()
    Stand(monkeypatch, clock, fail_with=ValueError("bad mass: -1\nsecond line"), fail_in=where)
    row = run_task(_task(warm_from="k9"))
    assert row["status"] == "error" and row["error"] == "ValueError: bad mass: -1"
    assert row["return_status"] == "" and row["warm_from"] == "k9"
    assert math.isnan(row["objective"]) and math.isnan(row["final_time_s"])
    assert "iterations" not in row and "solve_time_s" not in row
    assert row["key"] == "k123" and row["vehicle.mass_kg"] == 0.3
    assert row["wall_time_s"] == (3.5 if where == "solve" else 0.0)
    assert row["cpu_time_s"] == (2.0 if where == "solve" else 0.0)


def test_a_missing_output_is_an_error_row(monkeypatch):
    Stand(monkeypatch, Clock(), outputs={"objective": 1.0})
    row = run_task(_task())  # final_time_s is not an attribute of this Solution
    # an "error" row (a rerun tries it again), not a "solved" one with an error and NaN outputs
    assert row["status"] == "error" and row["error"].startswith("AttributeError: ")
    assert math.isnan(row["final_time_s"])
    assert row["wall_time_s"] == 3.5


def test_a_solution_vector_that_cannot_be_made_is_an_error_row(monkeypatch):
    stand = Stand(monkeypatch, Clock())
    stand.sol.t = np.array([0.0])  # no interval lengths: the stand-in pack cannot give a vector of floats
    stand.sol.X = [[1.0, "x"]]
    row = run_task(_task(keep_solution=True))
    assert row["status"] == "error" and row["error"].startswith("ValueError: ") and "w" not in row


def test_a_tracking_task_is_flown_by_the_tracking_module(monkeypatch):
    from quadopt.sweep import tracking
    seen = []
    monkeypatch.setattr(tracking, "run_tracking_task", lambda t: seen.append(t) or {"key": t["key"], "status": "tracked"})
    t = _task(tracking={"rate_hz": 200.0})
    assert run_task(t) == {"key": "k123", "status": "tracked"} and seen == [t]
    stand = Stand(monkeypatch, Clock())
    assert run_task(_task(tracking=None))["status"] == "solved" and stand.calls and len(seen) == 1


def test_the_solution_vector_is_the_transcription_layout_of_the_solution():
    # X, U and the grid's interval lengths of a solution, packed: the vector Problem.solve(w0) takes
    from quadopt.ocp import load_problem
    from quadopt.ocp.solve import build_transcription
    _, tr = build_transcription(load_problem("hop").with_changes(intervals=4), compiled=False)
    rng = np.random.default_rng(3)
    lb, ub = np.where(np.isfinite(tr.lbw), tr.lbw, tr.w0 - 1), np.where(np.isfinite(tr.ubw), tr.ubw, tr.w0 + 1)
    w = lb + (ub - lb) * rng.uniform(0.1, 0.9, tr.w0.size)
    X, U, _ = tr.layout.unpack(w)
    h = tr.h_values(w)
    t = 2.0 + np.concatenate([[0.0], np.cumsum(h)])  # a solution's node times (any start)
    sol = SimpleNamespace(X=X.T, U=U.T, t=t)
    got = _solution_vector(SimpleNamespace(tr=tr), sol)
    Xg, Ug, _ = tr.layout.unpack(got)
    np.testing.assert_allclose(Xg, X, rtol=1e-12)
    np.testing.assert_allclose(Ug, U, rtol=1e-12)
    np.testing.assert_allclose(tr.h_values(got), h, rtol=1e-9)

