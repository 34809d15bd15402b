"""Derived figures of a vehicle (hover thrust, rpm, pwm, thrust-to-weight), for reports and the CLI."""

from __future__ import annotations

import numpy as np

from . import propulsion
from .vehicle import Vehicle


def hover_thrust_N(vehicle: Vehicle) -> np.ndarray:
    """Per-rotor thrust (N) that holds the weight with zero moments (mixer pseudo-inverse)."""
    return propulsion.allocation_matrix(vehicle) @ np.array([vehicle.weight_N, 0.0, 0.0, 0.0])


def _motor_ranges(vehicle: Vehicle) -> dict[str, tuple[float, float, str]]:
    """Figure name -> (low, high, unit) of what the motors can do."""
    g = vehicle.gravity_m_s2
    return {
        "hover_thrust_per_motor_N": (vehicle.thrust_min_N, vehicle.thrust_max_N, "N"),
        "hover_thrust_per_motor_g": (vehicle.thrust_min_N / g * 1000.0, vehicle.thrust_max_N / g * 1000.0, "g"),
        "hover_rpm": (float(propulsion.thrust_to_rpm(vehicle, vehicle.thrust_min_N)), propulsion.rpm_max(vehicle),
                      "rpm"),
        "hover_pwm_us": (float(propulsion.thrust_to_pwm(vehicle, vehicle.thrust_min_N)), vehicle.pwm_max_us, "us"),
    }


def hover_warnings(vehicle: Vehicle) -> list[str]:
    """One-line warnings when the vehicle cannot hover within its motor limits (empty if it can).

    Such a file is legal (a what-if), but its hover thrust, rpm and pwm are outside the motor range.
    """
    thrust = hover_thrust_N(vehicle)
    lo, hi = vehicle.thrust_min_N, vehicle.thrust_max_N
    tol = 1e-9 * hi
    ratio = vehicle.n_rotors * hi / vehicle.weight_N
    shown_ratio = f"{ratio:.2f}" if round(ratio, 2) < 1 else f"{ratio:.6f}"  # never "1.00 < 1"
    with np.errstate(invalid="ignore"):
        pwm = np.asarray(propulsion.thrust_to_pwm(vehicle, thrust), float)
    beyond = "the hover thrust, rpm and pwm shown are outside the motor range"

    def rotors(mask) -> str:
        idx = np.flatnonzero(mask)
        return "every rotor" if len(idx) == len(thrust) else "rotor " + ", ".join(str(i + 1) for i in idx)

    warnings = []
    above = thrust > hi + tol
    if ratio < 1.0:
        warnings.append(
            f"cannot hover: thrust-to-weight {shown_ratio} < 1 ({vehicle.n_rotors} x motor.thrust_max_N = "
            f"{vehicle.n_rotors * hi:.4g} N against a weight of {vehicle.weight_N:.4g} N); {beyond} "
            f"(hover pwm {np.nanmax(pwm):.0f} us > motor.pwm_max_us = {vehicle.pwm_max_us:g} us)")
    elif above.any():
        warnings.append(
            f"cannot hover: {rotors(above)} needs as much as {thrust.max():.4g} N, above motor.thrust_max_N = {hi:g} N "
            f"(the rotor layout loads it unevenly); {beyond} (hover pwm up to {np.nanmax(pwm):.0f} us > "
            f"motor.pwm_max_us = {vehicle.pwm_max_us:g} us)")
    below = thrust < lo - tol
    if below.any():
        if thrust.min() < 0:
            low = "a negative thrust: the rotor would have to pull, which no pwm gives"
        else:
            low = (f"hover pwm down to {np.min(pwm):.0f} us, below the {float(propulsion.thrust_to_pwm(vehicle, lo)):.0f} us "
                   "of motor.thrust_min_N")
        warnings.append(
            f"cannot hover: {rotors(below)} needs as little as {thrust.min():.4g} N, below motor.thrust_min_N = {lo:g} N; "
            f"{beyond} ({low})")
    return warnings


def vehicle_report(vehicle: Vehicle) -> dict:
    """Parameters with provenance, derived hover figures (SI units; names carry the unit), and
    `warnings` (see `hover_warnings`) with `out_of_range`: figure name -> the motor range it leaves."""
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
    out_of_range = {}
    if warnings:  # flag each hover figure whose per-rotor values leave the motor range
        with np.errstate(invalid="ignore"):
            per_rotor = {"hover_thrust_per_motor_N": hover_thrust,
                         "hover_thrust_per_motor_g": hover_thrust / vehicle.gravity_m_s2 * 1000.0,
                         "hover_rpm": hover_rpm,
                         "hover_pwm_us": propulsion.rpm_to_pwm(vehicle, hover_rpm)}
        for key, (lo, hi, unit) in _motor_ranges(vehicle).items():
            tol = 1e-9 * max(abs(lo), abs(hi))
            bad = [i for i, x in enumerate(np.asarray(per_rotor[key], float), 1)
                   if not lo - tol <= x <= hi + tol]  # nan (a rotor that would have to pull) is bad too
            if bad:
                which = "every rotor" if len(bad) == vehicle.n_rotors else "rotor " + ", ".join(map(str, bad))
                out_of_range[key] = f"OUTSIDE the motor range {lo:.6g}..{hi:.6g} {unit} ({which}): cannot hover"
    return {"name": vehicle.name, "description": vehicle.description, "file": vehicle.path,
            "parameters": parameters, "derived": derived, "warnings": warnings, "out_of_range": out_of_range}
