"""Problem files: every shipped file loads; mistakes name the file, the key and the expectation."""

import math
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


# ---- what the loader returns, read back against the file, and its remaining branches ----------------
# (tools/mutation.sh ocp/spec). Defaults are the ones the module docstring documents.
ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ["hop", "hop-energy", "climb", "flip", "recover", "slalom", "circuit", "circuit-energy"]


def _expected_boundary(raw: dict) -> dict:
    angles = [raw.get(k) for k in ("roll_deg", "pitch_deg", "yaw_deg")]
    euler = None
    if raw.get("hover") or any(a is not None for a in angles):
        euler = tuple(math.radians(a or 0.0) for a in angles)
    if raw.get("yaw_free"):
        euler = (euler or (0.0, 0.0, 0.0))[:2] + (None,)
    free = lambda v: None if v is None else tuple(None if e == "free" else float(e) for e in v)  # noqa: E731
    return dict(hover=raw.get("hover", False), position_m=free(raw.get("position_m")),
                velocity_m_s=free(raw.get("velocity_m_s")), euler_rad=euler, yaw_free=raw.get("yaw_free", False),
                quaternion=free(raw.get("quaternion")), states=tuple(raw.get("states", {}).items()))


@pytest.mark.parametrize("name", [n for n in SHIPPED if (ROOT / "problems" / f"{n}.toml").exists()])
def test_shipped_problems_hold_what_their_files_say(name):
    import dataclasses
    import tomllib
    raw = tomllib.loads((ROOT / "problems" / f"{name}.toml").read_text())
    spec = load_problem(name)
    grid, time, guess = raw.get("grid", {}), raw.get("time", {}), raw.get("guess", {})
    assert (spec.name, spec.description) == (raw["name"], raw["description"])
    assert spec.vehicle == str(ROOT / "models" / f"{raw['vehicle']}.toml")
    assert (spec.attitude, spec.inputs) == (raw.get("attitude", "euler123"), raw.get("inputs", "thrust"))
    assert (spec.intervals, spec.integrator, spec.substeps) == (
        grid.get("intervals", 100), grid.get("integrator", "rk4"), grid.get("substeps", 1))
    fixed = "fixed_s" in time or "fixed_from" in time
    assert spec.free_time is time.get("free", not fixed)
    assert (spec.time_min_s, spec.time_max_s) == (time.get("min_s", 0.05), time.get("max_s", 60.0))
    assert spec.time_guess_s == time.get("fixed_s", time.get("guess_s", 2.0))
    assert spec.time_fixed_s == time.get("fixed_s")
    ff = time.get("fixed_from")
    assert spec.time_fixed_from == (None if ff is None else (ff["problem"], ff.get("factor", 1.0)))
    assert dict(spec.objective) == raw.get("objective", {"time": 1.0})
    for term in ("time", "energy", "effort"):
        assert spec.weight(term) == raw.get("objective", {"time": 1.0}).get(term, 0.0)
    for end in ("initial", "final"):
        assert dataclasses.asdict(getattr(spec, end)) == _expected_boundary(raw.get(end, {})), end
    bounds = {k: v for k, v in raw.get("bounds", {}).items() if k != "speed_m_s"}
    assert {n: (lo, hi) for n, lo, hi in spec.bounds} == {
        (k[:-4] if k.endswith("_deg") else k): tuple(math.radians(e) if k.endswith("_deg") else e for e in v)
        for k, v in bounds.items()}
    assert spec.speed_max_m_s == raw.get("bounds", {}).get("speed_m_s")
    assert dict(spec.rotation_rad) == {k[0]: math.radians(v) for k, v in raw.get("rotation", {}).items()}
    assert (spec.guess_roll_turns, spec.guess_pitch_turns) == (guess.get("roll_turns", 0.0),
                                                               guess.get("pitch_turns", 0.0))
    assert [(w.position_m, w.tolerance_m) for w in spec.waypoints] == [
        (tuple(w["position_m"]), w.get("tolerance_m", 0.1)) for w in raw.get("waypoints", [])]
    assert [(o.kind, o.center_m, o.radius_m, o.margin_m) for o in spec.obstacles] == [
        (o["kind"], tuple(o["center_m"]), o["radius_m"], o.get("margin_m", 0.0)) for o in raw.get("obstacles", [])]
    assert spec.thrust_reserve == raw.get("thrust_reserve", 0.0)


