"""Tracking studies (quadopt.sweep.tracking): one plan, TVLQR per sampled mismatch. The rows must be
the tracking function's own results for the same mismatch; bad files are refused before any task."""

import json
import math
import os
import re
import socket
import time
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("dask.distributed")

from cli_inprocess import run_cli
from quadopt.lqr import Mismatch  # noqa: E402
from quadopt.lqr.tracking import track  # noqa: E402
from quadopt.lqr.tvlqr import plan_from_solution  # noqa: E402
from quadopt.ocp import build_problem  # noqa: E402
from quadopt.ocp.spec import load_problem  # noqa: E402
from quadopt.errors import QuadoptError  # noqa: E402
from quadopt.sweep import SweepError, load_sweep, run  # noqa: E402
from quadopt.sweep.tracking import OUTPUTS as OUTPUTS_ALL  # noqa: E402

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


# ---- fast tests of quadopt.sweep.tracking without a solve (tools/mutation.sh sweep/tracking) ----
# A hover "plan" written by hand: the fpv250 at the origin, each rotor at its hover thrust m g / 4.
# What a mismatch does to it open loop is Newton's law: a flown mass s m under the thrust m g sinks
# with g (1 - 1/s); a wind force F down adds F / (s m).

HOVER_S, HOVER_N = 0.25, 5


def _hover_plan(waypoints=(), pass_times=()):
    from quadopt.vehicle import load_vehicle
    v = load_vehicle("fpv250")
    thrust = v.mass_kg * v.gravity_m_s2 / 4
    return {"key": "k", "name": "hover", "t": np.linspace(0, HOVER_S, HOVER_N + 1).tolist(),
            "x": [[0.0] * 12] * (HOVER_N + 1), "u": [[thrust] * 4] * HOVER_N, "model_file": str(v.path),
            "attitude": "euler123", "input_names": ["thrust1", "thrust2", "thrust3", "thrust4"],
            "waypoints": [list(w) for w in waypoints], "pass_times_s": list(pass_times)}


def _task(params, plan, outputs=None, within_m=0.10, rate_hz=100.0):
    from quadopt.sweep import tracking
    return {"key": "abc", "params": params, "outputs": list(outputs or tracking.OUTPUTS), "compiled": False,
            "tracking": {"thrust_reserve": None, "rate_hz": rate_hz, "within_m": within_m}, "plan": plan}


def _sink_m(mass_scale, wind_down_N=0.0):
    """Open-loop drop (m) of the hover after HOVER_S seconds (Newton, constant acceleration)."""
    m, g = 0.340, 9.80665
    return 0.5 * (g * (1 - 1 / mass_scale) + wind_down_N / (mass_scale * m)) * HOVER_S ** 2


def test_mismatch_parameters_are_the_documented_mismatch():
    from quadopt.lqr import Mismatch
    from quadopt.sweep import tracking
    assert tracking.PARAMETERS == ("mismatch.mass_scale", "mismatch.inertia_scale", "mismatch.wind_north_N",
                                   "mismatch.wind_east_N", "mismatch.wind_down_N", "mismatch.motor_tau_s")
    assert tracking.mismatch({}) == Mismatch(1.0, 1.0, (0.0, 0.0, 0.0), 0.0)  # none: the controller's own model
    m = tracking.mismatch({"mismatch.mass_scale": 1.1, "mismatch.inertia_scale": 0.9, "mismatch.wind_north_N": 1,
                           "mismatch.wind_east_N": 2, "mismatch.wind_down_N": 3, "mismatch.motor_tau_s": 0.02,
                           "vehicle.mass_kg": 5.0})
    assert m == Mismatch(1.1, 0.9, (1.0, 2.0, 3.0), 0.02)  # NED order; other names are not the mismatch
    assert tracking.mismatch({"mismatch.wind_east_N": 0.5}).wind_N == (0.0, 0.5, 0.0)
    with pytest.raises(QuadoptError, match="mass-scale must be a number > 0"):
        tracking.mismatch({"mismatch.mass_scale": 0.0})


