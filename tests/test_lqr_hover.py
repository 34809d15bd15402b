"""quadopt.lqr.hover and quadopt.lqr.trim: the trim checked by evaluating the model at it (f(x, u) =
[v_ned, 0]), a vehicle too heavy to hover refused, and the hover design's defaults, rates and the
pathological sampling of an oscillator at its own period. Cheap."""

import dataclasses
import math

import numpy as np
import pytest

from quadopt import build_model, load_vehicle
from quadopt.errors import QuadoptError
from quadopt.lqr import Mismatch, care, dare, hover_lqr, plant_model, zoh
from quadopt.lqr.hover import design, wrench_model
from quadopt.lqr.linearise import error_dynamics
from quadopt.lqr.trim import forward_flight_trim, hover_trim, trim
from quadopt.lqr.weights import bryson_from_vehicle

V = load_vehicle("fpv250")


def _xdot(m, tr):
    return np.array(m.f(tr.x, tr.u)).ravel()


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_hover_trim_holds_the_given_position_and_heading_at_rest(attitude):
    m = build_model(V, attitude, "thrust")
    tr = hover_trim(m, position=(1.0, 2.0, -3.0), yaw=0.4)
    assert tr.x == pytest.approx(m.x_hover((1.0, 2.0, -3.0), 0.4), abs=1e-12)
    assert np.abs(_xdot(m, tr)).max() < 1e-10 and tr.residual == pytest.approx(np.abs(_xdot(m, tr)).max(), abs=1e-15)


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_forward_flight_trim_flies_the_heading_at_the_altitude(attitude):
    """Heading east at 4 m/s, 5 m up: the position moves at (0, 4, 0) m/s NED and nothing else changes."""
    m = build_model(V, attitude, "thrust")
    tr = forward_flight_trim(m, 4.0, yaw=math.pi / 2, altitude_z_m=-5.0)
    xdot = _xdot(m, tr)
    assert xdot[:3] == pytest.approx([0.0, 4.0, 0.0], abs=1e-10) and np.abs(xdot[3:]).max() < 1e-10
    assert tr.x[:3] == pytest.approx([0.0, 0.0, -5.0], abs=1e-12) and np.abs(tr.x[-3:]).max() < 1e-12
    R_bv = np.array(m.attitude_dcm(tr.x)).T
    assert R_bv @ tr.x[3:6] == pytest.approx([0.0, 4.0, 0.0], abs=1e-9)
    assert tr.u.sum() == pytest.approx(V.weight_N, rel=1e-9)  # no drag in the model: thrust holds the weight
    if attitude == "euler123":
        assert tr.x[8] == pytest.approx(math.pi / 2, abs=1e-12)  # its third angle is the heading
    else:
        assert np.linalg.norm(tr.x[6:10]) == pytest.approx(1.0, abs=1e-12)  # on the unit sphere


def test_the_default_trims_are_level_at_the_origin_heading_north():
    m = build_model(V, "euler123", "thrust")
    assert hover_trim(m).x == pytest.approx(m.x_hover(), abs=1e-12)  # origin, yaw 0
    tr = forward_flight_trim(m, 3.0)
    assert tr.x[:3] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12) and tr.x[3:9] == pytest.approx([3, 0, 0, 0, 0, 0], abs=1e-9)


def test_a_quaternion_trim_against_a_head_wind_stays_on_the_unit_sphere():
    """The attitude must tilt (the thrust holds weight and wind): |q| = 1 and the thrust axis leans
    north by atan(F / W); the heading about that axis is free, so only the axis is checked."""
    F = 0.8
    m = plant_model(build_model(V, "quaternion", "thrust"), Mismatch(wind_N=(-F, 0.0, 0.0)))
    tr = forward_flight_trim(m, 5.0)
    assert np.linalg.norm(tr.x[6:10]) == pytest.approx(1.0, abs=1e-12)
    assert tr.residual < 1e-12  # a regular system: Gauss-Newton solves it to rounding
    z_body_ned = np.array(m.attitude_dcm(tr.x)).T @ [0.0, 0.0, 1.0]
    assert math.acos(z_body_ned[2]) == pytest.approx(math.atan(F / V.weight_N), rel=1e-9)
    assert -z_body_ned[0] > 0 and abs(z_body_ned[1]) < 1e-9  # the thrust leans north, into the wind
    assert tr.u.sum() == pytest.approx(math.hypot(F, V.weight_N), rel=1e-9)


def test_an_unknown_state_is_named():
    m = build_model(V, "euler123", "thrust")
    with pytest.raises(QuadoptError, match="^unknown state 'zz'; valid: x, y, z, u, v, w, "):
        trim(m, {"zz": 1.0})


