"""Tracking studies: one planned flight, flown by TVLQR (quadopt.lqr.tracking.track) once per sample
of the model mismatch. The only place a sweep calls the tracking API.

The plan is solved once, before any task, with the sweep's `thrust_reserve`, and kept in the result
folder as `plan.json` (plain arrays, no pickle) under a key of what determines it; a rerun reuses it.
A plan that is not solved stops the study (PlanFailed), its last iterate in `plan_failed.json`.
Each task carries the plan's arrays, so a worker needs no access to the result folder.

Parameters (`mismatch.*`, a sweep file's [grid] / [random] names):
`mass_scale`, `inertia_scale` (-): flown / file mass and inertia; `wind_north_N`, `wind_east_N`,
`wind_down_N` (N, NED): a constant wind force; `motor_tau_s` (s): first-order motor lag.

A row's outputs: `max_deviation_m`, `final_deviation_m` (closed-loop position error against the
plan, m), `within_tolerance` (1.0 when max_deviation_m <= the study's `within_m`, else 0.0),
`waypoints_passed`, `worst_waypoint_pass_m` (closed loop), `open_loop_max_deviation_m` (the planned
inputs replayed on the same vehicle). Status "tracked", or "failed" when the closed loop diverged.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import time
from pathlib import Path
from types import SimpleNamespace

from ..errors import QuadoptError

PARAMETERS = tuple(f"mismatch.{k}" for k in ("mass_scale", "inertia_scale", "wind_north_N", "wind_east_N",
                                             "wind_down_N", "motor_tau_s"))
OUTPUTS = ("max_deviation_m", "final_deviation_m", "within_tolerance", "waypoints_passed",
           "worst_waypoint_pass_m", "open_loop_max_deviation_m")
KEYS = {"thrust_reserve", "rate_hz", "within_m"}
DEFAULTS = {"thrust_reserve": None, "rate_hz": 250.0, "within_m": 0.10}  # None: the problem's own reserve


class PlanFailed(Exception):
    """The study's plan was not solved (the solver's message); nothing to track."""


def parse_tracking(table, fail) -> dict:
    """The [tracking] table -> {thrust_reserve, rate_hz, within_m} (`fail(key, expected)` on a mistake)."""
    if not isinstance(table, dict):
        raise fail("tracking", "a table with " + ", ".join(sorted(KEYS)))
    unknown = set(table) - KEYS
    if unknown:
        raise fail(f"tracking.{sorted(unknown)[0]}", "one of " + ", ".join(sorted(KEYS)))
    out = dict(DEFAULTS)
    for key, value in table.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise fail(f"tracking.{key}", "a number")
        out[key] = float(value)
    if out["thrust_reserve"] is not None and not 0 <= out["thrust_reserve"] < 0.5:
        raise fail("tracking.thrust_reserve", "a share of the thrust range in [0, 0.5)")
    if not out["rate_hz"] > 0:
        raise fail("tracking.rate_hz", "a control rate > 0 Hz")
    if not out["within_m"] > 0:
        raise fail("tracking.within_m", "a distance > 0 m")
    return out


def mismatch(params: dict):
    """The quadopt.lqr Mismatch of one sample: mass and inertia scales, wind_N (N, NED), motor_tau_s (s)
    (QuadoptError on a bad value, e.g. a mass scale <= 0)."""
    from ..lqr import Mismatch
    p = {k.split(".", 1)[1]: float(v) for k, v in params.items() if k.startswith("mismatch.")}
    wind = (p.get("wind_north_N", 0.0), p.get("wind_east_N", 0.0), p.get("wind_down_N", 0.0))
    return Mismatch(p.get("mass_scale", 1.0), p.get("inertia_scale", 1.0), wind, p.get("motor_tau_s", 0.0))


def plan_key(sweep) -> str:
    """sha256 (first 20 hex digits) of what determines the plan: problem and vehicle data,
    intervals, solver and the thrust reserve; `plan.json` is reused only when it matches."""
    blob = json.dumps({"problem": sweep.problem_data, "vehicle": sweep.vehicle_data, "intervals": sweep.intervals,
                       "solver": sweep.solver, "thrust_reserve": sweep.tracking["thrust_reserve"]},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def plan_for(sweep, out_dir) -> dict:
    """The study's plan as plain data: read from `out_dir/plan.json` when its key matches, else
    solved here (compiled=sweep.compiled) and written there atomically. PlanFailed if not solved.
    Keys: t (s), x (states: NED position, body velocity, attitude, body rates), u, waypoints
    ([position_m, tolerance_m], m, NED), pass_times_s and final_time_s (s), thrust_reserve."""
    from ..fileio import atomic_write
    path, key = Path(out_dir) / "plan.json", plan_key(sweep)
    try:
        cached = json.loads(path.read_text())
        if isinstance(cached, dict) and cached.get("key") == key:
            return cached
    except (OSError, ValueError):
        pass
    from ..ocp import build_problem
    from ..ocp.spec import parse_problem
    spec = parse_problem(sweep.problem_data, sweep.problem_path)
    if sweep.tracking["thrust_reserve"] is not None:
        spec = spec.with_changes(thrust_reserve=sweep.tracking["thrust_reserve"])
    sol = build_problem(spec, intervals=sweep.intervals, solver=sweep.solver, compiled=sweep.compiled,
                        cache=False).solve()
    passes = getattr(sol, "passes", None) or []
    plan = {"key": key, "name": str(getattr(sol, "problem", spec.name)), "t": _list(sol.t), "x": _list(sol.X),
            "u": _list(sol.U), "model_file": str(sol.model_file), "attitude": str(sol.attitude),
            "input_names": list(sol.input_names),
            "waypoints": [[list(map(float, w.position_m)), float(w.tolerance_m)]
                          for w in (getattr(sol, "waypoints", ()) or ())],
            "pass_times_s": [p.get("time_s") for p in passes],
            "final_time_s": float(sol.final_time_s), "thrust_reserve": float(spec.thrust_reserve)}
    if not sol.success:  # the last iterate is kept for a look, never read back as a plan
        plan["return_status"] = str(sol.return_status)
        failed = atomic_write(Path(out_dir) / "plan_failed.json", (json.dumps(plan) + "\n").encode())
        raise PlanFailed(f"{sweep.path}: the plan ({Path(sweep.problem_path).name}, thrust_reserve "
                         f"{spec.thrust_reserve:g}) was not solved: {sol.return_status}; last iterate in {failed}")
    atomic_write(path, (json.dumps(plan) + "\n").encode())
    return plan


def _list(a):
    import numpy as np
    return np.asarray(a, float).tolist()


def to_plan(data: dict):
    """A quadopt.lqr Plan (t in s, states in the model order: NED position, body velocity, attitude,
    body rates) from plan_for's data (through plan_from_solution, the one conversion)."""
    from ..lqr.tvlqr import plan_from_solution
    sol = SimpleNamespace(t=data["t"], x=data["x"], u=data["u"], model_file=data["model_file"],
                          attitude=data["attitude"], input_names=tuple(data["input_names"]), problem=data["name"],
                          waypoints=[SimpleNamespace(position_m=p, tolerance_m=tol) for p, tol in data["waypoints"]],
                          passes=[{"time_s": t} for t in data["pass_times_s"]])
    return plan_from_solution(sol)


