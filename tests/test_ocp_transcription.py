"""The hand-built NLP derivatives of `quadopt.ocp.transcription` against casadi's own AD of the same
NLP (an independent route), and the per-substep chained Hessian against the whole step's."""

import casadi as ca
import numpy as np
import pytest

from quadopt.ocp.solve import build_transcription
from quadopt.ocp.spec import load_problem, parse_problem


def _point(tr, n_g, seed=3):
    rng = np.random.default_rng(seed)
    w = tr.w0 + 0.05 * rng.standard_normal(tr.layout.n_w)
    return w, rng.standard_normal(n_g), 0.7


def _gates(substeps=1):
    """The 4-gate waypoint flight of test_ocp_waypoints on a segmented grid (4 free segment
    durations), with an energy term next to the time (h_k in the objective)."""
    from test_ocp_waypoints import SHORT
    raw = {**SHORT, "grid": {"intervals": 16, "integrator": "rk4", "substeps": substeps},
           "objective": {"time": 1.0, "energy": 0.01}}
    return parse_problem(raw, "<test gates>")


@pytest.mark.parametrize("name", ["hop", "flip", "hop-energy", "gates", "gates-3-substeps", "hop-2-substeps"])
def test_jacobian_and_hessian_equal_casadi_ad_of_the_oracle(name):
    """jac_g and hess_lag (compiled per-interval nonzeros scattered into the NLP) against the
    Jacobian and the Lagrangian Hessian casadi derives itself from the oracle (f, g: the plain SX
    step), on a uniform grid with free T (hop, flip), with fixed T (hop-energy) and on a segmented
    grid (gates); with several substeps the Hessian is chained per substep (quaternion and its
    renormalisation: gates-3-substeps, the circuit's step; Euler angles: hop-2-substeps)."""
    if name.startswith("gates"):
        spec = _gates(3 if name == "gates-3-substeps" else 1)
    elif name == "hop-energy":
        spec = load_problem(name).with_changes(intervals=12, time_fixed_s=2.5, time_fixed_from=None)
    elif name == "hop-2-substeps":
        spec = load_problem("hop").with_changes(intervals=12, substeps=2)
    else:
        spec = load_problem(name).with_changes(intervals=12)
    _, tr_vm = build_transcription(spec, compiled=False)  # the reference: AD through the plain SX step
    nlp = tr_vm.nlp_functions()["nlp"]
    n_g = nlp["g"].numel()
    lam_f, lam_g = ca.MX.sym("lf"), ca.MX.sym("lg", n_g)
    J_ad = ca.Function("J", [nlp["x"], nlp["p"]], [ca.jacobian(nlp["g"], nlp["x"])])
    lag = lam_f * nlp["f"] + ca.dot(lam_g, nlp["g"])
    H_ad = ca.Function("H", [nlp["x"], nlp["p"], lam_f, lam_g], [ca.triu(ca.hessian(lag, nlp["x"])[0])])
    w, lg, lf = _point(tr_vm, n_g)
    _, tr = build_transcription(spec, compiled=True)
    parts = tr.nlp_functions()
    assert tr.layout.n_w == tr_vm.layout.n_w
    J = parts["jac_g"](w, [])[1]
    H = parts["hess_lag"](w, [], lf, lg)
    np.testing.assert_allclose(ca.DM(J).full(), J_ad(w, []).full(), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ca.DM(H).full(), H_ad(w, [], lf, lg).full(), rtol=1e-10, atol=1e-9)


def test_chained_hessian_is_the_hessian_of_the_composed_step():
    """The per-substep chain (reverse sweep in MX) against casadi's SX Hessian of the whole
    M-substep step, for the quaternion (with its renormalisation) and Euler angles: the same
    pattern, gradient and nonzeros."""
    from quadopt.dynamics import build_model
    from quadopt.integrators import discretise
    from quadopt.ocp import interval
    from quadopt.vehicle import load_vehicle
    rng = np.random.default_rng(1)
    for attitude, M in (("quaternion", 3), ("euler123", 2)):
        m = build_model(load_vehicle("fpv250"), attitude, "thrust")
        F = interval.quaternion_step(discretise(m.f, "rk4", M), m)
        g1, (h1, a1), sp1 = interval._chained_hessian(m, F, "rk4", M, "t")
        x, u, h, lam = (ca.SX.sym(n, k) for n, k in (("x", m.nx), ("u", m.nu), ("h", 1), ("l", m.nx)))
        z = ca.vertcat(x, u, h)
        H, g = ca.hessian(ca.dot(lam, F(x, u, h)), z)
        assert sp1 == ca.triu(H).sparsity()
        args = (m.x_hover((1.0, 2.0, 3.0)) + 0.1 * rng.standard_normal(m.nx), m.u_hover + 0.3, 0.05,
                rng.standard_normal(m.nx))
        got = ca.Function("chain", a1, [g1, h1])(*args)
        want = ca.Function("whole", [x, u, h, lam], [g, ca.vertcat(*ca.triu(H).nonzeros())])(*args)
        for a, b in zip(got, want):
            np.testing.assert_allclose(a.full(), b.full(), rtol=1e-12, atol=1e-12)


def test_segmented_grid_interval_lengths():
    """h_k = D_j / n_j within segment j; the total time is the sum of the durations; the values
    round-trip through interval lengths."""
    from quadopt.ocp.grid import SegmentedGrid
    g = SegmentedGrid([2, 3, 1], 0.5, 10.0)
    D = np.array([1.0, 0.6, 0.25])
    h = g.h_values(D)
    np.testing.assert_allclose(h, [0.5, 0.5, 0.2, 0.2, 0.2, 0.25])
    np.testing.assert_allclose(g.values_from_h(h), D)
    assert list(g.segment_ends) == [2, 5, 6]
    v = ca.SX.sym("v", 3)
    hr = ca.Function("h", [v], [g.h_row(v), g.total_time(v)])(D)
    np.testing.assert_allclose(np.asarray(hr[0]).ravel(), h)
    assert float(hr[1]) == pytest.approx(D.sum())
