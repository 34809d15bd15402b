"""Vehicle files: the shipped ones load, and each kind of mistake gets its own clear error."""

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from quadopt.errors import VehicleError
from quadopt.vehicle import list_vehicles, load_vehicle, parse_vehicle

MODELS = Path(__file__).resolve().parent.parent / "models"


def _fpv250() -> dict:
    return tomllib.loads((MODELS / "fpv250.toml").read_text())


def test_shipped_vehicles_load_with_provenance():
    names = list_vehicles()
    assert {"fpv250", "fpv250x"} <= set(names)
    for path in names.values():
        v = load_vehicle(path)
        assert v.n_rotors == 4
        assert all(text.strip() for text in v.provenance.values())


def test_fpv250_matches_seed_table_2_2():
    v = load_vehicle("fpv250")
    assert v.mass_kg == pytest.approx(0.340)
    assert np.diag(v.inertia_kg_m2) == pytest.approx([321862.60e-9, 305825.42e-9, 576255.87e-9])
    arms = [np.hypot(*r.position_m[:2]) for r in v.rotors]
    assert arms == pytest.approx([0.088388] * 4)
    # Assumptions are labelled as such, not passed off as sources.
    assert v.provenance["motor.torque_to_thrust_m"].startswith("ASSUMPTION")


def _mutate(path, value):
    data = _fpv250()
    node = data
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


BAD_FILES = [
    (("body", "colour"), {"value": 1, "source": "x"}, r"body\.colour.*unknown key"),
    (("body", "mass_kg"), KeyError, r"body\.mass_kg.*missing key"),
    (("body", "mass_kg"), {"value": -0.34, "source": "x"}, r"body\.mass_kg.*positive"),
    (("body", "mass_kg"), {"value": "heavy", "source": "x"}, r"body\.mass_kg.*finite number"),
    (("body", "mass_kg"), {"value": 0.34}, r"body\.mass_kg.*'source' or an 'assumption'"),
    (("body", "mass_kg"), 0.34, r"body\.mass_kg.*value = "),
    (("body", "inertia_kg_m2"), {"value": [1e-4, -1e-4, 1e-4], "source": "x"}, r"inertia.*positive-definite"),
    (("body", "inertia_kg_m2"), {"value": [[1e-4, 1e-5, 0], [0, 1e-4, 0], [0, 0, 1e-4]], "source": "x"},
     r"inertia.*symmetric"),
    (("body", "inertia_kg_m2"), {"value": [1e-4, 1e-4, 5e-4], "source": "x"}, r"triangle inequality"),
    (("motor", "thrust_min_N"), {"value": 3.0, "source": "x"}, r"thrust_min_N.*less than"),
    (("rotors",), [], r"rotors.*at least 4"),
    (("schema_version",), 7, r"schema_version"),
]


# ids without backslashes: mutmut passes the ids back to pytest, which cannot find an escaped one
@pytest.mark.parametrize("path,value,message", BAD_FILES, ids=[m.replace("\\", "") for *_, m in BAD_FILES])
def test_each_bad_file_gets_its_own_error(path, value, message):
    with pytest.raises(VehicleError, match=message) as err:
        parse_vehicle(_mutate(path, value), "bad.toml")
    assert str(err.value).startswith("bad.toml: key ")


def test_bad_rotor_entries():
    data = _fpv250()
    data["rotors"][1]["spin"] = "sideways"
    with pytest.raises(VehicleError, match=r"rotors\[2\]\.spin"):
        parse_vehicle(data)
    data = _fpv250()
    data["rotors"][2]["position_m"] = [0.1, 0.2]
    with pytest.raises(VehicleError, match=r"rotors\[3\]\.position_m"):
        parse_vehicle(data)
    data = _fpv250()  # all rotors on one line cannot make a pitching moment
    for r in data["rotors"]:
        r["position_m"] = [0.0, r["position_m"][1] or 0.05, 0.0]
    with pytest.raises(VehicleError, match=r"rank 4"):
        parse_vehicle(data)