def _whole(data, key, expected):
    with pytest.raises(ProblemError) as e:
        parse_problem(data, "bad.toml")
    assert str(e.value) == f"bad.toml: key '{key}': expected {expected}"


def test_boundary_angles_hover_and_yaw_free():
    b = parse_problem(_with(initial={"roll_deg": 90.0}), "x.toml").initial
    assert b.euler_rad == (math.pi / 2, 0.0, 0.0) and not b.hover and b.position_m is None
    b = parse_problem(_with(initial={"hover": True}), "x.toml").initial
    assert b.euler_rad == (0.0, 0.0, 0.0)  # hover: level
    assert parse_problem(_with(initial={"position_m": [1, "free", 2]}), "x.toml").initial.euler_rad is None
    b = parse_problem(_with(final={"yaw_free": True}), "x.toml").final
    assert b.euler_rad == (0.0, 0.0, None) and b.yaw_free
    b = parse_problem(_with(final={"yaw_free": True, "pitch_deg": -45.0}), "x.toml").final
    assert b.euler_rad == (0.0, -math.pi / 4, None)
    b = parse_problem(_with(initial={"velocity_m_s": [1.0, "free", 0], "states": {"x": 2, "p": 0.5}}), "x.toml").initial
    assert b.velocity_m_s == (1.0, None, 0.0) and b.states == (("x", 2.0), ("p", 0.5))
    # A position state is not motion: hover with x given is fine, and a zero rate is at rest.
    b = parse_problem(_with(initial={"hover": True, "states": {"x": 3.0, "q": 0.0}}), "x.toml").initial
    assert b.states == (("x", 3.0), ("q", 0.0))


def test_boundary_errors_in_full():
    _whole(_with(initial={"hover": True, "velocity_m_s": [0, 0, 0]}), "initial.velocity_m_s",
           "no velocity with hover = true (hover means at rest)")
    _whole(_with(final={"yaw_free": True, "yaw_deg": 0.0}), "final.yaw_deg", "no yaw_deg together with yaw_free = true")
    _whole(_with(initial={"hover": True, "states": {"r": -0.5}}), "initial.states.r",
           "0 with hover = true (hover means at rest), got r = -0.5")
    _whole(_with(initial={"states": {"u": "fast"}}), "initial.states.u", "a finite number, got 'fast'")
    q = {"attitude": "quaternion", "bounds": {}}
    _whole(_with(**q, initial={"quaternion": [1.0, 0.0, 0.0, 0.75]}), "initial.quaternion",
           "a unit quaternion (norm is 1.25)")
    _whole(_with(**q, initial={"quaternion": [1.0, 0, 0, 0], "roll_deg": 0.0}), "initial.quaternion",
           "either a quaternion or roll/pitch/yaw angles, not both")
    _whole(_with(**q, final={"quaternion": [1.0, 0, 0, 0], "yaw_free": True}), "final.quaternion",
           "either a quaternion or roll/pitch/yaw angles, not both")
    _whole(_with(final={"quaternion": [1.0, 0, 0, 0]}), "final.quaternion",
           'attitude = "quaternion" (or give roll/pitch/yaw_deg)')
    _whole(_with(initial={"states": {"qw": 1.0}}), "initial.states.qw",
           "a state of the euler123 model: x, y, z, u, v, w, phi, theta, psi, p, q, r")
    # A unit quaternion to 1e-6 (six printed digits) is accepted; 1e-5 off is not.
    h = math.sqrt(0.5)
    spec = parse_problem(_with(**q, initial={"quaternion": [h, 0.0, h * (1 + 5e-7), 0.0]}), "x.toml")
    assert spec.initial.quaternion == (h, 0.0, h * (1 + 5e-7), 0.0)
    with pytest.raises(ProblemError, match="initial.quaternion"):
        parse_problem(_with(**q, initial={"quaternion": [h, 0.0, h * (1 + 2e-5), 0.0]}), "x.toml")


