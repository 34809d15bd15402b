"""quadopt.sweep.runner's bookkeeping without a cluster: a stand-in client runs a cheap stand-in
task when it is submitted and Dask's as_completed hands the futures back (in an order the test
chooses), so which tasks are submitted, how many at a time, with which warm start, what is stored,
what a lost task becomes, what a rerun skips and what is printed are checked in milliseconds. The
same runner on a real in-process Dask client: the last test; on local and external clusters with
real solves: tests/test_sweep_dask.py, tests/test_sweep_cluster.py."""

import io
import json
import math
import os
import re
import sys
import types
from dataclasses import replace
from pathlib import Path

import dask
import dask.distributed
import numpy as np
import pytest
from distributed import KilledWorker

from quadopt.sweep import load_sweep, runner
from quadopt.sweep.store import ResultStore

GRID = ('problem = "hop"\nintervals = 10\noutputs = ["objective", "energy_J"]\n{extra}'
        '[grid]\nvehicle.mass_kg = [0.3, 0.4]\nvehicle.thrust_to_weight = [2.0, 2.5, 3.0]\n')


def _sweep(tmp_path, extra="", name="g"):
    p = tmp_path / f"{name}.toml"
    p.write_text(GRID.format(extra=extra))
    return load_sweep(p)


def fake_task(task):
    """A cheap stand-in for run_task: a row whose outputs are functions of the parameters."""
    m, tw = task["params"]["vehicle.mass_kg"], task["params"]["vehicle.thrust_to_weight"]
    row = {"key": task["key"], **task["params"], "status": "solved", "objective": m * tw, "energy_J": m + tw,
           "warm_from": task.get("warm_from", ""), "seen_w0": task.get("w0")}
    if task.get("keep_solution"):
        row["w"] = [m, tw]
    return row


class Future:
    def __init__(self, fn, task, client):
        self.task, self.client, self.cancelled = task, client, False
        try:
            self.value, self.error = fn(task), None
        except BaseException as e:  # kept for result(), as Dask keeps a task's exception
            self.value, self.error = None, e

    def result(self):
        self.client.outstanding -= 1
        if self.error is not None:
            raise self.error
        return self.value

    def cancel(self):
        self.cancelled = True


class Client:
    """Runs each submitted task at once; records the submissions and the most in flight at once."""

    def __init__(self, n_workers=2, link=""):
        self.n_workers, self.dashboard_link = n_workers, link
        self.submitted, self.futures = [], []
        self.outstanding = self.most_in_flight = 0

    def scheduler_info(self):
        return {"workers": {f"tcp://127.0.0.1:{4000 + i}": {} for i in range(self.n_workers)}}

    def submit(self, fn, task, **kwargs):
        self.submitted.append((fn, task, kwargs))
        self.outstanding += 1
        self.most_in_flight = max(self.most_in_flight, self.outstanding)
        f = Future(fn, task, self)
        self.futures.append(f)
        return f


class AsCompleted:
    """dask.distributed.as_completed's contract: every future once, as it finishes, more can be
    added while iterating; here the newest first (`lifo`) or the oldest first."""

    lifo = True

    def __init__(self, futures):
        self.queue = list(futures)

    def add(self, f):
        self.queue.append(f)

    def __iter__(self):
        while self.queue:
            yield self.queue.pop(-1 if self.lifo else 0)


@pytest.fixture
def stand(monkeypatch):
    """The stand-in task and Dask's as_completed; the plot recorded instead of drawn."""
    monkeypatch.setattr(runner, "run_task", fake_task)
    monkeypatch.setattr(dask.distributed, "as_completed", AsCompleted)
    plots = []
    import quadopt.sweep.plot
    monkeypatch.setattr(quadopt.sweep.plot, "plot_sweep", lambda *a, **k: plots.append((a, k)))
    return plots


def _stored(out):
    return {p.stem: json.loads(p.read_text()) for p in (out / "tasks").glob("*.json")}


