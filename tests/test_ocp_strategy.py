"""The staged waypoint solve (quadopt.ocp.strategy), the warm start onto another grid
(quadopt.ocp.warmstart) and the wandering watch (quadopt.ocp.wandering).

The cheap tests use a 4-gate flight in the casadi VM (no compile); the slow ones the shipped
`circuit` and `race` (issue 14: convergence in N, looser bounds never slower, free start yaw)."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from four_gates import FOUR_GATES
from quadopt.ocp.acceptance import RESIM_FAILED_STATUS
from quadopt.ocp.grid import SegmentedGrid
from quadopt.ocp.solve import build_problem, problem_on_grid
from quadopt.ocp.spec import load_problem, parse_problem
from quadopt.ocp.strategy import solve_flight
from quadopt.ocp.wandering import WANDERING_STATUS, Watch
from quadopt.ocp.warmstart import node_times, onto_grid, segment_durations

GATES = FOUR_GATES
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


def test_free_end_yaw_is_no_slower_than_a_fixed_one_and_ends_level():
    """Ending at rest: with yaw_free the end is level at any heading; fixed at 0 deg or at 90 deg
    (the last leg's rough heading) it can only be slower or as fast."""
    end = lambda **k: _spec(final={"hover": True, **k})
    fixed = [build_problem(end(yaw_deg=y), compiled=False, cache=False).solve() for y in (0.0, 90.0)]
    free = build_problem(end(yaw_free=True), compiled=False, cache=False).solve()
    assert free.success and all(f.success for f in fixed), [f.return_status for f in (free, *fixed)]
    assert free.final_time_s <= min(f.final_time_s for f in fixed) * (1 + REL)
    qN = free.X[-1, 6:10]
    assert np.linalg.norm(qN) == pytest.approx(1.0, abs=1e-8)
    np.testing.assert_allclose(qN[1:3], 0.0, atol=1e-6)


def test_a_rate_bound_loosened_tenfold_is_no_slower(gates):
    _, tight = gates
    loose_bounds = {k: [10 * v[0], 10 * v[1]] for k, v in GATES["bounds"].items()}
    loose = build_problem(_spec(bounds=loose_bounds), compiled=False, cache=False).solve()
    assert loose.success, loose.return_status
    assert loose.final_time_s <= tight.final_time_s * (1 + REL)


# ---- loosening a bound never slows the flight -----------------------------------------------------
# Every bound a waypoint problem offers (quadopt.ocp.spec): the rate boxes, the waypoint tolerance,
# the total-time bounds, and, added to the problem just tight enough to bind (from where its flight
# goes), a speed bound, a tracker's thrust reserve, a gate margin, attitude (qx, qy) boxes, an
# altitude box and a lower rotor thrust limit. (tighter, looser) differ in that one bound.
LOOSENABLE = ("rates", "tolerance", "time", "speed", "thrust_reserve", "gate_margin", "attitude", "altitude",
              "rotor_thrust")


def _tighter_and_looser(bound, spec, flight, folder):
    """(tighter spec, looser spec) differing in `bound` only; one of them is `spec`, whose solved
    `flight` shows where an added bound binds; `folder` takes a changed vehicle file."""
    speed = float(np.max(np.linalg.norm(flight.X[:, 3:6], axis=1)))  # |body velocity| (m/s)
    q = np.max(np.abs(flight.X[:, 7:9]), axis=0)  # largest |qx|, |qy|
    z = [w.position_m[2] for w in spec.waypoints]  # m, NED (down)
    if bound == "rates":
        return spec, spec.with_changes(bounds=tuple((n, 10 * lo, 10 * hi) for n, lo, hi in spec.bounds))
    if bound == "tolerance":
        wider = tuple(dataclasses.replace(w, tolerance_m=w.tolerance_m + 0.1) for w in spec.waypoints)
        return spec, spec.with_changes(waypoints=wider)
    if bound == "time":
        return spec, spec.with_changes(time_min_s=spec.time_min_s / 5, time_max_s=2 * spec.time_max_s)
    if bound == "speed":
        tight = spec.with_changes(speed_max_m_s=0.95 * speed)
    elif bound == "thrust_reserve":
        tight = spec.with_changes(thrust_reserve=spec.thrust_reserve + 0.1)
    elif bound == "gate_margin":
        tight = spec.with_changes(gate_margin_m=spec.gate_margin_m + 0.05)
    elif bound == "attitude":
        tight = spec.with_changes(bounds=spec.bounds + (("qx", -0.9 * q[0], 0.9 * q[0]), ("qy", -0.9 * q[1], 0.9 * q[1])))
    elif bound == "altitude":  # no higher than the highest gate, no lower than the lowest, 5 cm spare
        tight = spec.with_changes(bounds=spec.bounds + (("z", min(z) - 0.05, max(z) + 0.05),))
    elif bound == "rotor_thrust":  # the same vehicle with 10 % less thrust per rotor
        text = Path(spec.vehicle).read_text()
        key = re.compile(r"(thrust_max_N = \{ value = )([0-9.eE+-]+)")
        old = float(key.search(text).group(2))
        weaker = folder / "weaker.toml"
        weaker.write_text(key.sub(lambda m: m.group(1) + repr(0.9 * old), text, count=1))
        tight = spec.with_changes(vehicle=str(weaker))
    return tight, spec


def _check_looser_is_no_slower(bound, spec, flight, folder, solve, rel):
    tight, loose = _tighter_and_looser(bound, spec, flight, folder)
    sols = [flight if s is spec else solve(s) for s in (tight, loose)]
    assert all(s.success and s.all_passed for s in sols), [s.return_status for s in sols]
    assert sols[1].objective <= sols[0].objective * (1 + rel), (bound, [s.objective for s in sols])


# In the default run three of them (~3 s each); the rates are test_a_rate_bound_loosened_tenfold_is_no_slower's.
CHEAP = ("tolerance", "attitude", "rotor_thrust")


@pytest.mark.parametrize("bound", [b if b in CHEAP else pytest.param(b, marks=pytest.mark.slow)
                                   for b in LOOSENABLE[1:]])
def test_four_gates_with_a_bound_loosened_are_no_slower(bound, gates, tmp_path):
    _, flight = gates
    _check_looser_is_no_slower(bound, _spec(), flight, tmp_path,
                               lambda s: build_problem(s, compiled=False, cache=False).solve(), REL)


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


def test_the_continuation_goes_on_from_a_coarse_flight_that_failed_only_its_acceptance_check(monkeypatch):
    """The 4-gate flight with one RK4 step per interval: at N = 48 it passes the re-simulation
    check, at 24 it does not (RK4 too coarse). The first solve made to stop as wandering, the
    continuation still goes 24 -> 48, the coarse flight a warm start, and solves."""
    import quadopt.ocp.strategy as strategy
    real, calls = strategy.watch_for, []

    def first_stops(prob):
        calls.append(prob.tr.N)
        return (lambda i, x, g: "wandering: made to stop") if len(calls) == 1 else real(prob)

    monkeypatch.setattr(strategy, "watch_for", first_stops)
    prob = build_problem(_spec(grid={"intervals": 48, "integrator": "rk4", "substeps": 1}), compiled=False,
                         cache=False)
    sol = solve_flight(prob)
    st = sol.stages
    assert st[1]["status"] == WANDERING_STATUS and st[1]["note"] == "wandering: made to stop"
    assert [(s["name"], s["intervals"]) for s in st[2:]] == [("continuation", 24), ("continuation", 48)]
    assert st[2]["status"] == RESIM_FAILED_STATUS and "warm start only" in st[2]["note"], st
    assert sol.success and sol.all_passed and len(sol.U) == 48


def test_quadopt_solve_prints_the_stages_and_writes_them(tmp_path, capsys):
    """`quadopt solve FILE --reallocate 1` on a waypoint problem (the euler123 hop through a gate,
    compiled like the hop): a line per stage on stderr, the same stages in summary.json."""
    from quadopt.cli import main
    f = tmp_path / "hop-gate.toml"
    f.write_text("""schema_version = 2
name = "hop-gate"
description = "the hop through a gate"
vehicle = "fpv250"
attitude = "euler123"
[grid]
intervals = 60
[time]
free = true
guess_s = 2.0
min_s = 0.1
max_s = 20.0
[initial]
hover = true
position_m = [0.0, 0.0, 0.0]
yaw_deg = 0.0
[final]
hover = true
position_m = [10.0, 0.0, 0.0]
[bounds]
phi = [-1.3, 1.3]
theta = [-1.3, 1.3]
[[waypoints]]
position_m = [5.0, 2.0, -1.0]
tolerance_m = 0.3
""")
    out = tmp_path / "out"
    assert main(["solve", str(f), "--reallocate", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    stage_lines = [line for line in err.splitlines() if line.startswith("stage ")]
    stages = json.loads((out / "summary.json").read_text())["stages"]
    assert len(stage_lines) == len(stages) >= 2
    assert stage_lines[0].startswith("stage point mass") and stage_lines[1].startswith("stage first solve")
    assert main(["solve", str(f), "--starts", "0", "--out", str(out)]) == 2


# ---- the shipped long waypoint problems (slow: N up to 1200) -------------------------------------
HOLD = 1e-4  # "holds" as N grows: within 0.01 %, the spread of this problem's nearby local optima
TWICE = 1e-3  # issue 14: N against 2N within 0.1 % for N >= 400
LOOSER = 5e-4  # issue 14: loosening a bound never slows the flight by more than 0.05 %
PROBLEMS = Path(__file__).resolve().parent.parent / "problems"
WAYPOINT_PROBLEMS = sorted(p.stem for p in PROBLEMS.glob("*.toml") if load_problem(p).waypoints)


def test_the_shipped_waypoint_problems_are_found():
    assert {"circuit", "circuit-energy", "race"} <= set(WAYPOINT_PROBLEMS)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circuit", "race"])
def test_lap_converges_with_the_grid(name):
    """The lap at N = 300, 600, 1200 agrees within 0.2 % and decreases or holds as N grows."""
    laps, times = [], []
    for N in (300, 600, 1200):
        sol = solve_flight(build_problem(name, intervals=N, cache=False))
        assert sol.success and sol.all_passed, (N, sol.return_status)
        laps.append(sol.lap_times_s[-1])
        times.append(sol.final_time_s)
    assert max(laps) <= 1.002 * min(laps), laps
    for coarse, fine in zip(laps[:-1], laps[1:]):
        assert fine <= coarse * (1 + HOLD), laps


@pytest.mark.slow
@pytest.mark.parametrize("name", WAYPOINT_PROBLEMS)
def test_objective_and_lap_at_n_and_2n_agree_within_0_1_percent(name):
    """Every shipped waypoint problem at N = 400 and 800: the objective (the time, or the energy of
    circuit-energy, whose time is fixed at 1.15 x the circuit's optimum on the same grid) and the
    last lap agree within 0.1 %."""
    sols = [solve_flight(build_problem(name, intervals=N, cache=False)) for N in (400, 800)]
    assert all(s.success and s.all_passed for s in sols), [s.return_status for s in sols]
    objectives = [s.objective for s in sols]
    laps = [s.lap_times_s[-1] for s in sols]
    assert abs(objectives[1] - objectives[0]) <= TWICE * objectives[1], objectives
    assert abs(laps[1] - laps[0]) <= TWICE * laps[1], laps


_SHIPPED: dict = {}


def _shipped(name):
    """The shipped problem's flight at its own N (300), solved once per test session."""
    if name not in _SHIPPED:
        _SHIPPED[name] = solve_flight(build_problem(name, cache=False))
    return _SHIPPED[name]


@pytest.mark.slow
@pytest.mark.parametrize("bound", LOOSENABLE)
@pytest.mark.parametrize("name", ["circuit", "race"])
def test_a_shipped_flight_with_a_bound_loosened_is_no_slower(name, bound, tmp_path):
    """Measured (circuit, N = 300, load ~8): 8.7612 s shipped; looser rates 8.7441, tolerance 8.6043,
    time bounds 8.7612; tighter speed 8.7617, reserve 9.3173, margin 8.8392, attitude 8.7638,
    rotor thrust 9.3131, altitude 8.7582: the shipped flight is 0.034 % slower than this tighter one
    (another local optimum), inside the issue's 0.05 %. race: 12.1303 s shipped; looser 12.1184,
    11.8230, 12.1295; tighter 12.1292 (speed: 0.009 % faster than the shipped), 12.9022, 12.2779,
    12.1336, 12.1724, 12.8980."""
    _check_looser_is_no_slower(bound, load_problem(name), _shipped(name), tmp_path,
                               lambda s: solve_flight(build_problem(s, cache=False)), LOOSER)


@pytest.mark.slow
def test_circuit_with_a_free_start_yaw_is_no_slower_than_yaw_0():
    spec = load_problem("circuit")
    at = lambda **k: spec.with_changes(initial=dataclasses.replace(spec.initial, **k))
    yaw0 = solve_flight(build_problem(at(euler_rad=(0.0, 0.0, 0.0)), cache=False))
    free = solve_flight(build_problem(at(euler_rad=(0.0, 0.0, None), yaw_free=True), cache=False))
    assert yaw0.success and free.success, (yaw0.return_status, free.return_status)
    assert free.final_time_s <= yaw0.final_time_s * (1 + REL)


def _guess_in_time(prob, c):
    """Fly the point-mass guess in c x its time: lengths x c, velocities and rates / c."""
    X, U, h = prob.plan.guess
    X = X.copy()
    X[:, prob.model.layout.velocity] /= c
    X[:, prob.model.layout.rates] /= c
    prob.tr.w0 = prob.tr.pack(X, U, h * c)


@pytest.mark.slow
def test_circuit_from_a_far_too_short_time_guess_solves_or_stops_early():
    """The point-mass guess squeezed into 5 % of its time (0.43 s for a 8.8 s flight): without the
    watch IPOPT needed 580 iterations, wandering at infeasibility 3e2 after it had found the flight.
    Now: solved in a few hundred iterations in all, or failed with one-line reasons."""
    prob = build_problem("circuit", cache=False)
    _guess_in_time(prob, 0.05)
    sol = solve_flight(prob)
    assert all("\n" not in s["note"] for s in sol.stages)
    total = sum(s["iterations"] for s in sol.stages[1:])
    if sol.success:
        assert total <= 700 and sol.all_passed, sol.stages
    else:
        assert sol.stages[1]["status"] == WANDERING_STATUS and sol.stages[1]["iterations"] <= 400


@pytest.mark.slow
def test_race_on_a_finer_grid_from_a_far_too_long_time_guess_stops_early_and_falls_back():
    """Issue 14's recipe for wandering: a finer grid (N = 800, one RK4 step per interval) and the
    guess stretched to 10 x its time (120 s, the time bound). Measured (load 11): the first solve
    crept with the time at 89 s (the flight takes 12.1 s) and infeasibility 0.8-1.0 for 110
    iterations, then lost it (infeasibility 5e5 to 2e7); the watch stopped it after 172 iterations (844 s
    at that load) with one line. The continuation's N = 200 flight then converged (12.1460 s) but
    failed the re-simulation check (one RK4 step per interval), and the fallback gave up there; now
    a coarse flight is a warm start all the same (`strategy.WARM_START_ONLY`), and N = 400, 800 solve. Unwatched, it was still iterating after 10
    minutes (3 min CPU), when it was stopped. (The same recipe on the circuit, guesses in 0.05,
    0.3, 3 and 10 x the time, solved in 118-369 iterations without a stop.)"""
    prob = build_problem(load_problem("race").with_changes(intervals=800, substeps=1), cache=False)
    _guess_in_time(prob, 10.0)
    sol = solve_flight(prob)
    first = sol.stages[1]
    assert all("\n" not in s["note"] for s in sol.stages)
    assert sol.success and sol.all_passed, sol.stages
    if first["status"] == WANDERING_STATUS:
        assert first["iterations"] <= 300 and first["note"].startswith("wandering"), first
        assert [s["name"] for s in sol.stages[2:]] == ["continuation"] * 3
    else:
        assert first["iterations"] <= 400, first
