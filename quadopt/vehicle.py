"""Vehicle parameters: load `models/*.toml`, validate every key, and derive figures.

A vehicle file holds quantities as `{ value = ..., source = "..." }` or
`{ value = ..., assumption = "..." }`, so every number carries its provenance. Units are part of the
key name (SI unless the suffix says `_in`, `_us` or `_deg`). The body frame is front-right-down.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from . import datafiles, naming
from .errors import VehicleError
from .propulsion import mixer_matrix, rpm_max, rpm_pwm_slope, thrust_coeff_N_per_rpm2
from .schema import Checker, Field, is_number

SCHEMA_VERSION = 1
SPINS = ("ccw", "cw")  # seen from above; ccw rotors push the body's yaw along +z (down)


def _positive(key, unit):
    return Field(key, "number", unit=unit, lo=0, lo_open=True)


def _nonneg(key, unit):
    return Field(key, "number", unit=unit, lo=0)


# section -> the quantities in it; each is written { value = ..., source|assumption = "..." }
_QUANTITIES = {
    "body": (
        _positive("mass_kg", "kg"),
        Field("inertia_kg_m2", "array", unit="kg m^2, body frame",
              what="3 diagonal entries or a 3x3 symmetric positive-definite matrix"),
        _positive("gravity_m_s2", "m/s^2"),
    ),
    "propeller": (_positive("diameter_in", "in"), _positive("pitch_in", "in")),
    "motor": (
        _positive("thrust_max_N", "N"), _nonneg("thrust_min_N", "N"), _positive("torque_to_thrust_m", "m"),
        _positive("pwm_min_us", "us"), _positive("pwm_max_us", "us"), _nonneg("rpm_at_pwm_min", "rpm"),
        # optional: energy objectives; a measured thrust coefficient (None: eq. 2.38) and a curved
        # rpm-pwm map (0: linear), both written by `quadopt calibrate`
        Field("electrical_efficiency", "number", default=1.0, lo=0, lo_open=True, hi=1),
        Field("thrust_coeff_N_per_rpm2", "number", default=None, unit="N/rpm^2", lo=0, lo_open=True),
        Field("rpm_pwm_curvature_rpm_per_us2", "number", default=0.0, unit="rpm/us^2"),
    ),
}
_TOP = (
    Field("schema_version", "integer", what=f"the integer {SCHEMA_VERSION}"),
    Field("name", "string"), Field("description", "string"),
)
_ROTOR = (
    Field("position_m", "vector", length=3, what="a list of 3 numbers [x, y, z] in metres, body frame FRD"),
    Field("spin", "string", choices=SPINS, what=f"one of {list(SPINS)} (seen from above)"),
    Field("source", "string", what="a string saying where the geometry comes from"),
)
_PROVENANCE_KEYS = {"value", "source", "assumption"}


@dataclass(frozen=True)
class Rotor:
    """One rotor: position in the body frame (m, FRD) and spin direction seen from above."""

    position_m: tuple[float, float, float]
    spin: str

    @property
    def spin_sign(self) -> int:
        """+1 for counter-clockwise seen from above (angular velocity along -z of the body frame), -1 for
        clockwise."""
        return 1 if self.spin == "ccw" else -1


@dataclass(frozen=True, eq=False)
class Vehicle:
    """Validated vehicle parameters (SI units; body frame FRD; rotors in file order). Two vehicles are
    equal when every parameter is (the inertia matrix elementwise; the provenance texts are not
    compared); a Vehicle is not hashable, as it holds an array."""

    name: str
    description: str
    path: str
    mass_kg: float
    inertia_kg_m2: np.ndarray  # 3x3, body frame
    gravity_m_s2: float
    propeller_diameter_in: float
    propeller_pitch_in: float
    thrust_max_N: float
    thrust_min_N: float
    torque_to_thrust_m: float
    pwm_min_us: float
    pwm_max_us: float
    rpm_at_pwm_min: float
    electrical_efficiency: float
    rotors: tuple[Rotor, ...]
    provenance: dict = field(default_factory=dict, compare=False)  # "section.key" -> source text
    thrust_coeff_N_per_rpm2: float | None = None  # measured static T/rpm^2 (N/rpm^2); None: eq. 2.38
    rpm_pwm_curvature_rpm_per_us2: float = 0.0  # quadratic term of the rpm-pwm map (rpm/us^2)

    @property
    def n_rotors(self) -> int:
        """Number of rotors."""
        return len(self.rotors)

    @property
    def weight_N(self) -> float:
        """Weight m g (N)."""
        return self.mass_kg * self.gravity_m_s2

    def __eq__(self, other: object) -> bool:
        # the generated __eq__ compares field tuples, which raises on the inertia ndarray
        if not isinstance(other, Vehicle):
            return NotImplemented
        def same(a, b) -> bool:
            return np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
        return all(same(getattr(self, f.name), getattr(other, f.name)) for f in fields(self) if f.compare)

    __hash__ = None

    def __reduce__(self):  # picklable for process pools: reload from the file
        return (load_vehicle, (self.path,))


def models_dirs() -> list[Path]:
    """Folders searched for `NAME.toml`: $QUADOPT_MODELS, ./models, then the repository's models/."""
    return datafiles.search_dirs("QUADOPT_MODELS", "models")


