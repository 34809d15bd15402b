"""`--solver fatrop`: the stage-wise re-ordering of the same NLP reaches IPOPT's optimum, meets the
analytic climb time, re-simulates, keeps the flip's rotation integral (accumulator states), refuses
problems that do not fit the stage structure, and solves waypoint flights (the segmented grid's
stage-wise form: segment duration as a control, its copy and the elapsed time as states) to the
IPOPT optimum."""

import json
import math

import numpy as np
import pytest

from quadopt.cli import main
from quadopt.errors import ProblemError
from quadopt.ocp import build_problem, load_problem
from quadopt.ocp.fatrop import Stagewise
from quadopt.ocp.solve import build_transcription
from quadopt.vehicle import load_vehicle


@pytest.fixture(scope="module")
def pair():
    cache = {}

    def get(name, **kw):
        key = (name, tuple(sorted(kw.items())))
        if key not in cache:
            cache[key] = (build_problem(name, solver="ipopt", **kw).solve(),
                          build_problem(name, solver="fatrop", **kw).solve())
        return cache[key]
    return get


@pytest.mark.parametrize("name", ["hop", "climb", "hop-energy"])
def test_fatrop_reaches_the_ipopt_optimum(pair, name):
    ipopt, fatrop = pair(name)
    assert ipopt.success and fatrop.success, fatrop.return_status
    assert fatrop.objective == pytest.approx(ipopt.objective, rel=1e-4)
    assert fatrop.final_time_s == pytest.approx(ipopt.final_time_s, rel=1e-4)
    assert fatrop.max_resimulation_error_m < 0.01
    # same boundary conditions, same rotor limits
    assert np.allclose(fatrop.X[[0, -1]], ipopt.X[[0, -1]], atol=1e-6)
    lo, hi = fatrop.thrust_limits_N
    assert fatrop.rotor_thrust_N.min() >= lo - 1e-6 and fatrop.rotor_thrust_N.max() <= hi + 1e-6


def test_fatrop_climb_meets_bang_bang_optimum(pair):
    veh = load_vehicle("fpv250")
    g = veh.gravity_m_s2
    a_u = veh.n_rotors * veh.thrust_max_N / veh.mass_kg - g
    a_d = g - veh.n_rotors * veh.thrust_min_N / veh.mass_kg
    D = -load_problem("climb").final.position_m[2]
    T_star = math.sqrt(2 * D * (a_u + a_d) / (a_u * a_d))
    _, sol = pair("climb")
    assert sol.final_time_s == pytest.approx(T_star, rel=0.01)
    assert sol.final_time_s >= T_star * (1 - 1e-3)


def test_fatrop_flip_keeps_the_rotation_integral():
    """The [rotation] integral is carried by an accumulator state: the trapezoid integral of p over the
    returned nodes must still be 360 degrees, with unit quaternions and a tight re-simulation."""
    sol = build_problem("flip", solver="fatrop").solve()
    assert sol.success, sol.return_status
    p, h = sol.state("p"), sol.final_time_s / (len(sol.t) - 1)
    assert h * (p.sum() - 0.5 * (p[0] + p[-1])) == pytest.approx(2 * math.pi, abs=1e-6)
    assert np.max(np.abs(np.linalg.norm(sol.X[:, 6:10], axis=1) - 1)) < 1e-6
    assert sol.max_resimulation_error_m < 0.01


def _transcription(name="climb", N=10):
    spec = load_problem(name).with_changes(intervals=N)
    return build_transcription(spec)[1], spec


def test_extra_variables_are_refused():
    tr, spec = _transcription()
    tr.add_variables("segment_times", 2, 0.1, 5.0, 1.0)
    with pytest.raises(ProblemError, match="couple all stages"):
        Stagewise(tr, spec)


def test_constraint_coupling_two_nodes_is_refused():
    tr, spec = _transcription()
    tr.add_constraint("coupled", tr.X[0, 2] - tr.X[0, 7], 0.0, 0.0)
    with pytest.raises(ProblemError, match="couples the nodes"):
        Stagewise(tr, spec)


def test_stage_structure_is_what_fatrop_is_told():
    tr, spec = _transcription()
    st = Stagewise(tr, spec)
    nz = tr.model.nx + 1  # the final time is a state
    assert st.structure["nx"] == [nz] * 11 and st.structure["nu"] == [tr.model.nu] * 10 + [0]
    assert sum(st.structure["ng"]) + nz * 10 == st.n_g
    # the guess maps back unchanged
    assert np.allclose(st.to_transcription(st.from_transcription(tr.w0)), tr.w0)


