"""Integrators: tableaus check themselves, measured convergence orders, agreement with DOP853."""
import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadopt import integrators
from quadopt.integrators import TABLEAUS, ButcherTableau, discretise, get_tableau, order_conditions

# ---------------------------------------------------------------------------------------------
# a smooth nonlinear test ODE with a known solution (u scales the rotation speed):
#   x1' = -u (x1^2 + x2^2) x2, x2' = u (x1^2 + x2^2) x1   radius-dependent rotation: with
#                                                        x(0) = (1, 0), x = (cos ut, sin ut)
#   x3' = 3 x3 (1 - x3),  x3(0) = 0.1                    x3 = 1 / (1 + 9 exp(-3t))  (logistic)
# Both parts are nonlinear, so every elementary differential up to order 4 is generic.
# ---------------------------------------------------------------------------------------------
_x = ca.SX.sym("x", 3)
_u = ca.SX.sym("u")
_r2 = _x[0] ** 2 + _x[1] ** 2
F_TEST = ca.Function("test_ode", [_x, _u],
                     [ca.vertcat(-_u * _r2 * _x[1], _u * _r2 * _x[0], 3 * _x[2] * (1 - _x[2]))],
                     ["x", "u"], ["xdot"])
X0 = np.array([1.0, 0.0, 0.1])
OMEGA = 1.0


def exact(t, w=OMEGA):
    return np.array([np.cos(w * t), np.sin(w * t), 1 / (1 + 9 * np.exp(-3 * t))])


def integrate(F, x0, u, h, n):
    """n steps of F with constant u and h, as one mapaccum call; returns the last state."""
    traj = F.mapaccum(n)(x0, u, h)
    return np.array(traj[:, -1]).ravel()


def measured_order(method, T=1.0, ns=(20, 40, 80, 160)):
    """Least-squares slope of log(error at T) against log(h), for the rotation part, the logistic
    part and the whole state."""
    F = discretise(F_TEST, method)
    E = np.array([integrate(F, X0, OMEGA, T / n, n) - exact(T) for n in ns])
    errs = [np.linalg.norm(E[:, :2], axis=1), np.abs(E[:, 2]), np.linalg.norm(E, axis=1)]
    logh = np.log([T / n for n in ns])
    return [np.polyfit(logh, np.log(e), 1)[0] for e in errs], E


@pytest.mark.parametrize("name", sorted(TABLEAUS))
def test_measured_convergence_order_matches_tableau(name):
    tab = get_tableau(name)
    slopes, E = measured_order(name)
    assert np.abs(E).max(axis=0).min() > 1e-10, "errors near round-off: the fit is meaningless"
    for slope in slopes:
        assert abs(slope - tab.order) <= 0.3, (name, slopes)


def test_custom_tableau_runs_through_the_same_loop():
    # a tableau that is not in the registry: generic code, not per-method bodies
    alpha = 0.3
    tab = ButcherTableau("rk2_alpha", [[0, 0], [alpha, 0]],
                         [1 - 1 / (2 * alpha), 1 / (2 * alpha)], [0, alpha], 2)
    slopes, _ = measured_order(tab)
    assert all(abs(s - 2) <= 0.3 for s in slopes), slopes


def test_exact_for_linear_ode_matches_stability_polynomial():
    # x' = lam x: one RK4 step multiplies by the degree-4 Taylor polynomial of exp(lam h)
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    f = ca.Function("lin", [x, u], [u * x])
    z = -0.7
    poly = sum(z ** k / np.prod(range(1, k + 1)) for k in range(5))
    assert float(discretise(f, "rk4")(1.0, z, 1.0)) == pytest.approx(poly, rel=1e-15)


# ---------------------------------------------------------------------------------------------
# tableaus check themselves
# ---------------------------------------------------------------------------------------------
RK4 = TABLEAUS["rk4"]


def test_registry_tableaus_declare_the_expected_orders():
    expected = {"euler": 1, "heun": 2, "midpoint": 2, "kutta3": 3, "ralston3": 3, "rk4": 4,
                "rk38": 4}
    for name, order in expected.items():
        assert get_tableau(name).order == order


def test_weights_not_summing_to_one_raise():
    b = list(RK4.b)
    b[0] += 0.01
    with pytest.raises(ValueError, match=r"order 1 condition sum b = 1/1"):
        ButcherTableau("bad", RK4.a, b, RK4.c, 4)


