"""Propulsion: rotor geometry -> mixer (eq. 2.36), allocation with saturation (eq. 2.37), the dynamic
thrust formula (eq. 2.38) and the rpm-pwm map.

Rotor i produces thrust T_i (N) along -z_body and a drag reaction torque kappa*T_i about z_body, whose
sign is the rotor's spin sign (+1 for ccw seen from above). With r_i its position (m, body FRD), the
mixer column is [1, (r_i x -e_z), spin_i*kappa] * T_i, i.e. wrench = M @ thrust with
wrench = [T, l, m, n] (N, N·m, body frame). As in PX4, the matrix is derived from geometry, never typed.

Rotor speeds are in rad/s unless a name says rpm. The functions work on floats, numpy arrays and
casadi expressions alike.

This module does not import `quadopt.vehicle`: the vehicle loader uses it to check a file's physics
(mixer rank, pwm map), so the arrow runs vehicle -> propulsion. The functions take any object with the
attributes of `PropulsionParameters`, which `quadopt.vehicle.Vehicle` has.
"""

from __future__ import annotations

import math
from typing import Protocol, Sequence

import casadi as ca
import numpy as np


class RotorGeometry(Protocol):
    """One rotor: position (m, body FRD) and spin sign (+1 ccw seen from above)."""

    position_m: tuple[float, float, float]
    spin_sign: int


class PropulsionParameters(Protocol):
    """The vehicle parameters propulsion reads (SI; `quadopt.vehicle.Vehicle` documents each)."""

    rotors: Sequence[RotorGeometry]
    torque_to_thrust_m: float
    propeller_diameter_in: float
    propeller_pitch_in: float
    thrust_min_N: float
    thrust_max_N: float
    pwm_min_us: float
    pwm_max_us: float
    rpm_at_pwm_min: float
    thrust_coeff_N_per_rpm2: float | None  # measured (a calibrated file), or None: eq. 2.38
    rpm_pwm_curvature_rpm_per_us2: float  # 0 unless calibrated


RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
# Constants of the dynamic thrust formula, eq. 2.38 (inches, rpm, m/s -> N).
_EQ238_GAIN = 4.392399e-8
_EQ238_SPEED = 4.23333e-4


def dynamic_thrust_N(rpm, diameter_in, pitch_in, airspeed_m_s=0.0):
    """Propeller thrust (N) from eq. 2.38 at `rpm`, for a propeller of `diameter_in` x `pitch_in`
    inches moving forward at `airspeed_m_s` (m/s, along the thrust axis)."""
    return (_EQ238_GAIN * rpm * diameter_in**3.5 / pitch_in**0.5
            * (_EQ238_SPEED * rpm * pitch_in - airspeed_m_s))


def eq238_thrust_coeff_N_per_rpm2(vehicle: PropulsionParameters) -> float:
    """Static thrust coefficient k with T = k * rpm^2 (N/rpm^2) that eq. 2.38 gives at zero airspeed
    for the vehicle's propeller (whatever the vehicle file says it measured)."""
    return float(dynamic_thrust_N(1.0, vehicle.propeller_diameter_in, vehicle.propeller_pitch_in))


def thrust_coeff_N_per_rpm2(vehicle: PropulsionParameters) -> float:
    """Static thrust coefficient k with T = k * rpm^2 (N/rpm^2): the file's measured
    `motor.thrust_coeff_N_per_rpm2` when it has one (a calibrated model), else eq. 2.38."""
    if vehicle.thrust_coeff_N_per_rpm2 is not None:
        return vehicle.thrust_coeff_N_per_rpm2
    return eq238_thrust_coeff_N_per_rpm2(vehicle)


def thrust_coeff_N_per_rad2(vehicle: PropulsionParameters) -> float:
    """The seed's thrust constant c with T = c * omega^2 (N/(rad/s)^2), eq. 2.36."""
    return thrust_coeff_N_per_rpm2(vehicle) * RPM_PER_RAD_S**2


def mixer_matrix(vehicle: PropulsionParameters, torque_to_thrust_m=None):
    """Mixer M (4 x n_rotors): [T, l, m, n] = M @ per-rotor thrust (N -> N, N·m; body FRD).

    `torque_to_thrust_m` overrides the vehicle's value; pass a casadi symbol to get a symbolic matrix.
    Numeric input gives a numpy array.
    """
    kappa = vehicle.torque_to_thrust_m if torque_to_thrust_m is None else torque_to_thrust_m
    thrust_axis = ca.DM([0.0, 0.0, -1.0])  # unit force per newton of rotor thrust, body frame
    columns = []
    for rotor in vehicle.rotors:
        moment_arm = ca.cross(ca.DM(rotor.position_m), thrust_axis)
        # Reaction torque: minus the rotor's angular-velocity direction (spin_sign * thrust_axis).
        reaction = -rotor.spin_sign * kappa * thrust_axis
        columns.append(ca.vertcat(1.0, moment_arm + reaction))
    m = ca.horzcat(*columns)
    return np.array(m, dtype=float) if isinstance(m, ca.DM) else m


