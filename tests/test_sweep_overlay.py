"""Sweep overlays (quadopt.sweep.overlay): each swept value lands in the vehicle or problem key it
names, as the module docstring defines it, and nothing else in the files changes."""

import copy
import hashlib
import math
import os
import re
import tomllib

import numpy as np
import pytest

from quadopt.errors import ProblemError, VehicleError
from quadopt.ocp.spec import parse_problem, resolve_problem_path
from quadopt.sweep import overlay
from quadopt.vehicle import load_vehicle, parse_vehicle

G = 9.80665  # the fpv250 file's gravity


def _toml(path):
    return tomllib.loads(open(path).read())


@pytest.fixture
def fpv250():
    path = str(load_vehicle("fpv250").path)
    return _toml(path), path


def _problem(name):
    path = str(resolve_problem_path(name))
    return _toml(path), path


def test_the_parameter_names_are_the_documented_ones():
    assert overlay.PARAMETERS == (
        "vehicle.mass_kg", "vehicle.thrust_max_N", "vehicle.torque_to_thrust_m", "vehicle.inertia_scale",
        "vehicle.arm_length_m", "vehicle.thrust_to_weight", "problem.time_fixed_s", "problem.waypoint_tolerance_m")


@pytest.mark.parametrize("key, section", [("mass_kg", "body"), ("thrust_max_N", "motor"),
                                          ("torque_to_thrust_m", "motor")])
def test_a_file_key_gets_the_value_and_keeps_its_source(fpv250, key, section):
    base, path = fpv250
    before = copy.deepcopy(base)
    data = overlay.vehicle_data(base, {f"vehicle.{key}": 0.5, "problem.time_fixed_s": 3.0, "mismatch.mass_scale": 2})
    assert base == before  # the base dict is not touched
    expected = copy.deepcopy(base)
    expected[section][key]["value"] = 0.5  # the source text stays: it still says what the key is
    assert data == expected and type(data[section][key]["value"]) is float
    assert getattr(parse_vehicle(data, path), key) == 0.5


def test_a_key_the_file_lacks_is_added_saying_where_it_comes_from(fpv250):
    base, path = fpv250
    del base["motor"]["torque_to_thrust_m"]
    with pytest.raises(VehicleError, match="motor.torque_to_thrust_m"):
        parse_vehicle(base, path)  # required: the file alone is refused
    data = overlay.vehicle_data(base, {"vehicle.torque_to_thrust_m": 0.02})
    assert data["motor"]["torque_to_thrust_m"] == {"value": 0.02, "assumption": "set by a sweep"}
    v = parse_vehicle(data, path)
    assert v.torque_to_thrust_m == 0.02 and v.provenance["motor.torque_to_thrust_m"] == "ASSUMPTION: set by a sweep"
    # a section the dict lacks altogether is created
    assert overlay.vehicle_data({}, {"vehicle.mass_kg": 1}) == {
        "body": {"mass_kg": {"value": 1.0, "assumption": "set by a sweep"}}}
    assert overlay.vehicle_data({}, {"vehicle.thrust_max_N": 2}) == {
        "motor": {"thrust_max_N": {"value": 2.0, "assumption": "set by a sweep"}}}


def test_no_vehicle_parameter_leaves_the_vehicle_as_it_is(fpv250):
    base, _ = fpv250
    assert overlay.vehicle_data(base, {"problem.time_fixed_s": 3.0, "mismatch.mass_scale": 1.1}) == base
    assert overlay.vehicle_data(base, {}) == base


@pytest.mark.parametrize("inertia", [[1e-3, 2e-3, 2.5e-3], [[1e-3, 1e-4, 0.0], [1e-4, 2e-3, 0.0], [0.0, 0.0, 2.5e-3]]])
def test_inertia_scale_multiplies_the_whole_matrix(fpv250, inertia):
    base, path = fpv250
    base["body"]["inertia_kg_m2"]["value"] = inertia
    J0 = parse_vehicle(base, path).inertia_kg_m2
    data = overlay.vehicle_data(base, {"vehicle.inertia_scale": 1.5})
    np.testing.assert_allclose(parse_vehicle(data, path).inertia_kg_m2, 1.5 * J0, rtol=1e-15)
    assert np.shape(data["body"]["inertia_kg_m2"]["value"]) == np.shape(inertia)  # diagonal or matrix, as written
    expected = copy.deepcopy(base)
    del expected["body"]["inertia_kg_m2"], data["body"]["inertia_kg_m2"]
    assert data == expected  # nothing else changed