def test_rows_not_summing_to_c_raise():
    c = list(RK4.c)
    c[2] = 0.6
    with pytest.raises(ValueError, match=r"row 2 of a sums to 0.5.*c\[2\] = 0.6"):
        ButcherTableau("bad", RK4.a, RK4.b, c, 4)


def test_implicit_or_nonsquare_table_raises():
    a = [list(r) for r in RK4.a]
    a[1][1] = 0.1
    a[1][0] = 0.4
    with pytest.raises(ValueError, match=r"not explicit: a\[1\]\[1\]"):
        ButcherTableau("bad", a, RK4.b, RK4.c, 4)
    with pytest.raises(ValueError, match="must be 4x4"):
        ButcherTableau("bad", RK4.a[:3], RK4.b, RK4.c, 4)


def test_overstated_order_raises_naming_the_failing_condition():
    k3 = TABLEAUS["kutta3"]
    with pytest.raises(ValueError, match=r"order 4 condition sum b\*c\*\(A c\) = 1/8"):
        ButcherTableau("kutta3?", k3.a, k3.b, k3.c, 4)


def test_consistent_but_wrong_rk4_raises_on_a_nonlinear_condition():
    # the stage coupling is changed but rows still sum to c and all "quadrature" conditions
    # (sum b c^k) still hold; only the tree conditions with A can catch it
    a = [list(r) for r in RK4.a]
    a[3] = [0.1, 0.0, 0.9, 0.0]
    with pytest.raises(ValueError, match=r"order 3 condition sum b\*\(A c\) = 1/6"):
        ButcherTableau("rk4?", a, RK4.b, RK4.c, 4)
    ButcherTableau("rk4 as order 2", a, RK4.b, RK4.c, 2)   # its true order is 2: accepted


def test_unknown_method_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown integration method 'rk5'.*euler.*rk4.*rk38"):
        get_tableau("rk5")
    with pytest.raises(ValueError, match="valid: euler"):
        discretise(F_TEST, "dopri")


# ---------------------------------------------------------------------------------------------
# discretise
# ---------------------------------------------------------------------------------------------
def test_signature_and_names():
    F = discretise(F_TEST, "heun", substeps=2)
    assert F.name_in() == ["x", "u", "h"] and F.name_out() == ["x_next"]
    assert F.size_in(0) == (3, 1) and F.size_out(0) == (3, 1)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_substeps_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match="substeps"):
        discretise(F_TEST, "rk4", substeps=bad)


@pytest.mark.parametrize("method", ["euler", "midpoint", "rk4"])
def test_substeps_equal_repeated_small_steps(method):
    M, h = 5, 0.3
    F1 = discretise(F_TEST, method)
    FM = discretise(F_TEST, method, substeps=M)
    x = X0.copy()
    for _ in range(M):
        x = np.array(F1(x, OMEGA, h / M)).ravel()
    xm = np.array(FM(X0, OMEGA, h)).ravel()
    np.testing.assert_allclose(xm, x, rtol=1e-14, atol=1e-15)
    assert np.linalg.norm(xm - np.array(F1(X0, OMEGA, h)).ravel()) > 1e-6   # substeps do act


def test_parameter_input_is_passed_after_h():
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 2)
    fp = ca.Function("fp", [x, u, p], [ca.vertcat(x[1], -p[0] * ca.sin(x[0]) - p[1] * x[1] + u)])
    F = discretise(fp, "rk4", substeps=3)
    assert F.name_in() == ["x", "u", "h", "p"]
    pv = np.array([9.81, 0.2])
    f_fixed = ca.Function("ff", [x, u], [fp(x, u, pv)])
    np.testing.assert_allclose(np.array(F([0.5, 0.1], 0.3, 0.05, pv)),
                               np.array(discretise(f_fixed, "rk4", substeps=3)([0.5, 0.1], 0.3, 0.05)),
                               rtol=1e-15, atol=1e-16)


