"""One sweep task on a worker: `run_task(task) -> row`. The only place that calls the solve API
(`quadopt.ocp.build_problem(...).solve(w0)`), so a change there touches this function alone.

A row is a flat JSON-able dict: `key`, the sample's parameters (dotted names), `status` ("solved",
"failed": the solver did not converge, "error": the task raised), the outputs, `return_status`,
`error` (the message, "" when solved), `warm_from` (the key whose solution was the initial guess),
`worker` (host:pid), `wall_time_s` (s, the whole task, build included), `cpu_time_s` (s, CPU time of
the task's thread over the same span: below `wall_time_s` when the machine is oversubscribed) and,
when asked for warm starts, `w` (the solution vector, kept in the per-task file only).
"""

from __future__ import annotations

import os
import socket
import time

from . import overlay


def run_task(task: dict) -> dict:
    """Solve one sample (or, in a tracking study, fly it: quadopt.sweep.tracking). Never raises for
    a solver failure or a bad sample: those are rows. A row holds the sample's values, status, the
    outputs (Solution attributes named with their unit: final_time_s, energy_J, ...), iterations and
    solve_time_s / wall_time_s (s)."""
    if task.get("tracking") is not None:
        from .tracking import run_tracking_task
        return run_tracking_task(task)
    t0, c0 = time.perf_counter(), time.thread_time()
    row = {"key": task["key"], **task["params"], "status": "error", "return_status": "", "error": "",
           "warm_from": task.get("warm_from", ""), "worker": f"{socket.gethostname()}:{os.getpid()}"}
    for name in task["outputs"]:
        row[name] = float("nan")
    try:
        from ..ocp import build_problem
        spec, _ = overlay.materialise(task["vehicle_data"], task["vehicle_path"], task["problem_data"],
                                      task["problem_path"], task["params"])
        # cache=False: a worker runs many distinct problems; keeping each built one would grow without bound
        prob = build_problem(spec, intervals=task["intervals"], solver=task["solver"], compiled=task["compiled"],
                             cache=False)
        w0 = task.get("w0")
        sol = prob.solve() if w0 is None else prob.solve(w0)
        row["return_status"] = str(sol.return_status)
        for name in task["outputs"]:
            row[name] = float(getattr(sol, name))
        row["iterations"] = int(sol.iterations)
        row["solve_time_s"] = float(sol.solve_time_s)
        if task.get("keep_solution") and sol.success:
            row["w"] = [float(v) for v in _solution_vector(prob, sol)]
        # last: a task that raised on the way (an output it cannot give) stays an "error" row
        row["status"] = "solved" if sol.success else "failed"
        row["error"] = "" if sol.success else f"solver: {sol.return_status}"
    except Exception as e:  # a failed task is a row, not a crash of the sweep
        row["error"] = f"{type(e).__name__}: {e}".splitlines()[0]
    row["wall_time_s"] = time.perf_counter() - t0
    row["cpu_time_s"] = time.thread_time() - c0
    return row


def _solution_vector(prob, sol):
    """The decision vector of a solution, in the layout `Problem.solve(w0)` takes back (states,
    inputs, the grid's time variables; any other variables keep the default guess)."""
    import numpy as np
    return prob.tr.pack(sol.X, sol.U, np.diff(sol.t))