def test_arm_length_puts_every_rotor_at_that_distance_from_the_z_axis_in_the_same_direction(fpv250):
    base, path = fpv250
    base["rotors"][1]["position_m"] = [0.06, 0.08, -0.01]  # off-axis, 0.1 m out, 1 cm above: the shape is kept
    data = overlay.vehicle_data(base, {"vehicle.arm_length_m": 0.2})
    for old, new in zip(base["rotors"], data["rotors"]):
        (x, y, z), (nx, ny, nz) = old["position_m"], new["position_m"]
        assert math.hypot(nx, ny) == pytest.approx(0.2, rel=1e-15) and nz == z
        assert math.atan2(ny, nx) == pytest.approx(math.atan2(y, x), abs=1e-15)
        assert {k: v for k, v in new.items() if k != "position_m"} == {k: v for k, v in old.items() if k != "position_m"}
    assert data["rotors"][1]["position_m"] == pytest.approx([0.12, 0.16, -0.01], rel=1e-15)
    assert {k: v for k, v in data.items() if k != "rotors"} == {k: v for k, v in base.items() if k != "rotors"}
    assert parse_vehicle(data, path).rotors[1].position_m == pytest.approx([0.12, 0.16, -0.01])
    # a rotor on the z axis has no direction to scale along: refused by the loader, not put anywhere
    base["rotors"][0]["position_m"] = [0.0, 0.0, 0.0]
    x, y, z = overlay.vehicle_data(base, {"vehicle.arm_length_m": 0.2})["rotors"][0]["position_m"]
    assert math.isnan(x) and math.isnan(y) and z == 0.0
    assert overlay.vehicle_data({}, {"vehicle.arm_length_m": 0.2}) == {}  # no rotors, nothing to move


def test_thrust_to_weight_sets_the_thrust_limit_from_the_mass_after_the_samples_mass(fpv250):
    base, path = fpv250
    data = overlay.vehicle_data(base, {"vehicle.thrust_to_weight": 2.5})
    assert data["motor"]["thrust_max_N"]["value"] == pytest.approx(2.5 * 0.340 * G / 4, rel=1e-15)
    v = parse_vehicle(overlay.vehicle_data(base, {"vehicle.thrust_to_weight": 2.5, "vehicle.mass_kg": 0.5}), path)
    assert v.thrust_max_N == pytest.approx(2.5 * 0.5 * G / 4, rel=1e-15)  # the sample's mass, in either order
    v = parse_vehicle(overlay.vehicle_data(base, {"vehicle.mass_kg": 0.5, "vehicle.thrust_to_weight": 2.5}), path)
    assert v.n_rotors * v.thrust_max_N / (v.mass_kg * v.gravity_m_s2) == pytest.approx(2.5, rel=1e-15)
    six = copy.deepcopy(base)
    six["rotors"] += copy.deepcopy(base["rotors"][:2])  # six rotors share the weight
    assert overlay.vehicle_data(six, {"vehicle.thrust_to_weight": 2.0})["motor"]["thrust_max_N"]["value"] == pytest.approx(
        2.0 * 0.340 * G / 6, rel=1e-15)
    plain = {"body": {"mass_kg": 0.3, "gravity_m_s2": 10.0}}  # plain numbers, no rotors: one rotor's share
    assert overlay.vehicle_data(plain, {"vehicle.thrust_to_weight": 2.0})["motor"] == {
        "thrust_max_N": {"value": pytest.approx(6.0, rel=1e-15), "assumption": "set by a sweep"}}


def test_a_fixed_time_replaces_the_problems_time_table(fpv250):
    base, path = _problem("hop-energy")
    assert base["time"] == {"fixed_from": {"problem": "hop", "factor": 2.0}}
    before = copy.deepcopy(base)
    data = overlay.problem_data(base, {"problem.time_fixed_s": 3, "vehicle.mass_kg": 0.5})
    assert base == before
    assert data["time"] == {"fixed_s": 3.0} and type(data["time"]["fixed_s"]) is float
    assert {k: v for k, v in data.items() if k != "time"} == {k: v for k, v in base.items() if k != "time"}
    spec = parse_problem(data, path)
    assert not spec.free_time and spec.time_fixed_s == 3.0
    assert overlay.problem_data(base, {"vehicle.mass_kg": 0.5, "mismatch.mass_scale": 1.1}) == base