def test_conditions_must_lie_inside_the_bounds():
    _whole(_with(bounds={"theta_deg": [-10.0, 10.0]}, initial={"pitch_deg": 20.0}), "initial",
           "conditions inside [bounds]: theta = 0.349066 is outside [-0.174533, 0.174533] (inconsistent bounds)")
    _whole(_with(bounds={"w": [-1.0, 1.0]}, final={"states": {"w": 2.0}}), "final",
           "conditions inside [bounds]: w = 2 is outside [-1, 1] (inconsistent bounds)")
    _whole(_with(bounds={"z": [-5.0, -1.0]}), "initial",
           "conditions inside [bounds]: z = 0 is outside [-5, -1] (inconsistent bounds)")
    # A free component is not a condition; a bound that holds both ends is consistent.
    parse_problem(_with(bounds={"z": [-5.0, -1.0]}, initial={"position_m": [0, 0, "free"]},
                        final={"position_m": [1, 0, -2]}), "x.toml")


def test_time_tables():
    spec = parse_problem(_with(time={"fixed_s": 2.5}, objective={"effort": 1.0}), "x.toml")
    assert (spec.free_time, spec.time_fixed_s, spec.time_guess_s, spec.time_fixed_from) == (False, 2.5, 2.5, None)
    spec = parse_problem(_with(time={"fixed_from": {"problem": "hop"}}, objective={"energy": 1.0}), "x.toml")
    assert (spec.free_time, spec.time_fixed_from, spec.time_fixed_s) == (False, ("hop", 1.0), None)
    spec = parse_problem(_with(time={"free": True, "guess_s": 3.0, "max_s": 9.0}), "x.toml")
    assert (spec.free_time, spec.time_guess_s, spec.time_min_s, spec.time_max_s) == (True, 3.0, 0.05, 9.0)
    assert parse_problem(_with(), "x.toml").free_time is True  # no [time]: free
    _whole(_with(time={"free": False}, objective={"effort": 1.0}), "time",
           "either free = true or one of fixed_s / fixed_from")
    _whole(_with(time={"fixed_s": 2.0, "fixed_from": {"problem": "hop"}}, objective={"effort": 1.0}),
           "time.fixed_from", "only one of fixed_s and fixed_from")
    _whole(_with(time={"min_s": 3.0, "max_s": 2.0}), "time.max_s",
           "a number greater than time.min_s = 3.0 (inconsistent bounds)")
    _whole(_with(time={"guess_s": 70.0}), "time.guess_s", "a number in [min_s, max_s] = [0.05, 60.0], got 70.0")
    # A fixed time needs no guess inside [min_s, max_s]: the guess is the fixed time.
    assert parse_problem(_with(time={"fixed_s": 70.0}, objective={"effort": 1.0}), "x.toml").time_guess_s == 70.0
    _whole(_with(time={"fixed_from": {"problem": "t"}}, objective={"effort": 1.0}), "time.fixed_from.problem",
           "another problem than this one")
    with pytest.raises(ProblemError) as e:
        parse_problem(_with(time={"fixed_from": {"problem": "nope"}}, objective={"effort": 1.0}), "bad.toml")
    assert str(e.value).startswith("bad.toml: key 'time.fixed_from.problem': expected the name of an existing "
                                   "problem (unknown problem 'nope'")
    # Fixed time with a time weight next to another positive weight is a legal (if odd) sum.
    parse_problem(_with(time={"fixed_s": 2.0}, objective={"time": 1.0, "effort": 1.0}), "x.toml")


def test_objective_rotation_guess_and_reserve():
    spec = parse_problem(_with(objective={"energy": 2.0, "effort": 0.0}), "x.toml")
    assert spec.objective == (("energy", 2.0), ("effort", 0.0)) and spec.weight("time") == 0.0
    _whole(_with(objective={"time": 0.0}), "objective", "at least one positive weight among time, energy, effort")
    q = {"attitude": "quaternion", "bounds": {}}
    spec = parse_problem(_with(**q, rotation={"q_deg": -720.0, "r_deg": 90.0}), "x.toml")
    assert spec.rotation_rad == (("q", -4 * math.pi), ("r", math.pi / 2))
    _whole(_with(rotation={"p_deg": 360.0}), "rotation",
           'attitude = "quaternion" (large rotations need the quaternion model)')
    spec = parse_problem(_with(guess={"roll_turns": 1.0, "pitch_turns": -2.0}), "x.toml")
    assert (spec.guess_roll_turns, spec.guess_pitch_turns) == (1.0, -2.0)
    assert parse_problem(_with(thrust_reserve=0.49), "x.toml").thrust_reserve == 0.49
    _whole(_with(thrust_reserve=0.5), "thrust_reserve",
           "a number in [0, 0.5): the share of the thrust range kept for the tracker, got 0.5")