def test_cli_solver_fatrop(tmp_path, capsys):
    out = tmp_path / "climb"
    assert main(["solve", "climb", "--solver", "fatrop", "--intervals", "50", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "solved" and summary["max_resimulation_error_m"] < 0.01


# ---- waypoint flights: the segmented grid stage-wise (segment duration a control, a clock of two states) --
@pytest.fixture(scope="module")
def gates():
    """The 4-gate problem of test_ocp_waypoints, both solvers, in the VM (no compile)."""
    from test_ocp_waypoints import SHORT
    from quadopt.ocp import parse_problem
    spec = parse_problem(SHORT, "<test gates>")
    ipopt = build_problem(spec, solver="ipopt", compiled=False)
    fatrop = build_problem(spec, solver="fatrop", compiled=False)
    return spec, fatrop, ipopt.solve(), fatrop.solve()


def test_fatrop_waypoints_reach_the_ipopt_optimum_and_pass_every_gate(gates):
    from quadopt.ocp.acceptance import check_passes
    from quadopt.ocp.constraints import waypoint_arrays
    spec, _, ipopt, fatrop = gates
    assert fatrop.solver == "fatrop" and fatrop.passes
    assert ipopt.success and fatrop.success, fatrop.return_status
    assert fatrop.final_time_s == pytest.approx(ipopt.final_time_s, rel=1e-4)
    assert fatrop.objective == pytest.approx(fatrop.final_time_s)
    # every gate passed in order on the re-simulated path (checked here again, not only the report)
    W, tol = waypoint_arrays(spec)
    passes = check_passes(fatrop.resim_t, fatrop.resim_X[:, 0:3], W, tol)
    assert all(p["passed"] for p in passes) and fatrop.all_passed, passes
    assert fatrop.max_resimulation_error_m < 0.01
    assert np.max(np.abs(np.linalg.norm(fatrop.X[:, 6:10], axis=1) - 1.0)) < 1e-6
    # the segment ties hold: one interval length per segment
    dt = np.diff(fatrop.t)
    for seg in np.split(dt, np.cumsum(fatrop.segment_nodes)[:-1]):
        assert np.ptp(seg) <= 1e-9 * seg[0]


def test_fatrop_waypoint_stages_carry_the_segment_clock(gates):
    """The segmented grid's stage-wise form: z_k gains (s_k, a_k), u_k the segment duration d_k;
    the guess maps to a point where the elapsed time a_N is the transcription's total time, and
    back unchanged; the total-time row (which couples every segment) is replaced by a_N's bounds."""
    _, prob, _, _ = gates
    tr, st = prob.tr, prob.backend.stage
    assert st.structure["nx"] == [tr.model.nx + 2] * (tr.N + 1)
    assert st.structure["nu"] == [tr.model.nu + 1] * tr.N + [0]
    z = st.from_transcription(tr.w0)
    assert z[st.Z[st.e_rows][1, -1]] == pytest.approx(tr.h_values(tr.w0).sum())
    assert z[st.Z[st.e_rows][1, -1]] == pytest.approx(tr.w0[tr.layout.time].sum())
    assert np.allclose(st.to_transcription(z), tr.w0)
    assert "time_range" in tr.grid_rows
    assert st.lbw[st.Z[st.e_rows][1, -1]] == prob.spec.time_min_s


@pytest.mark.slow
def test_fatrop_circuit_from_the_cli_is_an_optimum_of_the_ipopt_nlp(tmp_path, capsys):
    """`quadopt solve circuit --solver fatrop`: solved, all 20 gates passed on the re-simulated path.
    The circuit is non-convex and the two solvers, from the same guess, end in different local optima
    (measured: fatrop 8.75776 s, IPOPT 8.76124 s), so neither's time is the other's reference; what
    must hold is that fatrop's is an optimum of IPOPT's NLP (IPOPT started there stays there) and
    no faster than the point-mass lower bound. Compiled: minutes on a cold cache."""
    assert main(["solve", "circuit", "--solver", "fatrop", "--json", "--out", str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out)
    details = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "solved" and details["waypoints_passed"] == details["waypoints_total"] == 20
    assert summary["max_resimulation_error_m"] < 0.01
    flight = build_problem("circuit", solver="ipopt")
    assert summary["final_time_s"] >= flight.point_mass.total_time
    with np.load(tmp_path / "solution.npz") as z:
        X, U, t = z["X"], z["U"], z["t"]
    assert np.max(np.abs(np.linalg.norm(X[:, 6:10], axis=1) - 1.0)) < 1e-6
    again = flight.solve(flight.tr.pack(X, U, np.diff(t)))
    assert again.success and again.final_time_s == pytest.approx(summary["final_time_s"], rel=1e-5)


def test_default_solver_is_fatrop_on_uniform_grids_and_ipopt_otherwise(monkeypatch):
    """`solver="auto"` (the default): fatrop for a uniform-grid problem with compiled code; IPOPT
    for a waypoint flight, for the VM (compiled=False), and for a problem fatrop cannot take."""
    import importlib
    solve_mod = importlib.import_module("quadopt.ocp.solve")  # the module (quadopt.ocp.solve is also a function)
    from test_ocp_waypoints import SHORT
    from quadopt.ocp.spec import parse_problem
    assert build_problem("climb", intervals=10, solver="auto").solver_name == "fatrop"
    assert build_problem("climb", intervals=10, compiled=False, solver="auto").solver_name == "ipopt"
    gates = parse_problem({**SHORT, "grid": {**SHORT["grid"], "intervals": 24, "substeps": 1}}, "<test gates>")
    assert build_problem(gates, compiled=False, solver="auto").solver_name == "ipopt"

    def refuse(*args, **kwargs):
        raise ProblemError("p.toml: --solver fatrop cannot solve this problem: test")
    monkeypatch.setattr(solve_mod, "FatropBackend", refuse)
    assert build_problem("climb", intervals=12, cache=False, solver="auto").solver_name == "ipopt"
    with pytest.raises(ProblemError, match="cannot solve this problem"):
        build_problem("climb", intervals=12, solver="fatrop", cache=False)


def test_default_solver_falls_back_to_ipopt_and_says_so(capsys):
    """A fatrop failure (here its iteration limit) under the default solver: the same problem is
    solved again by IPOPT from the same guess, stderr names both, and the Solution is IPOPT's, at
    the optimum `--solver ipopt` finds. With `--solver fatrop` the failure is kept."""
    limited = {"max_iter": 3}
    sol = build_problem("climb", intervals=20, solver="auto", fatrop_options=limited).solve()
    err = capsys.readouterr().err
    assert "fatrop did not solve climb" in err and "solving it again with ipopt" in err
    assert sol.success and sol.solver == "ipopt"
    # summary.json says so too: the failed solve it replaces, whose time counts in solve_time_s
    fb = sol.details()["fallback"]
    assert fb["from"] == "fatrop" and fb["status"].startswith("fatrop_") and fb["iterations"] >= 3
    assert sol.solve_time_s > fb["solve_time_s"] > 0
    ref = build_problem("climb", intervals=20, solver="ipopt").solve()
    assert sol.objective == pytest.approx(ref.objective, rel=1e-9)
    kept = build_problem("climb", intervals=20, solver="fatrop", fatrop_options=limited).solve()
    assert not kept.success and kept.solver == "fatrop" and "ipopt" not in capsys.readouterr().err
    assert "fallback" not in kept.details() and "fallback" not in ref.details()


def test_the_hop_at_50_intervals_stalls_fatrop_and_the_retry_with_a_larger_pivot_threshold_solves_it(capsys):
    """Fatrop 1.1.8 with its own LU pivot threshold loops for ever in the hop's second iteration at
    N = 50 (an endless inertia correction). The worker is ended after a fraction of a second of CPU,
    and the solve run again with `STALL_RETRY_OPTIONS`: it solves, to IPOPT's optimum at N = 50."""
    from quadopt.ocp.fatrop import STALL_RETRY_OPTIONS
    sol = build_problem("hop", intervals=50, solver="fatrop").solve()
    err = capsys.readouterr().err
    assert "fatrop stalled in iteration" in err and "linsol_lu_fact_tol" in err
    assert sol.success and sol.solver == "fatrop"
    fb = sol.details()["fallback"]
    assert fb["status"] == "fatrop_stalled" and fb["retry_options"] == STALL_RETRY_OPTIONS
    ref = build_problem("hop", intervals=50, solver="ipopt").solve()
    assert sol.objective == pytest.approx(ref.objective, rel=1e-6)
