"""Benchmark of the waypoint race (`quadopt bench circuit`): the shipped `circuit` problem solved
from its default initial guess (point mass -> full model -> one node re-allocation), no tuning.

Figures: the first run in the process (it includes compiling the step Functions when the codegen
cache is cold), the median of 3 further runs (end to end, and IPOPT alone), iterations, final and
lap times at N and at 4N, the point-mass lower bound, the re-simulation error and the pass check.
The reference (DESIGN §5, a plain CPC implementation on a 19-waypoint track, same machine):
69 s at N = 200, 4.2 min at N = 400.
"""

from __future__ import annotations

import statistics
import time

REPEAT = 3


def _solve(spec, intervals=None):
    from .ocp.waypoints import solve_waypoints
    t0 = time.perf_counter()
    r = solve_waypoints(spec, intervals=intervals)
    return r, time.perf_counter() - t0


def bench_circuit() -> list:
    """circuit: 20 waypoints, 2 laps; solve time, iterations, lap time at N vs 4N"""
    from .ocp.spec import load_problem
    spec = load_problem("circuit")
    N = spec.intervals
    first, t_first = _solve(spec)
    runs = [_solve(spec) for _ in range(REPEAT)]
    walls = [t for _, t in runs]
    ipopt = [sum(s["seconds"] for s in r.stages if s["kind"] == "full") for r, _ in runs]
    r = runs[-1][0]
    fine, t_fine = _solve(spec, 4 * N)
    cmd = "quadopt bench circuit"
    lap, lap_f = r.lap_times_s[-1], fine.lap_times_s[-1]
    return [
        {"name": "first run (compile if cache cold)", "value": t_first, "unit": "s", "note": cmd},
        {"name": f"end-to-end solve, N={N} (median of {REPEAT})", "value": statistics.median(walls), "unit": "s",
         "note": "goal <= 60 s; plain CPC (DESIGN §5): 69 s at N=200"},
        {"name": f"IPOPT time, N={N} (median of {REPEAT})", "value": statistics.median(ipopt), "unit": "s",
         "note": "full-model solve(s)"},
        {"name": f"IPOPT iterations, N={N}", "value": r.iterations, "unit": "", "note": "full-model solve (re-allocation off by default)"},
        {"name": f"final time, N={N}", "value": r.final_time_s, "unit": "s", "note": "2 laps, standing start"},
        {"name": f"flying lap, N={N}", "value": lap, "unit": "s", "note": "between passes of the start/finish gate"},
        {"name": f"final time, N={4 * N}", "value": fine.final_time_s, "unit": "s",
         "note": f"solved in {t_fine:.1f} s, {fine.iterations} iterations"},
        {"name": f"flying lap, N={4 * N}", "value": lap_f, "unit": "s", "note": ""},
        {"name": "lap excess over 4N grid", "value": 100.0 * (lap / lap_f - 1.0), "unit": "%", "note": "goal <= 1 %"},
        {"name": "final-time excess over 4N grid", "value": 100.0 * (r.final_time_s / fine.final_time_s - 1.0),
         "unit": "%", "note": "goal <= 1 %"},
        {"name": "point-mass lower bound", "value": r.point_mass.total_time, "unit": "s",
         "note": "same max thrust/mass, tolerance - margin"},
        {"name": "max re-simulation error", "value": r.solution.max_resimulation_error_m, "unit": "m",
         "note": f"N={N}; {fine.solution.max_resimulation_error_m:.2e} m at N={4 * N}"},
        {"name": "waypoints passed (re-simulated path)", "value": sum(p["passed"] for p in r.passes),
         "unit": f"of {len(r.passes)}", "note": f"4N: {sum(p['passed'] for p in fine.passes)}"},
    ]


BENCHMARKS = {"circuit": bench_circuit}
