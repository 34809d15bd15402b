"""The 6-DOF model: equilibrium, free fall, torque-free invariants, agreement between attitude kinds."""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from quadopt import rotations
from quadopt.dynamics import build_model, rigid_body_rhs
from quadopt.errors import QuadoptError
from quadopt.simulation import simulate
from quadopt.vehicle import load_vehicle

V = load_vehicle("fpv250")
VX = load_vehicle("fpv250x")
angle = st.floats(-3.0, 3.0)
small = st.floats(-2.0, 2.0)


@pytest.mark.parametrize("vehicle", [V, VX], ids=["plus", "x"])
@pytest.mark.parametrize("inputs", ["thrust", "wrench", "omega_sq", "pwm"])
@pytest.mark.parametrize("attitude", ["euler123", "euler121", "quaternion"])
def test_hover_is_an_equilibrium(vehicle, inputs, attitude):
    m = build_model(vehicle, attitude, inputs)
    yaw = 1.0 if attitude == "euler121" else 0.3  # zero yaw is the 121 sequence's own singularity
    xdot = np.array(m.f(m.x_hover((1.0, -2.0, -3.0), yaw=yaw), m.u_hover)).ravel()
    assert np.abs(xdot).max() < 1e-12
    assert np.all(m.u_lb <= m.u_hover) and np.all(m.u_hover <= m.u_ub)


def test_hover_thrust_is_weight_over_four():
    m = build_model(V, inputs="thrust")
    assert m.u_hover == pytest.approx([0.340 * 9.80665 / 4] * 4, rel=1e-12)
    assert m.u_hover[0] == pytest.approx(0.834, abs=5e-4)


@settings(max_examples=40, deadline=None)
@given(st.tuples(angle, st.floats(-1.5, 1.5), angle), st.tuples(small, small, small),
       st.tuples(small, small, small))
def test_free_fall_is_g_in_every_attitude(att, uvw, pqr):
    m = build_model(V, "euler123", "thrust")
    x = np.array([0, 0, 0, *uvw, *att, *pqr], float)
    xdot = np.array(m.f(x, np.zeros(4))).ravel()
    R_vb = rotations.euler123_to_dcm(np.array(att))
    # Inertial acceleration of the centre of mass: d/dt (R_b^v v_b) = R_b^v (v_b' + omega x v_b).
    accel = R_vb.T @ (xdot[3:6] + np.cross(pqr, uvw))
    assert accel == pytest.approx([0, 0, V.gravity_m_s2], abs=1e-12)


def seed_xdot(x, wrench, mass, Ixx, Iyy, Izz, g):
    """xdot of the Euler 123 state from eqs. 2.17 and 2.33-2.35 as printed (an oracle independent of the code)."""
    T, l, mm, n = wrench
    _, _, _, u, v, w, ph, th, ps, p, q, r = x
    s, c, t = np.sin, np.cos, np.tan
    pos = np.array([
        [c(th) * c(ps), s(ph) * s(th) * c(ps) - c(ph) * s(ps), c(ph) * s(th) * c(ps) + s(ph) * s(ps)],
        [c(th) * s(ps), s(ph) * s(th) * s(ps) + c(ph) * c(ps), c(ph) * s(th) * s(ps) - s(ph) * c(ps)],
        [-s(th), s(ph) * c(th), c(ph) * c(th)]]) @ [u, v, w]
    att = np.array([[1, s(ph) * t(th), c(ph) * t(th)], [0, c(ph), -s(ph)],
                    [0, s(ph) / c(th), c(ph) / c(th)]]) @ [p, q, r]
    vel = np.array([0, 0, -T / mass]) + g * np.array([-s(th), c(th) * s(ph), c(th) * c(ph)]) + \
        np.array([r * v - q * w, p * w - u * r, q * u - p * v])
    rates = [(Iyy - Izz) / Ixx * q * r + l / Ixx, (Izz - Ixx) / Iyy * p * r + mm / Iyy,
             (Ixx - Iyy) / Izz * p * q + n / Izz]
    return np.concatenate([pos, vel, att, rates])


