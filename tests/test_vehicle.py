"""Vehicle files: the shipped ones load, and each kind of mistake gets its own clear error."""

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
