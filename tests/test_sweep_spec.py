"""Sweep files, parameter overlays and the task adapter (no Dask cluster here)."""

import math
import re
import sys
import tomllib

import numpy as np
import pytest

from cli_inprocess import run_cli
from quadopt.errors import QuadoptError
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
    assert s.compiled == "vehicle-parameters"  # "auto": mass and thrust limit are runtime inputs of the C code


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


# ---- the loader's values and each of its messages (tools/mutation.sh sweep/spec tests/test_sweep_spec.py) ----
def _sweep_fails(tmp_path, text, key, expected):
    p = _write(tmp_path, text)
    with pytest.raises(SweepError) as err:
        load_sweep(p)
    assert str(err.value) == f"{p}: key '{key}': expected {expected}"


GRID = '[grid]\nvehicle.mass_kg = [0.3]\n'


@pytest.mark.parametrize("text, key, expected", [
    ('problem = "hop"\nschema_version = 2\n' + GRID, "schema_version", "1"),
    ('problem = 3\n' + GRID, "problem", "a problem name or a path to a .toml file"),
    (GRID, "problem", "a problem name or a path to a .toml file"),
    ('problem = "hop"\nintervals = 1\n' + GRID, "intervals", "an integer >= 2"),
    ('problem = "hop"\nintervals = true\n' + GRID, "intervals", "an integer >= 2"),
    ('problem = "hop"\nintervals = 30.0\n' + GRID, "intervals", "an integer >= 2"),
    ('problem = "hop"\nsolver = "snopt"\n' + GRID, "solver", "'ipopt' or 'fatrop'"),
    ('problem = "hop"\ncompiled = "yes"\n' + GRID, "compiled", 'true, false or "auto"'),
    ('problem = "hop"\noutputs = []\n' + GRID, "outputs", "a non-empty list of " + ", ".join(
        ("objective", "final_time_s", "energy_J", "solve_time_s", "iterations", "max_resimulation_error_m"))),
    ('problem = "hop"\noutputs = "energy_J"\n' + GRID, "outputs", "a non-empty list of objective, final_time_s, "
     "energy_J, solve_time_s, iterations, max_resimulation_error_m"),
    ('problem = "hop"\noutputs = ["energy_J", "colour"]\n' + GRID, "outputs", "a non-empty list of objective, "
     "final_time_s, energy_J, solve_time_s, iterations, max_resimulation_error_m"),
    ('problem = "hop"\nwarm_start = 1\n' + GRID, "warm_start", "true or false"),
    ('problem = "hop"\n', "grid", "exactly one of a [grid] or a [random] table"),
    ('problem = "hop"\n' + GRID + '[random]\nseed = 1\nsamples = 2\n', "grid", "exactly one of a [grid] or a [random] table"),
    ('problem = "hop"\n[grid]\nvehicle.mass_kg = 0.3\n', "grid.vehicle.mass_kg", "a non-empty list of numbers"),
    ('problem = "hop"\n[grid]\nvehicle.mass_kg = [0.3, "x"]\n', "grid.vehicle.mass_kg", "a non-empty list of numbers"),
    ('problem = "hop"\n[grid]\nvehicle.mass_kg = [true]\n', "grid.vehicle.mass_kg", "a non-empty list of numbers"),
    ('problem = "hop"\n[random]\nseed = true\nsamples = 2\nvehicle.mass_kg = { uniform = [0.3, 0.4] }\n', "random.seed",
     "an integer (the samples are reproducible)"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = 0\nvehicle.mass_kg = { uniform = [0.3, 0.4] }\n', "random.samples",
     "an integer >= 1"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = true\nvehicle.mass_kg = { uniform = [0.3, 0.4] }\n',
     "random.samples", "an integer >= 1"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = 2\n', "random", "at least one parameter with a distribution"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = 2\nvehicle.mass_kg = { uniform = [0.4, 0.4] }\n',
     "random.vehicle.mass_kg", "low < high (uniform) or std > 0 (normal)"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = 2\nvehicle.mass_kg = { normal = [0.4, 0.0] }\n',
     "random.vehicle.mass_kg", "low < high (uniform) or std > 0 (normal)"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = 2\nvehicle.mass_kg = { normal = [0.4, 0.1], uniform = [0, 1] }\n',
     "random.vehicle.mass_kg", "{ uniform = [low, high] } or { normal = [mean, std] }"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = 2\nvehicle.mass_kg = { uniform = [0.3] }\n',
     "random.vehicle.mass_kg", "{ uniform = [low, high] } or { normal = [mean, std] }"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = 2\nvehicle.mass_kg = { uniform = [0.3, "0.4"] }\n',
     "random.vehicle.mass_kg", "{ uniform = [low, high] } or { normal = [mean, std] }"),
    ('problem = "hop"\n[random]\nseed = 1\nsamples = 2\nvehicle.mass_kg = { uniform = 0.3 }\n',
     "random.vehicle.mass_kg", "{ uniform = [low, high] } or { normal = [mean, std] }"),
    ('problem = "hop"\n[grid]\nmismatch.mass_scale = [1.1]\n', "grid.mismatch.mass_scale", "a parameter among "
     "vehicle.mass_kg, vehicle.thrust_max_N, vehicle.torque_to_thrust_m, vehicle.inertia_scale, vehicle.arm_length_m, "
     "vehicle.thrust_to_weight, problem.time_fixed_s, problem.waypoint_tolerance_m"),
    ('problem = "hop"\nwarm_start = true\n[tracking]\n[grid]\nmismatch.mass_scale = [1.1]\n', "warm_start",
     "false in a tracking study (the plan is solved once)"),
    ('problem = "hop"\n[tracking]\n[grid]\nvehicle.mass_kg = [0.3]\n', "grid.vehicle.mass_kg", "a parameter among "
     "mismatch.mass_scale, mismatch.inertia_scale, mismatch.wind_north_N, mismatch.wind_east_N, mismatch.wind_down_N, "
     "mismatch.motor_tau_s (a tracking study varies the mismatch only)"),
])
def test_each_sweep_mistake_in_full(tmp_path, text, key, expected):
    _sweep_fails(tmp_path, text, key, expected)