def test_tracking_table_defaults_values_and_each_message_in_full(tmp_path):
    def sweep(table):
        return load_sweep(_write(tmp_path, f'problem = "hop"\n[tracking]\n{table}[grid]\nmismatch.mass_scale = [1.0]\n'))

    assert sweep("").tracking == {"thrust_reserve": None, "rate_hz": 250.0, "within_m": 0.10}
    t = sweep("thrust_reserve = 0\nrate_hz = 50\nwithin_m = 1\n").tracking
    assert t == {"thrust_reserve": 0.0, "rate_hz": 50.0, "within_m": 1.0} and all(type(v) is float for v in t.values())
    assert sweep("thrust_reserve = 0.499\n").tracking["thrust_reserve"] == 0.499
    assert sweep("rate_hz = 0.5\n").tracking["rate_hz"] == 0.5  # any rate > 0 Hz

    def fails(text, key, expected):
        p = _write(tmp_path, 'problem = "hop"\n' + text + '[grid]\nmismatch.mass_scale = [1.0]\n')
        with pytest.raises(SweepError) as err:
            load_sweep(p)
        assert str(err.value) == f"{p}: key '{key}': expected {expected}"
    keys = "rate_hz, thrust_reserve, within_m"
    fails('tracking = 3\n', "tracking", f"a table with {keys}")
    fails('[tracking]\nrate = 1\nb = 2\n', "tracking.b", f"one of {keys}")
    fails('[tracking]\nrate_hz = "fast"\n', "tracking.rate_hz", "a number")
    fails('[tracking]\nwithin_m = true\n', "tracking.within_m", "a number")
    for bad in ("0.5", "-0.01"):
        fails(f'[tracking]\nthrust_reserve = {bad}\n', "tracking.thrust_reserve", "a share of the thrust range in [0, 0.5)")
    fails('[tracking]\nrate_hz = -1\n', "tracking.rate_hz", "a control rate > 0 Hz")
    for bad in ("0", "-0.1"):
        fails(f'[tracking]\nwithin_m = {bad}\n', "tracking.within_m", "a distance > 0 m")
    p = _write(tmp_path, 'problem = "hop"\noutputs = ["energy_J"]\n[tracking]\n[grid]\nmismatch.mass_scale = [1.0]\n')
    with pytest.raises(SweepError) as err:
        load_sweep(p)
    assert str(err.value) == (f"{p}: key 'outputs': expected a non-empty list of max_deviation_m, final_deviation_m, "
                              "within_tolerance, waypoints_passed, worst_waypoint_pass_m, open_loop_max_deviation_m")


def test_a_hover_task_row_is_newtons_sink_open_loop_and_less_closed_loop(monkeypatch):
    import quadopt.lqr.tracking as lqr_tracking
    from quadopt.lqr import Mismatch
    calls, real = [], lqr_tracking.track

    def spy(plan, rate_hz, mismatch, compiled):
        calls.append((rate_hz, mismatch, compiled))
        return real(plan, rate_hz, mismatch, compiled=compiled)
    monkeypatch.setattr(lqr_tracking, "track", spy)
    from quadopt.sweep.tracking import run_tracking_task
    params = {"mismatch.mass_scale": 1.2, "mismatch.wind_down_N": 0.1}
    row = run_tracking_task(_task(params, _hover_plan(), rate_hz=80.0))
    assert calls == [(80.0, Mismatch(1.2, 1.0, (0.0, 0.0, 0.1), 0.0), False)]
    assert row["open_loop_max_deviation_m"] == pytest.approx(_sink_m(1.2, 0.1), rel=1e-6)
    assert 0 < row["final_deviation_m"] <= row["max_deviation_m"] < row["open_loop_max_deviation_m"]
    assert row["within_tolerance"] == 1.0 and row["status"] == "tracked" and row["error"] == ""
    assert row["waypoints_passed"] == 0.0 and math.isnan(row["worst_waypoint_pass_m"])  # no waypoints
    assert {k: row[k] for k in ("key", "mismatch.mass_scale", "mismatch.wind_down_N", "return_status", "warm_from")} == {
        "key": "abc", **params, "return_status": "", "warm_from": ""}
    assert row["worker"] == f"{socket.gethostname()}:{os.getpid()}"
    assert all(type(row[o]) is float for o in OUTPUTS_ALL)
    # the row's columns: the store's table (key, the sample, status and messages, outputs, times)
    assert set(row) == {"key", *params, "status", "return_status", "error", "warm_from", "worker", *OUTPUTS_ALL,
                        "wall_time_s", "cpu_time_s"}
    # the wind up that holds the heavier vehicle exactly: no sink at all
    row = run_tracking_task(_task({"mismatch.mass_scale": 1.2, "mismatch.wind_down_N": -0.2 * 0.340 * 9.80665},
                                  _hover_plan(), outputs=["open_loop_max_deviation_m"]))
    assert row["open_loop_max_deviation_m"] == pytest.approx(0.0, abs=1e-12)
    assert "max_deviation_m" not in row and "within_tolerance" not in row  # only the outputs asked for


