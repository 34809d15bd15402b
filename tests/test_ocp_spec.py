"""Problem files: every shipped file loads; mistakes name the file, the key and the expectation."""

import pickle
import re
from pathlib import Path

import pytest

from quadopt.errors import ProblemError
from quadopt.ocp.spec import list_problems, load_problem, parse_problem

BASE = {
    "schema_version": 2, "name": "t", "description": "test", "vehicle": "fpv250",
    "initial": {"hover": True, "position_m": [0, 0, 0]},
    "final": {"hover": True, "position_m": [1, 0, 0]},
}


def _with(**changes):
    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    d.update(changes)
    return d


def test_shipped_problems_load_and_pickle():
    names = set(list_problems())
    assert {"hop", "hop-energy", "climb", "flip", "recover"} <= names
    for name in names:
        spec = load_problem(name)
        assert pickle.loads(pickle.dumps(spec)) == spec


@pytest.mark.parametrize("data, key, words", [
    (_with(colour="red"), "colour", "unknown key"),
    (_with(grid={"intervals": "many"}), "grid.intervals", "integer"),
    (_with(grid={"intervals": 100, "step": 2}), "grid.step", "unknown key"),
    (_with(bounds={"phi": [1.0, -1.0]}), "bounds.phi", "inconsistent bounds"),
    (_with(bounds={"x": [-1.0, 0.5]}), "final", "inconsistent bounds"),  # final x = 1 outside
    (_with(time={"free": True, "min_s": 5.0, "max_s": 1.0}), "time.max_s", "inconsistent bounds"),
    (_with(vehicle="no-such-vehicle"), "vehicle", "existing vehicle"),
    ({k: v for k, v in BASE.items() if k != "vehicle"}, "vehicle", "missing"),
    (_with(attitude="euler999"), "attitude", "one of"),
    (_with(schema_version=1, model="euler999"), "model", "one of"),
    (_with(objective={"time": -1.0}), "objective.time", ">= 0"),
    (_with(initial={"hover": True, "position_m": [0, 0]}), "initial.position_m", "3 numbers"),
    (_with(final={"states": {"nope": 1.0}}), "final.states.nope", "a state"),
    (_with(time={"fixed_s": 2.0}), "objective.time", "free final time"),
])
def test_bad_problem_files_name_file_key_expectation(data, key, words):
    with pytest.raises(ProblemError) as e:
        parse_problem(data, "bad.toml")
    msg = str(e.value)
    assert msg.startswith("bad.toml: key "), msg
    assert f"'{key}'" in msg and words in msg, msg


def test_degrees_are_converted_only_in_deg_keys():
    spec = parse_problem(_with(bounds={"p_deg": [-180.0, 180.0]}), "x.toml")
    (name, lo, hi), = spec.bounds
    assert name == "p" and hi == pytest.approx(3.141592653589793)


def test_unknown_problem_lists_the_known_ones():
    with pytest.raises(ProblemError, match="known: .*hop"):
        load_problem("no-such-problem")


def test_one_bound_per_state_and_no_motion_at_hover(tmp_path):
    from quadopt.errors import ProblemError
    from quadopt.ocp.spec import load_problem
    base = (Path(__file__).resolve().parents[1] / "problems" / "hop.toml").read_text()
    f = tmp_path / "twice.toml"
    f.write_text(base.replace("[bounds]\n", "[bounds]\nphi_deg = [-10.0, 10.0]\n"))
    with pytest.raises(ProblemError, match=re.escape(f"{f}: key 'bounds.phi") + ".*one bound per state"):
        load_problem(f)
    f = tmp_path / "moving.toml"
    f.write_text(base.replace("[final]\n", "[final]\nstates = { w = 1.0 }\n"))
    with pytest.raises(ProblemError, match=re.escape(f"{f}: key 'final.states.w'") + ".*hover"):
        load_problem(f)
    f = tmp_path / "deg.toml"
    f.write_text(base.replace("[bounds]\n", "[bounds]\nr_deg = [10.0, -10.0]\n"))
    with pytest.raises(ProblemError, match=re.escape("key 'bounds.r_deg'") + r".*\[10.0, -10.0\]"):
        load_problem(f)


