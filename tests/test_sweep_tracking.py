"""Tracking studies (quadopt.sweep.tracking): one plan, TVLQR per sampled mismatch. The rows must be
the tracking function's own results for the same mismatch; bad files are refused before any task."""

import json

import numpy as np
import pytest

pytest.importorskip("dask.distributed")

from cli_inprocess import run_cli
from quadopt.lqr import Mismatch  # noqa: E402
from quadopt.lqr.tracking import track  # noqa: E402
from quadopt.lqr.tvlqr import plan_from_solution  # noqa: E402
from quadopt.ocp import build_problem  # noqa: E402
from quadopt.ocp.spec import load_problem  # noqa: E402
from quadopt.sweep import SweepError, load_sweep, run  # noqa: E402

# 30 intervals: the fewest at which the hop with a 15 % reserve passes the acceptance check
HEAD = 'problem = "hop"\nintervals = {n}\n[tracking]\nthrust_reserve = 0.15\nrate_hz = 100\n'
RANDOM = ('outputs = ["max_deviation_m", "within_tolerance", "final_deviation_m", "open_loop_max_deviation_m"]\n'
          + HEAD + '[random]\nseed = 5\nsamples = 6\nmismatch.mass_scale = {{ uniform = [0.85, 1.15] }}\n'
          'mismatch.inertia_scale = {{ uniform = [0.85, 1.15] }}\nmismatch.wind_east_N = {{ uniform = [-0.2, 0.2] }}\n')


