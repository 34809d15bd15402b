"""Benchmarks of the waypoint races (`quadopt bench circuit`, `circuit-fatrop`, `race`): the shipped `circuit` problem (20
waypoints, 2 laps, quaternion model) solved end to end from its default initial guess (point mass
-> node allocation and guess -> one full-model IPOPT solve), no tuning, as `quadopt solve` does it.

Figures: the first run in the process (it includes compiling the per-interval step Functions when
the codegen cache is cold: about 40 s on this machine, once), then the median of 3 runs (end to end,
and IPOPT alone), iterations, final and lap times at N and at 4N and their ratios, the point-mass
lower bound, the re-simulation error and the pass check on the re-simulated path.

`circuit-fatrop` solves the same circuit NLP with fatrop and with IPOPT from the same guess (the
two can end in different local optima of this non-convex problem).

`race` solves the shipped `race` problem (20 waypoints with a climb, a dive and a hairpin) by the
staged strategy (`quadopt.ocp.strategy`: point mass, first solve, up to 3 re-allocations) at N = 300
and 1200, each twice in the process ("cold": the first run, which builds every Function and compiles
if the cache is cold; "warm": the second), with the lap, iterations and time of every stage, and the
default strategy's lap at N = 300 (warm) against the N = 1200 lap.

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


RACE_SIZES = (300, 1200)
RACE_REALLOCATE = 3  # rounds shown by the bench (the strategy stops earlier when the lap settles)
RACE_GOAL_S, RACE_GOAL_LAP = 10.0, 0.003  # issue 14: within 0.3 % of the N = 1200 lap in <= 10 s warm


def _race_run(N: int):
    """One end-to-end staged solve of `race` at N, as `quadopt solve race --reallocate 3` does it:
    (Solution (with `cpu_s`, this process's CPU time, s), wall time s, build time s, the end of the
    default strategy: (lap s, wall s) after its stages)."""
    from .ocp.solve import build_problem
    from .ocp.strategy import REALLOCATE_ROUNDS, solve_flight
    t0, c0 = time.perf_counter(), time.process_time()
    prob = build_problem("race", intervals=N, cache=False)
    build = time.perf_counter() - t0 - prob.plan.point_mass_time_s
    sol = solve_flight(prob, reallocate=RACE_REALLOCATE)
    wall = time.perf_counter() - t0
    sol.cpu_s = time.process_time() - c0  # this process's CPU time: the wall time of a quiet machine
    # the default strategy is the same run stopped after REALLOCATE_ROUNDS re-allocations
    kept = [s for s in sol.stages[1:] if s["status"] == "solved" and "dropped" not in s["note"]]
    upto = [s for s in sol.stages if not s["name"].startswith("re-allocation")
            or int(s["name"].split()[-1]) <= REALLOCATE_ROUNDS]
    default_kept = [s for s in kept if s in upto]
    default = (default_kept[-1]["lap_s"] if default_kept else None, build + sum(s["time_s"] for s in upto))
    return sol, wall, build, default


def bench_race() -> list:
    """race: 20 waypoints (climb, dive, hairpin), the staged solve at N=300 and 1200, cold and warm (s)"""
    figures, finals = [], {}
    for N in RACE_SIZES:
        for run in ("cold", "warm"):
            sol, wall, build, default = _race_run(N)
            label = f"N={N} {run}"
            figures.append({"name": f"{label}: build (point mass excluded)", "value": build, "unit": "s",
                            "note": "cold: first run in this process (compiles if the cache is cold)"})
            for st in sol.stages:
                value = st["lap_s"] if st["lap_s"] is not None else st["final_time_s"]
                figures.append({"name": f"{label}: {st['name']}", "value": value, "unit": "s lap",
                                "note": f"{st['iterations']} iterations, {st['time_s']:.2f} s, final time "
                                        f"{st['final_time_s']:.4f} s, {st['status']}"
                                        + (f"; {st['note']}" if st["note"] else "")})
            figures.append({"name": f"{label}: end to end", "value": wall, "unit": "s",
                            "note": f"final lap {sol.lap_times_s[-1]:.4f} s, {sol.return_status}; CPU "
                                    f"{sol.cpu_s:.1f} s (compilers excluded)"})
            finals[(N, run)] = (sol.lap_times_s[-1], default)
    ref = finals[(RACE_SIZES[-1], "warm")][0]
    lap, secs = finals[(RACE_SIZES[0], "warm")][1]
    figures.append({"name": f"default strategy N={RACE_SIZES[0]} warm: lap / N={RACE_SIZES[-1]} lap",
                    "value": lap / ref if lap else None, "unit": "",
                    "note": f"{100 * (lap / ref - 1):+.3f} % in {secs:.2f} s; goal within "
                            f"{100 * RACE_GOAL_LAP:g} % in <= {RACE_GOAL_S:g} s" if lap else "failed"})
    return figures


BENCHMARKS = {"circuit": bench_circuit, "circuit-fatrop": bench_circuit_fatrop, "race": bench_race}
