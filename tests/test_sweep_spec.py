"""Sweep files, parameter overlays and the task adapter (no Dask cluster here)."""

import math
import sys
import tomllib

import numpy as np
import pytest

from cli_inprocess import run_cli
from quadopt.sweep import SweepError, load_sweep
from quadopt.sweep import overlay, toml_writer
from quadopt.sweep.task import run_task
from quadopt.vehicle import load_vehicle, parse_vehicle


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p




@pytest.mark.parametrize("body, key", [
    ('[grid]\nvehicle.mass = [0.3]\n', "grid.vehicle.mass"),
    ('[grid]\nvehicle.mass_kg = []\n', "grid.vehicle.mass_kg"),
    ('[grid]\n', "grid"),
    ('[random]\nseed = 1\nsamples = 3\nvehicle.mass_kg = { gamma = [1, 2] }\n', "random.vehicle.mass_kg"),
    ('[random]\nsamples = 3\nvehicle.mass_kg = { uniform = [0.3, 0.4] }\n', "random.seed"),
    ('colour = "red"\n[grid]\nvehicle.mass_kg = [0.3]\n', "colour"),
])
def test_bad_sweep_files_name_the_key_and_exit_2(tmp_path, capsys, body, key):
    p = _write(tmp_path, 'problem = "hop"\n' + body)
    with pytest.raises(SweepError, match=f"key '{key}'"):
        load_sweep(p)
    r = run_cli(capsys, "sweep", p)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and str(p) in r.stderr and "Traceback" not in r.stderr


def test_negative_masses_among_samples_are_named_before_any_task(tmp_path, capsys):
    p = _write(tmp_path, 'problem = "hop"\n[random]\nseed = 3\nsamples = 40\n'
                         'vehicle.mass_kg = { normal = [0.1, 0.06] }\n')
    draws = np.random.default_rng(3).normal(0.1, 0.06, 40)  # the documented generator
    negative = [(i, v) for i, v in enumerate(draws) if v <= 0]
    assert negative  # the seed gives some, else the test proves nothing
    r = run_cli(capsys, "sweep", p, "--out", tmp_path / "out")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    for i, v in negative:
        assert f"sample {i} vehicle.mass_kg={v:.6g}" in r.stderr
    assert f"{len(negative)} of 40 samples" in r.stderr
    assert not (tmp_path / "out" / "tasks").exists() or not any((tmp_path / "out" / "tasks").iterdir())


def test_grid_is_every_combination_once(tmp_path):
    p = _write(tmp_path, 'problem = "hop"\n[grid]\n"vehicle.mass_kg" = [0.3, 0.35, 0.4]\n'
                         '[grid.vehicle]\nthrust_to_weight = [2.0, 3.0]\n')
    s = load_sweep(p)
    combos = {(t["params"]["vehicle.mass_kg"], t["params"]["vehicle.thrust_to_weight"]) for t in s.tasks()}
    assert len(s.tasks()) == 6 and combos == {(m, r) for m in (0.3, 0.35, 0.4) for r in (2.0, 3.0)}
    assert len({t["key"] for t in s.tasks()}) == 6
    assert s.compiled is False  # "auto": a vehicle value is swept


def test_random_samples_are_reproducible_and_in_range(tmp_path):
    text = 'problem = "hop"\n[random]\nseed = 7\nsamples = 25\nvehicle.inertia_scale = { uniform = [0.85, 1.15] }\n'
    a, b = load_sweep(_write(tmp_path, text, "a.toml")), load_sweep(_write(tmp_path, text, "b.toml"))
    va = [s["vehicle.inertia_scale"] for s in a.samples]
    assert va == [s["vehicle.inertia_scale"] for s in b.samples]
    assert all(0.85 <= v < 1.15 for v in va) and len(set(va)) == 25
    assert [t["key"] for t in a.tasks()] == [t["key"] for t in b.tasks()]


def test_vehicle_overlay_is_data_checked_by_the_loader(tmp_path):
    base_path = load_vehicle("fpv250").path
    base = tomllib.loads(open(base_path).read())
    v0 = parse_vehicle(base, base_path)
    params = {"vehicle.mass_kg": 0.5, "vehicle.thrust_to_weight": 2.5, "vehicle.arm_length_m": 0.12,
              "vehicle.inertia_scale": 1.1, "vehicle.torque_to_thrust_m": 0.02}
    data = overlay.vehicle_data(base, params)
    assert tomllib.loads(toml_writer.dumps(data)) == data  # the written file reads back the same
    problem_path = str(tmp_path / "p.toml")
    spec, v = overlay.materialise(base, base_path, {**_hop_data(), "vehicle": base_path}, problem_path, params,
                                  folder=tmp_path)
    assert load_vehicle(spec.vehicle).mass_kg == 0.5  # the solve reads this file
    assert v.mass_kg == 0.5 and v.torque_to_thrust_m == 0.02
    assert v.n_rotors * v.thrust_max_N / (v.mass_kg * v.gravity_m_s2) == pytest.approx(2.5, rel=1e-12)
    for r in v.rotors:
        assert math.hypot(r.position_m[0], r.position_m[1]) == pytest.approx(0.12, rel=1e-12)
    np.testing.assert_allclose(v.inertia_kg_m2, 1.1 * v0.inertia_kg_m2, rtol=1e-12)


def _hop_data():
    from quadopt.ocp.spec import resolve_problem_path
    return tomllib.loads(open(resolve_problem_path("hop")).read())


def test_problem_overlay_fixed_time(tmp_path):
    from quadopt.ocp.spec import resolve_problem_path
    path = str(resolve_problem_path("hop-energy"))
    spec, v = overlay.materialise({}, "", tomllib.loads(open(path).read()), path, {"problem.time_fixed_s": 3.25})
    assert v is None and not spec.free_time and spec.time_fixed_s == 3.25


def test_a_failed_solve_is_a_row_with_the_message(tmp_path):
    # 10 m from hover to hover in 0.5 s needs more than the fpv250's thrust: infeasible
    p = _write(tmp_path, 'problem = "hop-energy"\nintervals = 20\ncompiled = false\n'
                         '[grid]\nproblem.time_fixed_s = [0.5]\n')
    row = run_task(load_sweep(p).tasks()[0])
    assert row["status"] == "failed" and row["return_status"] in row["error"] and row["error"]
    assert row["problem.time_fixed_s"] == 0.5


def test_without_the_extra_the_command_names_it(tmp_path, monkeypatch, capsys):
    from quadopt.cli import main
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    p = _write(tmp_path, 'problem = "hop"\n[grid]\nvehicle.mass_kg = [0.3]\n')
    assert main(["sweep", str(p)]) == 2
    assert "pip install 'quadopt[sweep]'" in capsys.readouterr().err


def test_shipped_sweeps_load():
    from quadopt.ocp.spec import problems_dirs
    files = sorted(p for d in problems_dirs() for p in (d / "sweeps").glob("*.toml"))
    assert {f.stem for f in files} >= {"hop-mass-tw", "hop-monte-carlo", "hop-tracking-monte-carlo"}
    for f in files:
        s = load_sweep(f)
        assert len(s.tasks()) == len(s.samples) >= 20