def test_euler123_model_equals_printed_seed_equations():
    """Eqs. 2.33-2.35 are printed correctly (README, seed errata); with eq. 2.17 they are an independent oracle."""
    m = build_model(V, "euler123", "wrench")
    rng = np.random.default_rng(1)
    Ixx, Iyy, Izz = np.diag(V.inertia_kg_m2)
    for _ in range(20):
        x = rng.uniform(-1, 1, 12)
        wrench = [rng.uniform(0, 8), *rng.uniform(-0.2, 0.2, 3)]
        expected = seed_xdot(x, wrench, V.mass_kg, Ixx, Iyy, Izz, V.gravity_m_s2)
        assert np.array(m.f(x, wrench)).ravel() == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_input_kinds_agree_through_the_one_mixer():
    rng = np.random.default_rng(2)
    models = {k: build_model(V, "quaternion", k) for k in ("thrust", "wrench", "omega_sq", "pwm")}
    for _ in range(10):
        thrust = rng.uniform(0.1, 2.3, 4)
        x = rng.uniform(-1, 1, 13)
        x[6:10] /= np.linalg.norm(x[6:10])
        from quadopt import propulsion

        u = {"thrust": thrust, "wrench": propulsion.mixer_matrix(V) @ thrust,
             "omega_sq": thrust / propulsion.thrust_coeff_N_per_rad2(V),
             "pwm": propulsion.thrust_to_pwm(V, thrust)}
        ref = np.array(models["thrust"].f(x, thrust)).ravel()
        for kind, model in models.items():
            assert np.array(model.f(x, u[kind])).ravel() == pytest.approx(ref, rel=1e-10, abs=1e-12), kind


def test_symbolic_parameters_reproduce_the_numeric_model():
    numeric = build_model(V, "quaternion", "omega_sq")
    param = build_model(V, "quaternion", "omega_sq", symbolic_params=True)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, 13)
    u = rng.uniform(1e5, 2e6, 4)
    assert np.array(param.f(x, u, param.p0)).ravel() == pytest.approx(np.array(numeric.f(x, u)).ravel(), rel=1e-12)
    heavier = param.p0.copy()
    heavier[0] *= 2  # doubling the mass halves the thrust acceleration
    a1 = np.array(param.f(numeric.x_hover(), u, param.p0)).ravel()[5] - V.gravity_m_s2
    a2 = np.array(param.f(numeric.x_hover(), u, heavier)).ravel()[5] - V.gravity_m_s2
    assert a2 == pytest.approx(a1 / 2, rel=1e-12)


@pytest.mark.parametrize("attitude", ["quaternion", "euler123"])
def test_torque_free_tumble_conserves_energy_and_inertial_momentum(attitude):
    m = build_model(V, attitude, "wrench")
    x0 = m.x_hover()
    # rad/s about all three axes; for Euler mostly pitch, so theta passes 90 deg through the switch
    x0[-3:] = [1.5, -0.7, 2.0] if attitude == "quaternion" else [0.3, 2.0, -0.4]
    traj = simulate(m, x0, 10.0, 1e-3, inputs=np.zeros(4))
    if attitude == "euler123":
        assert len(traj.switch_times) >= 2
    inertia = V.inertia_kg_m2
    w = traj.x[:, -3:]
    energy = 0.5 * np.einsum("ki,ij,kj->k", w, inertia, w)
    momentum = np.einsum("kji,jl,kl->ki", traj.dcm(), inertia, w)  # R_b^v I omega
    assert np.abs(energy / energy[0] - 1).max() < 1e-9
    assert np.linalg.norm(momentum - momentum[0], axis=1).max() / np.linalg.norm(momentum[0]) < 1e-9


