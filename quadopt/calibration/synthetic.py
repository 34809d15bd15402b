"""Synthetic bench data, reproducible from a seed: the rotor of a vehicle file measured on a made-up
bench, for examples and for tests that must know the truth. NOT measurements.

Thrust comes from the dynamic thrust formula (eq. 2.38, `quadopt.propulsion.dynamic_thrust_N`) at
zero airspeed for the vehicle's propeller; torque is `torque_to_thrust_m` times that thrust; rpm
follows a quadratic map of pwm above a dead band (0 rpm below its edge). Gaussian noise is added to
each reading (rpm only while the rotor turns: a tachometer reads 0 at standstill). The generating
numbers live in a TOML spec (`models/bench/*-synthetic.toml`):

    schema_version = 1
    vehicle = "fpv250"                 # whose propeller eq. 2.38 uses
    seed = 2026                        # numpy.random.default_rng seed
    [pwm]      start_us, stop_us, step_us, sweeps (up, down, up, ...)
    [rpm_map]  dead_band_edge_us, rpm_at_pwm_max, curvature_rpm_per_us2
    [torque]   torque_to_thrust_m
    [noise]    rpm, thrust_N, torque_N_m   (standard deviations)

`python -m quadopt.calibration.synthetic SPEC.toml OUT.csv` writes the CSV.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import datafiles, propulsion
from ..vehicle import load_vehicle
from .bench import CalibrationError, write_bench_csv

_KEYS = {"pwm": ("start_us", "stop_us", "step_us", "sweeps"),
         "rpm_map": ("dead_band_edge_us", "rpm_at_pwm_max", "curvature_rpm_per_us2"),
         "torque": ("torque_to_thrust_m",),
         "noise": ("rpm", "thrust_N", "torque_N_m")}


@dataclass(frozen=True)
class SyntheticSpec:
    """The generating numbers, units in the key names: pwm sweep (start_us, stop_us, step_us), rpm map
    (dead_band_edge_us, rpm_at_pwm_max, curvature_rpm_per_us2), torque_to_thrust_m (m) and noise
    standard deviations (rpm, thrust_N, torque_N_m); see the module docstring."""

    path: str
    vehicle: str
    seed: int
    pwm: dict
    rpm_map: dict
    torque: dict
    noise: dict

    def true_rpm(self, pwm_us):
        """The generating rpm map (rpm) at `pwm_us`: 0 up to the dead band edge, quadratic above,
        reaching `rpm_at_pwm_max` at `pwm.stop_us`."""
        e, k2 = self.rpm_map["dead_band_edge_us"], self.rpm_map["curvature_rpm_per_us2"]
        span = self.pwm["stop_us"] - e
        slope = self.rpm_map["rpm_at_pwm_max"] / span - k2 * span
        d = np.maximum(np.asarray(pwm_us, float) - e, 0.0)
        return slope * d + k2 * d**2


def load_spec(path: str | os.PathLike) -> SyntheticSpec:
    """Read a synthetic-bench spec; CalibrationError naming the file and key on a mistake."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: synthetic bench spec not found")
    data = datafiles.read_toml(path, CalibrationError)
    if data.get("schema_version") != 1:
        raise CalibrationError(f"{path}: key 'schema_version': expected the integer 1")
    if not isinstance(data.get("vehicle"), str) or not isinstance(data.get("seed"), int):
        raise CalibrationError(f"{path}: keys 'vehicle', 'seed': expected a vehicle name and an integer seed")
    tables = {}
    for section, keys in _KEYS.items():
        table = data.get(section, {})
        for key in keys:
            v = table.get(key) if isinstance(table, dict) else None
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise CalibrationError(f"{path}: key '{section}.{key}': expected a number")
        tables[section] = {k: float(table[k]) for k in keys}
    return SyntheticSpec(str(path), data["vehicle"], data["seed"], **tables)


def generate(spec: SyntheticSpec) -> dict[str, np.ndarray]:
    """Bench columns (`pwm_us`, `rpm`, `thrust_N`, `torque_N_m`) drawn from `spec` with its seed."""
    vehicle = load_vehicle(_vehicle_ref(spec))
    p = spec.pwm
    up = np.arange(p["start_us"], p["stop_us"] + p["step_us"] / 2, p["step_us"])
    pwm = np.concatenate([up if i % 2 == 0 else up[::-1] for i in range(int(p["sweeps"]))])
    rng = np.random.default_rng(spec.seed)
    rpm_true = spec.true_rpm(pwm)
    thrust_true = propulsion.dynamic_thrust_N(rpm_true, vehicle.propeller_diameter_in, vehicle.propeller_pitch_in)
    torque_true = spec.torque["torque_to_thrust_m"] * thrust_true
    n = spec.noise
    rpm = np.where(rpm_true > 0, rpm_true + rng.normal(0.0, n["rpm"], pwm.size), 0.0)
    return {"pwm_us": pwm, "rpm": np.maximum(rpm, 0.0),
            "thrust_N": thrust_true + rng.normal(0.0, n["thrust_N"], pwm.size),
            "torque_N_m": torque_true + rng.normal(0.0, n["torque_N_m"], pwm.size)}


def _vehicle_ref(spec: SyntheticSpec) -> str:
    """The spec's vehicle: a name, or a path relative to the spec file."""
    ref = spec.vehicle
    if ref.endswith(".toml") and not os.path.isabs(ref):
        return str(Path(spec.path).parent / ref)
    return ref


def header(spec: SyntheticSpec) -> list[str]:
    """The comment lines that say plainly the data is synthetic, and how to regenerate it."""
    return ["SYNTHETIC bench data: NOT measurements. Generated by quadopt.calibration.synthetic from",
            f"{Path(spec.path).name} (seed {spec.seed}): thrust from eq. 2.38 for the propeller of "
            f"'{spec.vehicle}', torque = {spec.torque['torque_to_thrust_m']:g} m x thrust,",
            f"quadratic rpm-pwm map above a dead band at {spec.rpm_map['dead_band_edge_us']:g} us; Gaussian noise "
            f"sd {spec.noise['rpm']:g} rpm, {spec.noise['thrust_N']:g} N, {spec.noise['torque_N_m']:g} N*m.",
            f"Regenerate: python -m quadopt.calibration.synthetic {Path(spec.path).name} OUT.csv"]


def main(argv: list[str] | None = None) -> int:
    """`python -m quadopt.calibration.synthetic SPEC.toml OUT.csv`: write the synthetic bench CSV of
    SPEC; returns the exit code (2 on a bad spec, with a one-line error)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m quadopt.calibration.synthetic SPEC.toml OUT.csv", file=sys.stderr)
        return 2
    try:
        spec = load_spec(argv[0])
        write_bench_csv(argv[1], generate(spec), header(spec))
    except CalibrationError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {argv[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
