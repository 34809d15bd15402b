"""quadopt.lqr: linearisation, Riccati, trim, weights. Expected values come from finite differences,
analytic solutions and independent parametrisations, never from the code under test."""

import math

import numpy as np
import pytest

from quadopt import build_model, load_vehicle, propulsion
from quadopt.errors import QuadoptError, VehicleError
from quadopt.lqr import (bryson_from_vehicle, care, check_controllable, dare, error_dynamics, forward_flight_trim,
                         hover_lqr, hover_trim, jacobians, plant_model, Mismatch, zoh)
from quadopt.lqr.weights import parse_control_table

V = load_vehicle("fpv250")


def _central_differences(f, x, u):
    """(df/dx, df/du) by central differences with steps 1e-6 relative."""
    def fd(g, z):
        cols = []
        for i in range(z.size):
            h = 1e-6 * max(1.0, abs(z[i]))
            zp, zm = z.copy(), z.copy()
            zp[i] += h
            zm[i] -= h
            cols.append((g(zp) - g(zm)) / (2 * h))
        return np.column_stack(cols)
    ev = lambda xx, uu: np.array(f(xx, uu)).ravel()
    return fd(lambda z: ev(z, u), x), fd(lambda z: ev(x, z), u)


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
@pytest.mark.parametrize("inputs", ["wrench", "thrust", "pwm"])
def test_jacobians_equal_central_differences_at_hover_and_random_states(attitude, inputs):
    m = build_model(V, attitude, inputs)
    J = jacobians(m)
    rng = np.random.default_rng(3)
    points = [(m.x_hover(), m.u_hover)]
    for _ in range(3):
        x = m.x_hover() + rng.uniform(-1, 1, m.nx)
        if attitude == "quaternion":
            x[6:10] /= np.linalg.norm(x[6:10])
        points.append((x, m.u_lb + rng.uniform(0.1, 0.9, m.nu) * (m.u_ub - m.u_lb)))
    for x, u in points:
        A, B = (np.array(M) for M in J(x, u))
        A_fd, B_fd = _central_differences(m.f, x, u)
        for M, M_fd in ((A, A_fd), (B, B_fd)):
            assert np.linalg.norm(M - M_fd) <= 1e-6 * max(np.linalg.norm(M_fd), 1.0)


def test_quaternion_error_state_linearises_like_euler_angles_at_hover():
    """At level hover the 3 quaternion attitude errors are, to first order, the Euler-123 angles:
    two parametrisations, one linearisation."""
    e = build_model(V, "euler123", "wrench")
    q = build_model(V, "quaternion", "wrench")
    Ae, Be = (np.array(M) for M in error_dynamics(e)(e.x_hover(), e.u_hover))
    Aq, Bq = (np.array(M) for M in error_dynamics(q)(q.x_hover(), q.u_hover))
    assert Aq.shape == (12, 12) and Bq.shape == (12, 4)
    assert np.allclose(Aq, Ae, atol=1e-12) and np.allclose(Bq, Be, atol=1e-12)
    g = V.gravity_m_s2  # u' = -g theta, v' = g phi (small angles, NED)
    assert Ae[3, 7] == pytest.approx(-g) and Ae[4, 6] == pytest.approx(g)


def test_zoh_of_a_double_integrator_is_exact():
    A, B, dt = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 0.004
    Ad, Bd = zoh(A, B, dt)
    assert np.allclose(Ad, [[1, dt], [0, 1]], rtol=0, atol=1e-15)
    assert np.allclose(Bd, [[dt**2 / 2], [dt]], rtol=0, atol=1e-15)
    with pytest.raises(QuadoptError, match="> 0"):
        zoh(A, B, 0.0)


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_discrete_step_linearisation_equals_the_exact_zoh_at_trim(attitude):
    """Jacobians of the RK4 step over one period (TVLQR) against expm of the augmented matrix."""
    from quadopt.lqr.linearise import discrete_error_dynamics
    m = build_model(V, attitude, "wrench")
    tr = forward_flight_trim(m, 3.0)
    Ad, Bd = zoh(*(np.array(M) for M in error_dynamics(m)(tr.x, tr.u)), 0.004)
    Ad2, Bd2 = (np.array(M) for M in discrete_error_dynamics(m, 0.004)(tr.x, tr.u))
    assert np.abs(Ad2 - Ad).max() < 1e-9 and np.abs(Bd2 - Bd).max() < 1e-9 * np.abs(Bd).max()


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
@pytest.mark.parametrize("rate_hz", [None, 250.0, 1000.0])
def test_riccati_residual_and_stable_closed_loop(attitude, rate_hz):
    res, *_ = hover_lqr(V, rate_hz, attitude=attitude)
    assert res.riccati_residual <= 1e-9
    ev = np.linalg.eigvals(res.A - res.B @ res.K)  # recomputed, not the stored figure
    if rate_hz is None:
        assert np.all(ev.real < 0)
    else:
        assert np.all(np.abs(ev) < 1)
    assert np.allclose(np.sort_complex(ev), np.sort_complex(res.closed_loop_eigenvalues))


