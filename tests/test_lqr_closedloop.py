"""Prioritised desaturation and the closed loop on the nonlinear model (quadopt.lqr)."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadopt import build_model, load_vehicle, propulsion, rotations
from quadopt.errors import QuadoptError
from quadopt.lqr import Mismatch, closed_loop, desaturation_function, hover_law, hover_lqr

V = load_vehicle("fpv250")
M = propulsion.mixer_matrix(V)
TMAX, D, KAPPA = V.thrust_max_N, 0.088388, V.torque_to_thrust_m


def test_a_roll_demand_beyond_the_limits_makes_no_yaw_and_reports_the_rest():
    desat = desaturation_function(V)
    demand = np.array([V.weight_N, 1.0, 0.0, 0.0])  # 1 N m: about five times what the rotors give
    thrust, unallocated = (np.array(v).ravel() for v in desat(demand))
    # Roll first: rotor 1 full, rotor 3 off (the largest l = d T_max); thrust then gives way: rotors
    # 2 and 4 are held at T_max / 2, so T = 2 T_max; no yaw, no pitch.
    assert np.allclose(thrust, [TMAX, TMAX / 2, 0.0, TMAX / 2], atol=1e-12)
    produced = M @ thrust
    assert produced[3] == pytest.approx(0.0, abs=1e-15) and produced[2] == pytest.approx(0.0, abs=1e-15)
    assert produced[1] == pytest.approx(D * TMAX, rel=1e-6)
    assert np.allclose(unallocated, demand - produced, atol=1e-15)
    assert unallocated[1] == pytest.approx(1.0 - D * TMAX, rel=1e-6)
    # per-rotor clipping, the old mixer, leaks the same demand into yaw:
    clipped = np.clip(propulsion.allocation_matrix(V) @ demand, V.thrust_min_N, TMAX)
    assert abs((M @ clipped)[3]) > 1e-3


def test_a_feasible_wrench_is_allocated_exactly():
    desat = desaturation_function(V)
    demand = np.array([V.weight_N, 0.05, -0.03, 0.01])
    thrust, unallocated = (np.array(v).ravel() for v in desat(demand))
    assert np.allclose(thrust, propulsion.allocation_matrix(V) @ demand, atol=1e-14)
    assert np.abs(unallocated).max() < 1e-14


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4))
def test_desaturation_respects_limits_and_priorities(w):
    desat = desaturation_function(V)
    demand = np.array([V.weight_N * (1 + 2 * w[0]), 0.5 * w[1], 0.5 * w[2], 0.2 * w[3]])
    thrust, unallocated = (np.array(v).ravel() for v in desat(demand))
    assert np.all(thrust >= V.thrust_min_N - 1e-12) and np.all(thrust <= TMAX + 1e-12)
    got = M @ thrust
    assert np.allclose(unallocated, demand - got, atol=1e-12)
    # roll/pitch keep their direction and are scaled by at most 1; yaw is scaled by a factor in [0, 1]
    if np.linalg.norm(demand[1:3]) > 1e-6:
        s = np.dot(got[1:3], demand[1:3]) / np.dot(demand[1:3], demand[1:3])
        assert -1e-9 <= s <= 1 + 1e-9
        assert np.allclose(got[1:3], s * demand[1:3], atol=1e-9)
    else:
        assert np.linalg.norm(got[1:3]) <= np.linalg.norm(demand[1:3]) + 1e-12
    assert got[3] * np.sign(demand[3]) >= -1e-12 and abs(got[3]) <= abs(demand[3]) + 1e-12


def _tilted_start(m, roll_deg=45.0, offset=(1.0, 0.0, 0.0)):
    x0 = m.x_hover(offset)
    if m.attitude == "quaternion":
        x0[6:10] = rotations.euler123_to_quat(np.array([math.radians(roll_deg), 0.0, 0.0]))
    else:
        x0[6] = math.radians(roll_deg)
    return x0


@pytest.mark.parametrize("attitude,mass_scale", [("euler123", 1.0), ("euler123", 1.15), ("quaternion", 1.15)])
def test_recovers_from_45_deg_roll_and_1_m_offset_at_250_hz(attitude, mass_scale):
    m = build_model(V, attitude, "thrust")
    res, *_ = hover_lqr(V, 250.0, attitude=attitude)
    # compiled C once; the casadi VM (identical results, test_simulation) spares the other compiles
    traj = closed_loop(m, hover_law(m, res.K), _tilted_start(m), 5.0, 250.0, mismatch=Mismatch(mass_scale=mass_scale),
                       compiled=mass_scale == 1.0)
    assert np.all(traj.u >= V.thrust_min_N) and np.all(traj.u <= TMAX)
    assert traj.u.max() == pytest.approx(TMAX)  # the start really saturates the rotors
    assert np.linalg.norm(traj.x[-1, :3]) < 0.01
    assert np.degrees(np.abs(traj.euler123()[-1])).max() < 1.0


def test_steady_hover_in_a_constant_wind_tilts_by_the_force_balance():
    """Whatever the gains, at rest in a wind force F the thrust must cancel weight and F: the body
    z axis leans by atan(|F| / W) (here against a 0.5 N wind from the west), with a motor lag."""
    m = build_model(V, "quaternion", "thrust")
    res, *_ = hover_lqr(V, 250.0, attitude="quaternion")
    F = 0.5
    traj = closed_loop(m, hover_law(m, res.K), m.x_hover(), 10.0, 250.0,
                       mismatch=Mismatch(wind_N=(0.0, F, 0.0), motor_tau_s=0.02), compiled=False)
    assert np.abs(traj.x[-1, 3:6]).max() < 1e-4 and np.abs(traj.x[-1, 10:13]).max() < 1e-4
    body_z_ned = np.array(m.attitude_dcm(traj.x[-1])).T @ [0, 0, 1]
    tilt = math.acos(body_z_ned[2])
    assert tilt == pytest.approx(math.atan(F / V.weight_N), rel=1e-3)
    assert body_z_ned[1] > 0  # thrust (along -z_body) points west, into the wind


def test_the_law_is_one_casadi_function_in_the_convention():
    m = build_model(V, "euler123", "pwm")
    res, *_ = hover_lqr(V, 250.0)
    law = hover_law(m, res.K)
    assert isinstance(law, ca.Function) and law.name_in() == ["x", "x_ref", "u_ref"]
    u = np.array(law(m.x_hover(), m.x_hover(), m.u_hover)).ravel()
    assert np.allclose(u, m.u_hover, rtol=1e-12)  # at the reference, the law returns the trim


def test_the_hover_law_plugs_into_the_c_export_unchanged(tmp_path):
    """The one convention: the law simulation runs is the export's control_law (per-rotor thrust out)."""
    from quadopt.export import export_model

    m = build_model(V, "euler123", "thrust")
    law = hover_law(m, hover_lqr(V, 250.0)[0].K)
    pkg = export_model(V, tmp_path / "p", target="host", control_law=law, control_input="thrust")
    exported = pkg.symbol("fpv250_control_law").function
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = m.x_hover() + rng.uniform(-0.5, 0.5, 12)
        args = (x, m.x_hover(), m.u_hover)
        assert np.allclose(np.array(exported(*args)), np.array(law(*args)), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("rate", [0.0, -250.0, math.inf, math.nan])
def test_the_control_rate_must_be_positive_and_finite(rate):
    m = build_model(V, "euler123", "thrust")
    with pytest.raises(QuadoptError) as err:
        closed_loop(m, hover_law(m, np.zeros((4, 12))), m.x_hover(), 1.0, rate)
    assert str(err.value) == f"the control rate must be > 0 Hz, got {rate}"


def test_slow_rates_fly_and_the_euler_model_does_not_switch_sequences():
    """Any positive rate is a control rate (1 Hz here); the Euler-123 plant keeps its own angles, so a
    start within 1 deg of theta = 90 deg is refused (it would be NaN), not flown in the 121 sequence."""
    m = build_model(V, "euler123", "thrust")
    law = hover_law(m, np.zeros((4, 12)))
    slow = closed_loop(m, law, m.x_hover(), 2.0, 1.0, compiled=False)
    assert len(slow.t) == 3 and np.allclose(slow.x, m.x_hover(), atol=1e-9)  # at rest on the hover thrust
    x0 = m.x_hover()
    x0[7] = math.radians(89.5)
    with pytest.raises(QuadoptError, match="within 1 deg of the euler123 singularity"):
        closed_loop(m, law, x0, 0.1, 100.0, compiled=False)


def test_the_plant_is_integrated_with_rk4_substeps_at_fourth_order():
    """Halving the RK4 substep shrinks the change of the flight 16-fold (Richardson); the default is
    the signature's 4 substeps."""
    m = build_model(V, "euler123", "thrust")
    res, *_ = hover_lqr(V, 50.0)
    law = hover_law(m, res.K)
    x0 = _tilted_start(m, 20.0, (0.5, 0.0, 0.0))
    fly = lambda **kw: closed_loop(m, law, x0, 0.4, 50.0, compiled=False, **kw).x
    runs = {s: fly(substeps=s) for s in (1, 2, 4, 8)}
    d = [np.abs(runs[s] - runs[2 * s]).max() for s in (1, 2, 4)]
    assert d[0] > 1e-6 and 13 < d[0] / d[1] < 19 and 13 < d[1] / d[2] < 19
    assert np.array_equal(fly(), runs[4])


def test_a_held_reference_given_once_or_per_step_flies_the_same_with_a_motor_lag():
    """The law sees the vehicle's states (not the lag's) and rows [x_ref, u_ref, K] per step; a
    constant schedule of the hover gain is the hover law, and no reference is the controller's hover."""
    from quadopt.lqr import scheduled_law
    from quadopt.lqr.law import flatten_gains

    m = build_model(V, "quaternion", "thrust")
    K = hover_lqr(V, 100.0, attitude="quaternion")[0].K
    x0 = m.x_hover((0.3, -0.2, 0.1))
    lag = Mismatch(motor_tau_s=0.03, mass_scale=1.1)
    steps = 40
    fly = lambda law, ref: closed_loop(m, law, x0, steps / 100.0, 100.0, ref, lag, compiled=False)
    hover = fly(hover_law(m, K), None)
    assert hover.x.shape == (steps + 1, m.nx) and hover.state_names == m.state_names
    assert hover.u.shape == (steps, 4)
    once = fly(hover_law(m, K), np.concatenate([m.x_hover(), m.u_hover]))
    rows = np.tile(np.concatenate([m.x_hover(), m.u_hover, flatten_gains(K[None])[0]]), (steps, 1))
    scheduled = fly(scheduled_law(m), rows)
    for traj in (once, scheduled):
        assert np.allclose(traj.x, hover.x, rtol=0, atol=1e-12) and np.allclose(traj.u, hover.u, rtol=0, atol=1e-12)
    # the lag is there: the first command jumps, the applied thrust (hence the climb) follows later
    no_lag = closed_loop(m, hover_law(m, K), x0, steps / 100.0, 100.0, mismatch=Mismatch(mass_scale=1.1), compiled=False)
    assert np.allclose(no_lag.u[0], hover.u[0], atol=1e-12) and not np.allclose(no_lag.x[5], hover.x[5], atol=1e-6)
    # and it returns towards the reference from the 0.4 m offset
    assert np.linalg.norm(hover.x[-1, :3]) < np.linalg.norm(x0[:3])