def run_tracking_task(task: dict) -> dict:
    """Fly one sample. Never raises: a diverged loop is a "failed" row, anything else an "error" row.
    Outputs: max_deviation_m, final_deviation_m, worst_waypoint_pass_m, open_loop_max_deviation_m (m)
    and within_tolerance (1 or 0)."""
    import numpy as np
    t0, c0 = time.perf_counter(), time.thread_time()
    row = {"key": task["key"], **task["params"], "status": "error", "return_status": "", "error": "",
           "warm_from": "", "worker": f"{socket.gethostname()}:{os.getpid()}"}
    for name in task["outputs"]:
        row[name] = float("nan")
    try:
        from ..lqr.tracking import track
        if task.get("plan") is None:
            raise QuadoptError("no plan in the task (run it through quadopt.sweep.run)")
        cfg = task["tracking"]
        res = track(to_plan(task["plan"]), cfg["rate_hz"], mismatch(task["params"]), compiled=task["compiled"])
        c = res.summary()["closed_loop"]
        passes = c["waypoint_passes_m"]
        values = {"max_deviation_m": c["max_deviation_m"], "final_deviation_m": c["final_deviation_m"],
                  "within_tolerance": float(c["max_deviation_m"] <= cfg["within_m"]),
                  "waypoints_passed": float(c["waypoints_passed"]),
                  "worst_waypoint_pass_m": float(max(passes)) if passes else float("nan"),
                  "open_loop_max_deviation_m": float(res.open_deviation_m.max())}
        for name in task["outputs"]:
            row[name] = float(values[name])
        finite = bool(np.all(np.isfinite(res.closed.x)))
        row["status"] = "tracked" if finite else "failed"
        row["error"] = "" if finite else "the closed loop diverged (non-finite states)"
    except Exception as e:  # a failed task is a row, not a crash of the sweep
        row["error"] = f"{type(e).__name__}: {e}".splitlines()[0]
    row["wall_time_s"] = time.perf_counter() - t0
    row["cpu_time_s"] = time.thread_time() - c0
    return row
