"""Sweep benchmarks: `BENCHMARKS[name]() -> list of {name, value, unit, note}`.

- `sweep`: the 20-point grid of problems/sweeps/hop-mass-tw.toml (hop, N = 30, mass x
  thrust-to-weight) on a loopback LocalCluster with 1 and then 2 worker processes, in this run;
  throughput in solves per minute (from the first submission to the last row stored; the cluster's
  start, with each worker's first import of casadi and quadopt.ocp, is reported apart), the 2/1 ratio, and the per-task overhead against the same 20 tasks
  solved directly in this process, one after the other (build + solve, no Dask, no files).
- `sweep-warm`: the same grid on 2 workers with and without warm starts: summed IPOPT iterations and
  solve time, and whether the optima differ (a warm start may land in another local optimum).

Reproduce: `quadopt bench sweep sweep-warm` (needs the `sweep` extra). The machine has 2 cores; other
processes running at the same time lower the 2-worker figure most.
"""

from __future__ import annotations

import tempfile
import time

GRID = "hop-mass-tw"


def _sweep():
    from .sweep import load_sweep
    return load_sweep(GRID)


def _import_solver():
    import quadopt.ocp  # noqa: F401
    import quadopt.sweep.task  # noqa: F401


def _timed_run(sweep, n_workers, **overrides):
    from dask.distributed import Client
    from .sweep import run
    from .sweep.runner import local_cluster
    if overrides:
        import dataclasses
        sweep = dataclasses.replace(sweep, **overrides)
    t0 = time.perf_counter()
    with local_cluster(n_workers) as cluster, Client(cluster) as c:
        c.wait_for_workers(n_workers)
        c.run(_import_solver)  # a worker's first import of casadi + quadopt.ocp belongs to its start
        start = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as out:
            t1 = time.perf_counter()
            df = run(sweep, c, out=out, plot=False)
            return time.perf_counter() - t1, start, df


def bench_sweep() -> list[dict]:
    """20-point hop grid: solves/min with 1 and 2 workers, ratio, per-task overhead (% of the wall time
    in seconds) vs direct solves."""
    from .sweep.task import run_task
    sweep = _sweep()
    tasks = sweep.tasks()
    t0 = time.perf_counter()
    direct = [run_task(t) for t in tasks]
    t_direct = time.perf_counter() - t0
    t1, s1, df1 = _timed_run(sweep, 1)
    t2, s2, df2 = _timed_run(sweep, 2)
    n = len(tasks)
    same = all(a["objective"] == b for a, b in zip(direct, df1["objective"])) and \
        df1["objective"].tolist() == df2["objective"].tolist()
    return [
        {"name": "direct solves (this process)", "value": 60 * n / t_direct, "unit": "solves/min",
         "note": f"{n} tasks in {t_direct:.1f} s"},
        {"name": "sweep, 1 worker", "value": 60 * n / t1, "unit": "solves/min",
         "note": f"{t1:.1f} s; cluster start {s1:.1f} s"},
        {"name": "sweep, 2 workers", "value": 60 * n / t2, "unit": "solves/min",
         "note": f"{t2:.1f} s; cluster start {s2:.1f} s"},
        {"name": "ratio 2 workers / 1 worker", "value": t1 / t2, "unit": "x", "note": "goal >= 1.7"},
        {"name": "per-task overhead, 1 worker vs direct", "value": 100 * (t1 - t_direct) / t_direct, "unit": "%",
         "note": "goal <= 5 %"},
        {"name": "objectives identical (direct, 1, 2 workers)", "value": str(same), "unit": "", "note": ""},
    ]


def bench_sweep_warm() -> list[dict]:
    """The same grid on 2 workers, warm starts off vs on: iterations, solve time (seconds), optima."""
    sweep = _sweep()
    tc, _, cold = _timed_run(sweep, 2, warm_start=False)
    tw, _, warm = _timed_run(sweep, 2, warm_start=True)
    differ = int((abs(cold["objective"] - warm["objective"]) > 1e-6 * abs(cold["objective"])).sum())
    return [
        {"name": "cold: iterations, solve time", "value": int(cold["iterations"].sum()), "unit": "iterations",
         "note": f"{cold['solve_time_s'].sum():.1f} s solving, {tc:.1f} s wall"},
        {"name": "warm: iterations, solve time", "value": int(warm["iterations"].sum()), "unit": "iterations",
         "note": f"{warm['solve_time_s'].sum():.1f} s solving, {tw:.1f} s wall"},
        {"name": "wall time saved by warm starts", "value": 100 * (tc - tw) / tc, "unit": "%", "note": ""},
        {"name": "tasks whose optimum differs", "value": differ, "unit": f"of {len(cold)}",
         "note": "another local optimum"},
    ]


BENCHMARKS = {"sweep": bench_sweep, "sweep-warm": bench_sweep_warm}

if __name__ == "__main__":
    import sys
    for name in sys.argv[1:] or list(BENCHMARKS):
        for f in BENCHMARKS[name]():
            print(name, f)
