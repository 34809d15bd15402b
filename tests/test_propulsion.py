"""Mixer from geometry (eq. 2.36), allocation and saturation (eq. 2.37), thrust formula (eq. 2.38)."""

import math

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