def test_every_shipped_problem_keeps_its_name():
    """The problem name is what `quadopt solve NAME` reports and where it writes (results/solve/NAME):
    parsing later sections must not overwrite it (a bounds loop once did: 'hop' became 'theta')."""
    for name, path in list_problems().items():
        spec = load_problem(path)
        assert spec.name == name == path.stem


# ---- schema versions: `model` (version 1) became `attitude` (version 2) ---------------------------
HOP = (Path(__file__).resolve().parents[1] / "problems" / "hop.toml").read_text()


def _v1(text: str) -> str:
    assert 'schema_version = 2' in text and 'attitude = "euler123"' in text
    return text.replace("schema_version = 2", "schema_version = 1").replace('attitude = "euler123"', 'model = "quaternion"')


def test_version_2_file_loads_without_a_notice(tmp_path, capsys):
    f = tmp_path / "v2.toml"
    f.write_text(HOP.replace('attitude = "euler123"', 'attitude = "quaternion"')
                 .replace("[bounds]\nphi = [-1.3, 1.3]\ntheta = [-1.3, 1.3]", "[bounds]"))
    spec = load_problem(f)
    assert spec.attitude == "quaternion" and spec.model == "quaternion"  # model: the old name, kept readable
    assert capsys.readouterr().err == ""


def test_version_1_file_loads_with_a_one_line_notice(tmp_path, capsys):
    f = tmp_path / "v1.toml"
    f.write_text(_v1(HOP).replace("[bounds]\nphi = [-1.3, 1.3]\ntheta = [-1.3, 1.3]", "[bounds]"))
    spec = load_problem(f)
    assert spec.attitude == "quaternion"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"warning: {f}: schema_version = 1 is deprecated")
    assert "'model'" in err and "'attitude'" in err and "schema_version = 2" in err
    load_problem(f)  # once per file and process
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("version", [1, 2])
def test_files_mixing_model_and_attitude_are_refused(version):
    with pytest.raises(ProblemError, match=r"^bad.toml: key 'model': expected only one of 'model' .* and "
                                           r"'attitude'"):
        parse_problem(_with(schema_version=version, model="euler123", attitude="euler123"), "bad.toml")


def test_each_version_has_its_own_key():
    with pytest.raises(ProblemError, match=r"^bad.toml: key 'model': expected 'attitude' \(schema_version 2 renamed"):
        parse_problem(_with(model="euler123"), "bad.toml")
    with pytest.raises(ProblemError, match=r"^bad.toml: key 'attitude': expected schema_version = 2"):
        parse_problem(_with(schema_version=1, attitude="euler123"), "bad.toml")
    for v in (0, 3, True, "2"):
        with pytest.raises(ProblemError, match=r"^bad.toml: key 'schema_version': expected 1 or 2"):
            parse_problem(_with(schema_version=v), "bad.toml")


def test_defaults_are_the_declared_ones():
    """A spec built from the fewest keys carries the ProblemSpec defaults, which are the schema's."""
    from quadopt.ocp.spec import ProblemSpec
    spec = parse_problem(BASE, "x.toml")
    bare = ProblemSpec(name="t", description="test", path="x.toml", vehicle=spec.vehicle)
    for f in ("attitude", "inputs", "intervals", "integrator", "substeps", "free_time", "time_guess_s",
              "time_min_s", "time_max_s", "objective", "guess_roll_turns"):
        assert getattr(spec, f) == getattr(bare, f), f
    assert (spec.attitude, spec.intervals, spec.time_min_s, spec.time_max_s) == ("euler123", 100, 0.05, 60.0)