def test_bound_names_per_attitude_model():
    spec = parse_problem(_with(attitude="euler121", bounds={"theta1_deg": [-90.0, 90.0], "speed_m_s": 5.0},
                               initial={"position_m": [0, 0, 0]}, final={"position_m": [1, 0, 0]}), "x.toml")
    assert spec.bounds == (("theta1", -math.pi / 2, math.pi / 2),) and spec.speed_max_m_s == 5.0
    spec = parse_problem(_with(attitude="quaternion", bounds={"qw": [0.0, 1.0], "r_deg": [-180.0, 180.0]}), "x.toml")
    assert spec.bounds == (("qw", 0.0, 1.0), ("r", -math.pi, math.pi))
    with pytest.raises(ProblemError, match=r"^bad.toml: key 'bounds.qw_deg': expected one of \["):
        parse_problem(_with(attitude="quaternion", bounds={"qw_deg": [0.0, 1.0]}), "bad.toml")
    with pytest.raises(ProblemError, match=r"^bad.toml: key 'bounds.phi': expected one of \["):
        parse_problem(_with(attitude="quaternion", bounds={"phi": [0.0, 1.0]}), "bad.toml")
    _whole(_with(bounds={"phi": [1.0, -1.0]}), "bounds.phi",
           "[lower, upper] with lower <= upper (got [1.0, -1.0]: inconsistent bounds)")
    _whole(_with(bounds={"phi_deg": [-1.0, 1.0], "phi": [-1.0, 1.0]}), "bounds.phi",
           "one bound per state (bounds.phi and bounds.phi_deg both given)")


def test_waypoints_and_obstacles():
    spec = parse_problem(_with(waypoints=[{"position_m": [1, 2, -3]}, {"position_m": [0, 0, -1], "tolerance_m": 0.5}],
                               obstacles=[{"kind": "sphere", "center_m": [1, 0, -1], "radius_m": 0.5},
                                          {"kind": "cylinder", "center_m": [2, 1], "radius_m": 0.3, "margin_m": 0.1}]),
                         "x.toml")
    assert [(w.position_m, w.tolerance_m) for w in spec.waypoints] == [((1.0, 2.0, -3.0), 0.1), ((0.0, 0.0, -1.0), 0.5)]
    assert spec.obstacles[0].kind == "sphere" and spec.obstacles[0].center_m == (1.0, 0.0, -1.0)
    assert (spec.obstacles[0].radius_m, spec.obstacles[0].margin_m) == (0.5, 0.0)
    assert (spec.obstacles[1].kind, spec.obstacles[1].center_m, spec.obstacles[1].margin_m) == ("cylinder", (2.0, 1.0), 0.1)
    _whole(_with(waypoints=[{"position_m": [1, 2, 3]}, {"tolerance_m": 0.5}]), "waypoints[1].position_m",
           "a list of 3 numbers (m, NED) (missing key)")
    _whole(_with(obstacles=[{"kind": "cylinder", "center_m": [1, 2, 3], "radius_m": 0.5}]), "obstacles[0].center_m",
           "a list of 2 numbers [x, y] of the vertical axis (no z) (m), got [1, 2, 3]")
    _whole(_with(obstacles=[{"kind": "sphere", "center_m": [1, 2], "radius_m": 0.5}]), "obstacles[0].center_m",
           "a list of 3 numbers [x, y, z] of the centre (m), got [1, 2]")
    _whole(_with(obstacles=[{"kind": "cube", "center_m": [1, 2, 3], "radius_m": 0.5}]), "obstacles[0].kind",
           "one of sphere, cylinder, got 'cube'")
    _whole(_with(obstacles=[{"kind": "sphere", "center_m": [1, 2, 3], "radius_m": 0.0}]), "obstacles[0].radius_m",
           "a positive finite number (m), got 0.0")
    _whole(_with(obstacles=[{"kind": "sphere", "center_m": [1, 2, 3], "radius_m": 1.0, "margin_m": -0.1}]),
           "obstacles[0].margin_m", "a finite number >= 0 (m), got -0.1")
    _whole(_with(obstacles=[{"kind": "sphere", "center_m": [1, 2, 3], "radius_m": 1.0, "colour": 1}]),
           "obstacles[0].colour", "one of ['center_m', 'kind', 'margin_m', 'radius_m'] (unknown key)")


