"""Sweeps on a real dask.distributed LocalCluster: agreement with direct solves, loopback only,
skipping finished tasks, warm starts, and resuming after an interrupt."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("dask.distributed")

from quadopt.ocp import build_problem  # noqa: E402
from quadopt.sweep import load_sweep, overlay, run  # noqa: E402
from quadopt.sweep.runner import local_cluster  # noqa: E402

GRID = ('problem = "hop"\nintervals = 50\noutputs = ["objective", "final_time_s", "energy_J"]\n{extra}'
        '[grid]\nvehicle.mass_kg = [{masses}]\nvehicle.thrust_to_weight = [2.0, 2.5, 3.0]\n')


def _sweep_file(tmp_path, extra="", name="grid.toml", masses="0.30, 0.40"):
    p = tmp_path / name
    p.write_text(GRID.format(extra=extra, masses=masses))
    return p


@pytest.fixture(scope="module")
def client(codegen_cache_dir):
    from dask.distributed import Client
    with local_cluster(2) as cluster, Client(cluster) as c:
        yield c


def _rows(out):
    return {p.stem: json.loads(p.read_text()) for p in (Path(out) / "tasks").glob("*.json")}


def test_grid_on_two_workers_equals_six_direct_solves(tmp_path, client):
    sweep = load_sweep(_sweep_file(tmp_path))
    out = tmp_path / "out"
    df = run(sweep, client, out=out)
    assert len(df) == 6 and set(df["status"]) == {"solved"}
    for task in sweep.tasks():  # the same six solves, one by one, in this process
        spec, _ = overlay.materialise(sweep.vehicle_data, sweep.vehicle_path, sweep.problem_data,
                                      sweep.problem_path, task["params"], folder=tmp_path / "direct")
        sol = build_problem(spec, intervals=50, solver=sweep.solver, compiled=sweep.compiled).solve()
        row = df[df["key"] == task["key"]].iloc[0]
        assert row["objective"] == sol.objective and row["final_time_s"] == sol.final_time_s
        assert row["energy_J"] == sol.energy_J
    # the vehicle values are runtime inputs of the compiled step: each worker built it once at most
    def builds():
        from quadopt.ocp import interval
        return interval.BUILDS["runtime"]
    assert sweep.compiled == "vehicle-parameters"
    per_worker = client.run(builds)
    assert all(n <= 1 for n in per_worker.values()) and sum(per_worker.values()) >= 1, per_worker
    assert (out / "results.parquet").is_file() and (out / "objective.png").is_file()
    import pandas as pd
    assert pd.read_parquet(out / "results.parquet")["objective"].tolist() == df["objective"].tolist()
    # a rerun solves nothing: every row file keeps its content
    before = {k: (out / "tasks" / f"{k}.json").read_bytes() for k in _rows(out)}
    df2 = run(sweep, client, out=out)
    assert {k: (out / "tasks" / f"{k}.json").read_bytes() for k in _rows(out)} == before
    assert df2["objective"].tolist() == df["objective"].tolist()


def test_local_cluster_listens_on_loopback_only(client):
    info = client.scheduler_info()
    addresses = [info["address"], *info["workers"]]
    assert len(info["workers"]) == 2
    assert all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses
    dash = client.cluster.scheduler.services.get("dashboard")
    if dash is not None:  # the HTTP server (dashboard with bokeh, /health and metrics without): loopback too
        hosts = {s.getsockname()[0] for s in dash._sockets.values()}
        assert hosts == {"127.0.0.1"}, hosts


def test_local_workers_run_without_two_dask_defaults_that_slow_solves(client):
    # Dask's MALLOC_TRIM_THRESHOLD_ (pre-spawn environment) and its statistical profiler
    # (quadopt.sweep.runner.WORKER_CONFIG): the worker's environment is this process's, as for a direct solve
    def seen():
        import dask
        return os.environ.get("MALLOC_TRIM_THRESHOLD_"), dask.config.get("distributed.worker.profile.enabled")
    expected = (os.environ.get("MALLOC_TRIM_THRESHOLD_"), False)
    assert list(client.run(seen).values()) == [expected, expected]


def test_warm_start_passes_the_neighbours_solution(tmp_path, client):
    warm = run(load_sweep(_sweep_file(tmp_path, "warm_start = true\n", "warm.toml", masses="0.30")), client,
               out=tmp_path / "warm", plot=False)
    assert (warm["warm_from"] != "").sum() >= 1  # the first ones in flight (one per worker) start cold
    assert set(warm["warm_from"]) - {""} <= set(warm["key"]) and not (warm["warm_from"] == warm["key"]).any()
    assert set(warm["status"]) == {"solved"}


def test_a_solve_warm_started_at_its_own_optimum_stays_there(tmp_path):
    # IPOPT's barrier moves a primal-only start off the optimum (about as many iterations as cold),
    # but it must come back to the same optimum; and a w0 of the wrong size must reach the solver
    from quadopt.sweep.task import run_task
    task = {**load_sweep(_sweep_file(tmp_path)).tasks()[0], "keep_solution": True}
    cold = run_task(task)
    warm = run_task({**task, "w0": cold["w"], "warm_from": cold["key"]})
    assert cold["status"] == warm["status"] == "solved"
    assert warm["objective"] == pytest.approx(cold["objective"], rel=1e-7)
    bad = run_task({**task, "w0": cold["w"][:-1]})
    assert bad["status"] == "error" and bad["error"]


def test_interrupted_sweep_resumes_without_solving_twice(tmp_path):
    p = _sweep_file(tmp_path)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "quadopt", "sweep", str(p), "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while not _rows(out) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal reaches the whole group
    _, err = proc.communicate(timeout=120)
    first = _rows(out)
    assert proc.returncode == 130, err
    assert 1 <= len(first) < 6, "the interrupt came too late to test a resume"
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr
    assert f"{len(first)} already finished" in r.stderr
    rows = _rows(out)
    assert len(rows) == 6 and all(rows[k] == first[k] for k in first)  # untouched, not solved again
    assert len({rows[k]["run_id"] for k in rows if k not in first}) == 1
    assert {rows[k]["run_id"] for k in first}.isdisjoint({rows[k]["run_id"] for k in rows if k not in first})
