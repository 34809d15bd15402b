"""Waypoint flights: point-mass analytic optimum, the pass check, and full-model waypoint solves
checked on the re-simulated path (quadopt.ocp.pointmass, quadopt.ocp.waypoints, quadopt.ocp.acceptance)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from four_gates import FOUR_GATES
from quadopt.errors import ProblemError
from quadopt.ocp.pointmass import allocate_nodes, bang_bang_time, solve_point_mass
from quadopt.vehicle import load_vehicle
from quadopt.ocp.spec import load_problem, parse_problem
from quadopt.ocp.acceptance import check_passes
from quadopt.ocp.constraints import PASS_MARGIN_M, waypoint_arrays
from quadopt.ocp.solve import build_problem
from quadopt.ocp.waypoints import max_thrust_acceleration

G = load_vehicle("fpv250").gravity_m_s2  # m/s^2, from the vehicle file


# ---- point mass -----------------------------------------------------------------------------------
def test_point_mass_rest_to_rest_without_gravity_is_bang_bang():
    """|a| <= 5 m/s^2, 10 m rest to rest: T* = 2 sqrt(D / a); the switch is mid-flight, so an even
    grid represents the optimum exactly."""
    r = solve_point_mass([0, 0, 0], [[6.0, 8.0, 0.0]], [0.0], 5.0, gravity=[0, 0, 0],
                         end_velocity=[0, 0, 0], N=40)
    assert r.success
    assert r.total_time == pytest.approx(bang_bang_time(10.0, 5.0, 5.0), rel=1e-6)
    assert r.total_time == pytest.approx(2 * np.sqrt(10.0 / 5.0), rel=1e-6)
    # bang-bang: the thrust saturates everywhere
    np.testing.assert_allclose(np.linalg.norm(r.f, axis=1), 5.0, rtol=1e-5)


def test_point_mass_vertical_climb_matches_analytic_time():
    """Climb 10 m under gravity with |f| <= a_max: up at a_max - g, braking at a_max + g (thrust
    pointing down is allowed for a point mass). Within 0.5 % at N = 100 (the switch falls between
    nodes)."""
    a = 27.7
    r = solve_point_mass([0, 0, 0], [[0, 0, -10.0]], [0.0], a, gravity=[0, 0, G], end_velocity=[0, 0, 0], N=100)
    T = bang_bang_time(10.0, a - G, a + G)
    assert r.success
    assert T <= r.total_time <= 1.005 * T


def test_point_mass_tolerance_makes_it_faster_and_passes_within_it():
    W = np.array([[5.0, 0, 0], [5.0, 5.0, -2.0], [0.0, 5.0, 0.0]])
    exact = solve_point_mass([0, 0, 0], W, [0.0] * 3, 20.0, gravity=[0, 0, G], N=90)
    loose = solve_point_mass([0, 0, 0], W, [0.5] * 3, 20.0, gravity=[0, 0, G], N=90)
    assert exact.success and loose.success
    assert loose.total_time < exact.total_time
    d = np.linalg.norm(loose.p[loose.pass_nodes] - W, axis=1)
    assert np.all(d <= 0.5 + 1e-6)
    np.testing.assert_allclose(exact.p[exact.pass_nodes], W, atol=1e-7)


def test_allocate_nodes():
    n = allocate_nodes([1.0, 3.0, 0.0, 6.0], 50, 2)
    assert n.sum() == 50 and n.min() >= 2
    assert n[2] == 2 and n[3] > n[1] > n[0]
    with pytest.raises(ValueError):
        allocate_nodes([1, 1, 1], 5, 2)


# ---- the pass check -------------------------------------------------------------------------------
def test_check_passes_between_samples_and_order():
    t = np.array([0.0, 1.0, 2.0])
    P = np.array([[-1.0, 0.2, 0.0], [1.0, 0.2, 0.0], [1.0, 5.0, 0.0]])
    W = np.array([[0.0, 0.0, 0.0], [1.0, 4.0, 0.0]])
    r = check_passes(t, P, W, np.array([0.3, 0.3]))
    # both samples of the first leg are 1 m away, the chord passes at 0.2 m: it is a pass
    assert r[0]["passed"] and r[0]["closest_m"] == pytest.approx(0.2)
    assert r[0]["time_s"] == pytest.approx(0.5)
    assert r[1]["passed"]
    # tighter than the closest approach: missed
    assert not check_passes(t, P, W, np.array([0.19, 0.3]))[0]["passed"]
    # the same waypoints in the reverse order are not passed in order
    r = check_passes(t, P, W[::-1], np.array([0.3, 0.3]))
    assert r[0]["passed"] and not r[1]["passed"]


def test_waypoint_section_errors_name_file_and_key():
    for bad, key in (([{"position_m": [1, 2]}], "waypoints[0].position_m"),
                     ([{"position_m": [1, 2, 3], "tol": 0.1}], "waypoints[0].tol"),
                     ([{"position_m": [1, 2, 3], "tolerance_m": 0.0}], "waypoints[0].tolerance_m"),
                     ({"position_m": [1, 2, 3]}, "waypoints")):
        with pytest.raises(ProblemError, match=re.escape(f"p.toml: key '{key}'")):
            parse_problem({**SHORT, "waypoints": bad}, "p.toml")
    # a tolerance inside the re-simulation margin cannot be met honestly
    tight = parse_problem({**SHORT, "waypoints": [{"position_m": [1, 2, -3], "tolerance_m": PASS_MARGIN_M}]}, "p.toml")
    with pytest.raises(ProblemError, match=r"p\.toml: key 'waypoints\.tolerance_m': expected > "):
        build_problem(tight, compiled=False)


# ---- full model -----------------------------------------------------------------------------------
# the shared four-gate flight, as a version-1 file (the `model` key) on a 60-interval grid
SHORT = {**{k: v for k, v in FOUR_GATES.items() if k != "attitude"}, "schema_version": 1, "model": "quaternion",
         "grid": {**FOUR_GATES["grid"], "intervals": 60}}


@pytest.fixture(scope="module")
def short_solution():
    spec = parse_problem(SHORT, "<test gates>")
    # in the VM: no compile in the default test run
    return spec, build_problem(spec, compiled=False).solve()


def test_short_problem_passes_every_waypoint_on_the_resimulated_path(short_solution):
    spec, sol = short_solution
    assert sol.success, sol.return_status
    assert sol.max_resimulation_error_m < 0.01
    W, tol = waypoint_arrays(spec)
    passes = check_passes(sol.resim_t, sol.resim_X[:, 0:3], W, tol)
    assert all(p["passed"] for p in passes), passes
    times = [p["time_s"] for p in passes]
    assert np.all(np.diff(times) > 0)
    # the nodes assigned to the waypoints are inside the (margin-reduced) tolerance, and the passes
    # happen close to those node times
    node_d = np.linalg.norm(sol.X[np.cumsum(sol.segment_nodes), 0:3] - W, axis=1)
    assert np.all(node_d <= tol - PASS_MARGIN_M + 1e-6)
    assert np.all(np.abs(np.array(times) - sol.pass_times_s) < 0.1)


def test_short_problem_miss_is_detected(short_solution):
    """The check can fail: move one waypoint 0.5 m off the flown path and it is reported missed."""
    spec, sol = short_solution
    W, tol = waypoint_arrays(spec)
    k = np.cumsum(sol.segment_nodes)[1]
    v = sol.X[k, 0:3] - sol.X[k - 1, 0:3]
    off = np.cross(v, [0, 0, 1.0])
    W2 = W.copy()
    W2[1] = W[1] + 0.5 * off / np.linalg.norm(off)
    passes = check_passes(sol.resim_t, sol.resim_X[:, 0:3], W2, tol)
    assert passes[0]["passed"] and not passes[1]["passed"]


def test_short_problem_quaternion_norm_and_point_mass_bound(short_solution):
    spec, sol = short_solution
    q = sol.X[:, 6:10]
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0)) < 1e-6
    # a point mass with the same maximum acceleration and the full tolerance, on a fine grid, is a
    # lower bound on the quadrotor's time
    W, tol = waypoint_arrays(spec)
    from quadopt.dynamics import build_model
    from quadopt.vehicle import load_vehicle
    a_max = max_thrust_acceleration(build_model(load_vehicle("fpv250"), "quaternion", "thrust"))
    pm = solve_point_mass(np.array(spec.initial.position_m), W, tol, a_max, gravity=[0, 0, G], N=8 * spec.intervals)
    assert pm.success
    assert sol.final_time_s >= pm.total_time
    # and not absurdly far above it (a poor local optimum would be)
    assert sol.final_time_s <= 1.3 * pm.total_time


def test_build_problem_dispatches_waypoints_and_the_solution_reports_passes():
    """`build_problem` (what `quadopt solve` calls) gives the waypoint solver for a spec with
    waypoints; its Solution has the usual summary keys, and summary.json the passes."""
    import json
    spec = parse_problem({**SHORT, "grid": {**SHORT["grid"], "intervals": 40}}, "<test gates>")
    prob = build_problem(spec, compiled=False)
    assert prob.plan is not None and prob.tr.grid.segmented and prob.tr.layout.time.size == len(spec.waypoints)
    sol = prob.solve()
    assert sol.success and sol.status == "solved", sol.return_status
    assert sol.all_passed and [p["index"] for p in sol.passes] == list(range(len(spec.waypoints)))
    assert set(sol.summary()) == {"problem", "model", "status", "objective", "final_time_s", "energy_J",
                                  "iterations", "solve_time_s", "max_resimulation_error_m", "open_loop_drift_m",
                                  "output_dir"}
    assert np.isfinite(sol.energy_J) and sol.energy_J > 0
    assert np.max(np.abs(np.linalg.norm(sol.X[:, 6:10], axis=1) - 1.0)) < 1e-6


def test_waypoint_builder_refuses_a_uniform_grid():
    """The registered builder puts waypoint j at the end of grid segment j: a uniform grid has none."""
    from quadopt.ocp import constraints
    from quadopt.ocp.grid import UniformGrid
    from quadopt.ocp.solve import transcribe
    spec = parse_problem(SHORT, "<test gates>")
    with pytest.raises(ProblemError, match="segmented time grid"):
        transcribe(spec, compiled=False, grid=UniformGrid(spec.intervals, None, 0.2, 30.0, 3.0))
    assert constraints.waypoints in constraints.BUILDERS


def test_guess_starts_from_the_initial_quaternion_at_yaw_180():
    """Regression: at yaw 180 deg (q0 = (0, 0, 0, 1)) the guess used to start on the far hemisphere,
    and the solver flew a 290-degree rotation the long way (circuit: 2.4 % slower)."""
    from quadopt.dynamics import build_model
    from quadopt.ocp.waypoints import _initial_attitude, guess_from_point_mass, point_mass_for
    from quadopt.vehicle import load_vehicle
    spec = load_problem("circuit").with_changes(intervals=100)  # starts at yaw 180 deg
    model = build_model(load_vehicle("fpv250"), "quaternion", "thrust")
    pm = point_mass_for(spec, model, spec.intervals)
    q0 = _initial_attitude(spec, model)
    np.testing.assert_allclose(np.abs(q0), [0, 0, 0, 1], atol=1e-12)
    X, _, _ = guess_from_point_mass(model, pm, pm.segment_nodes, np.pi, q0)
    Q = X[:, 6:10]
    np.testing.assert_allclose(Q[0], q0)
    assert np.all(np.einsum("ij,ij->i", Q[:-1], Q[1:]) > 0.5)  # no jump between neighbours
    # the tilt at the first interval is the physical one (< 90 deg), reached the short way
    assert np.dot(q0, Q[1]) > np.cos(np.radians(90) / 2)
    # without the start attitude the sequence is on the far side of the fixed q0 (the old bug)
    X_old, _, _ = guess_from_point_mass(model, pm, pm.segment_nodes, np.pi)
    assert np.dot(q0, X_old[1, 6:10]) < 0


# ---- the shipped circuit (slow: on a cold cache ~40 s compiling the step Functions; N and 4N) -----
@pytest.fixture(scope="module")
def circuit():
    spec = load_problem("circuit")
    return spec, build_problem(spec).solve()


@pytest.mark.slow
def test_circuit_passes_every_waypoint_in_order(circuit):
    spec, r = circuit
    assert len(spec.waypoints) >= 15
    assert len(r.lap_times_s) >= len(spec.waypoints) // 2  # at least two laps of repeated gates
    assert r.success
    assert r.max_resimulation_error_m < 0.01
    assert r.all_passed, r.passes
    assert np.max(np.abs(np.linalg.norm(r.X[:, 6:10], axis=1) - 1.0)) < 1e-6


@pytest.mark.slow
def test_circuit_no_faster_than_point_mass_bound(circuit):
    from quadopt.dynamics import build_model
    from quadopt.vehicle import load_vehicle
    spec, r = circuit
    W, tol = waypoint_arrays(spec)
    a_max = max_thrust_acceleration(build_model(load_vehicle(spec.vehicle), spec.model, spec.inputs))
    pm = solve_point_mass(np.array(spec.initial.position_m), W, tol, a_max, gravity=[0, 0, G], N=8 * spec.intervals)
    assert pm.success and r.final_time_s >= pm.total_time


@pytest.mark.slow
def test_quadopt_solve_circuit_cli(tmp_path, capsys):
    """`quadopt solve circuit --json --plot`: exit 0, the summary keys, the 3D path plot, and the
    passes in summary.json."""
    import json
    from quadopt.cli import main
    assert main(["solve", "circuit", "--json", "--plot", "--out", str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "solved" and summary["problem"] == "circuit"
    assert summary["max_resimulation_error_m"] < 0.01
    assert (tmp_path / "path.png").stat().st_size > 0
    details = json.loads((tmp_path / "summary.json").read_text())
    assert details["waypoints_passed"] == details["waypoints_total"] == 20


@pytest.mark.slow
def test_circuit_finer_grid_is_within_one_percent(circuit):
    spec, r = circuit
    fine = build_problem(spec, intervals=4 * spec.intervals).solve()
    assert fine.success and fine.all_passed
    assert r.final_time_s <= 1.01 * fine.final_time_s
    assert r.lap_times_s[-1] <= 1.01 * fine.lap_times_s[-1]


# ---- waypoints with a fixed final position (an extra last segment) ------------------------------
def _hop_via(waypoint, tol, final=None):
    hop = load_problem("hop")
    raw = {"schema_version": 1, "name": "hop-via", "description": "the hop through a waypoint",
           "vehicle": "fpv250", "model": "euler123", "inputs": "thrust",
           "grid": {"intervals": 100, "integrator": "rk4", "substeps": 1},
           "time": {"free": True, "guess_s": 2.0, "min_s": 0.1, "max_s": 20.0}, "objective": {"time": 1.0},
           "initial": {"hover": True, "position_m": list(hop.initial.position_m), "yaw_deg": 0.0},
           "final": {"hover": True, "position_m": final or list(hop.final.position_m)},
           "bounds": {"phi": [-1.3, 1.3], "theta": [-1.3, 1.3]},
           "waypoints": [{"position_m": waypoint, "tolerance_m": tol}]}
    return parse_problem(raw, "<hop via>")


def test_waypoints_with_a_final_position_end_there_and_cost_a_detour():
    """The last waypoint's node used to be the final node too: the two conditions contradicted
    each other and every such problem was infeasible."""
    from quadopt.ocp import solve
    T_hop = solve("hop").final_time_s
    on_path = build_problem(_hop_via([5.0, 0.0, 0.0], 1.0), compiled=False).solve()
    detour = build_problem(_hop_via([5.0, 3.0, 0.0], 0.3), compiled=False).solve()
    for sol in (on_path, detour):
        assert sol.success, sol.return_status
        assert list(sol.segment_nodes) and len(sol.segment_nodes) == 2  # to the waypoint, then to [final]
        np.testing.assert_allclose(sol.X[-1, :3], [10.0, 0.0, 0.0], atol=1e-6)
        assert all(p["passed"] for p in sol.passes)
    # a 1 m ball around a point the hop flies through anyway: the same flight, up to the grid
    assert abs(on_path.final_time_s - T_hop) < 5e-3 * T_hop
    # 3 m off the straight line: any such flight is also a hop, so it cannot be faster
    assert detour.final_time_s > T_hop * 1.01


def test_a_partial_final_position_with_waypoints_is_refused():
    spec = _hop_via([5.0, 0.0, 0.0], 0.5, final=[10.0, "free", 0.0])
    with pytest.raises(ProblemError, match=re.escape("<hop via>: key 'final.position_m'")):
        build_problem(spec, compiled=False)