def test_sweep_values_defaults_and_keys(tmp_path):
    s = load_sweep(_write(tmp_path, 'problem = "hop-energy"\n[grid]\nproblem.time_fixed_s = [2.0, 3.0]\n', "mine.toml"))
    assert (s.name, s.description, s.kind, s.intervals, s.solver, s.warm_start) == ("mine", "", "grid", None, "ipopt", False)
    assert s.outputs == ("objective",) and s.main_output == "objective" and s.tracking is None
    assert s.compiled is True  # "auto" with only problem values swept: one compiled vehicle
    assert s.parameters == ("problem.time_fixed_s",) and s.samples == ({"problem.time_fixed_s": 2.0},
                                                                        {"problem.time_fixed_s": 3.0})
    tasks = s.tasks()
    assert [t["params"] for t in tasks] == list(s.samples) and tasks[0]["problem_path"] == s.problem_path
    assert tasks[0]["intervals"] is None and tasks[0]["outputs"] == ["objective"] and "tracking" not in tasks[0]
    assert tasks[0]["key"] != tasks[1]["key"] and len(tasks[0]["key"]) == 20
    t = load_sweep(_write(tmp_path, 'name = "n"\ndescription = "d"\nproblem = "hop-energy"\nintervals = 12\nsolver = "fatrop"\n'
                                    'compiled = false\nwarm_start = true\noutputs = ["energy_J", "iterations"]\n'
                                    '[grid]\nproblem.time_fixed_s = [2.0]\n', "other.toml"))
    assert (t.name, t.description, t.intervals, t.solver, t.compiled, t.warm_start) == ("n", "d", 12, "fatrop", False, True)
    assert t.outputs == ("energy_J", "iterations") and t.main_output == "energy_J"
    assert t.tasks()[0]["key"] != s.tasks()[0]["key"]  # another grid and solver: another result


def test_normal_draws_are_numpys_default_generator(tmp_path):
    s = load_sweep(_write(tmp_path, 'problem = "hop"\n[random]\nseed = 11\nsamples = 4\n'
                                    'vehicle.mass_kg = { normal = [0.34, 0.01] }\n'
                                    'vehicle.inertia_scale = { uniform = [0.9, 1.1] }\n'))
    rng = np.random.default_rng(11)  # columns drawn in file order
    mass, scale = rng.normal(0.34, 0.01, 4), rng.uniform(0.9, 1.1, 4)
    assert [x["vehicle.mass_kg"] for x in s.samples] == list(mass)
    assert [x["vehicle.inertia_scale"] for x in s.samples] == list(scale)
    assert s.kind == "random" and s.parameters == ("vehicle.mass_kg", "vehicle.inertia_scale")