def test_every_task_is_run_once_stored_and_tabled_in_task_order(tmp_path, stand):
    sweep = _sweep(tmp_path)
    out, client, err = tmp_path / "out", Client(), io.StringIO()
    df = runner.run(sweep, client, out=out, progress_stream=err)
    keys = [t["key"] for t in sweep.tasks()]
    assert sorted(t["key"] for _, t, _ in client.submitted) == sorted(keys) and len(client.submitted) == 6
    assert all(fn is fake_task for fn, _, _ in client.submitted)
    assert list(df["key"]) == keys  # task order, though the futures came back newest first
    for t, (_, row) in zip(sweep.tasks(), df.iterrows()):
        m, tw = t["params"]["vehicle.mass_kg"], t["params"]["vehicle.thrust_to_weight"]
        assert row["objective"] == m * tw and row["energy_J"] == m + tw and row["status"] == "solved"
    stored = _stored(out)
    assert set(stored) == set(keys)
    run_ids = {r["run_id"] for r in stored.values()}
    assert len(run_ids) == 1 and re.fullmatch(r"[0-9a-f]{12}", run_ids.pop())
    assert set(df["run_id"]) == {stored[keys[0]]["run_id"]}
    import pandas as pd
    assert pd.read_parquet(out / "results.parquet")["key"].tolist() == keys
    (args, kwargs), = stand
    assert args[0]["key"].tolist() == keys and args[1:] == (sweep.parameters, "objective", out / "objective.png")
    assert kwargs == {"grid": True, "title": "g: objective"}
    lines = err.getvalue().splitlines()
    assert lines[0] == "g: 6 tasks on 2 workers (0 already finished); no dashboard (install bokeh for one)"
    assert lines[-1] == f"g: 6 run now, 0 from earlier runs; table {out}"
    assert "g: 6/6 done (0 failed), 0 remaining, " in err.getvalue()


def test_each_task_has_a_dask_key_of_its_own_per_run_and_is_retried(tmp_path, stand):
    sweep = _sweep(tmp_path)
    first, second = Client(), Client()
    runner.run(sweep, first, out=tmp_path / "a", plot=False)
    runner.run(sweep, second, out=tmp_path / "b", plot=False)
    for c in (first, second):
        for _, task, kwargs in c.submitted:
            assert kwargs["retries"] == runner.RETRIES >= 1  # a worker that dies under a task is not the end
            run_id = _stored(tmp_path / ("a" if c is first else "b"))[task["key"]]["run_id"]
            assert kwargs["key"] == f"quadopt-sweep-{task['key']}-{run_id}"
    # a new run's futures never share a key with an old run's (Dask would hand back the old result)
    assert not {k["key"] for *_, k in first.submitted} & {k["key"] for *_, k in second.submitted}


def test_without_warm_starts_every_task_is_in_flight_at_once_and_none_keeps_its_solution(tmp_path, stand):
    client = Client(n_workers=2)
    df = runner.run(_sweep(tmp_path), client, out=tmp_path / "o", plot=False)
    assert client.most_in_flight == 6 and stand == []  # plot=False: no plot
    assert all("keep_solution" not in t and "w0" not in t for _, t, _ in client.submitted)
    assert set(df["warm_from"]) == {""} and "w" not in df.columns


def test_warm_starts_keep_one_task_per_worker_in_flight_each_from_its_nearest_solved_neighbour(tmp_path, stand):
    AsCompleted.lifo = False
    try:
        sweep = _sweep(tmp_path, "warm_start = true\n")
        client = Client(n_workers=2)
        out = tmp_path / "w"
        df = runner.run(sweep, client, out=out, plot=False)
    finally:
        AsCompleted.lifo = True
    assert client.most_in_flight == 2
    tasks = [t for _, t, _ in client.submitted]
    assert all(t["keep_solution"] is True for t in tasks)
    assert "w0" not in tasks[0] and "w0" not in tasks[1]  # the first two start cold: nothing solved yet
    params = sweep.parameters
    span = np.array([0.1, 1.0])  # the grid's range of each parameter
    point = {t["key"]: np.array([t["params"][p] for p in params]) for t in tasks}
    for i, t in enumerate(tasks[2:], 2):  # oldest first: task i is submitted when task i-2 has finished
        solved = [u["key"] for u in tasks[:i - 1]]
        def dist(k):
            return float(np.sum(((point[k] - point[t["key"]]) / span) ** 2))
        # the nearest (of equally near ones, any) of those finished, its solution as the guess
        assert t["warm_from"] in solved and dist(t["warm_from"]) <= min(map(dist, solved)) + 1e-9
        assert t["w0"] == list(point[t["warm_from"]])
    assert (df["warm_from"] != "").sum() == 4
    assert all(len(r["w"]) == 2 for r in _stored(out).values())  # kept in the per-task files
    assert "w" not in df.columns