def test_euler_and_quaternion_models_fly_the_same_path_below_60_deg():
    me, mq = build_model(V, "euler123", "thrust"), build_model(V, "quaternion", "thrust")
    t = np.arange(0, 2.0, 1e-3)
    # Differential thrust as cosines, so roll and pitch oscillate without drifting (tens of degrees).
    a, b = 0.01, 0.01
    u = 0.834 + np.stack([a * np.cos(5 * t), a * np.cos(4 * t), -a * np.cos(5 * t), -a * np.cos(4 * t)], 1)
    u += b * np.sin(3 * t)[:, None] * np.array([1, -1, 1, -1])
    te = simulate(me, me.x_hover((0, 0, -5)), 2.0, 1e-3, inputs=u, switching=False)
    tq = simulate(mq, mq.x_hover((0, 0, -5)), 2.0, 1e-3, inputs=u)
    tilt = np.degrees(np.arccos(np.cos(te.x[:, 6]) * np.cos(te.x[:, 7])))
    assert 20 < tilt.max() < 60
    assert np.abs(te.position() - tq.position()).max() < 1e-8


# ---------------------------------------------------------------------------------------------
# symbolic parameters away from the nominal values, against the seed's equations
# ---------------------------------------------------------------------------------------------
D_ARM = 0.088388  # the fpv250 "+" arm (seed Table 2.2)
RPM_PER_RAD_S = 60.0 / (2.0 * np.pi)
# a vehicle unlike the file: 1.5x mass, unequal inertia changes, 3x the torque ratio, 1.7x the thrust constant
P_OFF = np.array([1.5 * 0.340, 1.3 * 321862.60e-9, 0.8 * 305825.42e-9, 1.6 * 576255.87e-9, 3 * 0.0125,
                  1.7 * 4.392399e-8 * 5**3.5 / np.sqrt(3) * 4.23333e-4 * 3])


def plus_wrench(thrust, kappa):
    """Eq. 2.36 for the "+" layout in rotor thrusts: T = sum, l = d(T1-T3), m = d(T2-T4), n = kappa(T1-T2+T3-T4)."""
    t1, t2, t3, t4 = thrust
    return np.array([t1 + t2 + t3 + t4, D_ARM * (t1 - t3), D_ARM * (t2 - t4), kappa * (t1 - t2 + t3 - t4)])


def plus_allocation(wrench, kappa):
    """Eq. 2.36 solved for the rotor thrusts by hand."""
    T, l, m, n = wrench
    a, b = (T + n / kappa) / 4, (T - n / kappa) / 4
    return np.array([a + l / (2 * D_ARM), b + m / (2 * D_ARM), a - l / (2 * D_ARM), b - m / (2 * D_ARM)])


def _state(rng):
    x = rng.uniform(-1, 1, 12)
    x[7] = rng.uniform(-1.2, 1.2)
    return x


def test_parameter_names_and_nominal_values():
    m = build_model(V, "euler123", "thrust", symbolic_params=True)
    assert m.has_parameters and m.f.name_in() == ["x", "u", "p"]
    assert m.parameter_names == ("mass_kg", "Ixx_kg_m2", "Iyy_kg_m2", "Izz_kg_m2", "torque_to_thrust_m",
                                 "thrust_coeff_N_per_rpm2")
    assert m.p0 == pytest.approx([0.340, 321862.60e-9, 305825.42e-9, 576255.87e-9, 0.0125,
                                  4.392399e-8 * 5**3.5 / np.sqrt(3) * 4.23333e-4 * 3], rel=1e-12)
    plain = build_model(V, "euler123", "thrust")
    assert not plain.has_parameters and plain.p0.size == 0 and plain.f.name_in() == ["x", "u"]