def test_top_level_and_version_errors_in_full(tmp_path, monkeypatch):
    with pytest.raises(ProblemError) as e:
        parse_problem([1, 2], "bad.toml")
    assert str(e.value) == "bad.toml: key '': expected a table of keys"
    _whole(_with(schema_version=3), "schema_version", "1 or 2 (the current version), got 3")
    _whole(_with(name="a\\b"), "name", "a name without path separators ('/' or '\\') and not '.' or '..' "
                                       "(it names the results folder), got 'a\\\\b'")
    spec = parse_problem(_with(schema_version=1, model="quaternion", bounds={}), "v1.toml")
    assert spec.attitude == spec.model == "quaternion"
    with pytest.raises(ProblemError, match=r"^bad.toml: key 'grid.integrator': expected a known integrator \(.*rk9"):
        parse_problem(_with(grid={"integrator": "rk9"}), "bad.toml")
    spec = parse_problem(_with(grid={"intervals": 7, "integrator": "heun", "substeps": 2}, inputs="wrench"), "x.toml")
    assert (spec.intervals, spec.integrator, spec.substeps, spec.inputs) == (7, "heun", 2, "wrench")
    assert spec.with_changes(intervals=9).intervals == 9 and spec.intervals == 7


def test_vehicle_paths_and_problem_folders(tmp_path, monkeypatch):
    (tmp_path / "v").mkdir()
    text = (ROOT / "models" / "fpv250.toml").read_text().replace('"fpv250"', '"mine"')
    (tmp_path / "v" / "mine.toml").write_text(text)
    problem = tmp_path / "p.toml"
    problem.write_text(HOP.replace('vehicle = "fpv250"', 'vehicle = "v/mine.toml"'))
    assert load_problem(problem).vehicle == str(tmp_path / "v" / "mine.toml")  # next to the problem file
    (tmp_path / "v" / "broken.toml").write_text(text.replace("value = 0.340", "value = -0.340"))
    problem.write_text(HOP.replace('vehicle = "fpv250"', 'vehicle = "v/broken.toml"'))
    with pytest.raises(ProblemError) as e:
        load_problem(problem)
    msg = str(e.value)
    assert msg.startswith(f"{problem}: key 'vehicle': expected an existing vehicle that loads (") and "body.mass_kg" in msg
    # Problems are found by name in $QUADOPT_PROBLEMS first, and a shadowed file is listed after it.
    from quadopt.ocp.spec import list_problem_files
    (tmp_path / "hop.toml").write_text(HOP)
    monkeypatch.setenv("QUADOPT_PROBLEMS", str(tmp_path))
    assert list_problems()["hop"] == tmp_path / "hop.toml"
    files = list_problem_files()["hop"]
    assert files[0] == tmp_path / "hop.toml" and files[-1] == ROOT / "problems" / "hop.toml"
    assert load_problem("hop").path == str(tmp_path / "hop.toml")


def test_a_speed_bound_keeps_the_state_bounds_after_it_and_bad_toml_is_a_problem_error(tmp_path):
    spec = parse_problem(_with(bounds={"speed_m_s": 5.0, "phi": [-1.0, 1.0], "r_deg": [-2.0, 2.0]}), "x.toml")
    assert spec.speed_max_m_s == 5.0 and [n for n, _, _ in spec.bounds] == ["phi", "r"]
    f = tmp_path / "broken.toml"
    f.write_text("name = = 1")
    with pytest.raises(ProblemError, match="^" + re.escape(f"{f}: not valid TOML")):
        load_problem(f)


def test_version_messages_in_full():
    _whole(_with(schema_version=1, model="euler123", attitude="euler123"), "model",
           "only one of 'model' (schema_version 1) and 'attitude' (schema_version 2): both name the attitude model")
    _whole(_with(model="euler123"), "model",
           "'attitude' (schema_version 2 renamed 'model' to 'attitude'; the vehicle is the key 'vehicle')")
    _whole(_with(schema_version=1, attitude="euler123"), "attitude",
           "schema_version = 2 for the key 'attitude' (version-1 files call it 'model')")


