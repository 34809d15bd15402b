"""Bryson's rule weights: Q = diag(1 / largest acceptable deviation^2) over the 12 error states,
R = diag(1 / largest input deviation^2) over the wrench [T, l, m, n]. The defaults live in the
vehicle file's `[control]` table, each a `{ value, source | assumption }` like every vehicle number:

    [control]
    position_m = { value = [0.2, 0.2, 0.03], assumption = "..." } # m, x y z (one number: all axes)
    velocity_m_s = { value = 0.5, assumption = "..." }            # m/s, body axes
    attitude_deg = { value = 30.0, assumption = "..." }           # deg (error rotation vector)
    rate_deg_s = { value = 200.0, assumption = "..." }            # deg/s, body rates
    thrust_N = { value = 3.0, assumption = "..." }                # N, collective thrust deviation
    roll_pitch_moment_N_m = { value = 0.1, assumption = "..." }   # N·m, l and m
    yaw_moment_N_m = { value = 0.03, assumption = "..." }         # N·m, n

    [control.tracking]          # optional: limits that differ when tracking a plan (TVLQR)
    position_m = { value = 0.05, assumption = "..." }
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import datafiles
from ..errors import VehicleError
from ..vehicle import Vehicle

# key -> (unit factor to SI, how many error states / inputs it covers)
STATE_KEYS = {"position_m": (1.0, 3), "velocity_m_s": (1.0, 3), "attitude_deg": (math.pi / 180, 3),
              "rate_deg_s": (math.pi / 180, 3)}
INPUT_KEYS = {"thrust_N": (1.0, 1), "roll_pitch_moment_N_m": (1.0, 2), "yaw_moment_N_m": (1.0, 1)}


@dataclass(frozen=True)
class Bryson:
    """Largest acceptable deviations (SI: m, m/s, rad, rad/s) and largest wrench deviations (N, N·m)."""

    state_max: np.ndarray  # (12,)
    input_max: np.ndarray  # (4,) for [T, l, m, n]
    source: str

    @property
    def Q(self) -> np.ndarray:
        """diag(1 / state_max^2) (12 x 12), in the units of the error states: 1/m^2, s^2/m^2, 1/rad^2,
        s^2/rad^2."""
        return np.diag(1.0 / self.state_max**2)

    @property
    def R(self) -> np.ndarray:
        """diag(1 / input_max^2) (4 x 4) over the wrench [T, l, m, n]: 1/N^2 and 1/(N·m)^2."""
        return np.diag(1.0 / self.input_max**2)


def bryson_from_vehicle(vehicle: Vehicle, purpose: str = "hover") -> Bryson:
    """The `[control]` table of the vehicle's file as Bryson limits (SI: m, m/s, rad, rad/s; N, N·m)
    (VehicleError naming the file and key if absent or
    bad); purpose "tracking" applies the `[control.tracking]` overrides (TVLQR along a plan)."""
    path = vehicle.path
    if not Path(path).is_file():  # a vehicle parsed from a table, or a file gone since it was loaded
        raise VehicleError(f"{path}: key 'control': expected a vehicle file with a [control] table "
                           "(or give Q and R explicitly)")
    data = datafiles.read_toml(path, VehicleError)
    table = data.get("control")
    if not isinstance(table, dict):
        raise VehicleError(f"{path}: key 'control': expected a table [control] with the Bryson's-rule "
                           f"limits {', '.join([*STATE_KEYS, *INPUT_KEYS])} (or give Q and R explicitly)")
    return parse_control_table(table, path, purpose)


def parse_control_table(table: dict, path: str, purpose: str = "hover") -> Bryson:
    """Validate a `[control]` table (see the module docstring): limits in m, m/s, deg, deg/s, N, N·m,
    kept in SI (deg converted to rad)."""
    known = {**STATE_KEYS, **INPUT_KEYS}
    table = dict(table)
    overrides = table.pop("tracking", {})
    if not isinstance(overrides, dict):
        raise VehicleError(f"{path}: key 'control.tracking': expected a table of overrides [control.tracking]")
    for k in overrides:
        if k not in known:
            raise VehicleError(f"{path}: key 'control.tracking.{k}': expected one of {sorted(known)} (unknown key)")
    if purpose == "tracking":
        checked = parse_control_table({**table, **overrides}, path)  # validated through the same path
        return Bryson(checked.state_max, checked.input_max, f"{path} [control] with [control.tracking]")
    for k in table:
        if k not in known:
            raise VehicleError(f"{path}: key 'control.{k}': expected one of {sorted(known)} (unknown key)")
    values = {}
    for k, (factor, count) in known.items():
        entry = table.get(k)
        full = f"control.{k}"
        if not isinstance(entry, dict) or "value" not in entry:
            raise VehicleError(f"{path}: key '{full}': expected a table {{ value = ..., source | assumption = "
                               "\"...\" }" + (" (missing key)" if entry is None else ""))
        if not any(isinstance(entry.get(n), str) and entry[n].strip() for n in ("source", "assumption")):
            raise VehicleError(f"{path}: key '{full}': expected a 'source' or an 'assumption' string")
        v = entry["value"]
        items = v if isinstance(v, list) and len(v) == count else [v]
        if not all(not isinstance(c, bool) and isinstance(c, (int, float)) and math.isfinite(c) and c > 0
                   for c in items):
            what = "a positive number" + (f" or a list of {count} positive numbers" if count > 1 else "")
            raise VehicleError(f"{path}: key '{full}.value': expected {what}, got {v!r}")
        values[k] = np.broadcast_to(np.array(items, float) * factor, (count,)).copy()
    return Bryson(np.concatenate([values[k] for k in STATE_KEYS]),
                  np.concatenate([values[k] for k in INPUT_KEYS]), f"{path} [control]")
