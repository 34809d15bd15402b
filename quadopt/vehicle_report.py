"""Derived figures of a vehicle (hover thrust, rpm, pwm, thrust-to-weight), for reports and the CLI."""

from __future__ import annotations

import numpy as np

from . import propulsion
from .vehicle import Vehicle


def hover_thrust_N(vehicle: Vehicle) -> np.ndarray:
    """Per-rotor thrust (N) that holds the weight with zero moments (mixer pseudo-inverse)."""
    return propulsion.allocation_matrix(vehicle) @ np.array([vehicle.weight_N, 0.0, 0.0, 0.0])


def hover_warnings(vehicle: Vehicle) -> list[str]:
    """One-line warnings when some rotor's hover thrust (N) leaves [thrust_min_N, thrust_max_N] (empty if
    the vehicle can hover). Such a file is legal (a what-if), but its hover figures are then outside
    the motor range."""
    thrust = hover_thrust_N(vehicle)
    lo, hi = vehicle.thrust_min_N, vehicle.thrust_max_N
    bad = np.flatnonzero((thrust < lo - 1e-9 * hi) | (thrust > hi + 1e-9 * hi))
    if not bad.size:
        return []
    ratio = vehicle.n_rotors * hi / vehicle.weight_N
    shown_ratio = f"{ratio:.2f}" if round(ratio, 2) < 1 else f"{ratio:.6f}"  # never "1.00 < 1"
    which = "every rotor" if bad.size == thrust.size else "rotor " + ", ".join(str(i + 1) for i in bad)
    with np.errstate(invalid="ignore"):  # a rotor that would have to pull has no pwm
        pwm = np.asarray(propulsion.thrust_to_pwm(vehicle, thrust), float)[bad]
    pwm_text = ", ".join(dict.fromkeys("none (negative thrust)" if np.isnan(v) else f"{v:.0f} us" for v in pwm))
    need = ", ".join(dict.fromkeys(f"{thrust[i]:.4g}" for i in bad))  # each distinct value once
    return [f"cannot hover: {which} would need {need} N, outside "
            f"[motor.thrust_min_N, motor.thrust_max_N] = [{lo:g}, {hi:g}] N (thrust-to-weight "
            f"{shown_ratio}{' < 1' if ratio < 1 else ''}); the hover thrust, rpm and pwm shown are outside "
            f"the motor range (hover pwm {pwm_text}; motor range {vehicle.pwm_min_us:g}..{vehicle.pwm_max_us:g} us)"]


def vehicle_report(vehicle: Vehicle) -> dict:
    """Parameters with provenance, derived hover figures (SI units; names carry the unit), and
    `warnings` (see `hover_warnings`) and `out_of_range`: the hover figures a warning makes meaningless."""
    hover_thrust = hover_thrust_N(vehicle)
    with np.errstate(invalid="ignore"):
        hover_rpm = propulsion.thrust_to_rpm(vehicle, hover_thrust)
    values = {
        "body.mass_kg": vehicle.mass_kg,
        "body.inertia_kg_m2": np.diag(vehicle.inertia_kg_m2).tolist()
        if np.count_nonzero(vehicle.inertia_kg_m2 - np.diag(np.diag(vehicle.inertia_kg_m2))) == 0
        else vehicle.inertia_kg_m2.tolist(),
        "body.gravity_m_s2": vehicle.gravity_m_s2,
        "propeller.diameter_in": vehicle.propeller_diameter_in,
        "propeller.pitch_in": vehicle.propeller_pitch_in,
        "motor.thrust_max_N": vehicle.thrust_max_N,
        "motor.thrust_min_N": vehicle.thrust_min_N,
        "motor.torque_to_thrust_m": vehicle.torque_to_thrust_m,
        "motor.pwm_min_us": vehicle.pwm_min_us,
        "motor.pwm_max_us": vehicle.pwm_max_us,
        "motor.rpm_at_pwm_min": vehicle.rpm_at_pwm_min,
        "motor.electrical_efficiency": vehicle.electrical_efficiency,
    }
    if vehicle.thrust_coeff_N_per_rpm2 is not None:  # optional keys written by `quadopt calibrate`
        values["motor.thrust_coeff_N_per_rpm2"] = vehicle.thrust_coeff_N_per_rpm2
    if vehicle.rpm_pwm_curvature_rpm_per_us2:
        values["motor.rpm_pwm_curvature_rpm_per_us2"] = vehicle.rpm_pwm_curvature_rpm_per_us2
    parameters = {k: {"value": v, "source": vehicle.provenance.get(k, "default")} for k, v in values.items()}
    for i, r in enumerate(vehicle.rotors, 1):
        parameters[f"rotors[{i}]"] = {"value": f"{list(r.position_m)} {r.spin}", "source": vehicle.provenance.get(f"rotors[{i}]", "")}
    derived = {
        "hover_thrust_per_motor_N": float(np.mean(hover_thrust)),
        "hover_thrust_per_motor_g": float(np.mean(hover_thrust)) / vehicle.gravity_m_s2 * 1000.0,
        "thrust_to_weight": vehicle.n_rotors * vehicle.thrust_max_N / vehicle.weight_N,
        "hover_rpm": float(np.mean(hover_rpm)),
        "hover_pwm_us": float(np.mean(propulsion.rpm_to_pwm(vehicle, hover_rpm))),
        "max_rpm": propulsion.rpm_max(vehicle),
        "thrust_coeff_N_per_rpm2": propulsion.thrust_coeff_N_per_rpm2(vehicle),
        "thrust_coeff_N_per_rad2_s2": propulsion.thrust_coeff_N_per_rad2(vehicle),
    }
    derived = {k: (None if np.isnan(v) else v) for k, v in derived.items()}  # a pulling rotor: no rpm, no pwm
    warnings = hover_warnings(vehicle)
    hover_figures = ("hover_thrust_per_motor_N", "hover_thrust_per_motor_g", "hover_rpm", "hover_pwm_us")
    out_of_range = {k: "OUTSIDE the motor range: cannot hover (see the warning)" for k in hover_figures} \
        if warnings else {}
    return {"name": vehicle.name, "description": vehicle.description, "file": vehicle.path,
            "parameters": parameters, "derived": derived, "warnings": warnings, "out_of_range": out_of_range}
