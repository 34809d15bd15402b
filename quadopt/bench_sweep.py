"""Sweep benchmarks: `BENCHMARKS[name]() -> list of {name, value, unit, note}`.

- `sweep`: the 20-point grid of problems/sweeps/hop-mass-tw.toml (hop, N = 50, mass x
  thrust-to-weight) solved three ways in this run: directly in this process, one task after the
  other (`quadopt.sweep.task.run_task`, the function a worker runs: the same build and solve, no
  Dask, no rows stored), then on a loopback LocalCluster with 1 and with 2 worker processes.
  Throughput in solves per minute, from the first submission to the last row stored. Reported apart:
  the cluster's start (with each worker's first import of casadi, quadopt.ocp and the IPOPT plugin;
  this process pays the same warm-up before its direct solves) and the table gathered once at the
  end. Then the 2/1 ratio, and the per-task overhead of 1 worker against the direct solves twice: as
  a throughput ratio, and as median seconds per task (a task's wall time inside the worker against
  the same task solved directly; plus Dask's share, the sweep's wall time per task minus the tasks'
  own). The CPU seconds per task (the task thread's) are printed too: they hardly change when other
  processes load the machine, wall times do. The throughput figures note the load average (1 min)
  after each run.
- `sweep-settings`: the same grid on 1 worker with quadopt's settings for local workers
  (`quadopt.sweep.runner.WORKER_CONFIG`) and with Dask's defaults, in this run.
- `sweep-warm`: the same grid on 2 workers with and without warm starts: summed IPOPT iterations and
  solve time, and whether the optima differ (a warm start may land in another local optimum).

Reproduce: `quadopt bench sweep sweep-settings sweep-warm` (needs the `sweep` extra). The machine has 2 cores; other
processes running at the same time lower the 2-worker figure most.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

GRID = "hop-mass-tw"


def _sweep():
    from .sweep import load_sweep
    return load_sweep(GRID)


def _warm_up():
    """A process's one-time costs before its first task: imports and the IPOPT plugin's loading."""
    import casadi as ca

    import quadopt.ocp  # noqa: F401
    import quadopt.sweep.task  # noqa: F401
    x = ca.SX.sym("x")
    ca.nlpsol("warm_up", "ipopt", {"x": x, "f": x ** 2}, {"print_time": False, "ipopt.print_level": 0})


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def _timed_run(sweep, n_workers, config=None, **overrides):
    from dask.distributed import Client
    from .sweep import run
    from .sweep.runner import local_cluster
    if overrides:
        import dataclasses
        sweep = dataclasses.replace(sweep, **overrides)
    t0 = time.perf_counter()
    with local_cluster(n_workers, config) as cluster, Client(cluster) as c:
        c.wait_for_workers(n_workers)
        c.run(_warm_up)
        start = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as out:
            t1 = time.time()
            df = run(sweep, c, out=out, plot=False)
            end = time.time()
            # to the last row stored: the table written once at the end (the first run imports pandas
            # and pyarrow for it) is no task's; it is reported apart
            last = max(p.stat().st_mtime for p in Path(out, "tasks").glob("*.json"))
            return last - t1, start, df, end - last


def _median(values) -> float:
    return float(statistics.median(values))


def bench_sweep() -> list[dict]:
    """20-point hop grid: solves/min direct and with 1 and 2 workers, the 2/1 ratio, the per-task
    overhead of 1 worker vs direct solves (% of throughput, and median seconds per task)."""
    from .sweep.task import run_task
    sweep = _sweep()
    tasks = sweep.tasks()
    n = len(tasks)
    _warm_up()
    load_d = _load()
    t0 = time.perf_counter()
    direct = [run_task(t) for t in tasks]
    t_direct = time.perf_counter() - t0
    t1, s1, df1, e1 = _timed_run(sweep, 1)
    load_1 = _load()
    t2, s2, df2, e2 = _timed_run(sweep, 2)
    load_2 = _load()
    same = [r["objective"] for r in direct] == df1["objective"].tolist() == df2["objective"].tolist()
    wall_d, wall_1 = _median(r["wall_time_s"] for r in direct), _median(df1["wall_time_s"])
    cpu_d, cpu_1 = _median(r["cpu_time_s"] for r in direct), _median(df1["cpu_time_s"])
    dask_share = t1 / n - float(df1["wall_time_s"].mean())
    return [
        {"name": "direct solves (this process)", "value": 60 * n / t_direct, "unit": "solves/min",
         "note": f"{n} tasks in {t_direct:.1f} s; {load_d}"},
        {"name": "sweep, 1 worker", "value": 60 * n / t1, "unit": "solves/min",
         "note": f"{t1:.1f} s; cluster start {s1:.1f} s, table {e1:.1f} s; {load_1}"},
        {"name": "sweep, 2 workers", "value": 60 * n / t2, "unit": "solves/min",
         "note": f"{t2:.1f} s; cluster start {s2:.1f} s, table {e2:.1f} s; {load_2}"},
        {"name": "ratio 2 workers / 1 worker", "value": t1 / t2, "unit": "x", "note": "goal >= 1.7"},
        {"name": "per-task overhead, 1 worker vs direct: throughput", "value": 100 * (t1 - t_direct) / t_direct,
         "unit": "%", "note": "direct solves/min over 1-worker solves/min, minus 1; goal <= 5 %"},
        {"name": "per-task overhead, 1 worker vs direct: median task", "value": 100 * (wall_1 - wall_d) / wall_d,
         "unit": "%", "note": f"median wall per task {wall_1:.3f} s in the worker, {wall_d:.3f} s direct "
                              f"({wall_1 - wall_d:+.3f} s); goal <= 5 %"},
        {"name": "Dask's share per task, 1 worker", "value": dask_share, "unit": "s",
         "note": "sweep wall time / tasks - mean task wall time (scheduling, transfer, storing rows)"},
        {"name": "CPU per task, 1 worker vs direct", "value": 100 * (cpu_1 - cpu_d) / cpu_d, "unit": "%",
         "note": f"median CPU per task {cpu_1:.3f} s in the worker, {cpu_d:.3f} s direct"},
        {"name": "objectives identical (direct, 1, 2 workers)", "value": str(same), "unit": "", "note": ""},
    ]


def bench_sweep_settings() -> list[dict]:
    """1 worker with quadopt's worker settings (runner.WORKER_CONFIG) vs Dask's defaults: solves/min,
    median wall and CPU seconds per task."""
    sweep = _sweep()
    figures = []
    for label, config in (("quadopt's worker settings", None), ("Dask's defaults", {})):
        saved = dict(os.environ)
        try:
            t, _, df, _ = _timed_run(sweep, 1, config)
        finally:  # each nanny writes its pre-spawn variables into this process's environment
            os.environ.clear()
            os.environ.update(saved)
        figures.append({"name": f"1 worker, {label}", "value": 60 * len(df) / t, "unit": "solves/min",
                        "note": f"median task {_median(df['wall_time_s']):.3f} s wall, "
                                f"{_median(df['cpu_time_s']):.3f} s CPU; {_load()}"})
    return figures


def bench_sweep_warm() -> list[dict]:
    """The same grid on 2 workers, warm starts off vs on: iterations, solve time (seconds), optima."""
    sweep = _sweep()
    tc, _, cold, _ = _timed_run(sweep, 2, warm_start=False)
    tw, _, warm, _ = _timed_run(sweep, 2, warm_start=True)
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


BENCHMARKS = {"sweep": bench_sweep, "sweep-settings": bench_sweep_settings, "sweep-warm": bench_sweep_warm}

if __name__ == "__main__":
    import sys
    for name in sys.argv[1:] or list(BENCHMARKS):
        for f in BENCHMARKS[name]():
            print(name, f)