def test_unknown_name_and_bad_toml(tmp_path):
    with pytest.raises(VehicleError, match="unknown vehicle 'nope'; known: .*fpv250"):
        load_vehicle("nope")
    bad = tmp_path / "broken.toml"
    bad.write_text("mass = = 3")
    with pytest.raises(VehicleError, match=re.escape(str(bad)) + ": not valid TOML"):
        load_vehicle(bad)


def test_cli_exits_2_with_one_line_on_a_bad_file(tmp_path):
    bad = tmp_path / "neg.toml"
    bad.write_text((MODELS / "fpv250.toml").read_text().replace("value = 0.340", "value = -0.340"))
    proc = subprocess.run([sys.executable, "-m", "quadopt", "model", "show", str(bad)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "body.mass_kg" in proc.stderr
    assert "Traceback" not in proc.stderr


# Eq. 2.38 at zero airspeed for the fpv250's 5x3 in propeller, by hand: T = K_RPM2 * rpm^2.
K_RPM2 = 4.392399e-8 * 5**3.5 / 3**0.5 * 4.23333e-4 * 3
FPV250_WEIGHT_N = 0.340 * 9.80665


def _variant(tmp_path, name, *replacements) -> Path:
    """A copy of models/fpv250.toml with each (old, new) text replaced once."""
    text = (MODELS / "fpv250.toml").read_text()
    for old, new in replacements:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _show(path, *flags):
    return subprocess.run([sys.executable, "-m", "quadopt", "model", "show", str(path), *flags],
                          capture_output=True, text=True)


def test_pwm_map_must_rise_and_hold_the_thrust_range(tmp_path):
    rpm_max = (2.35359 / K_RPM2) ** 0.5  # rpm at thrust_max_N, i.e. at pwm_max (about 16,170)
    path = _variant(tmp_path, "fast_idle", ("rpm_at_pwm_min = { value = 0.0", "rpm_at_pwm_min = { value = 20000.0"))
    with pytest.raises(VehicleError) as err:
        load_vehicle(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: key 'motor.rpm_at_pwm_min': expected less than ") and msg.endswith("got 20000")
    assert float(re.search(r"less than ([0-9.]+) rpm", msg).group(1)) == pytest.approx(rpm_max, rel=1e-5)
    # An idle speed below the top is fine, but then thrusts below the idle thrust have no pulse width.
    idle_thrust = K_RPM2 * 3000.0**2
    path = _variant(tmp_path, "idle", ("rpm_at_pwm_min = { value = 0.0", "rpm_at_pwm_min = { value = 3000.0"))
    with pytest.raises(VehicleError, match=re.escape(f"{path}: key 'motor.thrust_min_N': expected at least ")) as err:
        load_vehicle(path)
    assert float(re.search(r"at least ([0-9.e-]+) N", str(err.value)).group(1)) == pytest.approx(idle_thrust, rel=1e-5)
    path = _variant(tmp_path, "idle_ok", ("rpm_at_pwm_min = { value = 0.0", "rpm_at_pwm_min = { value = 3000.0"),
                    ("thrust_min_N = { value = 0.0", f"thrust_min_N = {{ value = {idle_thrust:.6g}"))
    assert load_vehicle(path).rpm_at_pwm_min == 3000.0
    # pwm range the wrong way round: the message gives the limit and the value.
    path = _variant(tmp_path, "pwm", ("pwm_max_us = { value = 2000.0", "pwm_max_us = { value = 900.0"))
    with pytest.raises(VehicleError, match=re.escape(
            f"{path}: key 'motor.pwm_min_us': expected less than motor.pwm_max_us = 900, got 1000")):
        load_vehicle(path)


def test_vehicle_that_cannot_hover_loads_but_model_show_warns(tmp_path):
    path = _variant(tmp_path, "weak", ("thrust_max_N = { value = 2.35359", "thrust_max_N = { value = 0.5"))
    load_vehicle(path)  # a what-if file is legal
    ratio = 4 * 0.5 / FPV250_WEIGHT_N  # 0.60
    # Linear map from 0 rpm at 1000 us to the rpm of 0.5 N at 2000 us; T ~ rpm^2.
    hover_pwm = 1000.0 + 1000.0 * (FPV250_WEIGHT_N / 4 / 0.5) ** 0.5  # about 2291 us
    proc = _show(path)
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and str(path) in warnings[0] and "cannot hover" in warnings[0]
    assert f"thrust-to-weight {ratio:.2f} < 1" in warnings[0] and "outside the motor range" in warnings[0]
    pwm_line = next(line for line in proc.stdout.splitlines() if line.strip().startswith("hover_pwm_us"))
    assert float(pwm_line.split()[1]) == pytest.approx(hover_pwm, rel=1e-5) and "OUTSIDE" in pwm_line
    report = json.loads(_show(path, "--json").stdout)
    assert len(report["warnings"]) == 1 and "cannot hover" in report["warnings"][0]
    assert "hover_pwm_us" in report["out_of_range"] and "hover_rpm" in report["out_of_range"]
    # The shipped vehicle hovers: no warning, nothing flagged.
    ok = json.loads(_show("fpv250", "--json").stdout)
    assert ok["warnings"] == [] and ok["out_of_range"] == {}
    assert 1000.0 < ok["derived"]["hover_pwm_us"] < 2000.0


def test_model_show_adds_no_citation_outside_the_repo(tmp_path):
    """The wording model show adds itself (labels, warnings, errors) cites only shipped material;
    citations in a vehicle file's own source strings are the file's business."""
    text = re.sub(r'(source|assumption|description) = "[^"]*"', r'\1 = "x"', (MODELS / "fpv250.toml").read_text())
    plain = tmp_path / "plain.toml"
    plain.write_text(text)
    weak = tmp_path / "weak.toml"
    weak.write_text(text.replace("value = 2.35359", "value = 0.5"))
    fast = tmp_path / "fast.toml"
    fast.write_text(text.replace("rpm_at_pwm_min = { value = 0.0", "rpm_at_pwm_min = { value = 20000.0"))
    for path in (plain, weak, fast):
        for flags in ((), ("--json",)):
            proc = _show(path, *flags)
            assert "DESIGN" not in proc.stdout + proc.stderr, path


# ---- parsed values and every error branch of the loader (mutation run: tools/mutation.sh vehicle) ----
SECTION_ATTR = {("propeller", "diameter_in"): "propeller_diameter_in", ("propeller", "pitch_in"): "propeller_pitch_in"}


def _message(data, path="bad.toml") -> str:
    with pytest.raises(VehicleError) as err:
        parse_vehicle(data, path)
    return str(err.value)


def _expect(data, key, expected):
    """The whole one-line message: file, key, the expectation (and what was found, when given)."""
    assert _message(data) == f"bad.toml: key '{key}': expected {expected}"


@pytest.mark.parametrize("name", ["fpv250", "fpv250x"])
def test_every_value_and_source_of_the_file_is_what_the_vehicle_holds(name):
    """Read back against the TOML text itself: each quantity, its provenance, every rotor."""
    raw = tomllib.loads((MODELS / f"{name}.toml").read_text())
    v = parse_vehicle(raw, f"{name}.toml")
    assert (v.name, v.description, v.path) == (raw["name"], raw["description"], f"{name}.toml")
    n_quantities = 0
    for section in ("body", "propeller", "motor"):
        for key, entry in raw[section].items():
            value = getattr(v, SECTION_ATTR.get((section, key), key))
            if key == "inertia_kg_m2":
                assert np.array_equal(value, np.diag(entry["value"]))
            else:
                assert value == entry["value"], key
            expected = entry["source"] if "source" in entry else "ASSUMPTION: " + entry["assumption"]
            assert v.provenance[f"{section}.{key}"] == expected
            n_quantities += 1
    assert [r.position_m for r in v.rotors] == [tuple(r["position_m"]) for r in raw["rotors"]]
    assert [r.spin for r in v.rotors] == [r["spin"] for r in raw["rotors"]]
    assert [v.provenance[f"rotors[{i}]"] for i in (1, 2, 3, 4)] == [r["source"] for r in raw["rotors"]]
    assert len(v.provenance) == n_quantities + 4
    # Optional keys the shipped files leave out: eq. 2.38 (None) and a linear rpm-pwm map (0).
    assert (v.thrust_coeff_N_per_rpm2, v.rpm_pwm_curvature_rpm_per_us2) == (None, 0.0)
    assert v.weight_N == pytest.approx(0.340 * 9.80665, rel=1e-15)


def test_optional_motor_keys_default_and_load():
    data = _mutate(("motor", "electrical_efficiency"), KeyError)
    assert parse_vehicle(data).electrical_efficiency == 1.0
    data["motor"]["thrust_coeff_N_per_rpm2"] = {"value": 1e-8, "source": "bench"}
    data["motor"]["rpm_pwm_curvature_rpm_per_us2"] = {"value": 1e-3, "source": "bench"}
    v = parse_vehicle(data)
    assert (v.thrust_coeff_N_per_rpm2, v.rpm_pwm_curvature_rpm_per_us2) == (1e-8, 1e-3)
    for eff, ok in ((1.0, True), (1e-3, True), (1.001, False), (0.0, False)):
        data = _mutate(("motor", "electrical_efficiency"), {"value": eff, "source": "x"})
        if ok:
            assert parse_vehicle(data).electrical_efficiency == eff
        else:
            _expect(data, "motor.electrical_efficiency", f"a finite number in (0, 1], got {eff}")


def test_pickled_vehicle_is_reloaded_from_its_file():
    import pickle
    v = load_vehicle("fpv250")
    back = pickle.loads(pickle.dumps(v))
    assert back is not v and back.path == v.path and back.provenance == v.provenance
    assert np.array_equal(back.inertia_kg_m2, v.inertia_kg_m2) and back.rotors == v.rotors


def test_a_full_inertia_matrix_is_kept_and_its_checks_have_their_limits():
    # Products of inertia (symmetric, positive definite): kept as written, not reduced to a diagonal.
    full = [[3e-4, 1e-5, -2e-5], [1e-5, 3e-4, 0.0], [-2e-5, 0.0, 5e-4]]
    v = parse_vehicle(_mutate(("body", "inertia_kg_m2"), {"value": full, "source": "x"}))
    assert np.array_equal(v.inertia_kg_m2, full)
    # A flat plate has I3 = I1 + I2 exactly (perpendicular-axis theorem): the edge of what is physical.
    plate = parse_vehicle(_mutate(("body", "inertia_kg_m2"), {"value": [1e-4, 2e-4, 3e-4], "source": "x"}))
    assert np.array_equal(np.diag(plate.inertia_kg_m2), [1e-4, 2e-4, 3e-4])
    key = "body.inertia_kg_m2"
    for bad, expected in [
        ([1e-4, 1e-4, 2.001e-4], "principal moments satisfying the triangle inequality (I1 + I2 >= I3)"),
        ([1e-4, 3e-4, 4.5e-4], "principal moments satisfying the triangle inequality (I1 + I2 >= I3)"),
        ([0.0, 1e-4, 1e-4], "a positive-definite inertia (all eigenvalues > 0)"),  # a rod: I1 = 0
        ([[3e-4, 1e-5, 0], [1.00001e-5, 3e-4, 0], [0, 0, 5e-4]], "a symmetric 3x3 matrix"),  # 1e-5 relative
        ([1e-4, 1e-4], "3 diagonal entries or a 3x3 matrix of numbers"),
        ([1e-4, "heavy", 1e-4], "3 diagonal entries or a 3x3 matrix of numbers"),
        ([1e-4, float("nan"), 1e-4], "3 diagonal entries or a 3x3 matrix of numbers"),
        ([[1e-4, 0], [0, 1e-4, 0]], "3 diagonal entries or a 3x3 matrix of numbers"),  # ragged
        # numeric text and booleans are not numbers in TOML, though numpy would read them as floats
        (["3e-4", "3e-4", "5e-4"], "3 diagonal entries or a 3x3 matrix of numbers"),
        ([[3e-4, 0, 0], [0, 3e-4, "0"], [0, "0", 5e-4]], "3 diagonal entries or a 3x3 matrix of numbers"),
        ([3e-4, True, 5e-4], "3 diagonal entries or a 3x3 matrix of numbers"),
        ([[[3e-4, 3e-4, 5e-4]]], "3 diagonal entries or a 3x3 matrix of numbers"),
    ]:
        _expect(_mutate(("body", "inertia_kg_m2"), {"value": bad, "source": "x"}), key, expected)
    # TOML integers are numbers too, and the inertia is a float matrix whatever the file wrote
    ints = parse_vehicle(_mutate(("body", "inertia_kg_m2"), {"value": [[3, 0, 0], [0, 3, 0], [0, 0, 5]], "source": "x"}))
    assert ints.inertia_kg_m2.dtype == np.float64 and np.array_equal(ints.inertia_kg_m2, np.diag([3.0, 3.0, 5.0]))
    # An asymmetry at rounding level (one unit in the last place) is still a symmetric matrix.
    ulp = [[3e-4, 1e-5, 0], [np.nextafter(1e-5, 1), 3e-4, 0], [0, 0, 5e-4]]
    parse_vehicle(_mutate(("body", "inertia_kg_m2"), {"value": ulp, "source": "x"}))


def test_every_quantity_needs_a_provenance_and_nothing_else():
    for entry in ({"value": 0.34, "source": "  "}, {"value": 0.34, "assumption": ""}, {"value": 0.34, "source": 3},
                  {"value": 0.34, "source": "", "assumption": " \t"}):
        _expect(_mutate(("body", "mass_kg"), entry), "body.mass_kg",
                "a 'source' or an 'assumption' string saying where the value comes from")
    # Either one is enough; a source is cited as is, an assumption is labelled as one.
    v = parse_vehicle(_mutate(("body", "mass_kg"), {"value": 0.34, "source": "", "assumption": "guess"}))
    assert v.provenance["body.mass_kg"] == "ASSUMPTION: guess"
    v = parse_vehicle(_mutate(("body", "mass_kg"), {"value": 0.34, "source": "scale", "assumption": "  "}))
    assert v.provenance["body.mass_kg"] == "scale"
    _expect(_mutate(("body", "mass_kg"), {"value": 0.34, "source": "x", "unit": "kg"}), "body.mass_kg.unit",
            "only 'value', 'source' and 'assumption' (unknown key)")
    for entry in (0.34, {"source": "x"}):
        _expect(_mutate(("body", "mass_kg"), entry), "body.mass_kg",
                "a table { value = ..., source = \"...\" } or { value = ..., assumption = \"...\" }")


def test_sections_top_keys_and_names():
    for section in ("body", "propeller", "motor"):
        _expect(_mutate((section,), KeyError), section, f"a table [{section}] (missing key)")
    _expect(_mutate(("propeller",), 5.0), "propeller", "a table [propeller], got 5.0")
    _expect(_mutate(("schema_version",), 2), "schema_version", "the integer 1, got 2")
    _expect(_mutate(("name",), "a/b"), "name",
            "a name without path separators ('/' or '\\') and not '.' or '..' (it names the results folder), got 'a/b'")
    _expect(_mutate(("colour",), "red"), "colour",
            "one of ['body', 'control', 'description', 'motor', 'name', 'propeller', 'rotors', 'schema_version'] "
            "(unknown key)")
    parse_vehicle(_mutate(("control",), KeyError))  # [control] is optional (LQR limits)
    _expect(_mutate(("propeller", "pitch_in"), {"value": 0.0, "source": "x"}), "propeller.pitch_in",
            "a positive finite number (in), got 0.0")
    assert parse_vehicle(_mutate(("motor", "thrust_min_N"), {"value": 0.0, "source": "x"})).thrust_min_N == 0.0
    _expect(_mutate(("motor", "thrust_min_N"), {"value": -1e-9, "source": "x"}), "motor.thrust_min_N",
            "a finite number >= 0 (N), got -1e-09")


def test_motor_ranges_must_not_be_empty():
    _expect(_mutate(("motor", "thrust_min_N"), {"value": 2.35359, "source": "x"}), "motor.thrust_min_N",
            "less than motor.thrust_max_N = 2.35359, got 2.35359")
    _expect(_mutate(("motor", "pwm_min_us"), {"value": 2000.0, "source": "x"}), "motor.pwm_min_us",
            "less than motor.pwm_max_us = 2000, got 2000")


def test_rotor_list_entries():
    data = _fpv250()
    del data["rotors"][3]
    _expect(data, "rotors", "at least 4 [[rotors]] tables (position_m, spin, source)")
    _expect(_mutate(("rotors",), {"position_m": [0, 0, 0]}), "rotors",
            "at least 4 [[rotors]] tables (position_m, spin, source)")
    data = _fpv250()
    data["rotors"][1] = "rotor"
    _expect(data, "rotors[2]", "a table with position_m, spin, source")
    data = _fpv250()
    data["rotors"][0]["source"] = " "
    _expect(data, "rotors[1].source", "a string saying where the geometry comes from")
    data = _fpv250()
    data["rotors"][3]["colour"] = "red"
    _expect(data, "rotors[4].colour", "one of ['position_m', 'source', 'spin'] (unknown key)")
    # A hexarotor (six rotors at 60 deg, alternating spins) is a vehicle too.
    data = _fpv250()
    data["rotors"] = [{"position_m": [0.1 * np.cos(k * np.pi / 3), 0.1 * np.sin(k * np.pi / 3), 0.0],
                       "spin": ("ccw", "cw")[k % 2], "source": "hexa"} for k in range(6)]
    v = parse_vehicle(data)
    assert v.n_rotors == 6 and [r.spin_sign for r in v.rotors] == [1, -1] * 3


def _motor(**values):
    data = _fpv250()
    for k, val in values.items():
        data["motor"][k] = {"value": val, "source": "x"}
    return data


def test_curved_rpm_pwm_map_must_rise_over_the_pwm_range():
    """rpm(d) = r0 + s d + k2 d^2 with s chosen so that rpm(span) = rpm_max: s = (rpm_max - r0)/span - k2 span.
    The slope s + 2 k2 d is positive at both ends exactly when |k2| < (rpm_max - r0) / span^2."""
    rpm_max = (2.35359 / K_RPM2) ** 0.5
    limit = rpm_max / 1000.0**2  # r0 = 0, span = 1000 us
    for k2 in (0.99 * limit, -0.99 * limit):
        assert parse_vehicle(_motor(rpm_pwm_curvature_rpm_per_us2=k2)).rpm_pwm_curvature_rpm_per_us2 == k2
    for k2 in (1.01 * limit, -1.01 * limit):
        msg = _message(_motor(rpm_pwm_curvature_rpm_per_us2=k2))
        assert msg == (f"bad.toml: key 'motor.rpm_pwm_curvature_rpm_per_us2': expected a curvature that keeps the "
                       f"rpm-pwm map rising on [pwm_min_us, pwm_max_us], got {k2:g}")


def test_idle_thrust_uses_the_measured_coefficient_when_given():
    """With a measured k (N/rpm^2) the top speed is sqrt(T_max / k) and the idle thrust k r0^2."""
    k = 1e-8
    top = (2.35359 / k) ** 0.5  # 15,342 rpm
    idle = k * 3000.0**2  # 0.09 N
    base = dict(thrust_coeff_N_per_rpm2=k, rpm_at_pwm_min=3000.0)
    assert parse_vehicle(_motor(**base, thrust_min_N=idle)).thrust_min_N == idle
    assert parse_vehicle(_motor(**base, thrust_min_N=idle * (1 - 0.5e-6))).thrust_min_N < idle  # printed digits
    msg = _message(_motor(**base, thrust_min_N=idle * (1 - 2e-6)))
    assert msg.startswith("bad.toml: key 'motor.thrust_min_N': expected at least 0.09 N, the thrust at "
                          "motor.rpm_at_pwm_min = 3000 rpm through eq. 2.38")
    assert msg.endswith(f"got {idle * (1 - 2e-6):g}")
    assert parse_vehicle(_motor(thrust_coeff_N_per_rpm2=k, rpm_at_pwm_min=0.999 * top,
                                thrust_min_N=2.35359 * 0.999**2 * 1.000001)).rpm_at_pwm_min == 0.999 * top
    msg = _message(_motor(thrust_coeff_N_per_rpm2=k, rpm_at_pwm_min=1.001 * top, thrust_min_N=2.3))
    assert msg.startswith(f"bad.toml: key 'motor.rpm_at_pwm_min': expected less than {top:.6g} rpm, the rpm at "
                          f"motor.thrust_max_N = 2.35359 N through eq. 2.38 (the rpm at motor.pwm_max_us), got ")


def test_vehicles_are_found_by_name_in_QUADOPT_MODELS_first(tmp_path, monkeypatch):
    (tmp_path / "fpv250.toml").write_text((MODELS / "fpv250.toml").read_text().replace("value = 0.340", "value = 0.5"))
    (tmp_path / "mine.toml").write_text((MODELS / "fpv250.toml").read_text().replace('"fpv250"', '"mine"'))
    monkeypatch.setenv("QUADOPT_MODELS", str(tmp_path))
    names = list_vehicles()
    assert names["fpv250"] == tmp_path / "fpv250.toml" and names["mine"] == tmp_path / "mine.toml"
    assert names["fpv250x"] == MODELS / "fpv250x.toml"  # the shipped ones follow
    assert load_vehicle("fpv250").mass_kg == 0.5 and load_vehicle("mine").path == str(tmp_path / "mine.toml")


def test_a_geometry_without_all_three_moments_is_refused_in_full():
    """Four rotors on the y axis: no pitch moment (every x is 0), so the mixer has rank 3."""
    data = _fpv250()
    for r, y in zip(data["rotors"], (-0.1, -0.05, 0.05, 0.1)):
        r["position_m"] = [0.0, y, 0.0]
    _expect(data, "rotors", "a rotor geometry that can produce thrust and all three moments (mixer of rank 4)")


def test_a_map_that_is_flat_at_either_end_is_not_rising():
    """Numbers exact in binary: k = 2^-27 N/rpm^2 and T_max = 2 N give rpm_max = 2^14; over a span of
    1024 us, k2 = +-2^-6 rpm/us^2 makes the slope exactly 0 at pwm_min (+) or at pwm_max (-)."""
    exact = dict(thrust_coeff_N_per_rpm2=2.0**-27, thrust_max_N=2.0, pwm_max_us=2024.0)
    assert parse_vehicle(_motor(**exact, rpm_pwm_curvature_rpm_per_us2=2.0**-7)).thrust_max_N == 2.0
    for k2 in (2.0**-6, -(2.0**-6)):
        assert _message(_motor(**exact, rpm_pwm_curvature_rpm_per_us2=k2)) == (
            "bad.toml: key 'motor.rpm_pwm_curvature_rpm_per_us2': expected a curvature that keeps the rpm-pwm map "
            f"rising on [pwm_min_us, pwm_max_us], got {k2:g}")
    # An idle speed equal to the top speed leaves no range at all.
    assert _message(_motor(**exact, rpm_at_pwm_min=2.0**14, thrust_min_N=1.0)) == (
        "bad.toml: key 'motor.rpm_at_pwm_min': expected less than 16384 rpm, the rpm at motor.thrust_max_N = 2 N "
        "through eq. 2.38 (the rpm at motor.pwm_max_us), got 16384")


def test_a_table_without_a_file_is_named_dict():
    assert parse_vehicle(_fpv250()).path == "<dict>"
    with pytest.raises(VehicleError, match=r"^<dict>: key 'schema_version': expected the integer 1, got 2$"):
        parse_vehicle(_mutate(("schema_version",), 2))


def test_vehicles_compare_by_value_inertia_included():
    """Two loads of one file are equal; a changed mass or inertia entry makes them differ (the
    generated dataclass equality raised on the inertia array)."""
    import dataclasses

    a, b = load_vehicle("fpv250"), load_vehicle("fpv250")
    assert a == b and not (a != b)
    heavier = dataclasses.replace(a, mass_kg=a.mass_kg * 1.01)
    inertia = a.inertia_kg_m2.copy()
    inertia[2, 2] *= 1.01
    other_inertia = dataclasses.replace(a, inertia_kg_m2=inertia)
    assert a != heavier and a != other_inertia
    assert a != load_vehicle(sorted(set(list_vehicles()) - {"fpv250"})[0])
    assert a != "fpv250"
    with pytest.raises(TypeError):
        hash(a)