def test_warm_start_scales_each_parameter_by_its_range(tmp_path):
    sweep = _sweep(tmp_path, "warm_start = true\n")
    # mass spans 0.1 kg, thrust-to-weight 1: unscaled, (0.4, 2.9) would be nearer to (0.3, 2.9)
    rows = {"a": {"key": "a", "status": "solved", "vehicle.mass_kg": 0.3, "vehicle.thrust_to_weight": 2.0, "w": [1.0]},
            "b": {"key": "b", "status": "solved", "vehicle.mass_kg": 0.4, "vehicle.thrust_to_weight": 2.9, "w": [2.0]}}
    warm = runner._WarmStart(sweep, rows)
    task = {"key": "t", "params": {"vehicle.mass_kg": 0.3, "vehicle.thrust_to_weight": 2.9}}
    got = warm.prepare(task)
    assert got["warm_from"] == "a" and got["w0"] == [1.0] and got["keep_solution"] is True
    assert task == {"key": "t", "params": {"vehicle.mass_kg": 0.3, "vehicle.thrust_to_weight": 2.9}}  # not changed
    near_b = warm.prepare({"key": "u", "params": {"vehicle.mass_kg": 0.38, "vehicle.thrust_to_weight": 2.7}})
    assert near_b["warm_from"] == "b" and near_b["w0"] == [2.0]


def test_warm_start_takes_only_solved_rows_with_a_solution(tmp_path):
    sweep = _sweep(tmp_path, "warm_start = true\n")
    p = {"vehicle.mass_kg": 0.3, "vehicle.thrust_to_weight": 2.0}
    rows = {"f": {"key": "f", "status": "failed", **p, "w": [1.0]},
            "n": {"key": "n", "status": "solved", **p},
            "e": {"key": "e", "status": "solved", **p, "w": []},
            "t": {"key": "t", "status": "tracked", **p, "w": [3.0]}}
    warm = runner._WarmStart(sweep, rows)
    cold = warm.prepare({"key": "x", "params": p})
    assert "w0" not in cold and "warm_from" not in cold and cold["keep_solution"] is True
    warm.add({"key": "s", "status": "solved", "vehicle.mass_kg": 0.4, "vehicle.thrust_to_weight": 3.0, "w": [5.0]})
    assert warm.prepare({"key": "x", "params": p})["warm_from"] == "s"


def test_a_parameter_with_a_single_value_does_not_divide_by_zero(tmp_path):
    p = tmp_path / "one.toml"
    p.write_text('problem = "hop"\nintervals = 10\noutputs = ["objective"]\nwarm_start = true\n'
                 '[grid]\nvehicle.mass_kg = [0.3]\nvehicle.thrust_to_weight = [2.0, 4.0]\n')
    sweep = load_sweep(p)
    rows = {"a": {"key": "a", "status": "solved", "vehicle.mass_kg": 0.3, "vehicle.thrust_to_weight": 2.0, "w": [1.0]},
            "b": {"key": "b", "status": "solved", "vehicle.mass_kg": 0.3, "vehicle.thrust_to_weight": 4.0, "w": [2.0]}}
    warm = runner._WarmStart(sweep, rows)
    assert np.all(np.isfinite(warm.scale)) and list(warm.scale) == [1.0, 2.0]
    got = warm.prepare({"key": "x", "params": {"vehicle.mass_kg": 0.3, "vehicle.thrust_to_weight": 3.2}})
    assert got["warm_from"] == "b"


def test_a_rerun_submits_only_unfinished_tasks_and_a_lost_one_again(tmp_path, stand):
    sweep = _sweep(tmp_path)
    out = tmp_path / "out"
    tasks = sweep.tasks()
    store = ResultStore(out)
    earlier = {}
    for t, status in zip(tasks, ["solved", "failed", "error", "lost"]):
        earlier[t["key"]] = {**fake_task(t), "status": status, "objective": -1.0, "run_id": "old"}
        store.write(earlier[t["key"]])
    client, err = Client(), io.StringIO()
    df = runner.run(sweep, client, out=out, progress_stream=err)
    again = [t["key"] for t in tasks[3:]]  # the lost one and the two never run
    assert sorted(t["key"] for _, t, _ in client.submitted) == sorted(again)
    assert list(df["key"]) == [t["key"] for t in tasks]
    assert list(df["objective"][:3]) == [-1.0, -1.0, -1.0] and set(df["run_id"][:3]) == {"old"}
    assert set(df["status"]) == {"solved", "failed", "error"} and "old" not in set(df["run_id"][3:])
    lines = err.getvalue().splitlines()
    assert lines[0] == "g: 3 tasks on 2 workers (3 already finished); no dashboard (install bokeh for one)"
    assert "g: 6/6 done (0 failed, 3 already finished), 0 remaining, " in err.getvalue()
    assert lines[-1] == f"g: 3 run now, 3 from earlier runs; table {out}"


