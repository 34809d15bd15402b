"""Run a sweep on Dask: `run(sweep, client=None, out=None, workers=None) -> pandas.DataFrame`.

Without a client a `dask.distributed.LocalCluster` is started with one single-threaded worker
process per core, scheduler, workers and dashboard all on 127.0.0.1 (Dask's dashboard otherwise
binds every interface). `scheduler="tcp://..."` or `"tls://..."` connects to an existing cluster
with the user's Dask configuration (security settings included).

Tasks whose row is already in `OUT/tasks/` are not submitted again. Each row is written as soon as
its task finishes. A task whose worker dies is retried on another worker (`retries`); when Dask gives
up on it (KilledWorker) it becomes a row with status "lost", which a rerun tries again.

Warm starts (`warm_start = true`): tasks are submitted a few at a time, each with the solution of
its nearest solved neighbour (parameters scaled by their range) as the initial guess.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from pathlib import Path

import numpy as np

from .progress import Progress
from .spec import Sweep, load_sweep
from .store import ResultStore
from .task import run_task

RETRIES = 2  # on top of the first try: a worker killed twice under a task still leaves one


# Dask defaults changed on the local cluster (an external cluster keeps its own configuration).
# Measured on the hop grid (`quadopt bench sweep-settings`):
# - MALLOC_TRIM_THRESHOLD_=65536 (Dask's pre-spawn default, so workers hand freed memory back to the
#   OS): glibc then unmaps what IPOPT frees every iteration and faults it in again, about 5x the
#   minor page faults of the same solve in a plain process (7,900 against 1,300-1,800 per task) and
#   2-10 % more CPU in the task. Unset, the worker's malloc behaves as in the direct solve (glibc's
#   adaptive threshold).
# - the statistical profiler (the dashboard's Profile page) wakes every 10 ms to walk every thread's
#   stack under the GIL: CPU taken from the solves, which use both cores with 2 workers.
# - the event-loop health check every 20 ms (`admin.tick`: it only logs a loop blocked for over 3 s)
#   in the scheduler, each nanny and each worker, and the system monitor every 500 ms (the
#   dashboard's CPU, memory and network plots): an idle 1-worker cluster burned 73-76 ms of CPU
#   per second in its processes (7 % of a core, which a sweep loses once both cores are busy),
#   24-26 ms with the tick at 1 s and the monitor at 5 s (psutil process CPU over 10 s).
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                 "distributed.worker.profile.enabled": False,
                 "distributed.admin.tick.interval": "1s",
                 "distributed.admin.system-monitor.interval": "5s"}


def local_cluster(workers: int | None = None, config: dict | None = None):
    """A LocalCluster bound to the loopback interface: `workers` processes (default: one per core),
    one thread each (IPOPT and the compiled functions are single-threaded), with `config` (Dask
    settings; default WORKER_CONFIG)."""
    import dask
    from dask.distributed import LocalCluster
    n = workers or os.cpu_count() or 1
    # read when each nanny is made, and kept when it restarts its worker
    with dask.config.set(WORKER_CONFIG if config is None else config):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address="127.0.0.1:0", worker_dashboard_address="127.0.0.1:0")


def dashboard(client) -> str | None:
    """The dashboard's address, or None (bokeh not installed, or the scheduler has none)."""
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return None
    link = client.dashboard_link
    return link or None


@contextlib.contextmanager
def connect(client=None, scheduler: str | None = None, workers: int | None = None):
    """The client to use: the given one, one to `scheduler`, or one on a new local cluster."""
    from dask.distributed import Client
    if client is not None:
        yield client
        return
    if scheduler is not None:
        with Client(scheduler) as c:
            yield c
        return
    with local_cluster(workers) as cluster, Client(cluster) as c:
        yield c


