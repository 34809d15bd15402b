"""The staged waypoint solve (quadopt.ocp.strategy), the warm start onto another grid
(quadopt.ocp.warmstart) and the wandering watch (quadopt.ocp.wandering).

The cheap tests use a 4-gate flight in the casadi VM (no compile); the slow ones the shipped
`circuit` and `race` (issue 14: convergence in N, looser bounds never slower, free start yaw)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from quadopt.ocp.grid import SegmentedGrid
from quadopt.ocp.solve import build_problem, problem_on_grid
from quadopt.ocp.spec import load_problem, parse_problem
from quadopt.ocp.strategy import solve_flight
from quadopt.ocp.wandering import WANDERING_STATUS, Watch
from quadopt.ocp.warmstart import node_times, onto_grid, segment_durations

GATES = {
    "schema_version": 2, "name": "gates", "description": "four gates at varied heights",
    "vehicle": "fpv250", "attitude": "quaternion", "inputs": "thrust",
    "grid": {"intervals": 48, "integrator": "rk4", "substeps": 2},
    "time": {"free": True, "guess_s": 3.0, "min_s": 0.2, "max_s": 30.0},
    "objective": {"time": 1.0},
    "initial": {"hover": True, "position_m": [0.0, 0.0, -1.0], "yaw_deg": 0.0},
    "bounds": {"p_deg": [-600.0, 600.0], "q_deg": [-600.0, 600.0], "r_deg": [-200.0, 200.0]},
    "waypoints": [{"position_m": [4.0, 1.0, -2.0], "tolerance_m": 0.3},
                  {"position_m": [6.0, 4.0, -1.0], "tolerance_m": 0.3},
                  {"position_m": [2.0, 6.0, -2.5], "tolerance_m": 0.3},
                  {"position_m": [-1.0, 3.0, -1.5], "tolerance_m": 0.3}],
}
REL = 1e-6  # "no slower": the solver's own tolerance on the time (tol 1e-8) with room to spare


def _spec(**changes):
    raw = {**GATES, **changes}
    return parse_problem(raw, "<test gates>")


@pytest.fixture(scope="module")
def gates():
    prob = build_problem(_spec(), compiled=False, cache=False)
    return prob, prob.solve()


# ---- warm start ---------------------------------------------------------------------------------
def test_node_times_of_a_segmented_grid():
    np.testing.assert_allclose(node_times([1.0, 3.0], [2, 3]), [0.0, 0.5, 1.0, 2.0, 3.0, 4.0])


def test_warm_start_on_the_same_grid_is_the_solution(gates):
    prob, sol = gates
    assert sol.success, sol.return_status
    X, U, h = onto_grid(sol, prob.tr.grid, prob.tr.grid, prob.model)
    np.testing.assert_allclose(X, sol.X, atol=1e-9)
    np.testing.assert_allclose(U, sol.U)
    np.testing.assert_allclose(h, np.diff(sol.t), rtol=1e-12)


def test_warm_start_on_another_allocation_keeps_waypoints_and_durations(gates):
    """Moved nodes: every segment keeps its duration and its end node (the waypoint's), the new
    nodes lie on the re-simulated path (within its chord between fine samples), and the dynamics
    defects of the warm start are far below those of the point-mass guess."""
    prob, sol = gates
    old = prob.tr.grid
    nodes = old.segment_nodes + np.array([3, -3, 2, -2])
    new = SegmentedGrid(nodes, old.T_min, old.T_max)
    X, U, h = onto_grid(sol, old, new, prob.model)
    np.testing.assert_allclose(new.values_from_h(h), segment_durations(sol, old), rtol=1e-12)
    np.testing.assert_allclose(X[np.cumsum(nodes)], sol.X[np.cumsum(old.segment_nodes)])
    q = X[:, prob.model.layout.attitude]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    moved = problem_on_grid(prob, new)
    F = moved.tr.nlp_functions()["nlp"]
    import casadi as ca
    g = ca.Function("g", [F["x"]], [F["g"]])
    n_dyn = prob.model.nx * new.N

    def defect(w):
        return float(np.max(np.abs(np.asarray(g(w)).ravel()[:n_dyn])))

    warm = defect(moved.tr.pack(X, U, h))
    cold = defect(prob.tr.pack(*prob.plan.guess))
    assert warm < 0.05 * cold, (warm, cold)


# ---- the staged solve ---------------------------------------------------------------------------
def test_staged_solve_reports_every_stage_and_keeps_the_best(gates, tmp_path):
    prob, first = gates
    sol = solve_flight(prob, reallocate=2)
    names = [s["name"] for s in sol.stages]
    assert names[:2] == ["point mass", "first solve"]
    assert all(n.startswith("re-allocation") for n in names[2:])
    assert sol.success and sol.all_passed
    assert sol.final_time_s <= first.final_time_s * (1 + REL)  # a stage never makes it worse
    assert sol.final_time_s >= sol.stages[0]["final_time_s"]  # the point mass is a lower bound
    summary = json.loads((sol.save(tmp_path) / "summary.json").read_text())
    assert [s["name"] for s in summary["stages"]] == names
    assert {"intervals", "status", "final_time_s", "lap_s", "iterations", "time_s"} <= set(summary["stages"][0])


def test_several_starts_keep_the_best_accepted(gates):
    prob, first = gates
    sol = solve_flight(prob, reallocate=0, starts=2)
    assert [s["name"].split(":")[0] for s in sol.stages] == ["point mass", "first solve", "start 2"]
    accepted = [s["final_time_s"] for s in sol.stages[1:] if s["status"] == "solved"]
    assert sol.success and sol.final_time_s == pytest.approx(min(accepted), rel=1e-12)


def test_free_start_yaw_is_no_slower_than_yaw_0_and_starts_level(gates):
    _, fixed = gates
    initial = {k: v for k, v in GATES["initial"].items() if k != "yaw_deg"}
    free = build_problem(_spec(initial={**initial, "yaw_free": True}), compiled=False, cache=False).solve()
    assert free.success, free.return_status
    assert free.final_time_s <= fixed.final_time_s * (1 + REL)
    q0 = free.X[0, 6:10]
    assert np.linalg.norm(q0) == pytest.approx(1.0, abs=1e-8)
    np.testing.assert_allclose(q0[1:3], 0.0, atol=1e-12)  # level: a rotation about z only


def test_a_rate_bound_loosened_tenfold_is_no_slower(gates):
    _, tight = gates
    loose_bounds = {k: [10 * v[0], 10 * v[1]] for k, v in GATES["bounds"].items()}
    loose = build_problem(_spec(bounds=loose_bounds), compiled=False, cache=False).solve()
    assert loose.success, loose.return_status
    assert loose.final_time_s <= tight.final_time_s * (1 + REL)


# ---- wandering ----------------------------------------------------------------------------------
def _watch(T_max=10.0, **kw):
    return Watch(lambda x: x[0], T_max, np.zeros(1), np.zeros(1), **kw)


def test_watch_lets_a_converging_solve_run():
    w = _watch()
    for k in range(500):
        assert w(k, np.array([5.0]), np.array([10.0 * 0.97**k])) is None


def test_watch_stops_a_time_stuck_at_its_bound_while_infeasible():
    w = _watch(grace=30, stuck=60)
    reasons = [w(k, np.array([10.0]), np.array([3.0])) for k in range(200)]
    first = next(k for k, r in enumerate(reasons) if r)
    assert first == 59 and "bound" in reasons[first] and "\n" not in reasons[first]
    # at the bound but feasible (a flight that needs all the time it may take) is not wandering
    w = _watch()
    assert all(w(k, np.array([10.0]), np.array([1e-6])) is None for k in range(200))


def test_watch_stops_an_infeasibility_that_stays_far_above_its_best():
    w = _watch(grace=30, stuck=60)
    inf = [1.0] * 10 + [50.0] * 200
    reasons = [w(k, np.array([1.0]), np.array([v])) for k, v in enumerate(inf)]
    first = next(k for k, r in enumerate(reasons) if r)
    assert first == 10 + 59 and "infeasibility" in reasons[first]


def test_a_wandering_solve_stops_early_with_a_one_line_reason_and_falls_back(monkeypatch):
    """A watch that calls every iteration wandering (as one would after 60): the first solve stops
    at once, says why in one line, and the continuation from N/4 takes over and solves."""
    import quadopt.ocp.wandering as wandering
    monkeypatch.setattr(wandering, "GRACE", 0)
    monkeypatch.setattr(wandering, "STUCK_ITERATIONS", 1)
    monkeypatch.setattr(wandering, "FEASIBLE", -1.0)  # everything counts as infeasible
    monkeypatch.setattr(wandering, "BOUND_SHARE", 0.0)  # and at the bound
    prob = build_problem(_spec(), compiled=False, cache=False)
    lines = []
    sol = solve_flight(prob, reallocate=0, watch=True, report=lambda s: lines.append(s.line()))
    first = sol.stages[1]
    assert first["status"] == WANDERING_STATUS and first["iterations"] <= 2
    assert "wandering" in first["note"] and "\n" not in first["note"]
    assert [s["name"] for s in sol.stages[2:]] == ["continuation"]  # stopped as well: no solve left
