"""Bryson's rule weights from a vehicle's [control] table: Q = diag(1 / limit^2) over the 12 error
states, R = diag(1 / limit^2) over [T, l, m, n], degrees converted to radians; each mistake names
the file and the key. Cheap (no model)."""

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from quadopt.errors import VehicleError
from quadopt.lqr.weights import bryson_from_vehicle, parse_control_table
from quadopt.vehicle import load_vehicle, parse_vehicle

MODELS = Path(__file__).resolve().parent.parent / "models"
KEYS = ("position_m", "velocity_m_s", "attitude_deg", "rate_deg_s", "thrust_N", "roll_pitch_moment_N_m",
        "yaw_moment_N_m")


def _table(**values):
    t = {k: {"value": 1.0, "assumption": "test"} for k in KEYS}
    t.update({k: {"value": v, "source": "test"} for k, v in values.items()})
    return t


def test_each_limit_lands_on_its_own_diagonal_entries_in_SI():
    b = parse_control_table(_table(position_m=[0.1, 0.2, 0.4], velocity_m_s=0.5, attitude_deg=30, rate_deg_s=180.0,
                                   thrust_N=2.0, roll_pitch_moment_N_m=[0.1, 0.2], yaw_moment_N_m=0.05), "t.toml")
    deg = math.pi / 180
    state = [0.1, 0.2, 0.4, 0.5, 0.5, 0.5, 30 * deg, 30 * deg, 30 * deg, math.pi, math.pi, math.pi]
    assert b.state_max == pytest.approx(state, rel=1e-15) and b.input_max == pytest.approx([2.0, 0.1, 0.2, 0.05])
    assert np.allclose(b.Q, np.diag(1 / np.array(state) ** 2), rtol=1e-14, atol=0)
    assert np.allclose(b.R, np.diag([0.25, 100.0, 25.0, 400.0]), rtol=1e-14, atol=0)
    assert b.source == "t.toml [control]"


def test_the_shipped_vehicle_file_and_its_tracking_overrides():
    v = load_vehicle("fpv250")
    raw = tomllib.loads(Path(v.path).read_text())["control"]
    hover, track = bryson_from_vehicle(v), bryson_from_vehicle(v, "tracking")
    assert hover.state_max[:3] == pytest.approx(raw["position_m"]["value"])
    assert hover.state_max[3:6] == pytest.approx([raw["velocity_m_s"]["value"]] * 3)
    assert hover.state_max[6] == pytest.approx(math.radians(raw["attitude_deg"]["value"]))
    assert hover.input_max[0] == raw["thrust_N"]["value"] and hover.source == f"{v.path} [control]"
    overrides = raw["tracking"]
    assert track.state_max[:3] == pytest.approx([overrides["position_m"]["value"]] * 3)
    assert track.state_max[3:6] == pytest.approx([overrides["velocity_m_s"]["value"]] * 3)
    assert np.array_equal(track.state_max[6:], hover.state_max[6:])  # the rest as for hover
    assert np.array_equal(track.input_max, hover.input_max)
    assert track.source == f"{v.path} [control] with [control.tracking]"
    assert np.array_equal(parse_control_table(raw, "x").state_max, hover.state_max)  # tracking ignored for hover


def _fails(table, message, purpose="hover"):
    with pytest.raises(VehicleError) as err:
        parse_control_table(table, "t.toml", purpose)
    assert str(err.value) == message


