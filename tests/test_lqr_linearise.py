"""quadopt.lqr.linearise on small systems with closed-form answers: the Jacobians of a pendulum, the
exact zero-order hold of x' = a x + b u, and the PBH controllability test naming the stuck states.
(The quadrotor's own linearisations are checked in test_lqr.py.) Cheap."""

import math
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from quadopt.errors import QuadoptError
from quadopt.lqr.linearise import check_controllable, jacobians, zoh


def test_jacobians_of_a_pendulum():
    """theta'' = -sin(theta) - c theta' + u: A = [[0, 1], [-cos(theta), -c]], B = [[0], [1]]."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], -ca.sin(x[0]) - 0.3 * x[1] + u)])
    J = jacobians(SimpleNamespace(nx=2, nu=1, f=f))
    assert J.name_in() == ["x", "u"] and J.name_out() == ["A", "B"]
    for theta in (0.0, 0.7, 2.0):
        A, B = (np.array(M) for M in J([theta, 1.5], [0.2]))
        assert A == pytest.approx(np.array([[0.0, 1.0], [-math.cos(theta), -0.3]]), abs=1e-15)
        assert B == pytest.approx(np.array([[0.0], [1.0]]), abs=0)


@pytest.mark.parametrize("a, b, dt", [(-2.0, 3.0, 0.01), (0.5, -1.0, 0.2), (1e-3, 1.0, 1.0)])
def test_zoh_of_a_scalar_system(a, b, dt):
    """x(t + dt) = e^(a dt) x + (e^(a dt) - 1) / a * b u for u held over the step."""
    Ad, Bd = zoh(np.array([[a]]), np.array([[b]]), dt)
    assert Ad[0, 0] == pytest.approx(math.exp(a * dt), rel=1e-13)
    assert Bd[0, 0] == pytest.approx(math.expm1(a * dt) / a * b, rel=1e-12)


def test_zoh_of_two_inputs_keeps_shapes_and_columns():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0, 1.0], [1.0, 0.0]])  # input 1 accelerates, input 2 moves the position directly
    dt = 0.5
    Ad, Bd = zoh(A, B, dt)
    assert Ad.shape == (2, 2) and Bd.shape == (2, 2)
    assert Bd == pytest.approx(np.array([[dt**2 / 2, dt], [dt, 0.0]]), abs=1e-15)
    for bad in (0.0, -0.01, float("nan")):
        with pytest.raises(QuadoptError) as err:
            zoh(A, B, bad)
        assert str(err.value) == f"the control period must be > 0 s, got {bad}"


def _pbh_message(A, B, **kw):
    with pytest.raises(QuadoptError) as err:
        check_controllable(np.asarray(A, float), np.asarray(B, float), **kw)
    return str(err.value)


def test_pbh_names_the_states_of_the_mode_no_input_reaches():
    A = np.diag([1.0, 2.0, 3.0])
    msg = _pbh_message(A, [[1.0], [1.0], [0.0]], names=("a", "b", "c"))
    assert msg == ("uncontrollable: the continuous-time mode with eigenvalue 3 (states c) cannot be moved by the "
                   "inputs (PBH rank test), so no LQR gain can place it")
    assert "discrete-time mode with eigenvalue 3" in _pbh_message(A, [[1.0], [1.0], [0.0]], discrete=True,
                                                                  names=("a", "b", "c"))
    # Two states with the same eigenvalue and one input: the combination 2 a - b cannot be moved.
    msg = _pbh_message(np.diag([1.0, 1.0, 2.0]), [[1.0], [2.0], [1.0]], names=("a", "b", "c"))
    assert "eigenvalue 1 (states a, b)" in msg
    # Default names: the 12 LQR error states.
    A12 = np.zeros((12, 12))
    B12 = np.eye(12)[:, :11]  # no input on the last state (r)
    assert "(states r)" in _pbh_message(A12, B12)


def test_pbh_accepts_controllable_pairs_however_weakly_reached():
    double = np.array([[0.0, 1.0], [0.0, 0.0]])
    check_controllable(double, np.array([[0.0], [1.0]]))  # through the chain
    check_controllable(double, np.array([[0.0], [1e-3]]))  # weakly, but controllable
    check_controllable(np.diag([1.0, 2.0, 3.0]), np.ones((3, 1)))  # distinct eigenvalues, one input
    with pytest.raises(QuadoptError, match="eigenvalue 0"):
        check_controllable(double, np.array([[1.0], [0.0]]))  # pushes the position only: velocity stuck


def test_pbh_verdict_holds_at_every_scale_of_the_matrices():
    """Controllability is unchanged by scaling A and B (units: per s vs per ms, N vs mN): a pair
    with a mode no input reaches is refused at any scale, though rounding leaves that mode's
    singular value at eps times the largest matrix, far above 1e-9 once A or B is large."""
    rng = np.random.default_rng(1)
    T, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # eigenvectors in no axis: every entry rounds
    A = T @ np.diag([1.0, 2.0, 3.0]) @ T.T
    misses_3 = T @ np.array([[1.0], [1.0], [0.0]])  # reaches the modes 1 and 2 only
    reaches_all = T @ np.array([[1.0], [1.0], [1.0]])
    for c, d in ((1.0, 1.0), (1e9, 1e2), (1.0, 1e9), (1e9, 1e9), (1e-3, 1e-3)):
        with pytest.raises(QuadoptError, match="uncontrollable"):
            check_controllable(c * A, d * misses_3, names=("a", "b", "c"))
    for c in (1e-3, 1.0, 1e3, 1e9):
        check_controllable(c * A, c * reaches_all)
        msg = _pbh_message(c * A, c * misses_3, names=("a", "b", "c"))
        assert f"eigenvalue {3 * c:.4g} " in msg


def test_the_casadi_functions_are_named_for_code_generation():
    """Function names become C symbols in the export; inputs and outputs are named as documented."""
    from quadopt import build_model, load_vehicle
    from quadopt.lqr.linearise import discrete_error_dynamics, error_dynamics
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    J = jacobians(SimpleNamespace(nx=2, nu=1, f=ca.Function("f", [x, u], [ca.vertcat(x[1], u)])))
    assert J.name() == "jacobians"
    m = build_model(load_vehicle("fpv250"), "euler123", "wrench")
    E = error_dynamics(m)
    assert (E.name(), E.name_in(), E.name_out()) == ("error_dynamics", ["x_ref", "u_ref"], ["A", "B"])
    D = discrete_error_dynamics(m, 0.004)
    assert (D.name(), D.name_in(), D.name_out()) == ("discrete_error_dynamics", ["x_ref", "u_ref"], ["Ad", "Bd"])


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_discrete_linearisation_along_a_spinning_reference_converges_at_fourth_order(attitude):
    """Along a yawing, moving hover (the reference turns within the period, so RK4 is not exact) the
    error of the RK4 step's Jacobians falls 2^4 = 16-fold per halving of the substep; the default
    is the signature's 4 substeps."""
    from quadopt import build_model, load_vehicle
    from quadopt.lqr.linearise import discrete_error_dynamics
    V = load_vehicle("fpv250")
    m = build_model(V, attitude, "wrench")
    x = m.x_hover()
    x[3], x[-3], x[-1] = 2.0, 0.5, 3.0  # 2 m/s forward, rolling at 0.5 rad/s, yawing at 3 rad/s
    u = [V.weight_N, 0.0, 0.0, 0.0]
    dt = 0.1
    steps = {s: [np.array(M) for M in discrete_error_dynamics(m, dt, s)(x, u)] for s in (1, 2, 4, 8)}
    # differences of successive halvings (Richardson): C (1 - 2^-4) h^4 each, 16-fold smaller per halving
    diff = np.array([[np.abs(a - b).max() for a, b in zip(steps[s], steps[2 * s])] for s in (1, 2, 4)])
    assert np.all(diff[0] > 1e-5)  # the coarse step is really inexact
    assert np.all((diff[:-1] / diff[1:] > 14) & (diff[:-1] / diff[1:] < 19))
    default = [np.array(M) for M in discrete_error_dynamics(m, dt)(x, u)]
    assert all(np.array_equal(a, b) for a, b in zip(default, steps[4]))


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_continuous_error_dynamics_are_the_limit_of_the_one_period_step(attitude):
    """Along a reference that is not a trim (moving, rolling and yawing, so the error coordinates turn
    with it) Ad = I + A dt + O(dt^2) and Bd = B dt + O(dt^2): two independent linearisations (the
    casadi chain rule along both flows, and the Jacobian of the integrated step) agree to first order."""
    from quadopt import build_model, load_vehicle
    from quadopt.lqr.linearise import discrete_error_dynamics, error_dynamics
    V = load_vehicle("fpv250")
    m = build_model(V, attitude, "wrench")
    x = m.x_hover()
    x[3], x[-3], x[-1] = 2.0, 0.5, 3.0
    u = [V.weight_N, 0.01, 0.0, 0.0]
    A, B = (np.array(M) for M in error_dynamics(m)(x, u))
    err = []
    for dt in (1e-3, 1e-4):
        Ad, Bd = (np.array(M) for M in discrete_error_dynamics(m, dt, 1)(x, u))
        err.append([np.abs((Ad - np.eye(12)) / dt - A).max(), np.abs(Bd / dt - B).max() / np.abs(B).max()])
    err = np.array(err)
    assert np.all(err[0] / err[1] > 9) and np.all(err[0] / err[1] < 11)  # first order in dt
    assert err[1, 0] < 0.01 and err[1, 1] < 1e-3


def _pbh_names_of_a_left_null_vector(w):
    """A = 0 (4 states) and three inputs spanning the complement of w: w' [A - 0 I, B] = 0."""
    w = np.asarray(w, float)
    basis = np.linalg.svd(w[None, :])[2][1:].T  # 4 x 3, orthogonal to w
    return _pbh_message(np.zeros((4, 4)), basis, names=("a", "b", "c", "d"))


def test_pbh_names_at_most_three_states_each_carrying_a_tenth_of_the_largest_weight():
    assert "(states a, b, c)" in _pbh_names_of_a_left_null_vector([4.0, 3.0, 2.0, 1.0])  # the three largest
    assert "(states a, b, c)" in _pbh_names_of_a_left_null_vector([1.0, 0.5, 0.12, 0.0])
    assert "(states a, b)" in _pbh_names_of_a_left_null_vector([1.0, 0.5, 0.09, 0.0])  # below a tenth
    assert "(states d, a)" in _pbh_names_of_a_left_null_vector([-0.5, 0.0, 0.0, 1.0])  # by magnitude