def test_a_tracking_study_and_paths_relative_to_the_sweep(tmp_path):
    from quadopt.ocp.spec import resolve_problem_path
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "myhop.toml").write_text(
        open(resolve_problem_path("hop")).read().replace('name = "hop"', 'name = "myhop"'))
    s = load_sweep(_write(tmp_path, 'problem = "p/myhop.toml"\n[tracking]\nrate_hz = 100.0\n'
                                    '[grid]\nmismatch.mass_scale = [1.1]\n'))
    assert s.problem_path == str(tmp_path / "p" / "myhop.toml")
    assert s.tracking["rate_hz"] == 100.0 and s.compiled is False and s.outputs == ("max_deviation_m",)
    task = s.tasks()[0]
    assert task["tracking"] == s.tracking and task["plan"] is None
    p = _write(tmp_path, 'problem = "p/nope.toml"\n' + GRID)
    with pytest.raises(SweepError, match="^" + re.escape(f"{p}: key 'problem': ") + ".*nope.toml"):
        load_sweep(p)


def test_more_than_five_bad_samples_are_counted_not_listed(tmp_path):
    p = _write(tmp_path, 'problem = "hop"\n[grid]\nvehicle.mass_kg = [-1, -2, -3, -4, -5, -6, -7, 0.3]\n')
    with pytest.raises(SweepError) as err:
        load_sweep(p)
    msg = str(err.value)
    assert msg.startswith(f"{p}: [grid]: 7 of 8 samples are invalid: sample 0 vehicle.mass_kg=-1; ")
    assert "sample 4 vehicle.mass_kg=-5 (and 2 more); first reason: " in msg and "sample 5" not in msg


def test_a_task_carries_everything_a_worker_reads(tmp_path):
    """The task dict is the contract with quadopt.sweep.task (and the Dask workers): the problem and
    vehicle as paths and data, the grid, solver, compile choice, outputs, the sample and its key."""
    s = load_sweep(_write(tmp_path, 'problem = "hop"\nintervals = 12\nsolver = "fatrop"\noutputs = ["energy_J"]\n'
                                    '[grid]\nvehicle.mass_kg = [0.3, 0.32]\n'))
    problem_data = tomllib.loads(open(s.problem_path).read())
    vehicle_data = tomllib.loads(open(s.vehicle_path).read())
    assert s.problem_data == problem_data and s.vehicle_data == vehicle_data
    for task, mass in zip(s.tasks(), (0.3, 0.32)):
        assert task == {"problem_path": s.problem_path, "vehicle_path": s.vehicle_path,
                        "problem_data": problem_data, "vehicle_data": vehicle_data, "intervals": 12,
                        "solver": "fatrop", "compiled": False, "outputs": ["energy_J"],
                        "params": {"vehicle.mass_kg": mass}, "key": task["key"]}
    assert s.vehicle_path == str(load_vehicle("fpv250").path)


def _reordered(value):
    """The same TOML content with every table's keys in reverse order."""
    if isinstance(value, dict):
        return {k: _reordered(value[k]) for k in reversed(list(value))}
    return [_reordered(v) for v in value] if isinstance(value, list) else value


