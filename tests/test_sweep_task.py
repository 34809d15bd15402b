"""A sweep task on a worker: its row's timings, and the memory a long sweep keeps (a worker builds a
new model for every task, so per-model caches must let old models go)."""

import gc
import weakref

import numpy as np
import pytest

from quadopt.ocp import load_problem
from quadopt.ocp.acceptance import node_restarted
from quadopt.ocp.solve import build_transcription
from quadopt.ocp.transcription import MODEL_CACHE_SIZE


def test_per_model_caches_let_old_models_go():
    # the transcription's step functions and the acceptance check's re-integration are cached per
    # model (~1.7 MB each): after more than MODEL_CACHE_SIZE newer models the first must be freed
    spec = load_problem("hop").with_changes(intervals=4)
    refs = []
    for _ in range(MODEL_CACHE_SIZE + 2):
        model, tr = build_transcription(spec, compiled=False)
        tr.nlp_functions()  # builds (and caches) the step functions
        X, U, _ = tr.layout.unpack(tr.w0)
        node_restarted(model, X.T, U.T, np.full(4, 0.25), substeps=2)
        refs.append(weakref.ref(model.f))
        del model, tr
    gc.collect()
    assert refs[0]() is None
    assert refs[-1]() is not None  # the newest stay cached: the caches still work


def test_a_row_says_its_wall_and_cpu_time(tmp_path):
    from quadopt.sweep import load_sweep
    from quadopt.sweep.task import run_task
    p = tmp_path / "one.toml"
    p.write_text('problem = "hop"\nintervals = 50\noutputs = ["objective"]\n[grid]\nvehicle.mass_kg = [0.34]\n')
    row = run_task(load_sweep(p).tasks()[0])
    assert row["status"] == "solved"
    # one thread's CPU time cannot exceed the wall time it ran in (both clocks resolve well below 1 ms)
    assert 0 < row["cpu_time_s"] <= row["wall_time_s"] + 1e-3
    assert row["solve_time_s"] < row["wall_time_s"]


def test_a_vehicle_sweep_runs_compiled_with_the_vehicle_values_at_run_time(tmp_path):
    # mass and thrust limit are runtime inputs of the C code (quadopt.ocp.interval): every task gives
    # the optimum of a VM solve with that vehicle's own numbers, and the step is built once for all
    from quadopt.ocp import build_problem, interval
    from quadopt.sweep import load_sweep, overlay
    from quadopt.sweep.task import run_task
    p = tmp_path / "g.toml"
    p.write_text('problem = "hop"\nintervals = 50\noutputs = ["objective"]\n'
                 '[grid]\nvehicle.mass_kg = [0.30, 0.40]\nvehicle.thrust_to_weight = [2.2, 3.0]\n')
    sweep = load_sweep(p)
    assert sweep.compiled == interval.RUNTIME_PARAMETERS
    builds = interval.BUILDS["runtime"]
    objectives = set()
    for task in sweep.tasks():
        row = run_task(task)
        spec, _ = overlay.materialise(sweep.vehicle_data, sweep.vehicle_path, sweep.problem_data,
                                      sweep.problem_path, task["params"], folder=tmp_path)
        direct = build_problem(spec, intervals=50, compiled=False, cache=False).solve()
        assert row["status"] == "solved" and direct.success
        assert row["objective"] == pytest.approx(direct.objective, rel=1e-9)
        objectives.add(row["objective"])
    assert len(objectives) == 4  # four different vehicles, four different optima
    assert interval.BUILDS["runtime"] - builds <= 1  # 0 when an earlier test built it