# ---- boundaries of the time, bound and weight checks -------------------------------------------
@pytest.mark.parametrize("time, ok", [
    ({"free": True, "min_s": 1.0, "max_s": 3.0, "guess_s": 1.0}, True),  # guess at min_s
    ({"free": True, "min_s": 1.0, "max_s": 3.0, "guess_s": 3.0}, True),  # guess at max_s
    ({"free": True, "min_s": 1.0, "max_s": 3.0, "guess_s": 0.999}, "time.guess_s"),
    ({"free": True, "min_s": 1.0, "max_s": 3.0, "guess_s": 3.001}, "time.guess_s"),
    ({"free": True, "min_s": 2.0, "max_s": 2.0, "guess_s": 2.0}, "time.max_s"),  # empty interval
    ({"free": True, "min_s": 0.0, "guess_s": 1.0}, "time.min_s"),  # positive, not >= 0
    ({"free": True, "min_s": 1e-9, "guess_s": 1.0}, True),
    ({"fixed_s": 0.0}, "time.fixed_s"),
    ({"fixed_s": -1.0}, "time.fixed_s"),
    ({"free": False}, "time"),
    ({"free": True, "fixed_s": 2.0}, "time"),
    ({"fixed_s": 2.0, "fixed_from": {"problem": "hop"}}, "time.fixed_from"),
    ({"fixed_from": {"problem": "hop", "factor": 0.0}}, "time.fixed_from.factor"),
    ({"fixed_from": {"factor": 2.0}}, "time.fixed_from.problem"),
    ({"fixed_from": {"problem": "t"}}, "time.fixed_from.problem"),  # itself
])
def test_time_boundaries(time, ok):
    data = _with(time=time, objective={"time": 1.0} if "fixed_s" not in time and "fixed_from" not in time
                 else {"effort": 1.0})
    if ok is True:
        parse_problem(data, "x.toml")
        return
    with pytest.raises(ProblemError, match=rf"^bad.toml: key '{re.escape(ok)}': expected "):
        parse_problem(data, "bad.toml")


@pytest.mark.parametrize("bounds, ok", [
    ({"y": [0.0, 0.0]}, True),  # lower == upper: a fixed state (y = 0 at both ends)
    ({"phi": [0.5, 0.49]}, "bounds.phi"),
    ({"phi": [-1.0, 1.0], "phi_deg": [-10.0, 10.0]}, "bounds.phi_deg"),
    ({"phi": [-1.0]}, "bounds.phi"),
    ({"phi": [-1.0, "x"]}, "bounds.phi[1]"),
    ({"phi": [-1.0, float("inf")]}, "bounds.phi[1]"),
    ({"speed_m_s": 0.0}, "bounds.speed_m_s"),
    ({"speed_m_s": 1e-6}, True),
    ({"x": [0.0, 1.0]}, True),  # final x = 1 on the upper bound
    ({"x": [0.0, 0.999]}, "final"),
    ({"qw": [0.0, 1.0]}, "bounds.qw"),  # not a state of euler123
])
def test_bound_boundaries(bounds, ok):
    if ok is True:
        parse_problem(_with(bounds=bounds), "x.toml")
        return
    with pytest.raises(ProblemError, match=rf"^bad.toml: key '{re.escape(ok)}': expected "):
        parse_problem(_with(bounds=bounds), "bad.toml")


@pytest.mark.parametrize("objective, ok", [
    ({"time": 0.0, "effort": 1e-12}, True),
    ({"time": 0.0}, "objective"),
    ({"time": 0.0, "energy": 0.0, "effort": 0.0}, "objective"),
    ({"time": -1e-12, "effort": 1.0}, "objective.time"),
    ({"time": True}, "objective.time"),
    ({"time": float("nan")}, "objective.time"),
    ({"speed": 1.0}, "objective.speed"),
])
def test_weight_boundaries(objective, ok):
    if ok is True:
        assert parse_problem(_with(objective=objective), "x.toml").weight("effort") == 1e-12
        return
    with pytest.raises(ProblemError, match=rf"^bad.toml: key '{re.escape(ok)}': expected "):
        parse_problem(_with(objective=objective), "bad.toml")


@pytest.mark.parametrize("grid, key", [({"intervals": 1}, "grid.intervals"), ({"intervals": 2.0}, "grid.intervals"),
                                       ({"substeps": 0}, "grid.substeps"), ({"integrator": "rk9"}, "grid.integrator")])
def test_grid_boundaries(grid, key):
    parse_problem(_with(grid={"intervals": 2, "substeps": 1}), "x.toml")
    with pytest.raises(ProblemError, match=rf"^bad.toml: key '{re.escape(key)}': expected "):
        parse_problem(_with(grid=grid), "bad.toml")


def test_a_broken_version_1_file_shows_only_its_error(tmp_path, capsys):
    f = tmp_path / "v1.toml"
    f.write_text(_v1(HOP).replace("[grid]\n", "[grid]\ncolour = 1\n"))
    with pytest.raises(ProblemError, match="grid.colour"):
        load_problem(f)
    assert capsys.readouterr().err == ""