def test_task_keys_depend_on_the_content_and_on_everything_that_changes_a_result(tmp_path):
    from quadopt.ocp.spec import resolve_problem_path
    hop = tomllib.loads(open(resolve_problem_path("hop")).read())
    (tmp_path / "a.toml").write_text(toml_writer.dumps(hop))
    (tmp_path / "b.toml").write_text(toml_writer.dumps(_reordered(hop)))
    assert list(_reordered(hop)) != list(hop)

    def keys(text, name):
        return [t["key"] for t in load_sweep(_write(tmp_path, text, name)).tasks()]
    grid = '[grid]\nvehicle.mass_kg = [0.3, 0.32]\n'
    base = keys('problem = "a.toml"\n' + grid, "s1.toml")
    # the same content in another key order, another file, another sweep name or description: the same tasks
    assert keys('problem = "b.toml"\nname = "other"\ndescription = "d"\n' + grid, "s2.toml") == base
    assert keys('problem = "a.toml"\ncompiled = true\n' + grid, "s3.toml") == base  # C or VM: the same result
    # what changes a result changes the key
    for text in ('problem = "a.toml"\nintervals = 40\n' + grid, 'problem = "a.toml"\nsolver = "fatrop"\n' + grid,
                 'problem = "a.toml"\n[grid]\nvehicle.mass_kg = [0.31, 0.33]\n', 'problem = "hop-energy"\n' + grid):
        assert not set(keys(text, "s4.toml")) & set(base), text
    heavy = dict(hop, vehicle=str(tmp_path / "v.toml"))
    vehicle = tomllib.loads(open(load_vehicle("fpv250").path).read())
    vehicle["body"]["gravity_m_s2"]["value"] = 9.81
    (tmp_path / "v.toml").write_text(toml_writer.dumps(vehicle))
    (tmp_path / "c.toml").write_text(toml_writer.dumps(heavy))
    assert not set(keys('problem = "c.toml"\n' + grid, "s5.toml")) & set(base)  # another vehicle file content
    # a tracking study: its settings determine the flights
    track = '[grid]\nmismatch.mass_scale = [1.1]\n'
    k1 = keys('problem = "a.toml"\n[tracking]\nrate_hz = 100.0\n' + track, "t1.toml")
    k2 = keys('problem = "a.toml"\n[tracking]\nrate_hz = 200.0\n' + track, "t2.toml")
    assert k1 != k2 and k1 == keys('problem = "b.toml"\n[tracking]\nrate_hz = 100.0\n' + track, "t3.toml")


def test_invalid_samples_in_full(tmp_path):
    """Each bad sample with all its values, the count, and the first loader message (naming its file)."""
    p = _write(tmp_path, 'problem = "hop"\n[grid]\nvehicle.mass_kg = [0.3, -1.0]\nvehicle.inertia_scale = [1.0, 2.0]\n')
    with pytest.raises(SweepError) as err:
        load_sweep(p)
    vehicle_path = str(load_vehicle("fpv250").path)
    msg = str(err.value)
    head = (f"{p}: [grid]: 2 of 4 samples are invalid: sample 2 vehicle.mass_kg=-1, vehicle.inertia_scale=1; "
            f"sample 3 vehicle.mass_kg=-1, vehicle.inertia_scale=2; first reason: {vehicle_path}: key 'body.mass_kg")
    assert msg.startswith(head) and "more)" not in msg and msg.count("\n") == 0
    p = _write(tmp_path, 'problem = "hop-energy"\n[grid]\nproblem.time_fixed_s = [2.0, -1.0]\n')
    with pytest.raises(SweepError) as err:
        load_sweep(p)
    from quadopt.ocp.spec import resolve_problem_path
    assert str(err.value).startswith(f"{p}: [grid]: 1 of 2 samples are invalid: sample 1 problem.time_fixed_s=-1; "
                                     f"first reason: {resolve_problem_path('hop-energy')}: key 'time.")


def test_a_sweep_by_name_and_the_unknown_names_listed(tmp_path):
    by_name = load_sweep("hop-mass-tw")  # problems/sweeps/hop-mass-tw.toml
    assert by_name.path.endswith("sweeps/hop-mass-tw.toml") and by_name.name == "hop-mass-tw"
    with pytest.raises(SweepError) as err:
        load_sweep("no-such-sweep")
    assert str(err.value) == "unknown sweep 'no-such-sweep'; known: hop-mass-tw, hop-monte-carlo, hop-tracking-monte-carlo"
    with pytest.raises(SweepError, match="sweep file not found"):
        load_sweep(tmp_path / "missing.toml")
    with pytest.raises(SweepError, match="^" + re.escape(str(tmp_path / "bad.toml"))):
        load_sweep(_write(tmp_path, 'problem = "hop\n', "bad.toml"))  # not TOML