def test_within_tolerance_is_max_deviation_at_most_within_m_and_waypoints_are_judged(monkeypatch):
    import quadopt.lqr.tracking as lqr_tracking
    from quadopt.sweep import tracking
    deviations = []
    real = lqr_tracking.track

    def spy(*a, **k):
        res = real(*a, **k)
        deviations.append(float(res.closed_deviation_m.max()))
        return res
    monkeypatch.setattr(lqr_tracking, "track", spy)
    # a gate at the start and one 0.5 m north the hover never goes to
    plan = _hover_plan(waypoints=[([0.0, 0.0, 0.0], 0.1), ([0.5, 0.0, 0.0], 0.1)], pass_times=[0.0, HOVER_S])
    row = tracking.run_tracking_task(_task({"mismatch.mass_scale": 1.1}, plan, within_m=1.0))
    dev = deviations[0]
    assert row["max_deviation_m"] == dev and 0 < dev < _sink_m(1.1) and row["within_tolerance"] == 1.0
    assert row["waypoints_passed"] == 1.0  # the start gate; the far one is missed
    assert row["worst_waypoint_pass_m"] == pytest.approx(0.5, rel=1e-3)  # the worst: the hover is 0.5 m from it
    row = tracking.run_tracking_task(_task({"mismatch.mass_scale": 1.1}, plan, within_m=dev))
    assert row["max_deviation_m"] == dev and row["within_tolerance"] == 1.0  # at the limit: within
    row = tracking.run_tracking_task(_task({"mismatch.mass_scale": 1.1}, plan, within_m=dev * (1 - 1e-9)))
    assert row["within_tolerance"] == 0.0


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")  # the diverging states
def test_a_diverged_loop_is_a_failed_row_and_a_bad_task_an_error_row():
    from quadopt.sweep.tracking import run_tracking_task
    # a motor lag far below the integration step: explicit RK4 blows up (non-finite states)
    row = run_tracking_task(_task({"mismatch.motor_tau_s": 1e-7}, _hover_plan()))
    assert row["status"] == "failed" and row["error"] == "the closed loop diverged (non-finite states)"
    row = run_tracking_task(_task({"mismatch.mass_scale": 1.0}, None))
    assert row["status"] == "error" and row["error"] == "QuadoptError: no plan in the task (run it through quadopt.sweep.run)"
    assert all(math.isnan(row[o]) for o in OUTPUTS_ALL) and row["key"] == "abc" and row["mismatch.mass_scale"] == 1.0
    wall, cpu = time.perf_counter(), time.thread_time()
    row = run_tracking_task(_task({"mismatch.mass_scale": -1.0}, _hover_plan()))
    wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
    assert row["status"] == "error" and row["error"] == "QuadoptError: mass-scale must be a number > 0, got -1.0"
    assert 0 < row["wall_time_s"] <= wall and 0 <= row["cpu_time_s"] <= cpu  # the task's own time, within the call's


def test_to_plan_carries_the_plan_data():
    from quadopt.sweep.tracking import to_plan
    data = _hover_plan(waypoints=[([0.0, 0.0, -1.0], 0.2), ([1.0, 2.0, -1.0], 0.3)], pass_times=[0.1, 0.2])
    plan = to_plan(data)
    np.testing.assert_array_equal(plan.t, data["t"])
    np.testing.assert_array_equal(plan.x, data["x"])
    np.testing.assert_array_equal(plan.u, data["u"])
    assert plan.name == "hover" and plan.waypoints == (((0.0, 0.0, -1.0), 0.2), ((1.0, 2.0, -1.0), 0.3))
    assert plan.pass_times_s == (0.1, 0.2) and plan.model.nx == 12 and plan.model.nu == 4
    assert to_plan(dict(data, waypoints=[], pass_times_s=[])).pass_times_s is None


