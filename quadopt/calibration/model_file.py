"""A calibrated vehicle file: the source file's tables with the fitted motor constants replaced, each
with its provenance (bench file, fit, confidence interval), checked by the vehicle loader before it
is written atomically.

What the fits become (`models/*.toml` keys, see `quadopt.vehicle`):

- c -> `motor.thrust_coeff_N_per_rpm2` (c / (60 / 2 pi)^2), used in place of eq. 2.38;
- a / c -> `motor.torque_to_thrust_m`;
- the rpm map -> `motor.rpm_at_pwm_min` (and `motor.pwm_min_us` = the dead band edge when the
  dead band reaches past the file's pwm_min), `motor.rpm_pwm_curvature_rpm_per_us2` (quadratic map), and
  `motor.thrust_max_N` = c w(pwm_max)^2, since the file's map ends at the rpm of thrust_max at pwm_max.
"""

from __future__ import annotations

import copy
import datetime
import json
import os
import tomllib
from pathlib import Path

from .. import datafiles, propulsion
from ..errors import VehicleError
from ..fileio import atomic_write
from ..vehicle import parse_vehicle
from .bench import CalibrationError
from .fit import Coefficient
from .rotor import RotorCalibration


def _ci(c: Coefficient, scale: float = 1.0) -> str:
    lo, hi = (v * scale for v in c.ci)
    return f"{c.level:.0%} CI [{lo:.6g}, {hi:.6g}]"


def calibrated_vehicle_data(cal: RotorCalibration, name: str) -> dict:
    """The source vehicle's parsed TOML with the fitted constants and their provenance in place:
    `motor.thrust_coeff_N_per_rpm2` (N/rpm^2), `motor.torque_to_thrust_m` (m), the pwm map
    (`pwm_min_us`, `rpm_at_pwm_min`, `rpm_pwm_curvature_rpm_per_us2`) and `thrust_max_N` / `thrust_min_N`."""
    v = cal.vehicle
    data = copy.deepcopy(datafiles.read_toml(Path(v.path), VehicleError))
    motor = data["motor"]
    bench = Path(cal.bench.path).name
    stamp = datetime.date.today().isoformat()
    origin = f"quadopt calibrate {bench} on {stamp}"
    data["name"] = name
    data["description"] = f"{v.description}; motor constants fitted to bench data {bench}"

    k = propulsion.thrust_coeff_N_per_rpm2(v)
    if cal.thrust is not None:
        c = cal.thrust["c"]
        k = c.value / propulsion.RPM_PER_RAD_S**2
        motor["thrust_coeff_N_per_rpm2"] = {
            "value": k, "source": f"{origin}: T = c w^2 through the origin, c = {c.value:.6g} N/(rad/s)^2, "
                                  f"{_ci(c)}; eq. 2.38 gives {cal.c_eq238:.6g}"}
    if cal.torque_to_thrust is not None:
        kap = cal.torque_to_thrust
        motor["torque_to_thrust_m"] = {"value": kap.value, "source": f"{origin}: a / c from Q = a w^2 and "
                                                                     f"T = c w^2, {_ci(kap)}"}
    elif cal.torque is not None:
        a = cal.torque["a"]
        kap = a.value / (k * propulsion.RPM_PER_RAD_S**2)
        motor["torque_to_thrust_m"] = {"value": kap, "source": f"{origin}: a = {a.value:.6g} N*m/(rad/s)^2 "
                                                               f"({_ci(a)}) over the file's thrust coefficient"}
    rmap = cal.rpm_map
    if rmap is not None:
        pwm_min = float(v.pwm_min_us)
        if rmap.dead_band_edge_us is not None and rmap.dead_band_edge_us > pwm_min:
            pwm_min = rmap.dead_band_edge_us
            motor["pwm_min_us"] = {"value": pwm_min, "source": f"{origin}: dead band edge, where the fitted "
                                                               f"{rmap.kind} rpm map reaches 0 rpm"}
        r0 = 0.0 if pwm_min == rmap.dead_band_edge_us else float(rmap.rpm(pwm_min))
        motor["rpm_at_pwm_min"] = {"value": r0, "source": f"{origin}: {rmap.kind} rpm-pwm fit at pwm_min_us "
                                                          f"(residual std {rmap.fit.residual_std:.3g} rpm)"}
        motor.pop("rpm_pwm_curvature_rpm_per_us2", None)
        if rmap.kind == "quadratic":
            k2 = rmap.fit["rpm_per_us2"]
            motor["rpm_pwm_curvature_rpm_per_us2"] = {"value": k2.value, "source": f"{origin}: quadratic "
                                                                                   f"rpm-pwm fit, {_ci(k2)}"}
        top = float(rmap.rpm(v.pwm_max_us))
        motor["thrust_max_N"] = {"value": k * top**2, "source": f"{origin}: thrust at pwm_max_us = "
                                                                f"{v.pwm_max_us:g} us ({top:.6g} rpm on the fitted map)"}
        idle = k * r0**2
        if motor["thrust_min_N"]["value"] < idle:
            motor["thrust_min_N"] = {"value": idle, "source": f"{origin}: thrust at pwm_min_us"}
    return data


