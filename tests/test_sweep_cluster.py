"""A sweep on a cluster started the way a user would: `dask scheduler` and two `dask worker`
commands, then `quadopt sweep --scheduler ADDRESS`; and a worker killed in the middle of a sweep."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("dask.distributed")

DASK = shutil.which("dask", path=os.path.dirname(sys.executable)) or shutil.which("dask")
pytestmark = pytest.mark.skipif(DASK is None, reason="the dask command is not installed")

GRID = ('problem = "hop"\nintervals = 50\noutputs = ["final_time_s"]\n'
        '[grid]\nvehicle.mass_kg = [{masses}]\nvehicle.thrust_to_weight = [{ratios}]\n')


def _wait(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory, codegen_cache_dir):
    """{address, workers: [Popen, Popen]}; every process on 127.0.0.1, stopped at the end."""
    d = tmp_path_factory.mktemp("cluster")
    sched_file = d / "scheduler.json"
    common = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, cwd=d,
                  env={**os.environ, "QUADOPT_CACHE_DIR": str(codegen_cache_dir)})
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], **common)]
    try:
        _wait(sched_file.exists, 120, "the scheduler")
        address = json.loads(sched_file.read_text())["address"]
        workers = [subprocess.Popen([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                     "--no-nanny", "--no-dashboard", "--name", f"w{i}"], **common) for i in range(2)]
        procs += workers
        from dask.distributed import Client
        with Client(address) as c:
            c.wait_for_workers(2, timeout=120)
        yield {"address": address, "workers": workers}
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=10)  # a worker alone can linger reconnecting: then SIGKILL
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def _rows(out):
    return [json.loads(p.read_text()) for p in (Path(out) / "tasks").glob("*.json")]


def test_sweep_on_an_external_cluster(tmp_path, cluster):
    from quadopt.ocp import build_problem
    from quadopt.sweep import load_sweep, overlay
    p = tmp_path / "s.toml"
    p.write_text(GRID.format(masses="0.34", ratios="2.2, 2.8"))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "quadopt", "sweep", str(p), "--scheduler", cluster["address"],
                        "--out", str(out)], capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr
    assert "2 tasks on 2 workers" in r.stderr
    rows = {row["vehicle.thrust_to_weight"]: row for row in _rows(out)}
    assert set(rows) == {2.2, 2.8} and all(row["status"] == "solved" for row in rows.values())
    sweep = load_sweep(p)
    for task in sweep.tasks():  # the same solve in this process gives the same minimum time
        spec, _ = overlay.materialise(sweep.vehicle_data, sweep.vehicle_path, sweep.problem_data,
                                      sweep.problem_path, task["params"], folder=tmp_path)
        sol = build_problem(spec, intervals=50, solver=sweep.solver, compiled=sweep.compiled).solve()
        assert rows[task["params"]["vehicle.thrust_to_weight"]]["final_time_s"] == sol.final_time_s
    assert rows[2.8]["final_time_s"] < rows[2.2]["final_time_s"]  # more thrust, faster hop
    assert (out / "results.parquet").is_file()


def test_a_killed_worker_loses_no_task(tmp_path, cluster):
    # runs last in this module: it kills one of the two workers
    p = tmp_path / "s.toml"
    p.write_text(GRID.format(masses="0.30, 0.40", ratios="2.0, 2.5, 3.0"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "quadopt", "sweep", str(p), "--scheduler", cluster["address"],
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait(lambda: len(_rows(out)) >= 1 or proc.poll() is not None, 300, "the first row")
    victim = cluster["workers"][0]
    os.killpg(victim.pid, signal.SIGKILL)  # mid-sweep: the other tasks are queued or running
    at_kill = len(_rows(out))
    _, err = proc.communicate(timeout=400)
    rows = _rows(out)
    assert proc.returncode == 0, [(r["status"], r["error"]) for r in rows]
    assert len(rows) == 6 and {r["status"] for r in rows} == {"solved"}
    assert at_kill < 6, "the sweep ended before the kill: nothing was tested"
