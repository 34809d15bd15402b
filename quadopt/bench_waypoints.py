"""Benchmarks of the waypoint race (`quadopt bench circuit`, `quadopt bench circuit-fatrop`): the shipped `circuit` problem (20
waypoints, 2 laps, quaternion model) solved end to end from its default initial guess (point mass
-> node allocation and guess -> one full-model IPOPT solve), no tuning, as `quadopt solve` does it.

Figures: the first run in the process (it includes compiling the per-interval step Functions when
the codegen cache is cold: about 40 s on this machine, once), then the median of 3 runs (end to end,
and IPOPT alone), iterations, final and lap times at N and at 4N and their ratios, the point-mass
lower bound, the re-simulation error and the pass check on the re-simulated path.

`circuit-fatrop` solves the same circuit NLP with fatrop and with IPOPT from the same guess (the
two can end in different local optima of this non-convex problem).

For scale, the plain CPC figures (a 19-waypoint track, same machine, measured before quadopt existed) are
*recorded* figures, not measured in this process: building that baseline is minutes to
half an hour per run.
"""

from __future__ import annotations

import statistics
import time

REPEAT = 3
# Recorded on this machine type before quadopt: plain CasADi + IPOPT implementation of CPC (Foehn et al. 2021), 19 waypoints, quaternion
# model: (N, solve time s or None, iterations, result)
CPC_RECORDED = ((200, 69.0, 466, "lap 20.0 s"), (400, 4.2 * 60, 887, "lap 17.88 s"),
                (800, None, 2300, "still iterating after 30 min, > 2,300 iterations"))


def _solve(spec, intervals=None):
    """End to end, as `quadopt solve` does it: point mass, build, solve, check -> (Solution with the
    problem as `.prob`, wall time s)."""
    from .ocp.solve import build_problem
    t0 = time.perf_counter()
    prob = build_problem(spec, intervals=intervals, cache=False)
    r = prob.solve()
    r.prob = prob
    return r, time.perf_counter() - t0


def _nlp_seconds(r) -> float:
    """The solver's own time (the point-mass guess excluded)."""
    return r.solve_time_s - r.prob.plan.point_mass_time_s


def _passed(r) -> int:
    return sum(p["passed"] for p in r.passes)


def bench_circuit() -> list:
    """circuit: 20 waypoints, 2 laps; solve time, iterations, lap time (seconds) at N vs 4N"""
    from .ocp.spec import load_problem
    spec = load_problem("circuit")
    N = spec.intervals
    first, t_first = _solve(spec)
    runs = [_solve(spec) for _ in range(REPEAT)]
    walls = [t for _, t in runs]
    ipopt = [_nlp_seconds(r) for r, _ in runs]
    r = runs[-1][0]
    fine, t_fine = _solve(spec, 4 * N)
    fine_ipopt = _nlp_seconds(fine)
    cmd = "quadopt bench circuit"
    lap, lap_f = r.lap_times_s[-1], fine.lap_times_s[-1]
    figures = [
        {"name": "first run (compile if cache cold)", "value": t_first, "unit": "s", "note": cmd},
        {"name": f"end-to-end solve, N={N} (median of {REPEAT})", "value": statistics.median(walls), "unit": "s",
         "note": f"goal <= 60 s; runs {', '.join(f'{t:.2f}' for t in walls)}"},
        {"name": f"IPOPT time, N={N} (median of {REPEAT})", "value": statistics.median(ipopt), "unit": "s",
         "note": "the full-model solve"},
        {"name": f"IPOPT iterations, N={N}", "value": r.iterations, "unit": "", "note": r.return_status},
        {"name": f"final time, N={N}", "value": r.final_time_s, "unit": "s", "note": "2 laps, standing start"},
        {"name": f"flying lap, N={N}", "value": lap, "unit": "s", "note": "between the last two passes of the start gate"},
        {"name": f"end-to-end solve, N={4 * N}", "value": t_fine, "unit": "s",
         "note": f"IPOPT {fine_ipopt:.1f} s, {fine.iterations} iterations, {fine.return_status}"},
        {"name": f"final time, N={4 * N}", "value": fine.final_time_s, "unit": "s", "note": ""},
        {"name": f"flying lap, N={4 * N}", "value": lap_f, "unit": "s", "note": ""},
        {"name": f"final time ratio N={N} / N={4 * N}", "value": r.final_time_s / fine.final_time_s, "unit": "",
         "note": f"{100.0 * (r.final_time_s / fine.final_time_s - 1.0):+.3f} %; goal <= +1 %"},
        {"name": f"flying lap ratio N={N} / N={4 * N}", "value": lap / lap_f, "unit": "",
         "note": f"{100.0 * (lap / lap_f - 1.0):+.3f} %; goal <= +1 %"},
        {"name": "point-mass lower bound", "value": r.prob.point_mass.total_time, "unit": "s",
         "note": "same max thrust/mass, tolerance - margin"},
        {"name": "max re-simulation error", "value": r.max_resimulation_error_m, "unit": "m",
         "note": f"N={N}; {fine.max_resimulation_error_m:.2e} m at N={4 * N}"},
        {"name": "waypoints passed in order (re-simulated)", "value": _passed(r), "unit": f"of {len(r.passes)}",
         "note": f"N={4 * N}: {_passed(fine)} of {len(fine.passes)}"},
    ]
    for n, secs, iters, result in CPC_RECORDED:
        figures.append({"name": f"plain CPC, N={n} (recorded on this machine, not rerun)", "value": secs, "unit": "s",
                        "note": f"{iters} iterations, {result}; not measured in this process"})
    return figures


def bench_circuit_fatrop() -> list:
    """circuit, N=300: fatrop against IPOPT on the same NLP and guess (NLP solve time in seconds, median of 3)"""
    from .ocp.solve import build_problem
    figures = []
    for solver in ("ipopt", "fatrop"):
        flight = build_problem("circuit", solver=solver)
        flight.solve()  # warm-up: compile cache, first factorisation
        secs = []
        for _ in range(REPEAT):
            sol = flight.solve()
            secs.append(sol.solve_time_s - flight.plan.point_mass_time_s)
        figures += [
            {"name": f"{solver}: NLP solve, N=300 (median of {REPEAT})", "value": statistics.median(secs),
             "unit": "s", "note": f"point-mass guess excluded; runs {', '.join(f'{v:.2f}' for v in secs)}"},
            {"name": f"{solver}: final time", "value": sol.final_time_s, "unit": "s",
             "note": f"{sol.iterations} iterations, {sol.return_status}, waypoints passed "
                     f"{sum(p['passed'] for p in sol.passes)} of {len(sol.passes)}"}]
    return figures


BENCHMARKS = {"circuit": bench_circuit, "circuit-fatrop": bench_circuit_fatrop}