@pytest.mark.parametrize("inputs", ["thrust", "omega_sq", "pwm"])
def test_rotor_inputs_with_parameters_away_from_nominal_follow_the_seed(inputs):
    m = build_model(V, "euler123", inputs, symbolic_params=True)
    mass, Ixx, Iyy, Izz, kappa, k = P_OFF
    rng = np.random.default_rng(11)
    for _ in range(5):
        x = _state(rng)
        thrust_nominal_k = rng.uniform(0.2, 2.2, 4)
        if inputs == "thrust":
            u, thrust = thrust_nominal_k, thrust_nominal_k
        elif inputs == "omega_sq":
            u = rng.uniform(1e5, 2e6, 4)
            thrust = k * RPM_PER_RAD_S**2 * u          # T = k RPM^2 with the parameter's k
        else:
            u = rng.uniform(1000, 2000, 4)
            rpm_top = np.sqrt(V.thrust_max_N / m.p0[5])   # the file's rpm-pwm map, 0 rpm at 1000 us
            thrust = k * (rpm_top * (u - 1000) / 1000) ** 2
        assert np.array(m.rotor_thrust(u, P_OFF)).ravel() == pytest.approx(thrust, rel=1e-12)
        assert np.array(m.wrench(u, P_OFF)).ravel() == pytest.approx(plus_wrench(thrust, kappa), rel=1e-12, abs=1e-15)
        expected = seed_xdot(x, plus_wrench(thrust, kappa), mass, Ixx, Iyy, Izz, V.gravity_m_s2)
        assert np.array(m.f(x, u, P_OFF)).ravel() == pytest.approx(expected, rel=1e-11, abs=1e-12)


def test_torque_ratio_parameter_sets_the_yaw_acceleration():
    m = build_model(V, "euler123", "thrust", symbolic_params=True)
    x = m.x_hover()
    thrust = np.array([1.0, 0.6, 1.0, 0.6])  # ccw rotors 1 and 3 faster: yaw moment 0.8 kappa
    for kappa in (0.005, 0.0125, 0.04):
        p = m.p0.copy()
        p[4] = kappa
        rdot = np.array(m.f(x, thrust, p)).ravel()[11]
        assert rdot == pytest.approx(kappa * 0.8 / m.p0[3], rel=1e-12)


def test_wrench_inputs_with_parameters_away_from_nominal():
    m = build_model(V, "euler123", "wrench", symbolic_params=True)
    mass, Ixx, Iyy, Izz, kappa, _ = P_OFF
    rng = np.random.default_rng(12)
    for _ in range(5):
        x = _state(rng)
        u = np.array([rng.uniform(1, 8), *rng.uniform(-0.1, 0.1, 2), rng.uniform(-0.02, 0.02)])
        assert np.array(m.wrench(u, P_OFF)).ravel() == pytest.approx(u, rel=1e-15)
        # the rotor thrusts are the allocation with the parameter's kappa
        assert np.array(m.rotor_thrust(u, P_OFF)).ravel() == pytest.approx(plus_allocation(u, kappa), rel=1e-9)
        expected = seed_xdot(x, u, mass, Ixx, Iyy, Izz, V.gravity_m_s2)
        assert np.array(m.f(x, u, P_OFF)).ravel() == pytest.approx(expected, rel=1e-11, abs=1e-12)


def test_wrench_rotor_thrust_without_parameters_is_the_hand_allocation():
    m = build_model(V, "euler123", "wrench")
    u = np.array([3.0, 0.05, -0.03, 0.01])
    assert np.array(m.rotor_thrust(u)).ravel() == pytest.approx(plus_allocation(u, 0.0125), rel=1e-12)