def toml_text(data: dict, header: list[str] = ()) -> str:
    """TOML for a vehicle table: top-level keys, one `[section]` of inline tables per quantity group,
    and `[[rotors]]` (strings and numbers only, as in models/*.toml)."""
    def value(x) -> str:
        if isinstance(x, bool):
            return "true" if x else "false"
        if isinstance(x, str):
            return json.dumps(x, ensure_ascii=False)  # JSON string escapes are valid TOML basic strings
        if isinstance(x, (int, float)):
            return repr(x)
        if isinstance(x, list):
            return "[" + ", ".join(value(e) for e in x) + "]"
        if isinstance(x, dict):
            return "{ " + ", ".join(f"{k} = {value(e)}" for k, e in x.items()) + " }"
        raise TypeError(f"cannot write {type(x).__name__} to TOML")

    lines = [f"# {h}" if h else "#" for h in header]
    tables = {k: x for k, x in data.items() if isinstance(x, dict)}
    arrays = {k: x for k, x in data.items() if isinstance(x, list) and x and all(isinstance(e, dict) for e in x)}
    for k, x in data.items():
        if k not in tables and k not in arrays:
            lines.append(f"{k} = {value(x)}")
    for k, table in tables.items():
        lines += ["", f"[{k}]"] + [f"{key} = {value(e)}" for key, e in table.items()]
    for k, items in arrays.items():
        for item in items:
            lines += ["", f"[[{k}]]"] + [f"{key} = {value(e)}" for key, e in item.items()]
    return "\n".join(lines) + "\n"


def write_calibrated_vehicle(cal: RotorCalibration, out: str | os.PathLike) -> Path:
    """Write the calibrated vehicle file (`calibrated_vehicle_data`: SI keys with unit suffixes) to `out`
    (its stem is the new name) after checking it loads."""
    out = Path(out)
    if out.suffix != ".toml":
        raise CalibrationError(f"--out {out}: expected a .toml vehicle file name")
    if out.resolve() == Path(cal.vehicle.path).resolve():
        raise CalibrationError(f"--out {out}: expected a new file, not the source vehicle file itself")
    data = calibrated_vehicle_data(cal, out.stem)
    header = [f"{out.stem}: {cal.vehicle.name} with motor constants fitted by `quadopt calibrate`.",
              f"Source vehicle file: {cal.vehicle.name} ({Path(cal.vehicle.path).name})",
              f"Bench data: {Path(cal.bench.path).name} ({cal.bench.n_rows} rows)"]
    header += [f"  {line}" for line in cal.bench.comments[:3]]
    text = toml_text(data, header)
    try:
        parse_vehicle(tomllib.loads(text), str(out))
    except VehicleError as e:
        raise CalibrationError(f"{cal.bench.path}: the fitted constants make an inconsistent vehicle: {e}") from None
    if not out.parent.is_dir():
        raise CalibrationError(f"--out {out}: the folder {out.parent} does not exist")
    return atomic_write(out, text.encode())