def run(sweep: Sweep | str | os.PathLike, client=None, *, out: str | os.PathLike | None = None,
        scheduler: str | None = None, workers: int | None = None, progress_stream=None, plot: bool = True):
    """Run every unfinished task of `sweep` and return the whole table (pandas DataFrame, task order).

    Rows are stored in `out` (default `results/sweep/<name>`), the table in `out/results.parquet`
    (or .csv) and the plot of the main output in `out/<output>.png`."""
    from dask.distributed import as_completed
    from distributed import KilledWorker

    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    store = ResultStore(out or Path("results") / "sweep" / sweep.name)
    tasks = sweep.tasks()
    rows = store.finished(t["key"] for t in tasks)
    pending = [t for t in tasks if t["key"] not in rows]
    if pending and sweep.tracking is not None:  # one plan for every task, solved (or read back) here
        from .tracking import plan_for
        plan = plan_for(sweep, store.out)
        pending = [{**t, "plan": plan} for t in pending]
    prog = Progress(len(tasks), skipped=len(rows), stream=progress_stream, name=sweep.name)
    run_id = uuid.uuid4().hex[:12]
    if pending:
        with connect(client, scheduler, workers) as c:
            link = dashboard(c)
            n_workers = max(len(c.scheduler_info().get("workers", {})), 1)
            prog.say(f"{len(pending)} tasks on {n_workers} workers ({len(rows)} already finished)"
                     + (f"; dashboard {link}" if link else "; no dashboard (install bokeh for one)"))
            warm = _WarmStart(sweep, rows) if sweep.warm_start else None
            in_flight = n_workers if warm else len(pending)  # warm: submit as neighbours finish
            queue = list(pending)
            futures = {}

            def submit():
                task = queue.pop(0)
                if warm:
                    task = warm.prepare(task)
                f = c.submit(run_task, task, key=f"quadopt-sweep-{task['key']}-{run_id}", pure=False, retries=RETRIES)
                futures[f] = task
                return f

            done = as_completed([submit() for _ in range(min(in_flight, len(queue)))])
            try:
                for f in done:
                    task = futures.pop(f)
                    try:
                        row = f.result()
                    except KilledWorker as e:
                        row = _lost(task, f"worker died (Dask gave up after retries): {e}")
                    except Exception as e:  # the task itself raised outside run_task's guard
                        row = _lost(task, f"{type(e).__name__}: {e}")
                    row["run_id"] = run_id
                    store.write(row)
                    rows[row["key"]] = row
                    if warm:
                        warm.add(row)
                    prog.update(row)
                    if queue:
                        done.add(submit())
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    table = store.table([rows[t["key"]] for t in tasks if t["key"] in rows])
    store.write_table(table)
    if plot and len(table):
        from .plot import plot_sweep
        plot_sweep(table, sweep.parameters, sweep.main_output, store.out / f"{sweep.main_output}.png",
                   grid=sweep.kind == "grid", title=f"{sweep.name}: {sweep.main_output}")
    if prog.stream is not None:
        prog.say(f"{prog.done} run now, {prog.skipped} from earlier runs; table {store.out}")
    return table


def _lost(task: dict, message: str) -> dict:
    row = {"key": task["key"], **task["params"], "status": "lost", "error": message.splitlines()[0]}
    row.update({name: float("nan") for name in task["outputs"]})
    return row


class _WarmStart:
    """Nearest solved neighbour in parameter space (each parameter scaled by its range)."""

    def __init__(self, sweep: Sweep, rows: dict):
        params = sweep.parameters
        values = np.array([[s[p] for p in params] for s in sweep.samples], float)
        span = values.max(axis=0) - values.min(axis=0)
        self.params, self.scale = params, np.where(span > 0, span, 1.0)
        self.solved = {}
        for row in rows.values():
            self.add(row)

    def add(self, row: dict) -> None:
        if row.get("status") == "solved" and row.get("w"):
            self.solved[row["key"]] = (np.array([row[p] for p in self.params], float), row["w"])

    def prepare(self, task: dict) -> dict:
        task = {**task, "keep_solution": True}
        if self.solved:
            x = np.array([task["params"][p] for p in self.params], float)
            key = min(self.solved, key=lambda k: float(np.sum(((self.solved[k][0] - x) / self.scale) ** 2)))
            task["w0"], task["warm_from"] = self.solved[key][1], key
        return task