def test_a_full_inertia_matrix_is_solved_not_diagonalised():
    # products of inertia (a tilted payload): I pqr' = m - pqr x I pqr with the full matrix
    inertia = np.diag(np.diag(V.inertia_kg_m2)) + np.array([[0, 2e-5, -1e-5], [2e-5, 0, 3e-5], [-1e-5, 3e-5, 0]])
    tilted = replace(V, inertia_kg_m2=inertia)
    rng = np.random.default_rng(13)
    x, u = _state(rng), np.array([3.0, 0.02, -0.01, 0.004])
    pqr = x[9:]
    expected = np.linalg.solve(inertia, u[1:] - np.cross(pqr, inertia @ pqr))
    plain = build_model(tilted, "euler123", "wrench")
    assert np.array(plain.f(x, u)).ravel()[9:] == pytest.approx(expected, rel=1e-12)
    param = build_model(tilted, "euler123", "wrench", symbolic_params=True)
    assert np.array(param.f(x, u, param.p0)).ravel()[9:] == pytest.approx(expected, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# the wrench input box, the quaternion norm stabilisation, the Model interface
# ---------------------------------------------------------------------------------------------
def test_wrench_box_is_the_range_of_each_wrench_component():
    m = build_model(V, "euler123", "wrench")
    lo, hi, kappa = V.thrust_min_N, V.thrust_max_N, V.torque_to_thrust_m
    # "+" layout (eq. 2.36): l = d(T1 - T3) spans +-d (hi - lo), n = kappa(T1 + T3 - T2 - T4) spans +-2 kappa (hi - lo)
    assert m.u_lb == pytest.approx([4 * lo, -D_ARM * (hi - lo), -D_ARM * (hi - lo), -2 * kappa * (hi - lo)], rel=1e-12)
    assert m.u_ub == pytest.approx([4 * hi, D_ARM * (hi - lo), D_ARM * (hi - lo), 2 * kappa * (hi - lo)], rel=1e-12)
    assert m.input_names == ("T", "l", "m", "n") and m.input_units == ("N", "N*m", "N*m", "N*m")


@pytest.mark.parametrize("inputs,lb,ub,hover,unit", [
    ("thrust", 0.0, 2.35359, 0.340 * 9.80665 / 4, "N"),
    ("omega_sq", 0.0, 2.35359 / P_OFF[5] * 1.7 / RPM_PER_RAD_S**2, 0.340 * 9.80665 / 4 / P_OFF[5] * 1.7 / RPM_PER_RAD_S**2,
     "(rad/s)^2"),
    ("pwm", 1000.0, 2000.0, 1000.0 + 1000.0 * np.sqrt(0.340 * 9.80665 / 4 / 2.35359), "us"),
])
def test_rotor_input_bounds_and_hover_in_their_units(inputs, lb, ub, hover, unit):
    m = build_model(V, "euler123", inputs)
    assert m.nu == 4 and m.input_units == (unit,) * 4
    assert m.u_lb == pytest.approx([lb] * 4, rel=1e-12, abs=1e-12)
    assert m.u_ub == pytest.approx([ub] * 4, rel=1e-12)
    assert m.u_hover == pytest.approx([hover] * 4, rel=1e-12)


@pytest.mark.parametrize("k", [0.5, 2.0])
def test_quaternion_norm_drift_decays_at_the_analytic_rate(k):
    # q' = q (x) (0, w) / 2 + k (1 - |q|^2) q gives n = |q|^2 the logistic n' = 2 k n (1 - n):
    # n(t) = 1 / (1 + (1/n0 - 1) exp(-2 k t)), whatever the body rates.
    m = build_model(V, "quaternion", "thrust", quaternion_stabilisation=k)
    x0 = m.x_hover()
    x0[6:10] = 1.2 * np.array([0.8, 0.2, -0.5, 0.26]) / np.linalg.norm([0.8, 0.2, -0.5, 0.26])
    x0[10:] = [0.7, -0.4, 1.1]
    u = m.u_hover
    sol = solve_ivp(lambda t, x: np.array(m.f(x, u)).ravel(), (0, 2.0), x0, method="DOP853",
                    rtol=1e-11, atol=1e-12, t_eval=np.linspace(0, 2.0, 9))
    n = np.sum(sol.y[6:10] ** 2, axis=0)
    n0 = 1.44
    assert n == pytest.approx(1 / (1 + (1 / n0 - 1) * np.exp(-2 * k * sol.t)), rel=1e-8)
    # and the rate does not act on a unit quaternion
    x1 = x0.copy()
    x1[6:10] /= np.linalg.norm(x1[6:10])
    plain = build_model(V, "quaternion", "thrust")
    assert np.array(m.f(x1, u)).ravel() == pytest.approx(np.array(plain.f(x1, u)).ravel(), abs=1e-15)


def test_model_interface():
    m = build_model(V, "quaternion", "pwm")
    assert (m.nx, m.nu) == (13, 4) and m.attitude == "quaternion" and m.inputs == "pwm"
    assert m.input_names == ("pwm1", "pwm2", "pwm3", "pwm4")
    assert m.f.name() == "f" and m.f.name_in() == ["x", "u"] and m.f.name_out() == ["xdot"]
    assert m.wrench.name() == "wrench" and m.wrench.name_in() == ["u"] and m.wrench.name_out() == ["wrench"]
    assert m.rotor_thrust.name() == "rotor_thrust" and m.rotor_thrust.name_out() == ["thrust_N"]
    assert build_model(V, "euler123", "thrust").input_names == ("thrust1", "thrust2", "thrust3", "thrust4")
    assert build_model(V, "euler123", "omega_sq").input_names == ("omega1_sq", "omega2_sq", "omega3_sq", "omega4_sq")
    param = build_model(V, "euler123", "thrust", symbolic_params=True)
    assert param.wrench.name_in() == ["u", "p"] and param.rotor_thrust.name_in() == ["u", "p"]
    assert m.index("qw") == 6 and m.index("r") == 12
    with pytest.raises(QuadoptError, match=r"unknown state 'phi'; valid: x, y, z, u, v, w, qw"):
        m.index("phi")
    assert m.attitude_kind.name == "quaternion" and m.layout.nx == 13
    yaw = 0.7
    np.testing.assert_allclose(m.attitude_dcm(m.x_hover(yaw=yaw)), rotations.rot_z(yaw), atol=1e-15)
    with pytest.raises(QuadoptError, match=r"unknown input kind 'rpm'; valid: wrench, thrust, omega_sq, pwm"):
        build_model(V, "quaternion", "rpm")


def test_euler121_hover_at_north_is_refused_with_the_reason():
    m = build_model(V, "euler121", "thrust")
    with pytest.raises(QuadoptError, match=r"no euler121 hover state at yaw = 0 deg.*within 1 deg of the euler121 "
                                           r"singularity \(theta1 = 0 or ±180 deg.*divide by sin theta1\)"):
        m.x_hover()
    yaw = np.radians(1.5)  # level with this heading is R_z(yaw) = R_x(-90 deg) R_y(yaw) R_x(90 deg)
    np.testing.assert_allclose(rotations.euler121_to_dcm(m.x_hover(yaw=yaw)[6:9]), rotations.rot_z(yaw), atol=1e-15)


def test_hover_state_is_at_the_given_position_and_refused_within_1_deg_of_the_singularity():
    m = build_model(V, "euler121", "thrust")
    x = m.x_hover((1.0, -2.0, -3.0), yaw=0.4)
    assert x[:3] == pytest.approx([1.0, -2.0, -3.0]) and np.all(x[3:6] == 0) and np.all(x[9:] == 0)
    with pytest.raises(QuadoptError, match="within 1 deg"):
        m.x_hover(yaw=np.radians(0.5))       # theta1 = 0.5 deg: inside the 1 deg margin
    m.x_hover(yaw=np.radians(1.2))


def test_rigid_body_rhs_has_no_norm_stabilisation_by_default():
    x = ca.SX.sym("x", 13)
    inertia = V.inertia_kg_m2
    xdot = ca.Function("f", [x], [rigid_body_rhs("quaternion", x, ca.DM([3.0, 0, 0, 0]), V.mass_kg, inertia,
                                                  V.gravity_m_s2)])
    xv = np.zeros(13)
    xv[6:10] = [1.2, 0.3, -0.2, 0.1]             # not unit
    xv[10:] = [0.5, -0.3, 0.8]
    np.testing.assert_allclose(np.array(xdot(xv)).ravel()[6:10], rotations.quat_rate(xv[6:10], xv[10:]), atol=1e-15)


def test_build_model_defaults_are_euler123_thrust_without_stabilisation():
    m = build_model(V)
    assert (m.attitude, m.inputs, m.has_parameters) == ("euler123", "thrust", False)
    q = build_model(V, "quaternion")
    x = q.x_hover()
    x[6:10] = [1.1, 0.2, -0.3, 0.1]             # not unit: a stabilisation term would show
    x[10:] = [0.4, -0.6, 0.9]
    np.testing.assert_allclose(np.array(q.f(x, q.u_hover)).ravel()[6:10], rotations.quat_rate(x[6:10], x[10:]),
                               atol=1e-15)