def test_every_loader_message_of_the_top_table_in_full(tmp_path):
    top = ("compiled, description, grid, intervals, name, outputs, problem, random, schema_version, solver, "
           "tracking, warm_start")
    _sweep_fails(tmp_path, 'problem = "hop"\nzcolour = 1\nacolour = 2\n' + GRID, "acolour", f"one of {top}")
    _sweep_fails(tmp_path, 'problem = "hop"\n[grid]\n', "grid", "at least one parameter with a list of values")
    _sweep_fails(tmp_path, 'problem = "hop"\n[random]\nseed = 1\nvehicle.mass_kg = { uniform = [0.3, 0.4] }\n',
                 "random.samples", "an integer >= 1")
    _sweep_fails(tmp_path, 'problem = "hop"\n[random]\nseed = 1\nsamples = 2\nvehicle.mass_kg = 0.3\n',
                 "random.vehicle.mass_kg", "{ uniform = [low, high] } or { normal = [mean, std] }")
    one = load_sweep(_write(tmp_path, 'problem = "hop"\n[random]\nseed = 1\nsamples = 1\n'
                                      'vehicle.mass_kg = { uniform = [0.3, 0.4] }\n'))
    assert len(one.samples) == 1  # one sample is a sweep


def test_the_problems_vehicle_relative_to_the_problem_file_and_its_mistakes(tmp_path):
    from quadopt.ocp.spec import resolve_problem_path
    hop = tomllib.loads(open(resolve_problem_path("hop")).read())
    vehicle_text = open(load_vehicle("fpv250").path).read()
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "mine.toml").write_text(vehicle_text)
    (tmp_path / "p" / "hop.toml").write_text(toml_writer.dumps(dict(hop, vehicle="mine.toml")))
    s = load_sweep(_write(tmp_path, 'problem = "p/hop.toml"\n' + GRID))
    assert s.vehicle_path == str(tmp_path / "p" / "mine.toml")  # beside the problem, not the sweep
    (tmp_path / "mine.toml").write_text(vehicle_text.replace("0.340", "0.5"))  # a decoy beside the sweep
    assert load_sweep(_write(tmp_path, 'problem = "p/hop.toml"\n' + GRID)).vehicle_data["body"]["mass_kg"]["value"] == 0.340

    def fails(problem, start):
        (tmp_path / "p" / "q.toml").write_text(problem)
        p = _write(tmp_path, 'problem = "p/q.toml"\n' + GRID)
        with pytest.raises(SweepError) as err:
            load_sweep(p)
        assert str(err.value).startswith(start.format(p=p, q=tmp_path / "p" / "q.toml")), str(err.value)
    no_vehicle = dict(hop)
    del no_vehicle["vehicle"]
    fails(toml_writer.dumps(no_vehicle), "{p}: the problem's vehicle: unknown vehicle ''")
    fails(toml_writer.dumps(dict(hop, vehicle="nope.toml")), "{p}: the problem's vehicle: " + str(tmp_path / "p" / "nope.toml"))
    fails(toml_writer.dumps(dict(hop, vehicle=3)), "{p}: the problem's vehicle: ")
    fails('name = "q\n', "{q}: ")  # the problem file is not TOML


def test_loader_boundaries_and_the_files_it_reads(tmp_path):
    assert load_sweep(_write(tmp_path, 'problem = "hop"\nintervals = 2\n' + GRID)).intervals == 2  # the least grid
    _sweep_fails(tmp_path, 'problem = "hop"\n[tracking]\nrate_hz = 0\n[grid]\nmismatch.mass_scale = [1.1]\n',
                 "tracking.rate_hz", "a control rate > 0 Hz")
    # the problem's vehicle file is not TOML: named as such
    from quadopt.ocp.spec import resolve_problem_path
    hop = tomllib.loads(open(resolve_problem_path("hop")).read())
    (tmp_path / "v.toml").write_text('name = "v\n')
    (tmp_path / "p.toml").write_text(toml_writer.dumps(dict(hop, vehicle="v.toml")))
    with pytest.raises(SweepError, match="^" + re.escape(str(tmp_path / "v.toml"))):
        load_sweep(_write(tmp_path, 'problem = "p.toml"\n' + GRID))


