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


@pytest.mark.parametrize("path,value,message", BAD_FILES, ids=[m for *_, m in BAD_FILES])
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