def list_vehicles() -> dict[str, Path]:
    """Map vehicle name -> file for every `*.toml` in the model folders (first folder wins)."""
    return datafiles.list_named(models_dirs())


def resolve_vehicle_path(name_or_path: str | os.PathLike) -> Path:
    """A path to an existing file, or a vehicle name looked up in `models_dirs()`."""
    return datafiles.resolve(name_or_path, models_dirs(), "vehicle", VehicleError)


def load_vehicle(name_or_path: str | os.PathLike) -> Vehicle:
    """Load and validate a vehicle file; raise VehicleError naming the file and key on any mistake."""
    path = resolve_vehicle_path(name_or_path)
    return parse_vehicle(datafiles.read_toml(path, VehicleError), str(path))


def parse_vehicle(data: dict, path: str = "<dict>") -> Vehicle:
    """Validate a parsed vehicle table (see module docstring for the format)."""
    c = Checker(path, VehicleError)
    fail = c.fail
    # "control": Bryson's-rule limits for LQR, validated by quadopt.lqr.weights
    top = c.table(data, _TOP, extra=("rotors", "control", *_QUANTITIES))
    c.check(top["schema_version"] == SCHEMA_VERSION, "schema_version", f"the integer {SCHEMA_VERSION}",
            top["schema_version"])
    c.check(naming.name_error(top["name"]) is None, "name", naming.name_error(top["name"]), repr(top["name"]))

    values: dict[str, object] = {}
    provenance: dict[str, str] = {}
    for section, fields in _QUANTITIES.items():
        if section not in data:
            raise fail(section, f"a table [{section}] (missing key)")
        table = c.keys(data[section], {f.key for f in fields}, section)
        for f in fields:
            full = f"{section}.{f.key}"
            if f.key not in table:
                values[f.key] = c.value(table, f, section)  # the default, or "missing key"
                continue
            entry = table[f.key]
            if not isinstance(entry, dict) or "value" not in entry:
                raise fail(full, "a table { value = ..., source = \"...\" } or { value = ..., assumption = \"...\" }")
            extra = set(entry) - _PROVENANCE_KEYS
            if extra:
                raise fail(f"{full}.{sorted(extra)[0]}", "only 'value', 'source' and 'assumption' (unknown key)")
            notes = [entry.get("source"), entry.get("assumption")]
            if not any(isinstance(n, str) and n.strip() for n in notes):
                raise fail(full, "a 'source' or an 'assumption' string saying where the value comes from")
            provenance[full] = entry.get("source") or "ASSUMPTION: " + entry["assumption"]
            if f.key == "inertia_kg_m2":
                values[f.key] = _inertia(entry["value"], lambda e: fail(full, e))
            else:
                values[f.key] = c.convert(entry["value"], f, full)

    motor = values
    if motor["thrust_min_N"] >= motor["thrust_max_N"]:
        raise fail("motor.thrust_min_N",
                   f"less than motor.thrust_max_N = {motor['thrust_max_N']:g}, got {motor['thrust_min_N']:g}")
    if motor["pwm_min_us"] >= motor["pwm_max_us"]:
        raise fail("motor.pwm_min_us",
                   f"less than motor.pwm_max_us = {motor['pwm_max_us']:g}, got {motor['pwm_min_us']:g}")

    rotors_raw = data.get("rotors")
    if not isinstance(rotors_raw, list) or len(rotors_raw) < 4:
        raise fail("rotors", "at least 4 [[rotors]] tables (position_m, spin, source)")
    rotors = []
    for i, r in enumerate(rotors_raw, 1):
        key = f"rotors[{i}]"
        if not isinstance(r, dict):
            raise fail(key, "a table with position_m, spin, source")
        r = c.table(r, _ROTOR, key)
        if not r["source"].strip():
            raise fail(f"{key}.source", "a string saying where the geometry comes from")
        rotors.append(Rotor(r["position_m"], r["spin"]))
        provenance[key] = r["source"]

    vehicle = Vehicle(
        name=data["name"], description=data["description"], path=path,
        mass_kg=values["mass_kg"], inertia_kg_m2=values["inertia_kg_m2"], gravity_m_s2=values["gravity_m_s2"],
        propeller_diameter_in=values["diameter_in"], propeller_pitch_in=values["pitch_in"],
        thrust_max_N=values["thrust_max_N"], thrust_min_N=values["thrust_min_N"],
        torque_to_thrust_m=values["torque_to_thrust_m"], pwm_min_us=values["pwm_min_us"],
        pwm_max_us=values["pwm_max_us"], rpm_at_pwm_min=values["rpm_at_pwm_min"],
        electrical_efficiency=values["electrical_efficiency"],
        rotors=tuple(rotors), provenance=provenance,
        thrust_coeff_N_per_rpm2=values["thrust_coeff_N_per_rpm2"],
        rpm_pwm_curvature_rpm_per_us2=values["rpm_pwm_curvature_rpm_per_us2"],
    )
    _check_pwm_map(vehicle, fail)
    _check_controllable(vehicle, fail)
    return vehicle