def test_exactly_five_bad_samples_are_all_listed_and_the_first_reason_is_the_first_samples(tmp_path):
    p = _write(tmp_path, 'problem = "hop"\n[grid]\nvehicle.thrust_max_N = [-1.0, -2, -3, -4, -5]\n')
    with pytest.raises(SweepError) as err:
        load_sweep(p)
    msg = str(err.value)
    assert "5 of 5 samples are invalid" in msg and "sample 4 vehicle.thrust_max_N=-5; first reason: " in msg
    assert "more)" not in msg
    p = _write(tmp_path, 'problem = "hop"\n[grid]\nvehicle.mass_kg = [0.3, -1.0]\nvehicle.thrust_max_N = [-1.0, 2.0]\n')
    with pytest.raises(SweepError) as err:
        load_sweep(p)
    msg = str(err.value)  # samples 0 (thrust), 2 (both: the mass is read first), 3 (mass) are bad
    assert "3 of 4 samples are invalid" in msg and msg.split("first reason: ")[1].startswith(
        f"{load_vehicle('fpv250').path}: key 'motor.thrust_max_N")


@pytest.mark.parametrize("inputs, solver, grid, expected", [
    ("thrust", "ipopt", "vehicle.mass_kg = [0.3]\nvehicle.thrust_to_weight = [2.0]", "vehicle-parameters"),
    ("thrust", "ipopt", "vehicle.inertia_scale = [0.9]\nvehicle.torque_to_thrust_m = [0.01]", "vehicle-parameters"),
    ("thrust", "ipopt", "vehicle.mass_kg = [0.3]\nvehicle.arm_length_m = [0.12]", False),  # the rotor layout is code
    ("thrust", "ipopt", "problem.time_fixed_s = [2.0]", True),  # one vehicle: its numbers compiled in
    ("pwm", "ipopt", "vehicle.mass_kg = [0.3]", "vehicle-parameters"),
    ("pwm", "ipopt", "vehicle.thrust_to_weight = [2.0]", False),  # with rpm inputs the thrust limit sets the rpm range
    ("thrust", "fatrop", "vehicle.mass_kg = [0.3]", False),  # fatrop's own library holds the vehicle's numbers
])
def test_auto_compiles_with_runtime_vehicle_values_when_only_those_are_swept(tmp_path, inputs, solver, grid, expected):
    from quadopt.ocp.spec import resolve_problem_path
    text = resolve_problem_path("hop-energy").read_text()
    assert 'inputs = "thrust"' in text
    (tmp_path / "p.toml").write_text(text.replace('inputs = "thrust"', f'inputs = "{inputs}"'))
    s = load_sweep(_write(tmp_path, f'problem = "p.toml"\nsolver = "{solver}"\n[grid]\n{grid}\n'))
    assert s.compiled == expected


@pytest.mark.parametrize("study", ["[grid]\nvehicle.mass_kg = [0.3, 0.35]\n",
                                   "[tracking]\nrate_hz = 100.0\n[grid]\nmismatch.mass_scale = [1.1]\n"])
def test_a_bad_problem_no_sample_changes_is_refused_before_any_task(tmp_path, study):
    from quadopt.errors import ProblemError
    from quadopt.ocp.spec import resolve_problem_path
    text = open(resolve_problem_path("hop")).read()
    assert "guess_s = 2.0" in text
    (tmp_path / "bad.toml").write_text(text.replace("guess_s = 2.0", "guess_s = -1.0"))
    with pytest.raises(ProblemError, match="^" + re.escape(str(tmp_path / "bad.toml")) + ".*guess_s"):
        load_sweep(_write(tmp_path, 'problem = "bad.toml"\n' + study))


VEHICLE_AND_PROBLEM = ("vehicle.mass_kg, vehicle.thrust_max_N, vehicle.torque_to_thrust_m, vehicle.inertia_scale, "
                       "vehicle.arm_length_m, vehicle.thrust_to_weight, problem.time_fixed_s, problem.waypoint_tolerance_m")
MISMATCH = ("mismatch.mass_scale, mismatch.inertia_scale, mismatch.wind_north_N, mismatch.wind_east_N, "
            "mismatch.wind_down_N, mismatch.motor_tau_s (a tracking study varies the mismatch only)")
RANDOM = 'problem = "hop"\n[random]\nseed = 1\nsamples = 2\n'


