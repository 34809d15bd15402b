"""The hand-built NLP derivatives of `quadopt.ocp.transcription` against casadi's own AD of the same
NLP (an independent route), and the split of a large per-interval Hessian into compiled parts."""

import casadi as ca
import numpy as np
import pytest

from quadopt.ocp import transcription as trn
from quadopt.ocp.solve import build_transcription
from quadopt.ocp.spec import load_problem, parse_problem


def _point(tr, n_g, seed=3):
    rng = np.random.default_rng(seed)
    w = tr.w0 + 0.05 * rng.standard_normal(tr.layout.n_w)
    return w, rng.standard_normal(n_g), 0.7


def _gates():
    """The 4-gate waypoint flight of test_ocp_waypoints on a segmented grid (4 free segment
    durations), one RK4 substep, with an energy term next to the time (h_k in the objective)."""
    from test_ocp_waypoints import SHORT
    raw = {**SHORT, "grid": {"intervals": 16, "integrator": "rk4", "substeps": 1},
           "objective": {"time": 1.0, "energy": 0.01}}
    return parse_problem(raw, "<test gates>")


@pytest.mark.parametrize("name", ["hop", "flip", "hop-energy", "gates"])
def test_jacobian_and_hessian_equal_casadi_ad_of_the_oracle(name, monkeypatch):
    """jac_g and hess_lag (per-interval nonzeros scattered into the NLP) against the Jacobian and the
    Lagrangian Hessian casadi derives itself from the oracle (f, g), on a uniform grid with free T
    (hop, flip), with fixed T (hop-energy) and on a segmented grid (gates); the Hessian split into
    parts (as for large steps) must give the same."""
    if name == "gates":
        spec = _gates()
    elif name == "hop-energy":
        spec = load_problem(name).with_changes(intervals=12, time_fixed_s=2.5, time_fixed_from=None)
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
    for part_limit in (trn.HESS_PART_INSTRUCTIONS, 3000):
        monkeypatch.setattr(trn, "HESS_PART_INSTRUCTIONS", part_limit)
        trn._STEP_CACHE.clear()
        _, tr = build_transcription(spec, compiled=True)
        parts = tr.nlp_functions()
        assert tr.layout.n_w == tr_vm.layout.n_w
        J = parts["jac_g"](w, [])[1]
        H = parts["hess_lag"](w, [], lf, lg)
        np.testing.assert_allclose(ca.DM(J).full(), J_ad(w, []).full(), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(ca.DM(H).full(), H_ad(w, [], lf, lg).full(), rtol=1e-10, atol=1e-9)
    trn._STEP_CACHE.clear()


def test_split_parts_stack_to_the_whole_function():
    x = ca.SX.sym("x", 4)
    y = ca.vertcat(*[ca.sin(x[i % 4]) * ca.exp(x[(i + 1) % 4]) ** (i % 3 + 1) for i in range(40)])
    f = ca.Function("f", [x], [y])
    assert trn._split_outputs(f, 10 * f.n_instructions()) == [f]
    parts = trn._split_outputs(f, f.n_instructions() // 4)
    assert len(parts) >= 4 and all(p.n_instructions() < f.n_instructions() for p in parts)
    v = np.array([0.3, -0.2, 0.7, 0.1])
    np.testing.assert_array_equal(np.vstack([p(v).full() for p in parts]), f(v).full())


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
