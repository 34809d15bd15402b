"""The 6-DOF model: equilibrium, free fall, torque-free invariants, agreement between attitude kinds."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadopt import rotations
from quadopt.dynamics import build_model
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


def test_euler123_model_equals_printed_seed_equations():
    """Eqs. 2.33-2.35 are printed correctly (README, seed errata); with eq. 2.17 they are an independent oracle."""
    m = build_model(V, "euler123", "wrench")
    rng = np.random.default_rng(1)
    Ixx, Iyy, Izz = np.diag(V.inertia_kg_m2)
    g, mass = V.gravity_m_s2, V.mass_kg
    for _ in range(20):
        x = rng.uniform(-1, 1, 12)
        T, l, mm, n = rng.uniform(0, 8), *rng.uniform(-0.2, 0.2, 3)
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
        expected = np.concatenate([pos, vel, att, rates])
        assert np.array(m.f(x, [T, l, mm, n])).ravel() == pytest.approx(expected, rel=1e-12, abs=1e-12)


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