def _inertia(v, fail) -> np.ndarray:
    # numbers only: numpy would also read "0.1" and true as floats (v is a list: the schema checked it)
    if not all(is_number(x) for row in v for x in (row if isinstance(row, list) else [row])):
        raise fail("3 diagonal entries or a 3x3 matrix of numbers")
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise fail("3 diagonal entries or a 3x3 matrix of numbers") from None
    if a.shape == (3,):
        a = np.diag(a)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise fail("3 diagonal entries or a 3x3 matrix of numbers")
    if not np.allclose(a, a.T, rtol=0, atol=1e-12 * np.abs(a).max()):
        raise fail("a symmetric 3x3 matrix")
    if np.linalg.eigvalsh(a).min() <= 0:
        raise fail("a positive-definite inertia (all eigenvalues > 0)")
    # Rigid bodies obey the triangle inequality on principal moments.
    ev = np.linalg.eigvalsh(a)
    if ev[0] + ev[1] < ev[2] * (1 - 1e-12):
        raise fail("principal moments satisfying the triangle inequality (I1 + I2 >= I3)")
    return a


def _check_controllable(vehicle: Vehicle, fail) -> None:
    if np.linalg.matrix_rank(mixer_matrix(vehicle)) < 4:
        raise fail("rotors", "a rotor geometry that can produce thrust and all three moments (mixer of rank 4)")


def _check_pwm_map(vehicle: Vehicle, fail) -> None:
    """The linear rpm-pwm map must rise from `rpm_at_pwm_min` at pwm_min to the rpm of
    `thrust_max_N` (eq. 2.38) at pwm_max, and the thrust range must lie inside it, so that every
    thrust the allocation may command has a pulse width in [pwm_min_us, pwm_max_us]."""
    top = rpm_max(vehicle)
    if vehicle.rpm_at_pwm_min >= top:
        raise fail("motor.rpm_at_pwm_min",
                   f"less than {top:.6g} rpm, the rpm at motor.thrust_max_N = {vehicle.thrust_max_N:g} N "
                   f"through eq. 2.38 (the rpm at motor.pwm_max_us), got {vehicle.rpm_at_pwm_min:g}")
    slope, span = rpm_pwm_slope(vehicle), vehicle.pwm_max_us - vehicle.pwm_min_us
    k2 = vehicle.rpm_pwm_curvature_rpm_per_us2
    if min(slope, slope + 2 * k2 * span) <= 0:  # the derivative is affine in pwm: check both ends
        raise fail("motor.rpm_pwm_curvature_rpm_per_us2",
                   f"a curvature that keeps the rpm-pwm map rising on [pwm_min_us, pwm_max_us], got {k2:g}")
    idle_thrust = thrust_coeff_N_per_rpm2(vehicle) * vehicle.rpm_at_pwm_min**2
    if vehicle.thrust_min_N < idle_thrust * (1 - 1e-6):  # 1e-6: the 6 digits printed below pass
        raise fail("motor.thrust_min_N",
                   f"at least {idle_thrust:.6g} N, the thrust at motor.rpm_at_pwm_min = "
                   f"{vehicle.rpm_at_pwm_min:g} rpm through eq. 2.38 (lower thrusts would need a pulse "
                   f"below motor.pwm_min_us), got {vehicle.thrust_min_N:g}")
