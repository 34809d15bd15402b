"""Problem files: every shipped file loads; mistakes name the file, the key and the expectation."""

import pickle
import re
from pathlib import Path

import pytest

from quadopt.errors import ProblemError
from quadopt.ocp.spec import list_problems, load_problem, parse_problem

BASE = {
    "schema_version": 1, "name": "t", "description": "test", "vehicle": "fpv250",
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
    (_with(model="euler999"), "model", "one of"),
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