def test_discrete_lqr_approaches_continuous_as_the_rate_grows():
    """DARE of the ZOH model tends to CARE as dt -> 0 (K_d -> K_c)."""
    Kc = hover_lqr(V, None)[0].K
    errs = [np.linalg.norm(hover_lqr(V, r)[0].K - Kc) / np.linalg.norm(Kc) for r in (250.0, 1000.0, 4000.0)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 0.01


def test_scalar_lqr_matches_the_analytic_riccati_solution():
    """x' = a x + b u, cost q x^2 + r u^2: P = r (a + sqrt(a^2 + b^2 q / r)) / b^2."""
    a, b, q, r = 0.7, 2.0, 3.0, 0.5
    res = care(np.array([[a]]), np.array([[b]]), [[q]], [[r]])
    assert res.P[0, 0] == pytest.approx(r * (a + math.sqrt(a * a + b * b * q / r)) / b**2, rel=1e-12)
    d = dare(np.array([[1.1]]), np.array([[1.0]]), [[1.0]], [[1.0]])
    # p = 1.21 p - 1.21 p^2 / (1 + p) + 1  <=>  p^2 - 1.21 p - 1 = 0
    assert d.P[0, 0] == pytest.approx((1.21 + math.sqrt(1.21**2 + 4)) / 2, rel=1e-12)


def test_bad_weights_and_uncontrollable_pairs_are_refused():
    A, B = (np.array(M) for M in error_dynamics(build_model(V, "euler123", "wrench"))(
        build_model(V, "euler123", "wrench").x_hover(), [V.weight_N, 0, 0, 0]))
    Q, R = np.eye(12), np.eye(4)
    Q_bad = Q.copy()
    Q_bad[0, 0] = -1.0
    with pytest.raises(QuadoptError, match="Q must be positive semi-definite"):
        care(A, B, Q_bad, R)
    with pytest.raises(QuadoptError, match="R must be positive definite"):
        care(A, B, Q, np.diag([1.0, 1.0, 1.0, 0.0]))
    with pytest.raises(QuadoptError, match=r"uncontrollable.*states r"):
        check_controllable(A, B[:, :3])  # no yaw moment: yaw and its rate cannot be moved
    with pytest.raises(QuadoptError, match="rate must be > 0"):
        hover_lqr(V, -1.0)


def test_bryson_defaults_come_from_the_vehicle_file():
    b = bryson_from_vehicle(V)
    assert b.Q.shape == (12, 12) and b.R.shape == (4, 4)
    table = {k: {"value": 1.0, "assumption": "test"} for k in
             ("position_m", "velocity_m_s", "attitude_deg", "rate_deg_s", "thrust_N", "roll_pitch_moment_N_m",
              "yaw_moment_N_m")}
    b1 = parse_control_table(table, "t.toml")
    assert b1.Q[6, 6] == pytest.approx((180 / math.pi) ** 2)  # 1 deg -> rad
    table["thrust_N"] = {"value": 0.0, "assumption": "x"}
    with pytest.raises(VehicleError, match=r"t.toml: key 'control.thrust_N.value'"):
        parse_control_table(table, "t.toml")
    del table["thrust_N"]
    with pytest.raises(VehicleError, match=r"control.thrust_N.*missing key"):
        parse_control_table(table, "t.toml")


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
@pytest.mark.parametrize("inputs", ["wrench", "thrust", "omega_sq", "pwm"])
def test_hover_trim_for_every_input_kind(attitude, inputs):
    t_rotor = V.weight_N / 4  # the "+" layout shares the weight equally
    expected = {"wrench": [V.weight_N, 0, 0, 0], "thrust": [t_rotor] * 4,
                "omega_sq": [t_rotor / propulsion.thrust_coeff_N_per_rad2(V)] * 4,
                "pwm": [propulsion.thrust_to_pwm(V, t_rotor)] * 4}[inputs]
    tr = hover_trim(build_model(V, attitude, inputs), position=(1.0, 2.0, -3.0), yaw=0.4)
    assert np.allclose(tr.u, expected, rtol=1e-9, atol=1e-12)
    assert tr.residual < 1e-9


def test_forward_flight_trim_against_a_head_wind_tilts_by_the_force_balance():
    """Level flight north at 5 m/s against a constant 0.8 N wind force from the north: the thrust
    must hold weight and wind, |T| = sqrt(W^2 + F^2), nose down by atan(F / W)."""
    F = 0.8
    m = plant_model(build_model(V, "euler123", "thrust"), Mismatch(wind_N=(-F, 0.0, 0.0)))
    tr = forward_flight_trim(m, 5.0)
    assert tr.residual < 1e-9
    assert tr.x[7] == pytest.approx(-math.atan(F / V.weight_N), abs=1e-9)  # theta < 0: nose down
    assert tr.x[6] == pytest.approx(0.0, abs=1e-9)
    assert tr.u.sum() == pytest.approx(math.hypot(F, V.weight_N), rel=1e-9)
    R_bv = np.array(m.attitude_dcm(tr.x)).T
    assert np.allclose(R_bv @ tr.x[3:6], [5.0, 0, 0], atol=1e-9)
