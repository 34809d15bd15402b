"""Derived figures of a vehicle (hover thrust, rpm, pwm, thrust-to-weight), for reports and the CLI."""

from __future__ import annotations

import numpy as np

from . import propulsion
from .vehicle import Vehicle


def vehicle_report(vehicle: Vehicle) -> dict:
    """Parameters with provenance and derived hover figures (SI units; names carry the unit)."""
    hover_thrust = propulsion.allocation_matrix(vehicle) @ np.array([vehicle.weight_N, 0.0, 0.0, 0.0])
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
    return {"name": vehicle.name, "description": vehicle.description, "file": vehicle.path,
            "parameters": parameters, "derived": derived}