def test_a_waypoint_tolerance_reaches_every_waypoint_and_nothing_else():
    base, path = _problem("race")
    assert len(base["waypoints"]) > 2
    data = overlay.problem_data(base, {"problem.waypoint_tolerance_m": 0.2})
    for old, new in zip(base["waypoints"], data["waypoints"], strict=True):
        assert new == dict(old, tolerance_m=0.2)
    assert base["waypoints"][0]["tolerance_m"] == 0.3  # not touched
    assert {k: v for k, v in data.items() if k != "waypoints"} == {k: v for k, v in base.items() if k != "waypoints"}
    assert {w.tolerance_m for w in parse_problem(data, path).waypoints} == {0.2}
    assert overlay.problem_data({"name": "x"}, {"problem.waypoint_tolerance_m": 0.2}) == {"name": "x"}  # none to change


def test_check_refuses_a_bad_sample_with_the_loaders_message(fpv250):
    vehicle, vehicle_path = fpv250
    problem, problem_path = _problem("hop-energy")
    overlay.check(vehicle, vehicle_path, problem, problem_path, {"vehicle.mass_kg": 0.5, "problem.time_fixed_s": 2.0})
    with pytest.raises(VehicleError, match="^" + re.escape(f"{vehicle_path}: key 'body.mass_kg'")):
        overlay.check(vehicle, vehicle_path, problem, problem_path, {"vehicle.mass_kg": -0.5})
    with pytest.raises(ProblemError, match="^" + re.escape(f"{problem_path}: key 'time.")):
        overlay.check(vehicle, vehicle_path, problem, problem_path, {"problem.time_fixed_s": -1.0})
    # each loader checks what the sample changes (the unchanged file is checked once by the sweep loader)
    overlay.check({}, vehicle_path, problem, problem_path, {"problem.time_fixed_s": 2.0})
    overlay.check(vehicle, vehicle_path, {}, problem_path, {"vehicle.mass_kg": 0.5})
    with pytest.raises(ProblemError, match="^" + re.escape(problem_path)):
        overlay.check_problem({}, problem_path)
    overlay.check_problem(problem, problem_path)