class _Sol:
    """What plan_for reads of a quadopt.ocp Solution (a fake: these tests solve nothing)."""

    def __init__(self, success=True, **extra):
        self.t, self.X, self.U = np.array([0.0, 0.5, 1.0]), np.arange(6.0).reshape(3, 2), np.array([[1.0], [2.0]])
        self.model_file, self.attitude, self.input_names = "models/fpv250.toml", "euler123", ("thrust1",)
        self.final_time_s, self.success, self.return_status = 1.0, success, "Solve_Succeeded" if success else "Infeasible"
        self.__dict__.update(extra)


@pytest.fixture
def solver(monkeypatch):
    """quadopt.ocp.build_problem replaced: records each build and returns a problem whose solve gives `sol`."""
    import quadopt.ocp
    state = SimpleNamespace(builds=[], sol=_Sol())

    def build(spec, **kw):
        state.builds.append((spec, kw))
        return SimpleNamespace(solve=lambda: state.sol)
    monkeypatch.setattr(quadopt.ocp, "build_problem", build)
    return state


def _study(tmp_path, tracking="thrust_reserve = 0.15\n", head="", name="study.toml"):
    return load_sweep(_write(tmp_path, f'problem = "hop"\n{head}[tracking]\n{tracking}'
                                       '[grid]\nmismatch.mass_scale = [1.0, 1.1]\n', name))


def test_the_plan_is_solved_once_and_read_back_while_its_key_matches(tmp_path, solver):
    from quadopt.sweep.tracking import plan_for, plan_key
    wp = SimpleNamespace(position_m=np.array([1.0, 2.0, 3.0]), tolerance_m=0.25)
    solver.sol = _Sol(problem="hop", waypoints=[wp], passes=[{"time_s": 0.4}])
    sweep = _study(tmp_path, head="intervals = 30\nsolver = \"fatrop\"\ncompiled = true\n")
    out = tmp_path / "out"
    out.mkdir()
    plan = plan_for(sweep, out)
    ((spec, kw),) = solver.builds
    assert kw == {"intervals": 30, "solver": "fatrop", "compiled": True, "cache": False}
    assert spec.thrust_reserve == 0.15 and spec.name == "hop"  # the study's reserve on the sweep's problem
    assert plan == {"key": plan_key(sweep), "name": "hop", "t": [0.0, 0.5, 1.0], "x": [[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]],
                    "u": [[1.0], [2.0]], "model_file": "models/fpv250.toml", "attitude": "euler123",
                    "input_names": ["thrust1"], "waypoints": [[[1.0, 2.0, 3.0], 0.25]], "pass_times_s": [0.4],
                    "final_time_s": 1.0, "thrust_reserve": 0.15}
    assert json.loads((out / "plan.json").read_text()) == plan and not (out / "plan_failed.json").exists()
    assert plan_for(sweep, out) == plan and len(solver.builds) == 1  # cached: read back, not solved again
    # another sweep of the same plan (other samples, rate, tolerance) reuses it too
    other = load_sweep(_write(tmp_path, 'problem = "hop"\nintervals = 30\nsolver = "fatrop"\n[tracking]\n'
                                        'thrust_reserve = 0.15\nrate_hz = 50\nwithin_m = 0.3\n'
                                        '[grid]\nmismatch.wind_east_N = [0.1]\n', "other.toml"))
    assert plan_key(other) == plan_key(sweep) and plan_for(other, out) == plan and len(solver.builds) == 1


def test_a_plan_of_other_content_or_an_unreadable_file_is_solved_again(tmp_path, solver):
    from quadopt.sweep.tracking import plan_for
    out = tmp_path / "out"
    out.mkdir()
    sweep = _study(tmp_path, tracking="")  # no reserve given: the problem's own
    plan = plan_for(sweep, out)
    ((spec, kw),) = solver.builds
    assert spec.thrust_reserve == 0.0 and plan["thrust_reserve"] == 0.0 and kw["intervals"] is None
    assert plan["name"] == "hop" and plan["waypoints"] == [] and plan["pass_times_s"] == []  # the spec's name, no passes
    for text in ("{not json", json.dumps([plan]), json.dumps(dict(plan, key="0" * 20)), json.dumps({"t": []})):
        (out / "plan.json").write_text(text)
        n = len(solver.builds)
        assert plan_for(sweep, out) == plan and len(solver.builds) == n + 1
        assert json.loads((out / "plan.json").read_text()) == plan
    (out / "plan.json").unlink()
    assert plan_for(sweep, out) == plan  # no file: solved
    reserve = _study(tmp_path, tracking="thrust_reserve = 0.2\n", name="r.toml")
    assert plan_for(reserve, out)["thrust_reserve"] == 0.2 and solver.builds[-1][0].thrust_reserve == 0.2


