"""Mixer from geometry (eq. 2.36), allocation and saturation (eq. 2.37), thrust formula (eq. 2.38)."""

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadopt import propulsion
from quadopt.vehicle import load_vehicle

PLUS = load_vehicle("fpv250")
CROSS = load_vehicle("fpv250x")


def test_plus_mixer_is_eq_2_36_symbolically():
    s = ca.SX.sym("s", 4)  # squared rotor speeds, (rad/s)^2
    kappa = ca.SX.sym("kappa")  # rotor torque / thrust, m
    c = propulsion.thrust_coeff_N_per_rad2(PLUS)
    d = 0.088388
    a = kappa * c / d  # the seed's drag constant: n = a d sum(+-w^2) with rotor torque kappa c w^2
    wrench = ca.mtimes(propulsion.mixer_matrix(PLUS, kappa), c * s)
    seed = ca.vertcat(c * (s[0] + s[1] + s[2] + s[3]), c * d * (s[0] - s[2]), c * d * (s[1] - s[3]),
                      a * d * (s[0] - s[1] + s[2] - s[3]))
    # Both sides are linear in s and affine in kappa, so they are the same polynomial iff the
    # coefficient matrix of the difference and its kappa-derivative vanish.
    coeff = ca.jacobian(wrench - seed, s)
    slope = ca.jacobian(ca.vec(coeff), kappa)
    assert not ca.depends_on(coeff, s) and not ca.depends_on(slope, kappa)
    values = ca.Function("coeff", [kappa], [coeff, slope])(0.0)
    assert all(np.abs(np.array(v)).max() < 1e-18 for v in values)


def test_cross_layout_has_the_same_moment_arms():
    m = propulsion.mixer_matrix(CROSS)
    assert np.abs(m[1:3]) == pytest.approx(np.full((2, 4), 0.088388))
    assert np.sort(m[3]) == pytest.approx([-0.0125, -0.0125, 0.0125, 0.0125])
    # Hover: equal thrusts give a pure vertical force.
    assert np.abs(m[1:] @ np.ones(4)).max() < 1e-15


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, PLUS.thrust_max_N), min_size=4, max_size=4), st.sampled_from([PLUS, CROSS]))
def test_allocation_inverts_the_mixer_inside_the_limits(thrust, vehicle):
    allocate = propulsion.allocation_function(vehicle)
    wrench = propulsion.mixer_matrix(vehicle) @ np.array(thrust)
    t_back, omega_sq, pwm = (np.array(o).ravel() for o in allocate(wrench))
    assert np.allclose(t_back, thrust, atol=1e-12)
    assert np.allclose(omega_sq * propulsion.thrust_coeff_N_per_rad2(vehicle), thrust, atol=1e-12)
    assert np.allclose(propulsion.pwm_to_thrust(vehicle, pwm), thrust, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=4, max_size=4))
def test_saturation_keeps_every_rotor_within_limits(wrench):
    t, _, pwm = (np.array(o).ravel() for o in propulsion.allocation_function(PLUS)(wrench))
    assert np.all(t >= PLUS.thrust_min_N) and np.all(t <= PLUS.thrust_max_N)
    assert np.all(pwm >= PLUS.pwm_min_us - 1e-9) and np.all(pwm <= PLUS.pwm_max_us + 1e-9)


def test_eq_2_38_thrust_coefficient_and_max_rpm():
    # Hand evaluation of eq. 2.38 for a 5x3 prop: 4.392399e-8 * 5^3.5 / sqrt(3) * 4.23333e-4 * 3.
    k = 4.392399e-8 * 5**3.5 / math.sqrt(3) * 4.23333e-4 * 3
    assert propulsion.thrust_coeff_N_per_rpm2(PLUS) == pytest.approx(k, rel=1e-12)
    assert 9.0e-9 == pytest.approx(k, rel=2e-3)
    assert 16000 < propulsion.rpm_max(PLUS) < 16400  # eq. 2.38 for a 5x3 propeller: about 16,200 rpm at 240 g
    # Thrust vanishes when the airspeed reaches the pitch speed.
    rpm = 12000.0
    assert abs(propulsion.dynamic_thrust_N(rpm, 5, 3, 4.23333e-4 * rpm * 3)) < 1e-15


def test_pwm_maps_round_trip_and_hit_the_limits():
    pwm = np.linspace(PLUS.pwm_min_us, PLUS.pwm_max_us, 11)
    assert np.allclose(propulsion.rpm_to_pwm(PLUS, propulsion.pwm_to_rpm(PLUS, pwm)), pwm)
    assert propulsion.pwm_to_thrust(PLUS, PLUS.pwm_max_us) == pytest.approx(PLUS.thrust_max_N)
    torque = propulsion.pwm_to_torque(PLUS, pwm)
    assert np.allclose(torque, PLUS.torque_to_thrust_m * propulsion.pwm_to_thrust(PLUS, pwm))