@pytest.mark.parametrize("text, key, expected", [
    # an unknown parameter with a distribution is named as written, however TOML spells the key
    (RANDOM + '"vehicle.mass" = { uniform = [0.3, 0.4] }\n', "random.vehicle.mass", VEHICLE_AND_PROBLEM),
    (RANDOM + 'vehicle.mass = { normal = [0.3, 0.01] }\n', "random.vehicle.mass", VEHICLE_AND_PROBLEM),
    (RANDOM + '[random.vehicle]\nmass = { uniform = [0.3, 0.4] }\n', "random.vehicle.mass", VEHICLE_AND_PROBLEM),
    (RANDOM + 'vehicle.mass_kg = { uniform = [0.3, 0.4] }\nvehicle.mas_kg = { uniform = [0.3, 0.4] }\n',
     "random.vehicle.mas_kg", VEHICLE_AND_PROBLEM),
    ('problem = "hop"\n[tracking]\n[random]\nseed = 1\nsamples = 2\nmismatch.mass = { uniform = [0.9, 1.1] }\n',
     "random.mismatch.mass", MISMATCH),
    # the grid names its unknown parameters the same way, also one given a distribution by mistake
    ('problem = "hop"\n[grid]\n"vehicle.mass" = [0.3]\n', "grid.vehicle.mass", VEHICLE_AND_PROBLEM),
    ('problem = "hop"\n[grid.vehicle]\nmass = [0.3]\n', "grid.vehicle.mass", VEHICLE_AND_PROBLEM),
    ('problem = "hop"\n[grid]\nvehicle.mass = { uniform = [0.3, 0.4] }\n', "grid.vehicle.mass", VEHICLE_AND_PROBLEM),
])
def test_an_unknown_parameter_is_named_as_written_with_the_known_ones(tmp_path, text, key, expected):
    _sweep_fails(tmp_path, text, key, f"a parameter among {expected}")


def test_a_known_parameter_given_a_distribution_in_a_grid_is_asked_for_a_list(tmp_path):
    _sweep_fails(tmp_path, 'problem = "hop"\n[grid]\nvehicle.mass_kg = { uniform = [0.3, 0.4] }\n',
                 "grid.vehicle.mass_kg", "a non-empty list of numbers")


def _problem_and_vehicle(tmp_path, problem_edit=lambda t: t, vehicle_edit=lambda t: t):
    """hop-energy beside a copy of the fpv250 file (p.toml, v.toml), each text edited."""
    from quadopt.ocp.spec import resolve_problem_path
    text = resolve_problem_path("hop-energy").read_text()
    assert 'vehicle = "fpv250"' in text
    (tmp_path / "v.toml").write_text(vehicle_edit(open(load_vehicle("fpv250").path).read()))
    (tmp_path / "p.toml").write_text(problem_edit(text.replace('vehicle = "fpv250"', 'vehicle = "v.toml"')))


@pytest.mark.parametrize("inputs, grid, expected", [
    # thrust or wrench inputs: the thrust limit only bounds u, a runtime value of the C code
    ("wrench", "vehicle.thrust_to_weight = [2.0]", "vehicle-parameters"),
    ("wrench", "vehicle.thrust_max_N = [2.0]", "vehicle-parameters"),
    (None, "vehicle.thrust_to_weight = [2.0]", "vehicle-parameters"),  # no `inputs` key: thrust, the default
    # rotor-speed inputs: the thrust limit sets the rpm range in code
    ("pwm", "vehicle.thrust_max_N = [2.0]", False),
    ("omega_sq", "vehicle.thrust_max_N = [2.0]", False),
    ("omega_sq", "vehicle.mass_kg = [0.3]\nvehicle.inertia_scale = [1.1]\nvehicle.torque_to_thrust_m = [0.01]",
     "vehicle-parameters"),  # every runtime value at once
    ("thrust", "vehicle.mass_kg = [0.3]\nvehicle.inertia_scale = [1.1]\nvehicle.torque_to_thrust_m = [0.01]\n"
     "vehicle.thrust_max_N = [2.0]\nvehicle.thrust_to_weight = [2.0]", "vehicle-parameters"),
])
def test_auto_compiled_by_the_problems_inputs(tmp_path, inputs, grid, expected):
    def edit(text):
        assert 'inputs = "thrust"\n' in text
        return text.replace('inputs = "thrust"\n', f'inputs = "{inputs}"\n' if inputs else "")
    _problem_and_vehicle(tmp_path, edit)
    assert load_sweep(_write(tmp_path, f'problem = "p.toml"\n[grid]\n{grid}\n')).compiled == expected