def test_materialise_writes_the_changed_vehicle_to_a_content_named_file_once(tmp_path, fpv250):
    vehicle, vehicle_path = fpv250
    problem, problem_path = _problem("hop-energy")
    params = {"vehicle.mass_kg": 0.5, "problem.time_fixed_s": 2.5}
    folder = tmp_path / "new" / "v"  # its parent is new too
    spec, v = overlay.materialise(vehicle, vehicle_path, problem, problem_path, params, folder=str(folder))
    files = list(folder.iterdir())
    assert len(files) == 1 and spec.vehicle == str(files[0])
    f = files[0]
    assert re.fullmatch(r"fpv250-[0-9a-f]{16}", f.stem) and f.suffix == ".toml"
    assert f.stem.endswith(hashlib.sha256(f.read_bytes()).hexdigest()[:16])  # named by its content
    assert tomllib.loads(f.read_text()) == overlay.vehicle_data(vehicle, params)  # the file is the overlaid data
    assert v == load_vehicle(f) and v.mass_kg == 0.5 and v.path == str(f)
    assert spec.time_fixed_s == 2.5
    assert spec == parse_problem(overlay.problem_data(problem, params), problem_path).with_changes(vehicle=str(f))
    stat = os.stat(f)
    again, _ = overlay.materialise(vehicle, vehicle_path, problem, problem_path, params, folder=str(folder))
    assert again.vehicle == str(f) and (os.stat(f).st_ino, os.stat(f).st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    other, _ = overlay.materialise(vehicle, vehicle_path, problem, problem_path, {"vehicle.mass_kg": 0.6},
                                   folder=str(folder))
    assert other.vehicle != str(f) and len(list(folder.iterdir())) == 2


def test_materialise_defaults_to_the_temp_folder_and_keeps_the_problems_vehicle_when_none_is_swept(tmp_path, monkeypatch,
                                                                                                  fpv250):
    vehicle, vehicle_path = fpv250
    problem, problem_path = _problem("hop-energy")
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    spec, v = overlay.materialise(vehicle, vehicle_path, problem, problem_path, {"vehicle.mass_kg": 0.45})
    assert v.mass_kg == 0.45 and os.path.dirname(spec.vehicle) == str(tmp_path / "quadopt-sweep-vehicles")
    spec, v = overlay.materialise({}, "", problem, problem_path, {"problem.time_fixed_s": 2.5}, folder=str(tmp_path / "n"))
    assert v is None and spec == parse_problem(overlay.problem_data(problem, {"problem.time_fixed_s": 2.5}), problem_path)
    assert spec.vehicle == str(load_vehicle("fpv250").path) and not (tmp_path / "n").exists()  # nothing written


def test_a_value_the_overlay_reads_missing_or_malformed_is_named_by_the_loader(fpv250):
    """A sample scales or reads a key of the file (the inertia, the gravity, the rotor positions, the
    waypoints): when that key is missing or malformed, the loader's message names it, not a KeyError."""
    vehicle, vehicle_path = fpv250
    problem, problem_path = _problem("race")

    def refused(error, key, vehicle=vehicle, problem=problem, **params):
        params = {k.replace("__", "."): v for k, v in params.items()}
        path = problem_path if error is ProblemError else vehicle_path
        with pytest.raises(error, match="^" + re.escape(f"{path}: key '{key}")):
            overlay.check(vehicle, vehicle_path, problem, problem_path, params)
    no_inertia, no_gravity, short_rotor = copy.deepcopy(vehicle), copy.deepcopy(vehicle), copy.deepcopy(vehicle)
    del no_inertia["body"]["inertia_kg_m2"]
    del no_gravity["body"]["gravity_m_s2"]
    short_rotor["rotors"][2]["position_m"] = [0.1, 0.0]
    refused(VehicleError, "body.inertia_kg_m2", vehicle=no_inertia, vehicle__inertia_scale=1.1)  # a KeyError
    refused(VehicleError, "body.gravity_m_s2", vehicle=no_gravity, vehicle__thrust_to_weight=2.0)
    refused(VehicleError, "rotors[3]", vehicle=short_rotor, vehicle__arm_length_m=0.1)  # a ValueError (unpacking)
    not_a_table = dict(problem, waypoints=[3] + problem["waypoints"][1:])
    refused(ProblemError, "waypoints[0]", problem=not_a_table, problem__waypoint_tolerance_m=0.2)  # a TypeError


def test_an_inertia_given_as_text_is_refused_by_the_loader_before_any_task(fpv250):
    """TOML text is not a number, though numpy reads "3e-4" as one: the vehicle loader refuses it,
    so a sweep scaling it is refused at its check, naming the key (not one error row per task)."""
    vehicle, vehicle_path = fpv250
    problem, problem_path = _problem("hop")
    text = copy.deepcopy(vehicle)
    text["body"]["inertia_kg_m2"]["value"] = [str(v) for v in vehicle["body"]["inertia_kg_m2"]["value"]]
    for params in ({"vehicle.inertia_scale": 1.1}, {"vehicle.mass_kg": 0.5}):
        with pytest.raises(VehicleError, match="^" + re.escape(f"{vehicle_path}: key 'body.inertia_kg_m2': expected "
                                                               "3 diagonal entries or a 3x3 matrix of numbers")):
            overlay.check(text, vehicle_path, problem, problem_path, params)


def test_an_overlay_that_fails_on_a_file_the_loader_accepts_is_a_defect_and_raises_as_one():
    """The loader names a missing or malformed key; if it accepts the file the overlay could not
    read, that is a defect of the overlay: its own exception, not a message blaming the file."""
    def apply(base, params):
        raise KeyError("inertia_kg_m2")

    def refuse(base, path):
        raise ProblemError(f"{path}: key 'time': expected a table")

    with pytest.raises(ProblemError, match=r"^p.toml: key 'time': expected a table$"):
        overlay._applied(apply, refuse, {}, "p.toml", {"problem.time_fixed_s": 3})
    with pytest.raises(KeyError, match="inertia_kg_m2"):
        overlay._applied(apply, lambda base, path: None, {}, "v.toml", {"vehicle.mass_kg": 1})
    assert overlay._applied(lambda b, p: {"applied": p}, refuse, {}, "p.toml", {"x": 1}) == {"applied": {"x": 1}}