def test_each_mistake_names_the_key():
    _fails({**_table(), "gain": {"value": 1, "source": "x"}},
           f"t.toml: key 'control.gain': expected one of {sorted(KEYS)} (unknown key)")
    _fails({**_table(), "tracking": {"gain": 1}},
           f"t.toml: key 'control.tracking.gain': expected one of {sorted(KEYS)} (unknown key)")
    _fails({**_table(), "tracking": 0.05}, "t.toml: key 'control.tracking': expected a table of overrides [control.tracking]")
    t = _table()
    del t["rate_deg_s"]
    _fails(t, "t.toml: key 'control.rate_deg_s': expected a table { value = ..., source | assumption = \"...\" } (missing key)")
    _fails({**_table(), "thrust_N": 3.0}, "t.toml: key 'control.thrust_N': expected a table { value = ..., source | "
                                          "assumption = \"...\" }")
    _fails({**_table(), "thrust_N": {"value": 3.0, "source": " "}},
           "t.toml: key 'control.thrust_N': expected a 'source' or an 'assumption' string")
    _fails({**_table(), "thrust_N": {"value": 3.0, "assumption": 3}},
           "t.toml: key 'control.thrust_N': expected a 'source' or an 'assumption' string")
    for bad in (0.0, -1.0, True, "big", float("inf"), [1.0, 2.0]):
        _fails(_table(thrust_N=bad), f"t.toml: key 'control.thrust_N.value': expected a positive number, got {bad!r}")
    for bad in ([0.1, 0.2], [0.1, 0.0, 0.2], 0.0):  # a list must have one entry per axis
        _fails(_table(position_m=bad), "t.toml: key 'control.position_m.value': expected a positive number or a "
                                       f"list of 3 positive numbers, got {bad!r}")
    # The overrides go through the same checks, and only when tracking.
    t = {**_table(), "tracking": {"thrust_N": {"value": -1.0, "source": "x"}}}
    assert parse_control_table(t, "t.toml").input_max[0] == 1.0
    _fails(t, "t.toml: key 'control.thrust_N.value': expected a positive number, got -1.0", "tracking")
    # Either provenance string is enough (integers are numbers too).
    b = parse_control_table({**_table(), "thrust_N": {"value": 2, "source": "", "assumption": "a"}}, "t.toml")
    assert b.input_max[0] == 2.0


def test_a_vehicle_file_without_a_control_table(tmp_path):
    data = tomllib.loads((MODELS / "fpv250.toml").read_text())
    del data["control"]
    v = parse_vehicle(data, str(tmp_path / "bare.toml"))
    (tmp_path / "bare.toml").write_text((MODELS / "fpv250.toml").read_text().split("[control]")[0])
    with pytest.raises(VehicleError) as err:
        bryson_from_vehicle(v)
    assert str(err.value) == (f"{tmp_path / 'bare.toml'}: key 'control': expected a table [control] with the "
                              f"Bryson's-rule limits {', '.join(KEYS)} (or give Q and R explicitly)")


def test_two_axis_limits_and_a_vehicle_without_a_file():
    for bad in ([0.1], [0.1, -0.1], "x"):
        _fails(_table(roll_pitch_moment_N_m=bad), "t.toml: key 'control.roll_pitch_moment_N_m.value': expected a "
                                                  f"positive number or a list of 2 positive numbers, got {bad!r}")
    v = parse_vehicle(tomllib.loads((MODELS / "fpv250.toml").read_text()))  # no file behind it: "<dict>"
    with pytest.raises(VehicleError, match="^<dict>: "):
        bryson_from_vehicle(v)


def test_a_vehicle_parsed_from_a_table_has_no_file_to_read_the_control_table_from():
    data = tomllib.loads((MODELS / "fpv250.toml").read_text())
    v = parse_vehicle(data)  # path "<dict>"
    with pytest.raises(VehicleError) as err:
        bryson_from_vehicle(v)
    assert str(err.value) == ("<dict>: key 'control': expected a vehicle file with a [control] table "
                              "(or give Q and R explicitly)")


def test_a_vehicle_file_broken_since_it_was_loaded_is_named(tmp_path):
    """The [control] table is read from the file when the design needs it: a file that is no longer
    TOML is a VehicleError naming it (not a crash)."""
    path = tmp_path / "v.toml"
    path.write_text((MODELS / "fpv250.toml").read_text())
    v = parse_vehicle(tomllib.loads(path.read_text()), str(path))
    path.write_text("[control\n")
    with pytest.raises(VehicleError, match="^" + re.escape(f"{path}: ")):
        bryson_from_vehicle(v)