def test_auto_keeps_an_inertia_with_products_on_the_vm_when_it_is_scaled(tmp_path):
    """The runtime inputs are the inertia's diagonal: a vehicle with products of inertia scaled by a
    sweep needs its off-diagonal terms in code, so 'auto' picks the VM; a diagonal one, or one not
    scaled, keeps the runtime inputs."""
    diagonal = "[321862.60e-9, 305825.42e-9, 576255.87e-9]"
    full = "[[321862.60e-9, 1e-6, 0.0], [1e-6, 305825.42e-9, 0.0], [0.0, 0.0, 576255.87e-9]]"

    def compiled(inertia, grid):
        _problem_and_vehicle(tmp_path, vehicle_edit=lambda t: t.replace(diagonal, inertia))
        s = load_sweep(_write(tmp_path, f'problem = "p.toml"\n[grid]\n{grid}\n'))
        assert np.asarray(parse_vehicle(s.vehicle_data, s.vehicle_path).inertia_kg_m2)[0, 1] == (
            1e-6 if inertia == full else 0.0)
        return s.compiled
    assert compiled(full, "vehicle.inertia_scale = [1.1]") is False
    assert compiled(full, "vehicle.inertia_scale = [1.1]\nvehicle.mass_kg = [0.3]") is False
    assert compiled(full, "vehicle.mass_kg = [0.3]") == "vehicle-parameters"  # the inertia is not swept
    assert compiled(diagonal, "vehicle.inertia_scale = [1.1]") == "vehicle-parameters"


def test_a_bad_vehicle_file_of_an_inertia_sweep_is_refused_naming_the_file_and_key(tmp_path):
    _problem_and_vehicle(tmp_path, vehicle_edit=lambda t: t.replace("electrical_efficiency = { value = 0.7",
                                                                    "electrical_efficiency = { value = 1.7"))
    with pytest.raises(QuadoptError) as err:
        load_sweep(_write(tmp_path, 'problem = "p.toml"\n[grid]\nvehicle.inertia_scale = [1.1]\n'))
    assert f"{tmp_path / 'v.toml'}: key 'motor.electrical_efficiency'" in str(err.value)


def test_a_problem_key_every_sample_replaces_is_not_checked_as_written(tmp_path):
    # hop-energy's time is fixed at a factor of the hop's optimum: a bad factor, but each sample sets the time
    _problem_and_vehicle(tmp_path, lambda t: t.replace("factor = 2.0", "factor = -2.0"))
    from quadopt.errors import ProblemError
    with pytest.raises(ProblemError, match="factor"):
        load_sweep(_write(tmp_path, 'problem = "p.toml"\n[grid]\nvehicle.mass_kg = [0.3]\n'))  # as written: refused
    s = load_sweep(_write(tmp_path, 'problem = "p.toml"\n[grid]\nproblem.time_fixed_s = [2.0, 3.0]\n'))
    assert [x["problem.time_fixed_s"] for x in s.samples] == [2.0, 3.0]


def test_a_toml_date_in_a_value_every_sample_replaces_still_gives_task_keys(tmp_path):
    # TOML dates are not JSON: the key hashes them as text rather than failing on a value no task uses
    _problem_and_vehicle(tmp_path, lambda t: t.replace("factor = 2.0", "factor = 1979-05-27"))
    s = load_sweep(_write(tmp_path, 'problem = "p.toml"\n[grid]\nproblem.time_fixed_s = [2.0]\nvehicle.mass_kg = [0.3]\n'))
    keys = [t["key"] for t in s.tasks()]
    assert len(keys) == 1 and re.fullmatch("[0-9a-f]{20}", keys[0])


def test_a_vehicle_without_the_inertia_a_sweep_scales_is_one_error_naming_the_key(tmp_path):
    # compiled = false and a problem value swept: the samples' check is the first to read the vehicle
    _problem_and_vehicle(tmp_path, vehicle_edit=lambda t: re.sub(r"inertia_kg_m2 = .*\n", "", t))
    p = _write(tmp_path, 'problem = "p.toml"\ncompiled = false\n[grid]\nvehicle.inertia_scale = [1.1]\n'
                         'problem.time_fixed_s = [2.0]\n')
    with pytest.raises(SweepError) as err:
        load_sweep(p)
    assert str(err.value).startswith(f"{p}: [grid]: 1 of 1 samples are invalid: sample 0 vehicle.inertia_scale=1.1, "
                                     f"problem.time_fixed_s=2; first reason: {tmp_path / 'v.toml'}: key 'body.inertia_kg_m2'")