def test_a_vehicle_file_next_to_the_problem_and_a_name_that_is_not_a_file(tmp_path, monkeypatch):
    text = (ROOT / "models" / "fpv250.toml").read_text().replace('"fpv250"', '"mine"')
    (tmp_path / "mine.toml").write_text(text)
    problem = tmp_path / "p.toml"
    problem.write_text(HOP.replace('vehicle = "fpv250"', 'vehicle = "mine.toml"'))
    monkeypatch.chdir(ROOT)  # not the problem's folder: the file is found next to the problem
    assert load_problem(problem).vehicle == str(tmp_path / "mine.toml")
    # A plain name is a vehicle name even when a file of that name lies next to the problem.
    (tmp_path / "fpv250").write_text("not a vehicle")
    problem.write_text(HOP)
    assert load_problem(problem).vehicle == str(ROOT / "models" / "fpv250.toml")


def test_a_table_without_a_file_is_named_dict_and_fixed_time_minimum_time_in_full():
    assert parse_problem(_with()).path == "<dict>"
    with pytest.raises(ProblemError, match=r"^<dict>: key 'colour': expected "):
        parse_problem(_with(colour="red"))
    _whole(_with(time={"fixed_s": 2.0}), "objective.time",
           "a free final time (time is fixed, so minimum time is meaningless)")


def test_rotation_and_guess_keys_are_named_with_their_table():
    q = {"attitude": "quaternion", "bounds": {}}
    _whole(_with(**q, rotation={"x_deg": 1.0}), "rotation.x_deg", "one of ['p_deg', 'q_deg', 'r_deg'] (unknown key)")
    _whole(_with(**q, rotation={"p_deg": "360"}), "rotation.p_deg", "a finite number (deg), got '360'")
    _whole(_with(guess={"yaw_turns": 1.0}), "guess.yaw_turns", "one of ['pitch_turns', 'roll_turns'] (unknown key)")
    _whole(_with(guess={"roll_turns": "1"}), "guess.roll_turns", "a finite number, got '1'")


@pytest.mark.parametrize("kind_name", ["euler123", "euler121", "quaternion"])
def test_boundary_attitudes_are_the_euler_123_rotation_in_each_kinds_states(kind_name):
    """A fully given boundary attitude (roll, pitch, yaw) becomes the states of the kind whose DCM
    is the Euler 123 one; a free angle (None) stays a free state only where one state is that angle
    alone (Euler 123); elsewhere it frees no single state: None."""
    import numpy as np

    from quadopt.attitude import attitude_kind
    from quadopt.ocp.spec import attitude_states
    from quadopt.rotations import euler123_to_dcm

    kind = attitude_kind(kind_name)
    for e in [(0.1, -0.4, 2.5), (0, 0, 0), (-1.2, 0.3, -3.0)]:
        a = attitude_states(kind, e)
        assert a is not None and a.shape == (kind.size,) and a.dtype == np.float64
        np.testing.assert_allclose(np.asarray(kind.dcm(a), float), np.asarray(euler123_to_dcm(e), float), atol=1e-12)
    partial = [(0.1, None, 0.3), (None, None, None), (None, 0.2, 0.3), (0.1, 0.2, None)]
    for e in partial:
        a = attitude_states(kind, e)
        if kind_name == "euler123":  # each state is one angle: free exactly where the angle is
            assert np.array_equal(np.isnan(a), [v is None for v in e])
            assert all(a[i] == v for i, v in enumerate(e) if v is not None)
        if a is None:
            continue
        # the states it fixes are those no value of the free angles changes, and it frees the others
        for fill in (-1.0, 0.4, 2.0):
            full = attitude_states(kind, [fill if v is None else v for v in e])
            np.testing.assert_allclose(a[~np.isnan(a)], full[~np.isnan(a)], atol=1e-12)
    if kind_name == "quaternion":  # every component depends on every angle
        assert all(attitude_states(kind, e) is None for e in partial)
    if kind_name == "euler121":  # its angles all depend on the yaw
        assert attitude_states(kind, (0.1, 0.2, None)) is None and attitude_states(kind, (None,) * 3) is None


def test_the_gate_margin_is_read_from_the_file():
    assert parse_problem(_with(gate_margin_m=0.07), "p.toml").gate_margin_m == 0.07