def test_rk4_agrees_with_dop853_on_van_der_pol():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    vdp = ca.Function("vdp", [x, u], [ca.vertcat(x[1], u * (1 - x[0] ** 2) * x[1] - x[0])])
    mu, T, n = 1.5, 2.0, 2000
    x0 = np.array([2.0, 0.0])
    F = discretise(vdp, "rk4")
    x_rk4 = integrate(F, x0, mu, T / n, n)
    ref = solve_ivp(lambda t, y: np.array(vdp(y, mu)).ravel(), (0, T), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.all(np.abs(ref) > 0.1)                 # rtol is meaningful componentwise
    np.testing.assert_allclose(x_rk4, ref, rtol=1e-10, atol=0)
    # and the comparison can fail: a coarse RK4 run is far off
    x_coarse = integrate(F, x0, mu, T / 20, 20)
    assert np.max(np.abs(x_coarse - ref) / np.abs(ref)) > 1e-7


# ---------------------------------------------------------------------------------------------
# the rooted-tree generator behind the order conditions
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def fresh_trees():
    """The tree generator caches its results (the registry builds them at import): clear the
    cache so the test exercises the generator, not a stored answer."""
    integrators._trees.cache_clear()
    yield
    integrators._trees.cache_clear()


def test_order_condition_counts_are_partial_sums_of_rooted_tree_counts(fresh_trees):
    # rooted trees with n nodes: 1, 1, 2, 4, 9, 20 (OEIS A000081); conditions up to order p: partial sums
    assert [len(order_conditions(p)) for p in range(1, 7)] == [1, 2, 4, 8, 17, 37]
    conds = order_conditions(5)
    assert [p for p, _, _ in conds] == sorted(p for p, _, _ in conds)
    trees = [t for _, _, t in conds]
    assert len(set(trees)) == len(trees)                      # no tree twice


def test_order_conditions_up_to_3_read_as_the_textbook_ones(fresh_trees):
    # Butcher's conditions: b.1 = 1; b.c = 1/2; b.c^2 = 1/3, b.(A c) = 1/6
    texts = sorted(text for _, text, _ in order_conditions(3))
    assert texts == sorted(["sum b = 1/1", "sum b*c = 1/2", "sum b*c^2 = 1/3", "sum b*(A c) = 1/6"])
    order4 = {text for p, text, _ in order_conditions(4) if p == 4}
    assert order4 == {"sum b*c^3 = 1/4", "sum b*c*(A c) = 1/8", "sum b*(A c^2) = 1/12",
                      "sum b*(A (A c)) = 1/24"}
    # order 5 (Hairer, Norsett & Wanner, Table II.2.2), with a product inside A written in brackets
    order5 = {text for p, text, _ in order_conditions(5) if p == 5}
    assert order5 == {"sum b*c^4 = 1/5", "sum b*c^2*(A c) = 1/10", "sum b*c*(A c^2) = 1/15",
                      "sum b*c*(A (A c)) = 1/30", "sum b*(A c)^2 = 1/20", "sum b*(A c^3) = 1/20",
                      "sum b*(A (c*(A c))) = 1/40", "sum b*(A (A c^2)) = 1/60", "sum b*(A (A (A c))) = 1/120"}


def test_tree_densities_of_the_bushy_and_the_tall_trees(fresh_trees):
    # gamma(bushy tree with n nodes) = n; gamma(chain of n nodes) = n!
    gammas = {p: sorted(int(text.rsplit("/", 1)[1]) for q, text, _ in order_conditions(5) if q == p)
              for p in range(1, 6)}
    assert gammas == {1: [1], 2: [2], 3: [3, 6], 4: [4, 8, 12, 24], 5: [5, 10, 15, 20, 20, 30, 40, 60, 120]}


DOPRI5 = dict(  # Dormand & Prince (1980), the 5th-order weights
    a=[[0] * 7, ["1/5", 0, 0, 0, 0, 0, 0], ["3/40", "9/40", 0, 0, 0, 0, 0],
       ["44/45", "-56/15", "32/9", 0, 0, 0, 0],
       ["19372/6561", "-25360/2187", "64448/6561", "-212/729", 0, 0, 0],
       ["9017/3168", "-355/33", "46732/5247", "49/176", "-5103/18656", 0, 0],
       ["35/384", 0, "500/1113", "125/192", "-2187/6784", "11/84", 0]],
    b=["35/384", 0, "500/1113", "125/192", "-2187/6784", "11/84", 0],
    c=[0, "1/5", "3/10", "4/5", "8/9", 1, 1])


def test_a_fifth_order_method_passes_order_5_and_fails_order_6(fresh_trees):
    tab = ButcherTableau("dopri5", order=5, **DOPRI5)
    assert tab.stages == 7
    with pytest.raises(ValueError, match="order 6 condition"):
        ButcherTableau("dopri5", order=6, **DOPRI5)
    with pytest.raises(ValueError, match="order 5 condition"):
        ButcherTableau("rk4 as 5", RK4.a, RK4.b, RK4.c, 5)


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------
def test_tableau_shape_and_order_errors():
    with pytest.raises(ValueError, match=r"Butcher tableau 'empty': no stages"):
        ButcherTableau("empty", [], [], [], 1)
    with pytest.raises(ValueError, match=r"'short c': a must be 2x2 and c of length 2 \(len\(b\) = 2\)"):
        ButcherTableau("short c", [[0, 0], [1, 0]], ["1/2", "1/2"], [0], 2)
    with pytest.raises(ValueError, match=r"a must be 2x2"):
        ButcherTableau("ragged", [[0, 0], [1]], ["1/2", "1/2"], [0, 1], 2)
    for bad in (0, -1, 2.0, "2"):
        with pytest.raises(ValueError, match=rf"order must be an integer >= 1, got {bad!r}"):
            ButcherTableau("heun", [[0, 0], [1, 0]], ["1/2", "1/2"], [0, 1], bad)


def test_tableau_entries_are_parsed_as_exact_fractions():
    tab = ButcherTableau("ralston", [[0, 0], ["2/3", 0]], ["1/4", "3/4"], [0, "2/3"], 2)
    assert tab.a == ((0.0, 0.0), (2 / 3, 0.0)) and tab.b == (0.25, 0.75) and tab.c == (0.0, 2 / 3)
    assert all(isinstance(x, float) for x in tab.b + tab.c + tab.a[1])
    assert get_tableau(tab) is tab


def test_unknown_or_unhashable_method_names_list_the_valid_ones():
    for bad in (None, ["rk4"], 4):
        with pytest.raises(ValueError, match=r"unknown integration method .*; valid: euler, heun, midpoint"):
            get_tableau(bad)


def test_discretise_rejects_what_is_not_a_dynamics_function():
    with pytest.raises(TypeError, match="f must be a casadi.Function, got function"):
        discretise(lambda x, u: x, "rk4")
    x = ca.SX.sym("x", 2)
    one = ca.Function("one", [x], [x])
    with pytest.raises(ValueError, match=r"f must have inputs \(x, u\) or \(x, u, p\), it has 1: \['i0'\]"):
        discretise(one, "rk4")
    y = [ca.SX.sym(f"y{i}") for i in range(4)]
    four = ca.Function("four", y, [y[0]])
    with pytest.raises(ValueError, match="it has 4"):
        discretise(four, "rk4")


def test_discretised_function_is_named_after_f_and_the_method():
    F = discretise(F_TEST, "ralston3")
    assert F.name() == "test_ode_ralston3"
    assert F.size_in(1) == (1, 1) and F.size_in(2) == (1, 1)


def test_defaults_are_one_rk4_step():
    x0, h = X0, 0.2
    got = np.array(discretise(F_TEST)(x0, OMEGA, h)).ravel()
    k1 = np.array(F_TEST(x0, OMEGA)).ravel()
    k2 = np.array(F_TEST(x0 + h / 2 * k1, OMEGA)).ravel()
    k3 = np.array(F_TEST(x0 + h / 2 * k2, OMEGA)).ravel()
    k4 = np.array(F_TEST(x0 + h * k3, OMEGA)).ravel()
    np.testing.assert_allclose(got, x0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-15, atol=1e-16)


def test_vector_inputs_keep_their_shape():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    f = ca.Function("lin2", [x, u], [ca.vertcat(u[0] * x[0], u[1] * x[1])])
    F = discretise(f, "euler")
    assert F.size_in(1) == (2, 1)
    np.testing.assert_allclose(np.array(F([1.0, 2.0], [-1.0, 3.0], 0.1)).ravel(), [0.9, 2.6], rtol=1e-15)


def test_first_order_tableaus_are_accepted_and_failures_give_the_wanted_value():
    euler = ButcherTableau("euler, again", [[0]], [1], [0], 1)
    assert euler.order == 1 and euler.stages == 1
    k3 = TABLEAUS["kutta3"]
    # by hand for kutta3: A c = (0, 0, 2 * 1/2), c*(A c) = (0, 0, 1), b.c*(A c) = 1/6; order 4 wants 1/8
    with pytest.raises(ValueError, match=r"\(got 0\.1666666666666666\d*, want 0\.125\); declared order 4"):
        ButcherTableau("kutta3?", k3.a, k3.b, k3.c, 4)
    with pytest.raises(ValueError, match=r"not explicit: a\[0\]\[0\] = 1.0 must be 0 \(a must be strictly lower triangular\)$"):
        ButcherTableau("implicit euler", [[1]], [1], [1], 1)