def allocation_matrix(vehicle: PropulsionParameters) -> np.ndarray:
    """Pseudo-inverse of the mixer: per-rotor thrust (N) = A @ [T, l, m, n] (minimum-norm for n > 4)."""
    return np.linalg.pinv(mixer_matrix(vehicle))


def rpm_max(vehicle: PropulsionParameters) -> float:
    """Rotor speed (rpm) at the maximum thrust, through eq. 2.38."""
    return math.sqrt(vehicle.thrust_max_N / thrust_coeff_N_per_rpm2(vehicle))


def rpm_pwm_slope(vehicle: PropulsionParameters) -> float:
    """Slope (rpm/us) of the rpm-pwm map at pwm_min: the map rises from `rpm_at_pwm_min` at pwm_min
    to `rpm_max` at pwm_max with the file's curvature (rpm/us^2, 0 unless calibrated)."""
    span = vehicle.pwm_max_us - vehicle.pwm_min_us
    return (rpm_max(vehicle) - vehicle.rpm_at_pwm_min) / span - vehicle.rpm_pwm_curvature_rpm_per_us2 * span


def pwm_to_rpm(vehicle: PropulsionParameters, pwm_us):
    """Rotor speed (rpm) at a pwm pulse width (us): r0 + s (pwm - pwm_min) + k2 (pwm - pwm_min)^2 with
    r0 = `rpm_at_pwm_min`, k2 = `rpm_pwm_curvature_rpm_per_us2` and s such that pwm_max gives `rpm_max`."""
    d = pwm_us - vehicle.pwm_min_us
    rpm = vehicle.rpm_at_pwm_min + rpm_pwm_slope(vehicle) * d
    k2 = vehicle.rpm_pwm_curvature_rpm_per_us2
    return rpm + k2 * d**2 if k2 else rpm


def rpm_to_pwm(vehicle: PropulsionParameters, rpm):
    """Inverse of `pwm_to_rpm` (us); the map rises on [pwm_min, pwm_max] (checked when loading)."""
    s, k2, excess = rpm_pwm_slope(vehicle), vehicle.rpm_pwm_curvature_rpm_per_us2, rpm - vehicle.rpm_at_pwm_min
    if not k2:
        return vehicle.pwm_min_us + excess / s
    # Root of k2 d^2 + s d - excess = 0 in the form that does not cancel for small k2.
    return vehicle.pwm_min_us + 2 * excess / (s + (s**2 + 4 * k2 * excess) ** 0.5)


def thrust_to_rpm(vehicle: PropulsionParameters, thrust_N):
    """Rotor speed (rpm) giving `thrust_N` (N >= 0) statically."""
    return (thrust_N / thrust_coeff_N_per_rpm2(vehicle)) ** 0.5


def pwm_to_thrust(vehicle: PropulsionParameters, pwm_us):
    """Static thrust (N) at a pwm pulse width (us), through the rpm map and eq. 2.38."""
    return thrust_coeff_N_per_rpm2(vehicle) * pwm_to_rpm(vehicle, pwm_us) ** 2


def pwm_to_torque(vehicle: PropulsionParameters, pwm_us):
    """Rotor drag torque (N·m) at a pwm pulse width (us)."""
    return vehicle.torque_to_thrust_m * pwm_to_thrust(vehicle, pwm_us)


def thrust_to_pwm(vehicle: PropulsionParameters, thrust_N):
    """Pwm pulse width (us) that gives `thrust_N` statically."""
    return rpm_to_pwm(vehicle, thrust_to_rpm(vehicle, thrust_N))


def shaft_power_W(vehicle: PropulsionParameters, thrust_N, torque_to_thrust_m=None):
    """Mechanical power of one rotor, Q * omega (W), at static thrust `thrust_N` (N).

    Q = kappa T and omega = sqrt(T / c), so P = kappa T^1.5 / sqrt(c).
    """
    kappa = vehicle.torque_to_thrust_m if torque_to_thrust_m is None else torque_to_thrust_m
    return kappa * thrust_N**1.5 / math.sqrt(thrust_coeff_N_per_rad2(vehicle))


def saturate(vehicle: PropulsionParameters, thrust_N):
    """Clip each rotor's thrust (N) to [thrust_min_N, thrust_max_N]."""
    return ca.fmin(ca.fmax(thrust_N, vehicle.thrust_min_N), vehicle.thrust_max_N)


def allocation_function(vehicle: PropulsionParameters) -> ca.Function:
    """casadi Function `allocate(wrench) -> (thrust_N, omega_sq, pwm_us)`, eq. 2.37 with saturation.

    wrench = [T, l, m, n] (N, N·m, body FRD) -> per-rotor thrust via the mixer's pseudo-inverse,
    clipped to the rotor limits, then squared speed ((rad/s)^2) and pwm (us) of each rotor.
    """
    wrench = ca.SX.sym("wrench", 4)
    thrust = saturate(vehicle, ca.mtimes(ca.DM(allocation_matrix(vehicle)), wrench))
    omega_sq = thrust / thrust_coeff_N_per_rad2(vehicle)
    pwm = thrust_to_pwm(vehicle, thrust)
    return ca.Function("allocate", [wrench], [thrust, omega_sq, pwm],
                       ["wrench"], ["thrust_N", "omega_sq", "pwm_us"])
