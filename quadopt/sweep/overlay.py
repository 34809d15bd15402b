"""Sweep parameters applied as data: a vehicle or problem file's TOML dict with values replaced, then
validated again by the ordinary loader (`parse_vehicle`, `parse_problem`). No number lives in code.

Parameters (dotted names, as in a sweep file's `[grid]` / `[random]` tables):

- `vehicle.mass_kg` (kg), `vehicle.thrust_max_N` (N per rotor), `vehicle.torque_to_thrust_m` (m):
  the vehicle file's keys of the same name;
- `vehicle.inertia_scale` (-): multiplies the whole inertia matrix (body frame FRD);
- `vehicle.arm_length_m` (m): every rotor's position scaled so its distance from the body z axis is
  this value (the layout's shape is kept);
- `vehicle.thrust_to_weight` (-): sets `thrust_max_N = ratio * mass * g / n_rotors`, with the mass
  after any `vehicle.mass_kg` of the same sample;
- `problem.time_fixed_s` (s): the problem's `[time]` becomes `fixed_s = value` (a fixed-time flight);
- `problem.waypoint_tolerance_m` (m): every waypoint's `tolerance_m`.
"""

from __future__ import annotations

import copy
import hashlib
import math
import tempfile
from pathlib import Path

from ..fileio import atomic_write
from ..ocp.spec import ProblemSpec, parse_problem
from ..vehicle import Vehicle, parse_vehicle
from . import toml_writer

_VEHICLE_KEYS = {"mass_kg": "body", "thrust_max_N": "motor", "torque_to_thrust_m": "motor"}
VEHICLE_PARAMETERS = (*_VEHICLE_KEYS, "inertia_scale", "arm_length_m", "thrust_to_weight")
PROBLEM_PARAMETERS = ("time_fixed_s", "waypoint_tolerance_m")
PARAMETERS = tuple(f"vehicle.{k}" for k in VEHICLE_PARAMETERS) + tuple(f"problem.{k}" for k in PROBLEM_PARAMETERS)


def _set_value(table: dict, key: str, value) -> None:
    entry = table.get(key)
    if isinstance(entry, dict):
        entry["value"] = value
    else:
        table[key] = {"value": value, "assumption": "set by a sweep"}


def _value(table: dict, key: str):
    entry = table[key]
    return entry["value"] if isinstance(entry, dict) else entry


def vehicle_data(base: dict, params: dict) -> dict:
    """The vehicle file's dict with the sample's `vehicle.*` values applied (not yet validated)."""
    data = copy.deepcopy(base)
    p = {k.split(".", 1)[1]: v for k, v in params.items() if k.startswith("vehicle.")}
    for key, section in _VEHICLE_KEYS.items():
        if key in p:
            _set_value(data.setdefault(section, {}), key, float(p[key]))
    if "inertia_scale" in p:
        body = data.setdefault("body", {})
        J = _value(body, "inertia_kg_m2")
        s = float(p["inertia_scale"])
        _set_value(body, "inertia_kg_m2", [[s * v for v in row] if isinstance(row, list) else s * row for row in J])
    if "arm_length_m" in p:
        for rotor in data.get("rotors", []):
            x, y, z = rotor["position_m"]
            r = math.hypot(x, y)
            k = float(p["arm_length_m"]) / r if r > 0 else float("nan")
            rotor["position_m"] = [k * x, k * y, z]
    if "thrust_to_weight" in p:
        m, g = _value(data["body"], "mass_kg"), _value(data["body"], "gravity_m_s2")
        n = max(len(data.get("rotors", [])), 1)
        _set_value(data.setdefault("motor", {}), "thrust_max_N", float(p["thrust_to_weight"]) * m * g / n)
    return data


def problem_data(base: dict, params: dict) -> dict:
    """The problem file's dict with the sample's `problem.*` values applied (not yet validated)."""
    data = copy.deepcopy(base)
    p = {k.split(".", 1)[1]: v for k, v in params.items() if k.startswith("problem.")}
    if "time_fixed_s" in p:
        data["time"] = {"fixed_s": float(p["time_fixed_s"])}
    if "waypoint_tolerance_m" in p:
        for w in data.get("waypoints", []):
            w["tolerance_m"] = float(p["waypoint_tolerance_m"])
    return data


def _applied(apply, parse, base: dict, path: str, params: dict) -> dict:
    """`apply(base, params)`; when a value the overlay reads is missing or malformed (a file without
    the inertia the sweep scales), `parse(base, path)` raises the loader's error naming that key."""
    try:
        return apply(base, params)
    except (KeyError, TypeError, ValueError):
        parse(base, path)
        raise  # the loader accepts what the overlay cannot read: a defect here, not the user's mistake


def check(base_vehicle: dict, vehicle_path: str, base_problem: dict, problem_path: str, params: dict) -> None:
    """Validate one sample through the loaders; raises their VehicleError / ProblemError."""
    if any(k.startswith("vehicle.") for k in params):
        parse_vehicle(_applied(vehicle_data, parse_vehicle, base_vehicle, vehicle_path, params), vehicle_path)
    if any(k.startswith("problem.") for k in params):
        parse_problem(_applied(problem_data, parse_problem, base_problem, problem_path, params), problem_path)


def check_problem(problem: dict, problem_path: str) -> None:
    """Validate a problem table through the loader (raises its ProblemError naming file and key)."""
    parse_problem(problem, problem_path)


def materialise(base_vehicle: dict, vehicle_path: str, base_problem: dict, problem_path: str,
                params: dict, folder: str | None = None) -> tuple[ProblemSpec, Vehicle | None]:
    """(spec, vehicle) of one sample. A changed vehicle is written, validated, to a content-named
    TOML file (the solve API takes vehicle files) in `folder` (default: the temp dir)."""
    spec = parse_problem(problem_data(base_problem, params), problem_path)
    if not any(k.startswith("vehicle.") for k in params):
        return spec, None
    data = vehicle_data(base_vehicle, params)
    text = toml_writer.dumps(data)
    folder = Path(folder or Path(tempfile.gettempdir()) / "quadopt-sweep-vehicles")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{data.get('name', 'vehicle')}-{hashlib.sha256(text.encode()).hexdigest()[:16]}.toml"
    if not path.exists():
        atomic_write(path, text.encode())
    vehicle = parse_vehicle(data, str(path))
    return spec.with_changes(vehicle=str(path)), vehicle