def test_plan_keys_change_with_what_determines_the_plan_only(tmp_path):
    from quadopt.sweep.tracking import plan_key
    base = plan_key(_study(tmp_path))
    assert re.fullmatch("[0-9a-f]{20}", base)
    assert plan_key(_study(tmp_path, tracking="thrust_reserve = 0.15\nrate_hz = 50\nwithin_m = 0.5\n", name="b.toml")) == base
    for other in (_study(tmp_path, tracking="thrust_reserve = 0.2\n", name="c.toml"),
                  _study(tmp_path, tracking="", name="d.toml"),
                  _study(tmp_path, head="intervals = 40\n", name="e.toml"),
                  _study(tmp_path, head='solver = "fatrop"\n', name="f.toml")):
        assert plan_key(other) != base
    s = _study(tmp_path, name="g.toml")
    for changed in (dict(s.problem_data, description="x"), ):
        assert plan_key(SimpleNamespace(**{**s.__dict__, "problem_data": changed})) != base
    vehicle = dict(s.vehicle_data, description="another vehicle")
    assert plan_key(SimpleNamespace(**{**s.__dict__, "vehicle_data": vehicle})) != base


def test_a_plan_that_is_not_solved_is_refused_and_its_last_iterate_kept(tmp_path, solver):
    from quadopt.sweep.tracking import PlanFailed, plan_for
    solver.sol = _Sol(success=False)
    sweep = _study(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(PlanFailed) as err:
        plan_for(sweep, out)
    failed = out / "plan_failed.json"
    assert str(err.value) == (f"{sweep.path}: the plan (hop.toml, thrust_reserve 0.15) was not solved: Infeasible; "
                              f"last iterate in {failed}")
    kept = json.loads(failed.read_text())
    assert kept["return_status"] == "Infeasible" and kept["t"] == [0.0, 0.5, 1.0] and not (out / "plan.json").exists()
    (out / "plan.json").write_text(json.dumps(dict(kept, key=None)))  # never read back as a plan
    with pytest.raises(PlanFailed):
        plan_for(sweep, out)


def test_the_plan_is_named_by_the_solution_and_its_vehicle_found_beside_the_problem(tmp_path, solver):
    from quadopt.ocp.spec import resolve_problem_path
    from quadopt.sweep.tracking import plan_for
    from quadopt.vehicle import load_vehicle
    (tmp_path / "v.toml").write_text(open(load_vehicle("fpv250").path).read())
    (tmp_path / "p.toml").write_text(resolve_problem_path("hop").read_text().replace('vehicle = "fpv250"',
                                                                                     'vehicle = "v.toml"'))
    solver.sol = _Sol(problem="the solution's name")
    sweep = load_sweep(_write(tmp_path, 'problem = "p.toml"\n[tracking]\n[grid]\nmismatch.mass_scale = [1.0]\n'))
    out = tmp_path / "out"
    out.mkdir()
    assert plan_for(sweep, out)["name"] == "the solution's name"
    assert solver.builds[0][0].vehicle == str(tmp_path / "v.toml")  # relative to the problem file, not the cwd


def test_plan_keys_ignore_key_order_and_hash_any_toml_value(tmp_path):
    from quadopt.sweep.tracking import plan_key
    s = _study(tmp_path)

    def reordered(value):
        if isinstance(value, dict):
            return {k: reordered(value[k]) for k in reversed(list(value))}
        return [reordered(v) for v in value] if isinstance(value, list) else value
    same = SimpleNamespace(**{**s.__dict__, "problem_data": reordered(s.problem_data),
                              "vehicle_data": reordered(s.vehicle_data)})
    assert list(same.problem_data) != list(s.problem_data) and plan_key(same) == plan_key(s)
    import datetime
    dated = SimpleNamespace(**{**s.__dict__, "vehicle_data": dict(s.vehicle_data, built=datetime.date(2024, 5, 1))})
    assert re.fullmatch("[0-9a-f]{20}", plan_key(dated)) and plan_key(dated) != plan_key(s)  # a TOML date is a value
