"""Sweep benchmarks: `BENCHMARKS[name]() -> list of {name, value, unit, note}`.

- `sweep`: the 20-point grid of problems/sweeps/hop-mass-tw.toml (hop, N = 50, mass x
  thrust-to-weight) run three ways, in `ROUNDS` rounds whose order rotates (drift and other
  processes' load fall on each way alike): directly, one task after the other in this process
  (`quadopt.sweep.task.run_task`, the function a worker runs, and each row stored as the sweep
  stores it: the same work without Dask), then on a loopback LocalCluster with 1 and with 2 worker
  processes (`quadopt.sweep.run`). Throughput in solves per minute, from the first task to the last
  row stored; the medians over the rounds. Reported apart: the cluster's start (with each worker's
  first import of casadi, quadopt.ocp and the IPOPT plugin, and its one-time build of the compiled
  step: one untimed task; this process pays the same before its direct solves) and the table
  gathered once at the end. Then the 2/1 ratio, and the per-task overhead of 1 worker against the
  direct solves: the median over rounds of each round's throughput ratio; the CPU of every process
  per task (scheduler, nannies, client and workers against this process alone: what the sweep costs
  once the cores are busy, and little changed by other processes' load); the median task wall and
  CPU time (the task thread's) over every round's tasks; and Dask's share per task (the sweep's wall
  time per task minus the tasks' own, less the direct run's same difference). Wall-time figures
  need a quiet machine: each login session gets an equal share of the CPU (Linux autogroups,
  whatever the nice values inside), which a cluster's several processes split among themselves.
  The figures note the load average (1 min) at the end.
- `sweep-settings`: the same grid on 1 worker with quadopt's settings for local workers
  (`quadopt.sweep.runner.WORKER_CONFIG`) and with Dask's defaults, in this run: solves/min, the
  task's wall and CPU time, and the CPU of every process (this one included) per task.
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
ROUNDS = 3  # rounds of direct / 1 worker / 2 workers, in rotated order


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


def _last_row(out) -> float:
    """The time (time.time(), s) the last row of a sweep folder was stored."""
    return max(p.stat().st_mtime for p in Path(out, "tasks").glob("*.json"))


def _cpu(processes) -> float:
    """CPU seconds (user + system, every thread) used so far by these psutil processes."""
    return sum(sum(p.cpu_times()[:2]) for p in processes)


def _first_task(sweep):
    """Each process's one-time build for the sweep's tasks (the compiled step with runtime vehicle
    values is built once per process), done before timing: run its first task."""
    from .sweep.task import run_task
    run_task(sweep.tasks()[0])


def _timed_run(sweep, n_workers, config=None, warm=True, **overrides):
    """(seconds to the last row stored, cluster start s, table, seconds writing the table, CPU
    seconds of every process of the cluster and this one during the sweep) of one sweep. `warm`:
    each worker does its one-time build (`_first_task`) during the start."""
    import psutil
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
        if warm:
            c.gather([c.submit(_first_task, sweep, workers=[w], pure=False) for w in c.scheduler_info()["workers"]])
        procs = [psutil.Process(), *(psutil.Process(pid) for pid in c.run(os.getpid).values())]
        start = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as out:
            cpu0, t1 = _cpu(procs), time.time()
            df = run(sweep, c, out=out, plot=False)
            cpu, end = _cpu(procs) - cpu0, time.time()
            # to the last row stored: the table written once at the end (the first run imports pandas
            # and pyarrow for it) is no task's; it is reported apart
            last = _last_row(out)
            return last - t1, start, df, end - last, cpu


def _direct_run(sweep):
    """(seconds, rows, CPU seconds of this process) of the sweep's tasks run one after the other in
    this process, each row stored as the sweep stores it (`ResultStore.write`): a sweep's work
    without Dask."""
    from .sweep.store import ResultStore
    from .sweep.task import run_task
    with tempfile.TemporaryDirectory() as out:
        store = ResultStore(out)
        c0, t0 = time.process_time(), time.time()
        rows = []
        for task in sweep.tasks():
            rows.append(run_task(task))
            store.write(rows[-1])
        return _last_row(out) - t0, rows, time.process_time() - c0


def _median(values) -> float:
    return float(statistics.median(values))


def bench_sweep() -> list[dict]:
    """20-point hop grid in `ROUNDS` rotated rounds: solves/min direct and with 1 and 2 workers, the
    2/1 ratio, the per-task overhead of 1 worker vs direct solves (% of throughput, median seconds
    and CPU seconds per task, Dask's share)."""
    sweep = _sweep()
    n = len(sweep.tasks())
    _warm_up()
    _first_task(sweep)
    ways = ("direct", "1 worker", "2 workers")
    secs = {w: [] for w in ways}
    cpus = {w: [] for w in ways}
    rows = {w: [] for w in ways}
    starts = {w: [] for w in ways}
    objectives = set()
    for r in range(ROUNDS):
        for way in ways[r % 3:] + ways[:r % 3]:
            if way == "direct":
                t, got, cpu = _direct_run(sweep)
            else:
                t, s, df, _, cpu = _timed_run(sweep, 1 if way == "1 worker" else 2)
                got = df.to_dict("records")
                starts[way].append(s)
            secs[way].append(t)
            cpus[way].append(cpu)
            rows[way] += got
            objectives.add(tuple(row["objective"] for row in got))
    load = _load()
    t_d, t_1, t_2 = (_median(secs[w]) for w in ways)
    over = _median(100 * (a - b) / b for a, b in zip(secs["1 worker"], secs["direct"]))
    cpu_over = {w: _median(100 * (a - b) / b for a, b in zip(cpus[w], cpus["direct"])) for w in ways[1:]}
    wall = {w: _median(row["wall_time_s"] for row in rows[w]) for w in ways}
    cpu = {w: _median(row["cpu_time_s"] for row in rows[w]) for w in ways}
    mean_wall = {w: statistics.fmean(row["wall_time_s"] for row in rows[w]) for w in ways}
    dask_share = (t_1 / n - mean_wall["1 worker"]) - (t_d / n - mean_wall["direct"])
    spread = {w: f"{min(secs[w]):.1f}-{max(secs[w]):.1f} s" for w in ways}
    return [
        {"name": "direct solves (this process)", "value": 60 * n / t_d, "unit": "solves/min",
         "note": f"{n} tasks, median of {ROUNDS} rounds {t_d:.1f} s ({spread['direct']}); {load}"},
        {"name": "sweep, 1 worker", "value": 60 * n / t_1, "unit": "solves/min",
         "note": f"{t_1:.1f} s ({spread['1 worker']}); cluster start {_median(starts['1 worker']):.1f} s"},
        {"name": "sweep, 2 workers", "value": 60 * n / t_2, "unit": "solves/min",
         "note": f"{t_2:.1f} s ({spread['2 workers']}); cluster start {_median(starts['2 workers']):.1f} s"},
        {"name": "ratio 2 workers / 1 worker", "value": t_1 / t_2, "unit": "x", "note": "goal >= 1.7"},
        {"name": "per-task overhead, 1 worker vs direct: throughput", "value": over, "unit": "%",
         "note": "median over rounds of (direct solves/min) / (1-worker solves/min) - 1; goal <= 5 %"},
        {"name": "per-task overhead, 1 worker vs direct: median task", "value": 100 * (wall["1 worker"] - wall["direct"]) / wall["direct"],
         "unit": "%", "note": f"median wall per task {wall['1 worker']:.3f} s in the worker, {wall['direct']:.3f} s direct; goal <= 5 %"},
        {"name": "CPU per task, 1 worker vs direct", "value": 100 * (cpu["1 worker"] - cpu["direct"]) / cpu["direct"], "unit": "%",
         "note": f"median CPU per task {cpu['1 worker']:.3f} s in the worker, {cpu['direct']:.3f} s direct"},
        {"name": "per-task overhead, 1 worker vs direct: all CPU", "value": cpu_over["1 worker"], "unit": "%",
         "note": f"CPU of every process per task (scheduler, nanny, client and worker against this process "
                 f"alone): {_median(cpus['1 worker']) / n:.3f} s against {_median(cpus['direct']) / n:.3f} s; "
                 f"2 workers {cpu_over['2 workers']:+.1f} %; goal <= 5 %"},
        {"name": "Dask's share per task, 1 worker", "value": dask_share, "unit": "s",
         "note": "(sweep wall time / tasks - mean task wall time), less the same for the direct run: "
                 "scheduling, transfer"},
        {"name": "objectives identical (every way and round)", "value": str(len(objectives) == 1), "unit": "", "note": ""},
    ]


def bench_sweep_settings() -> list[dict]:
    """1 worker with quadopt's worker settings (runner.WORKER_CONFIG) vs Dask's defaults: solves/min,
    median wall and CPU seconds per task."""
    sweep = _sweep()
    figures = []
    for label, config in (("quadopt's worker settings", None), ("Dask's defaults", {})):
        saved = dict(os.environ)
        try:
            t, _, df, _, cpu = _timed_run(sweep, 1, config)
        finally:  # each nanny writes its pre-spawn variables into this process's environment
            os.environ.clear()
            os.environ.update(saved)
        figures.append({"name": f"1 worker, {label}", "value": 60 * len(df) / t, "unit": "solves/min",
                        "note": f"median task {_median(df['wall_time_s']):.3f} s wall, "
                                f"{_median(df['cpu_time_s']):.3f} s CPU; every process's CPU per task "
                                f"{cpu / len(df):.3f} s; {_load()}"})
    return figures


def bench_sweep_warm() -> list[dict]:
    """The same grid on 2 workers, warm starts off vs on: iterations, solve time (seconds), optima."""
    sweep = _sweep()
    tc, _, cold, _, _ = _timed_run(sweep, 2, warm_start=False)
    tw, _, warm, _, _ = _timed_run(sweep, 2, warm_start=True)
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