def test_shaft_power_is_torque_times_speed():
    thrust = 0.8
    omega = math.sqrt(thrust / propulsion.thrust_coeff_N_per_rad2(PLUS))
    assert propulsion.shaft_power_W(PLUS, thrust) == pytest.approx(
        PLUS.torque_to_thrust_m * thrust * omega, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Rotor physics against the seed's formulas written out here (§2.4), and units arithmetic
# ---------------------------------------------------------------------------------------------
def seed_eq_2_38(rpm, d_in, pitch_in, v0=0.0):
    """Eq. 2.38 as printed: F = 4.392399e-8 RPM d^3.5 / sqrt(pitch) (4.23333e-4 RPM pitch - V0)."""
    return 4.392399e-8 * rpm * d_in**3.5 / math.sqrt(pitch_in) * (4.23333e-4 * rpm * pitch_in - v0)


def test_rpm_per_rad_s_is_60_over_2_pi():
    # 1 rad/s = 1/(2 pi) rev/s = 60/(2 pi) rev/min
    assert propulsion.RPM_PER_RAD_S == pytest.approx(60.0 / (2.0 * math.pi), rel=1e-15)


@pytest.mark.parametrize("rpm,d,pitch,v0", [
    (1000.0, 5.0, 3.0, 0.0), (9623.0, 5.0, 3.0, 0.0), (16200.0, 5.0, 3.0, 4.0),
    (12000.0, 6.0, 4.5, 7.5), (3000.0, 5.0, 3.0, 10.0), (500.0, 7.0, 3.8, 0.3)])
def test_eq_2_38_at_several_speeds_propellers_and_airspeeds(rpm, d, pitch, v0):
    assert propulsion.dynamic_thrust_N(rpm, d, pitch, v0) == pytest.approx(
        seed_eq_2_38(rpm, d, pitch, v0), rel=1e-13)


def test_static_thrust_is_k_rpm_squared_and_c_omega_squared():
    # at zero airspeed eq. 2.38 is quadratic in the speed: T = k RPM^2 = c omega^2, c = k (60 / 2 pi)^2
    k = seed_eq_2_38(1.0, 5.0, 3.0)
    c = k * (60.0 / (2.0 * math.pi)) ** 2
    assert propulsion.thrust_coeff_N_per_rpm2(PLUS) == pytest.approx(k, rel=1e-13)
    assert propulsion.thrust_coeff_N_per_rad2(PLUS) == pytest.approx(c, rel=1e-13)
    for rpm in (2000.0, 9623.0, 15000.0):
        omega = rpm * 2.0 * math.pi / 60.0
        assert propulsion.thrust_coeff_N_per_rad2(PLUS) * omega**2 == pytest.approx(
            seed_eq_2_38(rpm, 5.0, 3.0), rel=1e-13)
        assert propulsion.thrust_to_rpm(PLUS, seed_eq_2_38(rpm, 5.0, 3.0)) == pytest.approx(rpm, rel=1e-13)


def test_rpm_max_reaches_the_maximum_thrust_through_eq_2_38():
    rpm = propulsion.rpm_max(PLUS)
    assert seed_eq_2_38(rpm, 5.0, 3.0) == pytest.approx(PLUS.thrust_max_N, rel=1e-13)


IDLE = replace(PLUS, rpm_at_pwm_min=3000.0)  # an ESC that idles at 3000 rpm (both shipped files: 0)


def test_pwm_map_with_a_nonzero_idle_rpm_is_the_line_through_both_ends():
    top = math.sqrt(IDLE.thrust_max_N / seed_eq_2_38(1.0, 5.0, 3.0))   # rpm of the maximum thrust
    lo, hi = IDLE.pwm_min_us, IDLE.pwm_max_us
    for frac in (0.0, 0.25, 0.5, 1.0):
        pwm = lo + frac * (hi - lo)
        rpm = 3000.0 + frac * (top - 3000.0)
        assert propulsion.pwm_to_rpm(IDLE, pwm) == pytest.approx(rpm, rel=1e-12)
        assert propulsion.rpm_to_pwm(IDLE, rpm) == pytest.approx(pwm, rel=1e-12)
        assert propulsion.pwm_to_thrust(IDLE, pwm) == pytest.approx(seed_eq_2_38(rpm, 5.0, 3.0), rel=1e-12)
    # the idle thrust is at pwm_min, and its torque is kappa times it
    idle_thrust = seed_eq_2_38(3000.0, 5.0, 3.0)
    assert propulsion.thrust_to_pwm(IDLE, idle_thrust) == pytest.approx(lo, rel=1e-12)
    assert propulsion.pwm_to_torque(IDLE, lo) == pytest.approx(IDLE.torque_to_thrust_m * idle_thrust, rel=1e-12)


def test_allocation_with_a_nonzero_idle_rpm_returns_the_pwm_of_each_thrust():
    thrust = np.array([0.3, 0.8, 1.5, 2.2])
    _, omega_sq, pwm = (np.array(o).ravel() for o in propulsion.allocation_function(IDLE)(
        propulsion.mixer_matrix(IDLE) @ thrust))
    rpm = np.sqrt(omega_sq) * 60.0 / (2.0 * math.pi)
    assert np.allclose([seed_eq_2_38(r, 5.0, 3.0) for r in rpm], thrust, rtol=1e-12)
    top = math.sqrt(IDLE.thrust_max_N / seed_eq_2_38(1.0, 5.0, 3.0))
    expected_pwm = IDLE.pwm_min_us + (rpm - 3000.0) / (top - 3000.0) * (IDLE.pwm_max_us - IDLE.pwm_min_us)
    assert np.allclose(pwm, expected_pwm, rtol=1e-12)


def test_shaft_power_takes_the_torque_ratio_override():
    thrust = 1.2
    omega = math.sqrt(thrust / (seed_eq_2_38(1.0, 5.0, 3.0) * (60.0 / (2.0 * math.pi)) ** 2))
    for kappa in (0.005, 0.02):
        assert propulsion.shaft_power_W(PLUS, thrust, kappa) == pytest.approx(kappa * thrust * omega, rel=1e-12)


def test_allocation_function_names_its_inputs_and_outputs():
    allocate = propulsion.allocation_function(PLUS)
    assert allocate.name() == "allocate"
    assert allocate.name_in() == ["wrench"]
    assert allocate.name_out() == ["thrust_N", "omega_sq", "pwm_us"]
    assert allocate.size_in(0) == (4, 1)


def test_saturate_clips_to_the_thrust_limits():
    t = np.array([-1.0, 0.0, 1.0, 10.0])
    got = np.array(propulsion.saturate(PLUS, t)).ravel()
    assert got == pytest.approx(np.clip(t, PLUS.thrust_min_N, PLUS.thrust_max_N), abs=0)


def test_mixer_symbolic_in_the_torque_ratio_matters_away_from_the_nominal_value():
    kappa = ca.SX.sym("kappa")
    M = ca.Function("M", [kappa], [propulsion.mixer_matrix(PLUS, kappa)])
    for k in (0.0, 0.01, 0.05):
        m = np.array(M(k))
        # yaw row: the reaction torque of each rotor, +kappa for ccw, -kappa for cw (eq. 2.36)
        assert m[3] == pytest.approx([k * r.spin_sign for r in PLUS.rotors], abs=1e-15)
        assert np.array_equal(m[:3], propulsion.mixer_matrix(PLUS)[:3])


def test_a_measured_thrust_coefficient_replaces_eq_2_38():
    measured = replace(PLUS, thrust_coeff_N_per_rpm2=1.1e-8)
    assert propulsion.thrust_coeff_N_per_rpm2(measured) == 1.1e-8
    assert propulsion.eq238_thrust_coeff_N_per_rpm2(measured) == pytest.approx(seed_eq_2_38(1.0, 5.0, 3.0), rel=1e-13)
    assert propulsion.rpm_max(measured) == pytest.approx(math.sqrt(PLUS.thrust_max_N / 1.1e-8), rel=1e-13)
    assert propulsion.thrust_coeff_N_per_rad2(measured) == pytest.approx(1.1e-8 * (60 / (2 * math.pi)) ** 2, rel=1e-13)


@pytest.mark.parametrize("k2", [0.004, -0.002, 1e-12])
def test_a_curved_rpm_map_passes_through_both_ends(k2):
    curved = replace(PLUS, rpm_at_pwm_min=2000.0, rpm_pwm_curvature_rpm_per_us2=k2)
    top = math.sqrt(PLUS.thrust_max_N / seed_eq_2_38(1.0, 5.0, 3.0))
    span = PLUS.pwm_max_us - PLUS.pwm_min_us
    assert propulsion.pwm_to_rpm(curved, PLUS.pwm_min_us) == pytest.approx(2000.0, rel=1e-12)
    assert propulsion.pwm_to_rpm(curved, PLUS.pwm_max_us) == pytest.approx(top, rel=1e-12)
    # a parabola through both ends sits k2 span^2 / 4 below the chord at the middle
    mid = propulsion.pwm_to_rpm(curved, PLUS.pwm_min_us + span / 2)
    assert mid == pytest.approx(2000.0 + (top - 2000.0) / 2 - k2 * span**2 / 4, rel=1e-12)
    assert propulsion.rpm_pwm_slope(curved) == pytest.approx((top - 2000.0) / span - k2 * span, rel=1e-12)
    pwm = np.linspace(PLUS.pwm_min_us, PLUS.pwm_max_us, 9)
    assert propulsion.rpm_to_pwm(curved, propulsion.pwm_to_rpm(curved, pwm)) == pytest.approx(pwm, rel=1e-12)