def test_a_finished_sweep_needs_no_cluster_and_still_writes_the_table(tmp_path, stand):
    sweep = _sweep(tmp_path)
    out = tmp_path / "out"
    store = ResultStore(out)
    for t in sweep.tasks():
        store.write(fake_task(t))

    class NoClient:
        def __getattr__(self, name):
            raise AssertionError(f"the client was used ({name})")
    err = io.StringIO()
    df = runner.run(sweep, NoClient(), out=out, progress_stream=err)
    assert len(df) == 6 and (out / "results.parquet").is_file() and len(stand) == 1
    assert err.getvalue() == f"g: 0 run now, 6 from earlier runs; table {out}\n"


def test_a_lost_task_is_a_row_a_rerun_tries_again(tmp_path, stand, monkeypatch):
    sweep = _sweep(tmp_path)
    tasks = sweep.tasks()
    killed, raised = tasks[1]["key"], tasks[4]["key"]

    class Killed(KilledWorker):  # Dask's message with a second line, which the row leaves out
        def __str__(self):
            return "all workers died\nsee the logs"

    def flaky(task):
        if task["key"] == killed:
            raise Killed("quadopt-sweep-x", types.SimpleNamespace(address="tcp://127.0.0.1:4001"), 2)
        if task["key"] == raised:
            raise MemoryError("no memory\nat all")
        return fake_task(task)
    monkeypatch.setattr(runner, "run_task", flaky)
    out, err = tmp_path / "out", io.StringIO()
    df = runner.run(sweep, Client(), out=out, progress_stream=err)
    rows = _stored(out)
    k = rows[killed]
    assert k["status"] == "lost" and k["error"] == "worker died (Dask gave up after retries): all workers died"
    assert k["vehicle.mass_kg"] == tasks[1]["params"]["vehicle.mass_kg"]
    assert k["objective"] is None and k["energy_J"] is None  # NaN outputs, stored as null
    r = rows[raised]
    assert r["status"] == "lost" and r["error"] == "MemoryError: no memory"
    assert r["vehicle.thrust_to_weight"] == tasks[4]["params"]["vehicle.thrust_to_weight"]
    assert r["run_id"] == k["run_id"] == rows[tasks[0]["key"]]["run_id"]
    assert math.isnan(df[df["key"] == killed]["objective"].iloc[0])
    assert "(2 failed)" in err.getvalue()
    monkeypatch.setattr(runner, "run_task", fake_task)
    client = Client()
    df2 = runner.run(sweep, client, out=out)
    assert sorted(t["key"] for _, t, _ in client.submitted) == sorted([killed, raised])
    assert set(df2["status"]) == {"solved"}


def test_an_interrupt_cancels_the_futures_in_flight_and_propagates(tmp_path, stand, monkeypatch):
    sweep = _sweep(tmp_path)
    stop = sweep.tasks()[3]["key"]

    def interrupted(task):
        if task["key"] == stop:
            raise KeyboardInterrupt
        return fake_task(task)
    monkeypatch.setattr(runner, "run_task", interrupted)
    client = Client()
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        runner.run(sweep, client, out=out)
    # newest first: tasks 5 and 4 finished and were stored, then 3 raised; 0-2 are still in flight
    by_key = {f.task["key"]: f for f in client.futures}
    keys = [t["key"] for t in sweep.tasks()]
    assert set(_stored(out)) == set(keys[4:])
    assert all(by_key[k].cancelled for k in keys[:3]) and not any(by_key[k].cancelled for k in keys[4:])
    assert not (out / "results.parquet").exists()