def _write(tmp_path, text, name="track.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p




@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as c:
        yield c


def test_rows_equal_direct_tracking_calls_with_the_same_mismatch(tmp_path, client):
    sweep = load_sweep(_write(tmp_path, RANDOM.format(n=30)))
    assert not sweep.compiled and sweep.main_output == "max_deviation_m"
    out = tmp_path / "out"
    df = run(sweep, client, out=out)
    assert len(df) == 6 and set(df["status"]) == {"tracked"}
    rng = np.random.default_rng(5)  # the documented generator, columns in file order
    mass, inertia, wind = rng.uniform(0.85, 1.15, 6), rng.uniform(0.85, 1.15, 6), rng.uniform(-0.2, 0.2, 6)
    assert np.array_equal(df["mismatch.mass_scale"], mass) and np.array_equal(df["mismatch.wind_east_N"], wind)
    # the plan solved here, independently of the sweep's cached plan.json
    spec = load_problem("hop").with_changes(thrust_reserve=0.15)
    plan = plan_from_solution(build_problem(spec, intervals=30, compiled=False).solve())
    for i in range(6):
        res = track(plan, 100.0, Mismatch(mass[i], inertia[i], (0.0, wind[i], 0.0)), compiled=False)
        row = df.iloc[i]
        assert row["max_deviation_m"] == pytest.approx(res.closed_deviation_m.max(), rel=1e-12, abs=1e-15)
        assert row["final_deviation_m"] == pytest.approx(res.closed_deviation_m[-1], rel=1e-12, abs=1e-15)
        assert row["open_loop_max_deviation_m"] == pytest.approx(res.open_deviation_m.max(), rel=1e-12)
        assert row["within_tolerance"] == float(res.closed_deviation_m.max() <= 0.10)
    assert (out / "results.parquet").is_file() and (out / "max_deviation_m.png").is_file()
    assert json.loads((out / "plan.json").read_text())["thrust_reserve"] == 0.15


def test_cli_writes_table_and_plot_and_a_rerun_reuses_plan_and_rows(tmp_path, capsys):
    p = _write(tmp_path, HEAD.format(n=30) + '[grid]\nmismatch.mass_scale = [1.0, 1.1]\n')
    out = tmp_path / "out"
    r = run_cli(capsys, "sweep", p, "--workers", "1", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "2 rows, 0 not tracked" in r.stdout and "within 0.1 m in" in r.stdout
    assert (out / "results.parquet").is_file() and (out / "max_deviation_m.png").is_file()
    import pandas as pd
    df = pd.read_parquet(out / "results.parquet")
    assert df["mismatch.mass_scale"].tolist() == [1.0, 1.1]
    # the controller's own model (no mismatch) tracks better than a 10 % heavier vehicle
    assert df["max_deviation_m"].iloc[0] < df["max_deviation_m"].iloc[1]
    before = {f.name: f.read_bytes() for f in [out / "plan.json", *(out / "tasks").iterdir()]}
    r = run_cli(capsys, "sweep", p, "--workers", "1", "--out", out)
    assert r.returncode == 0
    assert {f.name: f.read_bytes() for f in [out / "plan.json", *(out / "tasks").iterdir()]} == before


@pytest.mark.parametrize("body, key", [
    ('[grid]\nmismatch.mass = [1.0]\n', "grid.mismatch.mass"),
    ('[grid]\nvehicle.mass_kg = [0.3]\n', "grid.vehicle.mass_kg"),  # the plan is solved once
    ('[grid]\nmismatch.mass_scale = []\n', "grid.mismatch.mass_scale"),
    ('[grid]\n', "grid"),
    ('outputs = ["objective"]\n[grid]\nmismatch.mass_scale = [1.0]\n', "outputs"),
    ('[tracking]\nrate = 100\n[grid]\nmismatch.mass_scale = [1.0]\n', "tracking.rate"),
    ('[tracking]\nthrust_reserve = 0.6\n[grid]\nmismatch.mass_scale = [1.0]\n', "tracking.thrust_reserve"),
    ('[tracking]\nrate_hz = 0\n[grid]\nmismatch.mass_scale = [1.0]\n', "tracking.rate_hz"),
    ('warm_start = true\n[tracking]\n[grid]\nmismatch.mass_scale = [1.0]\n', "warm_start"),
])
def test_bad_tracking_sweep_files_are_one_line_exit_2(tmp_path, capsys, body, key):
    if "[tracking]" not in body:
        body = body + "[tracking]\n"
    p = _write(tmp_path, 'problem = "hop"\n' + body)
    with pytest.raises(SweepError, match=f"key '{key}'"):
        load_sweep(p)
    r = run_cli(capsys, "sweep", p, "--out", tmp_path / "out")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and str(p) in r.stderr and "Traceback" not in r.stderr


def test_bad_mismatch_samples_are_named_before_the_plan_is_solved(tmp_path, capsys):
    p = _write(tmp_path, HEAD.format(n=30) + '[random]\nseed = 3\nsamples = 30\n'
                         'mismatch.mass_scale = { normal = [0.3, 0.25] }\n')
    draws = np.random.default_rng(3).normal(0.3, 0.25, 30)
    bad = [(i, v) for i, v in enumerate(draws) if v <= 0]
    assert bad  # the seed gives some, else the test proves nothing
    r = run_cli(capsys, "sweep", p, "--out", tmp_path / "out")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    for i, v in bad[:5]:
        assert f"sample {i} mismatch.mass_scale={v:.6g}" in r.stderr
    assert f"{len(bad)} of 30 samples" in r.stderr
    assert not (tmp_path / "out" / "plan.json").exists()


def test_a_plan_that_is_not_solved_exits_1_with_the_reason(tmp_path, capsys):
    # 12 intervals: the solver converges but the re-simulation check refuses the plan
    p = _write(tmp_path, HEAD.format(n=12) + '[grid]\nmismatch.mass_scale = [1.0]\n')
    r = run_cli(capsys, "sweep", p, "--workers", "1", "--out", tmp_path / "out")
    assert r.returncode == 1 and "was not solved" in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and "Resimulation_Error_Above_Tolerance" in r.stderr
    failed = json.loads((tmp_path / "out" / "plan_failed.json").read_text())  # the last iterate, kept
    assert len(failed["t"]) == 13 and not (tmp_path / "out" / "plan.json").exists()
    assert not (tmp_path / "out" / "tasks").exists() or not any((tmp_path / "out" / "tasks").iterdir())