def test_no_trim_for_a_vehicle_too_heavy_to_hover_or_a_fixed_tilt():
    """Thrust-to-weight 2.8: three times the mass cannot hover; a fixed 30 deg roll at rest cannot be steady."""
    assert 4 * V.thrust_max_N / V.weight_N < 3
    heavy = plant_model(build_model(V, "euler123", "thrust"), Mismatch(mass_scale=3.0))
    with pytest.raises(QuadoptError, match=r"^no trim of 'fpv250' within the input limits for states \{'x': 0.0, "
                                           r"'y': 0.0, 'z': 0.0, 'phi': 0.0, 'theta': 0.0, 'psi': 0.0\} at velocity "
                                           r"\[0.0, 0.0, 0.0\] m/s \(residual "):
        hover_trim(heavy)  # the states held read as numbers, not as numpy reprs
    m = build_model(V, "euler123", "thrust")
    with pytest.raises(QuadoptError, match=r"no trim of 'fpv250'.*'phi': 0.5.* at velocity \[1.0, 0.0, 0.0\] m/s"):
        trim(m, {"x": 0.0, "y": 0.0, "z": 0.0, "phi": 0.5, "p": 0.0, "q": 0.0, "r": 0.0}, (1.0, 0.0, 0.0))
    ok = trim(m, {"phi": 0.0}, (1.0, 0.0, 0.0), tol=1e-10)  # the same flight level is a trim
    # rotors that cannot idle below 0.9 N each (the hover share is W / 4 = 0.83 N) cannot hover either
    idle = build_model(dataclasses.replace(V, thrust_min_N=0.9), "euler123", "thrust")
    assert V.weight_N / 4 < 0.9
    with pytest.raises(QuadoptError, match=r"^no trim of 'fpv250' within the input limits"):
        hover_trim(idle)
    assert ok.residual < 1e-10


def test_wrench_model_is_the_same_vehicle_and_attitude_with_wrench_inputs():
    q = build_model(V, "quaternion", "pwm")
    w = wrench_model(q)
    assert (w.inputs, w.attitude, w.vehicle) == ("wrench", "quaternion", V)
    assert wrench_model(w) is w
    v = wrench_model(V, "quaternion")
    assert (v.inputs, v.attitude) == ("wrench", "quaternion") and wrench_model(V).attitude == "euler123"


def test_hover_design_defaults_and_the_trim_it_returns():
    """Q or R left out are Bryson's from the vehicle file; the design is about the hover asked for."""
    b = bryson_from_vehicle(V)
    Q = np.eye(12)
    res, m, x, u = hover_lqr(V, None, Q=Q, attitude="quaternion", position=(1.0, 0.0, -2.0), yaw=0.3)
    assert (m.inputs, m.attitude) == ("wrench", "quaternion")
    assert x == pytest.approx(m.x_hover((1.0, 0.0, -2.0), 0.3), abs=1e-12)
    assert u == pytest.approx([V.weight_N, 0, 0, 0], abs=1e-12)
    A, B = (np.array(M) for M in error_dynamics(m)(x, u))
    assert np.allclose(res.K, care(A, B, Q, b.R).K, rtol=1e-9, atol=1e-12) and not res.discrete
    R = np.diag([1.0, 2.0, 3.0, 4.0])
    res2 = hover_lqr(V, 100.0, R=R)[0]
    A0, B0 = (np.array(M) for M in error_dynamics(wrench_model(V))(wrench_model(V).x_hover(), [V.weight_N, 0, 0, 0]))
    assert np.allclose(res2.K, dare(*zoh(A0, B0, 0.01), b.Q, R).K, rtol=1e-9, atol=1e-12)
    assert res2.discrete and res2.rate_hz == 100.0
    default = hover_lqr(V)[0]
    assert default.rate_hz == 250.0 and np.allclose(default.Q, b.Q) and np.allclose(default.R, b.R)


@pytest.mark.parametrize("rate", [0.0, -1.0, math.inf, math.nan])
def test_a_control_rate_must_be_positive_and_finite(rate):
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    with pytest.raises(QuadoptError) as err:
        design(A, B, np.eye(2), np.eye(1), rate)
    assert str(err.value) == f"the control rate must be > 0 Hz, got {rate}"


@pytest.mark.parametrize("rate", [0.5, 1.0])
def test_slow_control_rates_are_designs_too(rate):
    """Any positive rate is a discrete design: the double integrator at 0.5 Hz and 1 Hz."""
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    res = design(A, B, np.eye(2), np.eye(1), rate)
    assert res.discrete and res.rate_hz == rate and np.all(np.abs(res.closed_loop_eigenvalues) < 1)


def test_an_oscillator_sampled_at_its_own_period_is_not_controllable():
    """x'' = -w^2 x sampled every 2 pi / w: Ad = I, so one input moves a single direction per step
    (pathological sampling), though the continuous pair is controllable."""
    rate = 50.0
    w = 2 * math.pi * rate
    A, B = np.array([[0.0, w], [-w, 0.0]]), np.array([[0.0], [1.0]])
    assert not design(A, B, np.eye(2), np.eye(1), None).discrete
    with pytest.raises(QuadoptError, match="^uncontrollable: the discrete-time mode"):
        design(A, B, np.eye(2), np.eye(1), rate)
    assert design(A, B, np.eye(2), np.eye(1), 3 * rate).discrete  # sampled faster, it is controllable