def test_a_tracking_study_gets_one_plan_for_every_task(tmp_path, stand, monkeypatch):
    from quadopt.sweep import tracking
    sweep = replace(_sweep(tmp_path), tracking={"rate_hz": 100.0})
    calls = []
    monkeypatch.setattr(tracking, "plan_for", lambda s, out: calls.append((s, out)) or {"t": [0.0, 1.0]})
    client = Client()
    runner.run(sweep, client, out=tmp_path / "out", plot=False)
    assert calls == [(sweep, tmp_path / "out")]
    assert len(client.submitted) == 6 and all(t["plan"] == {"t": [0.0, 1.0]} for _, t, _ in client.submitted)
    again = Client()  # nothing left to run: no plan is needed
    runner.run(sweep, again, out=tmp_path / "out", plot=False)
    assert len(calls) == 1 and not again.submitted
    plain = Client()
    runner.run(_sweep(tmp_path), plain, out=tmp_path / "plain", plot=False)
    assert len(calls) == 1 and all("plan" not in t for _, t, _ in plain.submitted)


def test_the_default_folder_a_sweep_file_and_a_random_sweep(tmp_path, stand, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = tmp_path / "rnd.toml"
    p.write_text('problem = "hop"\nintervals = 10\noutputs = ["energy_J", "objective"]\n'
                 '[random]\nseed = 1\nsamples = 3\nvehicle.mass_kg = { uniform = [0.3, 0.4] }\n'
                 'vehicle.thrust_to_weight = { uniform = [2.0, 3.0] }\n')
    df = runner.run(str(p), Client(n_workers=0))  # a path, no out, a cluster reporting no workers
    assert len(df) == 3 and (tmp_path / "results" / "sweep" / "rnd" / "results.parquet").is_file()
    (args, kwargs), = stand
    assert args[2] == "energy_J" and args[3] == Path("results", "sweep", "rnd", "energy_J.png")
    assert kwargs == {"grid": False, "title": "rnd: energy_J"}


def test_no_workers_reported_counts_as_one(tmp_path, stand):
    err = io.StringIO()
    for n, info in ((0, {"workers": {}}), (0, {})):
        client = Client(n_workers=n)
        client.scheduler_info = lambda info=info: info
        runner.run(_sweep(tmp_path, "warm_start = true\n"), client, out=tmp_path / f"o{len(info)}", progress_stream=err,
                   plot=False)
        assert client.most_in_flight == 1  # warm starts: one at a time
    assert err.getvalue().count("g: 6 tasks on 1 workers (0 already finished)") == 2


def test_the_dashboard_link_is_printed_when_there_is_one(tmp_path, stand, monkeypatch):
    monkeypatch.setitem(sys.modules, "bokeh", types.ModuleType("bokeh"))
    err = io.StringIO()
    runner.run(_sweep(tmp_path), Client(link="http://127.0.0.1:8787/status"), out=tmp_path / "o", progress_stream=err,
               plot=False)
    assert err.getvalue().splitlines()[0] == "g: 6 tasks on 2 workers (0 already finished); dashboard http://127.0.0.1:8787/status"


def test_dashboard_is_the_link_or_none(monkeypatch):
    real_import = __import__

    def no_bokeh(name, *args, **kwargs):
        if name == "bokeh":
            raise ImportError("No module named 'bokeh'")
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr("builtins.__import__", no_bokeh)
    assert runner.dashboard(Client(link="http://x")) is None  # without bokeh Dask serves no dashboard
    monkeypatch.undo()
    monkeypatch.setitem(sys.modules, "bokeh", types.ModuleType("bokeh"))
    assert runner.dashboard(Client(link="http://127.0.0.1:1/status")) == "http://127.0.0.1:1/status"
    assert runner.dashboard(Client(link="")) is None
    assert runner.dashboard(Client(link=None)) is None


class Recorder:
    """A context manager class standing in for Client / LocalCluster: records its arguments."""

    made = []

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs
        self.closed = False
        self.config = {k: dask.config.get(k, "unset") for k in runner.WORKER_CONFIG}
        self.made.append(self)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.closed = True


def test_connect_uses_the_given_client_a_scheduler_or_a_new_local_cluster(monkeypatch):
    Recorder.made = []
    monkeypatch.setattr(dask.distributed, "Client", Recorder)
    given = object()
    with runner.connect(given, "tcp://ignored:8786") as c:
        assert c is given
    assert Recorder.made == []
    with runner.connect(None, "tls://10.0.0.5:8786") as c:
        assert c.args == ("tls://10.0.0.5:8786",) and c.kwargs == {} and not c.closed
    assert c.closed and len(Recorder.made) == 1
    clusters = []

    class Cluster(Recorder):
        made = clusters
    monkeypatch.setattr(runner, "local_cluster", lambda workers: Cluster(workers))
    with runner.connect(None, None, 3) as c:
        (cluster,) = clusters
        assert cluster.args == (3,) and c.args == (cluster,) and not c.closed and not cluster.closed
    assert c.closed and cluster.closed


def test_local_cluster_is_on_loopback_with_single_threaded_workers_and_the_worker_config(monkeypatch):
    made = []

    class Cluster(Recorder):
        pass
    Cluster.made = made
    monkeypatch.setattr(dask.distributed, "LocalCluster", Cluster)
    cluster = runner.local_cluster(3)
    assert made == [cluster] and cluster.args == ()
    assert cluster.kwargs == {"n_workers": 3, "threads_per_worker": 1, "processes": True, "host": "127.0.0.1",
                              "dashboard_address": "127.0.0.1:0", "worker_dashboard_address": "127.0.0.1:0"}
    assert cluster.config == runner.WORKER_CONFIG  # set while the cluster (its nannies) is made
    assert dask.config.get("distributed.admin.tick.interval") != "1s"  # and not left set afterwards
    monkeypatch.setattr(os, "cpu_count", lambda: 5)
    assert runner.local_cluster().kwargs["n_workers"] == 5  # one per core by default
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert runner.local_cluster().kwargs["n_workers"] == 1
    mine = {"distributed.admin.tick.interval": "7s"}
    own = runner.local_cluster(1, config=mine)
    assert own.config["distributed.admin.tick.interval"] == "7s"
    # the other settings are Dask's own, not WORKER_CONFIG's
    assert own.config["distributed.worker.profile.enabled"] == dask.config.get("distributed.worker.profile.enabled")


def test_the_worker_config_values_are_dask_settings():
    # every key names an existing Dask setting (a misspelt one would be silently ignored)
    for key in runner.WORKER_CONFIG:
        if not key.startswith("distributed.nanny.pre-spawn-environ."):
            assert dask.config.get(key, "missing") != "missing", key
    assert runner.WORKER_CONFIG["distributed.worker.profile.enabled"] is False


def test_the_runner_on_a_real_in_process_dask_client(tmp_path, monkeypatch):
    # the real as_completed, futures and KilledWorker-free path, with the stand-in task on threads
    from dask.distributed import Client as DaskClient
    monkeypatch.setattr(runner, "run_task", fake_task)
    sweep = _sweep(tmp_path, "warm_start = true\n")
    with DaskClient(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as c:
        df = runner.run(sweep, c, out=tmp_path / "out", plot=False)
    assert list(df["key"]) == [t["key"] for t in sweep.tasks()] and set(df["status"]) == {"solved"}
    assert (df["warm_from"] != "").sum() == 5  # one worker: only the first starts cold


def test_without_a_client_the_run_connects_to_the_scheduler_or_starts_a_local_cluster(tmp_path, stand, monkeypatch):
    made, clusters = [], []

    class DaskClient(Client):  # dask.distributed.Client(address or cluster), a context manager
        def __init__(self, target):
            super().__init__()
            self.target, self.closed = target, False
            made.append(self)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.closed = True
    monkeypatch.setattr(dask.distributed, "Client", DaskClient)
    monkeypatch.setattr(runner, "local_cluster", lambda workers: clusters.append(workers) or Recorder(workers))
    sweep = _sweep(tmp_path)
    runner.run(sweep, scheduler="tcp://10.0.0.5:8786", workers=7, out=tmp_path / "a", plot=False)
    assert [c.target for c in made] == ["tcp://10.0.0.5:8786"] and clusters == []  # the user's cluster as it is
    assert len(made[0].submitted) == 6 and made[0].closed
    runner.run(sweep, workers=3, out=tmp_path / "b", plot=False)
    assert clusters == [3] and isinstance(made[1].target, Recorder) and made[1].target.args == (3,)
    assert len(made[1].submitted) == 6 and made[1].closed and made[1].target.closed
    runner.run(sweep, out=tmp_path / "c", plot=False)
    assert clusters == [3, None]  # the default: one worker per core (quadopt.sweep.runner.local_cluster)
