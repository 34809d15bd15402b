"""OCP benchmarks: `BENCHMARKS[name]() -> list of {name, value, unit, note}`.

- `hop`: the benchmark hop (10 m, hover to hover) (N = 100) solved by the default solver
  (`quadopt.ocp.solve.DEFAULT_SOLVER`, "auto": fatrop on this uniform grid) with a warm compile cache
  (median of RUNS solves of the same built problem, from the default guess), against the plain-Opti
  baseline built and solved in the same process (median of 3), and their ratio.
- `hop-ipopt`, `hop-fatrop`: the same hop with `--solver ipopt` and `--solver fatrop`, against the
  same baseline (built once per process and shared). `hop-ipopt` also prints IPOPT's own time (the
  solve minus every NLP function evaluation, from casadi's per-function timers) and baseline / that
  time: the speedup that would remain if the functions cost nothing, i.e. the ceiling MUMPS and the
  algorithm put on any transcription of this NLP.
- `fatrop-grid`: fatrop on every shipped uniform-grid problem at N = 20, 30, ..., 200: how many
  solve, stall (and are retried, `quadopt.ocp.fatrop.STALL_RETRY_OPTIONS`) or fail.
- `hop-cold`, `circuit-cold`: the first solve in a fresh process with an empty compile cache
  (compilation included), with the default solver.
- `solvers`: every shipped problem with both solvers (warm solve time, iterations, optimum): the
  table in the README from which the default solver is chosen.

Reproduce: `python -m quadopt.bench_ocp [hop hop-ipopt hop-fatrop hop-cold]` or `quadopt bench hop`.
The machine has 2 cores: anything else running (a compile, a test run) inflates every figure, the
baseline's too; the ratio is the more stable number.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import casadi as ca
import numpy as np

RUNS = 5


def _median(fn, runs=RUNS):
    vals, last = [], None
    for _ in range(runs):
        v, last = fn()
        vals.append(v)
    return statistics.median(vals), last


def plain_opti_hop(N: int = 100):
    """The plain baseline: casadi Opti, the RK4 step as an SX Function mapped over the intervals,
    bounds as subject_to, IPOPT/MUMPS with default options. Returns the solve closure: () -> (wall
    time in seconds, (final time T in s, iterations))."""
    from .dynamics import build_model
    from .integrators import discretise
    from .vehicle import load_vehicle

    m = build_model(load_vehicle("fpv250"), "euler123", "thrust")
    F = discretise(m.f, "rk4", 1).map(N)
    opti = ca.Opti()
    X, U, T = opti.variable(m.nx, N + 1), opti.variable(m.nu, N), opti.variable()
    opti.minimize(T)
    opti.subject_to(X[:, 1:] == F(X[:, :N], U, T / N))
    opti.subject_to(opti.bounded(ca.DM(m.u_lb) @ np.ones((1, N)), U, ca.DM(m.u_ub) @ np.ones((1, N))))
    opti.subject_to(opti.bounded(-1.3, X[6, :], 1.3))
    opti.subject_to(opti.bounded(-1.3, X[7, :], 1.3))
    x0, xf = m.x_hover((0, 0, 0)), m.x_hover((10, 0, 0))
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(X[:, N] == xf)
    opti.subject_to(opti.bounded(0.1, T, 20.0))
    s = np.linspace(0, 1, N + 1)
    opti.set_initial(X, x0[:, None] * (1 - s) + xf[:, None] * s)
    opti.set_initial(U, np.repeat(m.u_hover[:, None], N, 1))
    opti.set_initial(T, 2.0)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})

    def run():
        t0 = time.perf_counter()
        sol = opti.solve()
        dt = time.perf_counter() - t0
        return dt, (float(sol.value(T)), int(sol.stats()["iter_count"]))

    return run


_BASELINE: dict = {}


def baseline_opti_hop():
    """The plain-Opti baseline, built and timed once per process (median of 3), shared by every
    benchmark that quotes a ratio against it: {"time": solve wall time (s), "T": final time (s),
    "iterations"}."""
    if not _BASELINE:
        t_base, (T_base, it_base) = _median(plain_opti_hop(), runs=3)
        _BASELINE.update(time=t_base, T=T_base, iterations=it_base)
    return _BASELINE


def _bench_hop(solver: str, key: str):
    from .ocp import build_problem

    prob = build_problem("hop", solver=solver)
    prob.solve()  # warm-up: compile cache, MUMPS symbolic analysis

    own = []

    def ours():
        s = prob.solve()
        if solver == "ipopt":
            own.append(s.solve_time_s - _function_time(prob))
        return s.solve_time_s, s

    t_ours, sol = _median(ours)
    base = baseline_opti_hop()
    t_own = statistics.median(own) if own else None
    rows = [
        {"name": f"ocp.{key}.solve", "value": t_ours, "unit": "s",
         "note": f"{solver} ({sol.solver}): median of {RUNS} warm solves, N=100, {sol.iterations} iterations, "
                 f"T*={sol.final_time_s:.5f} s, goal <= 0.25 s"},
        {"name": f"ocp.{key}.baseline_opti", "value": base["time"], "unit": "s",
         "note": f"plain Opti + IPOPT, same process, median of 3, {base['iterations']} iterations, "
                 f"T*={base['T']:.5f} s"},
        {"name": f"ocp.{key}.speedup", "value": base["time"] / t_ours, "unit": "x",
         "note": "baseline / ours, goal >= 10"},
    ]
    if solver == "ipopt":  # what function-evaluation engineering can still win
        rows += [
            {"name": f"ocp.{key}.solver_own", "value": t_own, "unit": "s",
             "note": "IPOPT's own time (MUMPS + algorithm), solve minus all NLP function evaluations"},
            {"name": f"ocp.{key}.speedup_bound", "value": base["time"] / t_own, "unit": "x",
             "note": "baseline / IPOPT's own time: the ratio if functions cost nothing"},
        ]
    return rows


def _function_time(prob) -> float:
    """Wall time the last solve spent in NLP function evaluations (casadi's per-function stats)."""
    stats = prob.solver.stats()
    return sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_"))


def bench_hop():
    """hop N=100, the default solver (auto: fatrop), warm compile cache, vs the plain-Opti baseline in
    the same process (median solve times in seconds, speedup ratio)"""
    from .ocp.solve import DEFAULT_SOLVER
    return _bench_hop(DEFAULT_SOLVER, "hop")


def bench_hop_ipopt():
    """hop N=100, IPOPT, warm compile cache, vs the same plain-Opti baseline (median solve times in
    seconds, speedup ratios, IPOPT's own time and the ratio it caps)"""
    return _bench_hop("ipopt", "hop_ipopt")


def bench_hop_fatrop():
    """hop N=100, fatrop (stage-wise), warm compile cache, vs the same plain-Opti baseline (median solve
    times in seconds, speedup ratio)"""
    return _bench_hop("fatrop", "hop_fatrop")


_COLD_SCRIPT = """
import time, json
t0 = time.perf_counter()
from quadopt.ocp import build_problem
prob = build_problem({name!r})
t1 = time.perf_counter()
sol = prob.solve()
t2 = time.perf_counter()
print(json.dumps({{"build": t1 - t0, "solve": sol.solve_time_s, "total": t2 - t0, "T": sol.final_time_s,
                  "solver": sol.solver, "iterations": sol.iterations}}))
"""


def _cold_first_solve(name: str) -> dict:
    """build (s), solve (s), total (s), T (s), solver, iterations of problem `name`'s first solve in a
    fresh process on an empty compile cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, QUADOPT_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", _COLD_SCRIPT.format(name=name)], env=env, capture_output=True,
                             text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_hop_cold():
    """hop N=100: first solve in a fresh process with an empty compile cache (wall time in seconds)"""
    r = _cold_first_solve("hop")
    return [{"name": "ocp.hop.cold_first_solve", "value": r["total"], "unit": "s",
             "note": f"fresh process, empty compile cache: build+compile {r['build']:.1f} s, solve {r['solve']:.3f} s; goal <= 20 s"}]


def bench_circuit_cold():
    """circuit: first solve (default solver) in a fresh process with an empty compile cache (s)"""
    r = _cold_first_solve("circuit")
    return [{"name": "ocp.circuit.cold_first_solve", "value": r["total"], "unit": "s",
             "note": f"fresh process, empty compile cache, {r['solver']}: build+compile {r['build']:.1f} s, "
                     f"solve {r['solve']:.2f} s ({r['iterations']} iterations, T*={r['T']:.5f} s); goal <= 20 s"}]


SOLVER_RUNS = 3  # waypoint flights (seconds to minutes per solve): one solve, no warm-up


def solver_table(names=None, runs: int = SOLVER_RUNS) -> list[dict]:
    """Every shipped problem (or `names`) with both solvers, warm compile cache: per solver the
    median solve time (s) of `runs` solves from the default guess after one warm-up (waypoint flights: the first
    solve after the build), iterations, objective and status; a problem a solver cannot take is
    marked so."""
    from .errors import ProblemError
    from .ocp import build_problem

    rows = []
    for name in names or SHIPPED_PROBLEMS:
        row = {"problem": name}
        for solver in ("ipopt", "fatrop"):
            try:
                prob = build_problem(name, solver=solver)
            except ProblemError as e:
                row[solver] = {"error": str(e)}
                continue
            n = 1 if prob.tr.grid.segmented else runs
            if n > 1:
                prob.solve()
            t, sol = _median(lambda: (lambda s: (s.solve_time_s, s))(prob.solve()), n)
            row[solver] = {"runs": n, "time_s": t, "iterations": sol.iterations, "objective": sol.objective,
                           "status": sol.return_status, "success": sol.success}
        rows.append(row)
    return rows


SHIPPED_PROBLEMS = ("hop", "hop-energy", "climb", "slalom", "flip", "recover", "circuit", "circuit-energy")


def bench_solvers():
    """every shipped problem with IPOPT and fatrop: warm solve time (s), iterations, optimum"""
    out = []
    for r in solver_table():
        ip, fa = r["ipopt"], r["fatrop"]
        for solver, d in (("ipopt", ip), ("fatrop", fa)):
            if "error" in d:
                out.append({"name": f"ocp.solvers.{r['problem']}.{solver}", "value": float("nan"), "unit": "s",
                            "note": d["error"][:120]})
                continue
            note = f"{d['iterations']} iterations, objective {d['objective']:.9g}, {d['status']}"
            if solver == "fatrop" and "objective" in ip:
                rel = (d["objective"] - ip["objective"]) / abs(ip["objective"])
                note += f", vs ipopt {rel:+.1e} relative, time ratio ipopt/fatrop {ip['time_s'] / d['time_s']:.2f}"
            out.append({"name": f"ocp.solvers.{r['problem']}.{solver}", "value": d["time_s"], "unit": "s",
                        "note": (f"median of {d['runs']} warm solves; " if d["runs"] > 1 else "one solve; ") + note})
    return out


UNIFORM_PROBLEMS = ("hop", "hop-energy", "climb", "slalom", "flip", "recover")
GRID_INTERVALS = tuple(range(20, 201, 10))


def fatrop_grid(names=UNIFORM_PROBLEMS, intervals=GRID_INTERVALS) -> list[dict]:
    """Fatrop (`--solver fatrop`) on each problem at each N: {problem, N, status, iterations,
    objective, solve_time_s (s), retried (the first try stalled)}. A problem whose reference problem
    does not solve at that N (hop-energy's time comes from the hop) is recorded with its error."""
    from .errors import ProblemError
    from .ocp import build_problem

    rows = []
    for name in names:
        for N in intervals:
            try:
                sol = build_problem(name, intervals=N, solver="fatrop", cache=False).solve()
            except ProblemError as e:
                rows.append({"problem": name, "N": N, "status": "error", "error": str(e)})
                continue
            rows.append({"problem": name, "N": N, "status": sol.return_status, "iterations": sol.iterations,
                         "objective": sol.objective, "solve_time_s": sol.solve_time_s,
                         "retried": bool(sol.fallback)})
    return rows


def bench_fatrop_grid():
    """fatrop on every shipped uniform-grid problem at N = 20..200 step 10: solved, stalled and retried,
    failed (counts per problem; solve times in seconds; minutes in all: one build per N)"""
    out = []
    rows = fatrop_grid()
    for name in UNIFORM_PROBLEMS:
        mine = [r for r in rows if r["problem"] == name]
        solved = [r["N"] for r in mine if r["status"] == "Solve_Succeeded"]
        retried = [r["N"] for r in mine if r.get("retried")]
        failed = [f"{r['N']} ({r['status']})" for r in mine if r["status"] != "Solve_Succeeded"]
        out.append({"name": f"ocp.fatrop_grid.{name}.solved", "value": len(solved), "unit": f"of {len(mine)}",
                    "note": f"stalled and retried at N = {retried or 'none'}; not solved: {', '.join(failed) or 'none'}"})
    return out


BENCHMARKS = {"hop": bench_hop, "hop-ipopt": bench_hop_ipopt, "hop-fatrop": bench_hop_fatrop,
              "hop-cold": bench_hop_cold, "circuit-cold": bench_circuit_cold, "solvers": bench_solvers,
              "fatrop-grid": bench_fatrop_grid}


def run(names=None):
    """Print the figures of the benchmarks `names` (default all): name, value, unit, note per line."""
    for name in names or BENCHMARKS:
        for row in BENCHMARKS[name]():
            print(f"{row['name']:32s} {row['value']:10.4f} {row['unit']:3s}  {row['note']}")


if __name__ == "__main__":
    run(sys.argv[1:] or None)
