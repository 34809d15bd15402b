"""quadopt.lqr.tracking's figures on flights whose answers are geometry: the distance from a point to a
polyline, which visit of a gate is judged, and the open-loop fall of a heavier vehicle on the hover
thrust (z = a t^2 / 2). Cheap: synthetic trajectories and a short hover flown on the casadi VM."""

import math

import numpy as np
import pytest

from quadopt import build_model, load_vehicle
from quadopt.lqr import Mismatch
from quadopt.lqr.tracking import (OPEN_LOOP_SUBSTEPS, TrackResult, _passes, _plan_pass_times, _polyline_distance,
                                  deviation_and_passes, open_loop, track)
from quadopt.lqr.tvlqr import Plan, Schedule
from quadopt.simulation import Trajectory

V = load_vehicle("fpv250")
M = build_model(V, "euler123", "thrust")


def _traj(t, P):
    t = np.asarray(t, float)
    x = np.zeros((len(t), 12))
    x[:, :3] = P
    return Trajectory(t, x, np.zeros((len(t) - 1, 4)), M.state_names, M.input_names)


def _plan(t, P, waypoints=(), pass_times=None):
    x = np.zeros((len(t), 12))
    x[:, :3] = P
    return Plan(np.asarray(t, float), x, np.zeros((len(t) - 1, 4)), M, tuple(waypoints), "p", pass_times)


def test_distance_to_a_polyline_is_to_its_nearest_segment_not_its_nearest_sample():
    P = np.array([[0.0, 0, 0], [2.0, 0, 0], [2.0, 2.0, 0]])
    assert _polyline_distance(P, np.array([1.0, 0.5, 0])) == pytest.approx(0.5)  # inside the first segment
    assert _polyline_distance(P, np.array([-3.0, 4.0, 0])) == pytest.approx(5.0)  # beyond its start: the end point
    assert _polyline_distance(P, np.array([3.0, 1.0, 0])) == pytest.approx(1.0)  # beside the second segment
    assert _polyline_distance(P, np.array([2.0, 5.0, 0])) == pytest.approx(3.0)  # beyond its end
    assert _polyline_distance(P[:1], np.array([3.0, 4.0, 0])) == pytest.approx(5.0)  # one sample
    assert _polyline_distance(np.array([[1.0, 1, 1], [1.0, 1, 1]]), np.array([1.0, 1, 3])) == pytest.approx(2.0)


def test_the_distance_to_a_single_sample_is_the_distance_between_the_points():
    assert _polyline_distance(np.array([[1.0, 2.0, 3.0]]), np.array([1.0, 2.0, 5.0])) == pytest.approx(2.0)


def test_a_gate_window_reaches_one_sample_beyond_each_edge_and_an_empty_one_takes_the_nearest_sample():
    """Flown path (0,0,0) -> (1,0,0) -> (1,1,0) at t = 0, 1, 2. Each gate is judged on the samples
    between the midpoints of the neighbouring pass times, plus one sample either side (the segments
    reaching into its part of the flight); a part that holds no sample: the sample nearest the pass
    and its neighbours."""
    t = np.array([0.0, 1.0, 2.0])
    P = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    gates = [((0.0, 0.5, 0.0), 0.1), ((0.5, -0.25, 0.0), 0.1), ((2.0, 1.0, 0.0), 0.1), ((1.0, 1.5, 0.0), 0.1)]
    # windows [-inf, 0.8], [0.8, 1.6], [1.6, 1.8] (no sample: t = 2 is nearest 1.7), [1.8, inf]
    d = _passes(_traj(t, P), _plan(t, P, gates, (0.1, 1.5, 1.7, 1.9)))
    assert d == pytest.approx([0.5, 0.25, 1.0, 0.5], abs=1e-12)
    # a window edge on a sample (the midpoint of 0.5 and 1.5 is t = 1): the sample belongs to both
    # windows, so each reaches one segment beyond it
    gates = [((1.3, 0.5, 0.0), 0.1), ((0.5, 0.3, 0.0), 0.1)]
    d = _passes(_traj(t, P), _plan(t, P, gates, (0.5, 1.5)))
    assert d == pytest.approx([0.3, 0.3], abs=1e-12)


def test_pass_times_are_the_closest_node_of_the_first_visit_after_the_previous_pass():
    # a path out along x and back: the gate at x = 1 is met on the way out and the way back
    xs = np.array([0.0, 0.5, 0.9, 1.0, 1.2, 2.0, 1.1, 1.0, 0.4, 0.0])
    t = np.arange(len(xs)) * 0.1
    P = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    gates = [((1.0, 0.0, 0.0), 0.15), ((2.0, 0.0, 0.0), 0.05), ((1.0, 0.0, 0.0), 0.15), ((0.0, 3.0, 0.0), 0.1)]
    times = _plan_pass_times(_plan(t, P, gates))
    # out: nodes 2-4 within 0.15 of x = 1 (0.9, 1.0, 1.2 is not: 0.2), closest node 3; then node 5; then
    # back: nodes 6, 7 (1.1, 1.0), closest 7; the last gate is never within 0.1: the nearest node after node 7
    assert times == pytest.approx([0.3, 0.5, 0.7, 0.9])
    # the plan's own pass times win when there is one per waypoint
    assert _plan_pass_times(_plan(t, P, gates, (0.1, 0.2, 0.3, 0.4))) == pytest.approx([0.1, 0.2, 0.3, 0.4])
    assert _plan_pass_times(_plan(t, P, gates, (0.1, 0.2))) == pytest.approx([0.3, 0.5, 0.7, 0.9])


def test_each_gate_is_judged_on_its_own_part_of_the_flight():
    """Two passes of the same gate: the first flown 0.3 m off, the second on it; each keeps its own
    distance, because each is judged between the midpoints to the neighbouring planned passes (and
    the segments reaching into that part)."""
    t = np.arange(7.0)
    planned = np.column_stack([[0.0, 1, 2, 3, 2, 1, 0], np.zeros(7), np.zeros(7)])
    gates = [((1.0, 0.0, 0.0), 0.2), ((1.0, 0.0, 0.0), 0.2)]
    plan = _plan(t, planned, gates, (1.0, 5.0))
    flown = planned + np.outer([1, 1, 1, 1, 1, 0, 0], [0, 0.3, 0])
    assert _passes(_traj(t, flown), plan) == pytest.approx([0.3, 0.0], abs=1e-12)
    # a part of the flight that holds no sample: the sample nearest the planned pass and its neighbour
    coarse = _traj([0.0, 6.0], flown[[0, 6]])  # from (0, 0.3, 0) to (0, 0, 0): 1 m from each gate
    three = _plan(t, planned, gates + [((1.0, 0.0, 0.0), 0.2)], (1.0, 1.1, 1.2))
    assert _passes(coarse, three) == pytest.approx([1.0, 1.0, 1.0], abs=1e-12)
    assert _passes(_traj(t, flown), _plan(t, planned)).shape == (0,)


def test_a_heavier_vehicle_on_the_planned_hover_thrust_falls_as_a_t2_over_2_open_loop():
    m = build_model(V, "euler123", "thrust")
    n, dt = 5, 0.02
    t = np.arange(n + 1) * dt
    plan = Plan(t, np.tile(m.x_hover(), (n + 1, 1)), np.tile(m.u_hover, (n, 1)), m,
                (((0.0, 0.0, 0.02), 0.01),), "hover")  # a gate 2 cm below, 1 cm wide
    s = 1.25
    a = V.gravity_m_s2 * (1 - 1 / s)  # down: the hover thrust holds 1 / s of the weight
    ol = open_loop(plan, Mismatch(mass_scale=s), compiled=False)
    assert np.allclose(ol.t[::OPEN_LOOP_SUBSTEPS], t, rtol=0, atol=1e-15) and len(ol.t) == n * OPEN_LOOP_SUBSTEPS + 1
    assert ol.x[::OPEN_LOOP_SUBSTEPS, 2] == pytest.approx(0.5 * a * t**2, rel=1e-9, abs=1e-15)
    res = track(plan, 250.0, Mismatch(mass_scale=s), compiled=False)
    assert res.open_deviation_m == pytest.approx(0.5 * a * t**2, rel=1e-9, abs=1e-15)
    # closed loop: less than open loop at the end, and the deviation is measured at every control instant
    assert len(res.closed_deviation_m) == len(res.schedule.t) + 1 == 26
    assert res.closed_deviation_m[-1] < res.open_deviation_m[-1]
    dev, passes = deviation_and_passes(res.closed, res.schedule, plan)
    assert np.array_equal(dev, res.closed_deviation_m) and np.array_equal(passes, res.closed_passes_m)
    assert res.open_passes_m[0] == pytest.approx(0.02 - 0.5 * a * t[-1] ** 2, rel=1e-6)  # nearest at the end
    out = res.summary()
    assert out["plan"] == "hover" and out["rate_hz"] == 250.0 and out["duration_s"] == pytest.approx(0.1)
    assert (out["mass_scale"], out["inertia_scale"], out["wind_N"], out["motor_tau_s"]) == (1.25, 1.0, [0.0, 0.0, 0.0], 0.0)
    ol_out = out["open_loop"]
    assert ol_out["max_deviation_m"] == pytest.approx(0.5 * a * t[-1] ** 2, rel=1e-9)
    assert ol_out["final_deviation_m"] == ol_out["max_deviation_m"]
    assert (ol_out["waypoints"], ol_out["waypoints_passed"]) == (1, 0)  # fell 0.98 cm, 1.02 cm short of it
    assert out["closed_loop"]["max_deviation_m"] == pytest.approx(res.closed_deviation_m.max())
    assert out["closed_loop"]["waypoint_passes_m"] == res.closed_passes_m.tolist()


def test_summary_counts_the_passes_within_each_tolerance():
    plan = _plan([0.0, 1.0], np.zeros((2, 3)), [((0, 0, 0), 0.1), ((1, 0, 0), 0.2), ((2, 0, 0), 0.3)])
    sched = Schedule(np.array([0.0, 0.5]), np.zeros((2, 12)), np.zeros((2, 4)), np.zeros((2, 4, 12)), 2.0)
    r = TrackResult(plan, sched, Mismatch(wind_N=(1.0, 2.0, 3.0)), None, None, np.array([0.1, 0.3, 0.2]),
                    np.array([0.5, 0.4]), np.array([0.1, 0.25, 0.0]), np.array([0.2, 0.1, 0.4]))
    assert np.array_equal(r.tolerances_m, [0.1, 0.2, 0.3])
    out = r.summary()
    assert out["duration_s"] == 1.0 and out["wind_N"] == [1.0, 2.0, 3.0]
    assert out["closed_loop"] == {"max_deviation_m": 0.3, "final_deviation_m": 0.2, "waypoint_passes_m": [0.1, 0.25, 0.0],
                                  "waypoints_passed": 2, "waypoints": 3}  # 0.1 <= 0.1 counts as passed
    assert out["open_loop"]["waypoints_passed"] == 1 and out["open_loop"]["max_deviation_m"] == 0.5


def _line(n=5, dt=0.02):
    """Level flight north at 2 m/s from (1, -2, -3) on the hover thrust: x(t) = x0 + v t exactly."""
    m = build_model(V, "euler123", "thrust")
    t = np.arange(n + 1) * dt
    x = np.tile(m.x_hover((1.0, -2.0, -3.0)), (n + 1, 1))
    x[:, 3] = 2.0
    x[:, 0] += 2.0 * t
    return Plan(t, x, np.tile(m.u_hover, (n, 1)), m, (), "line")


def test_deviation_is_measured_against_the_plan_at_each_control_instant_and_one_period_after():
    from quadopt.lqr.tvlqr import gain_schedule, plan_states
    plan = _line()
    s = gain_schedule(plan, 100.0)
    t = np.append(s.t, s.t[-1] + 0.01)  # the flight's samples: each control instant and the end
    on_plan = Trajectory(t, plan_states(plan, t), np.zeros((len(s.t), 4)), M.state_names, M.input_names)
    dev, passes = deviation_and_passes(on_plan, s, plan)
    assert np.abs(dev).max() < 1e-12 and passes.shape == (0,)
    shifted = Trajectory(t, plan_states(plan, t) + np.array([0.0, 0.3, 0.4] + [0.0] * 9), on_plan.u, M.state_names, M.input_names)
    assert deviation_and_passes(shifted, s, plan)[0] == pytest.approx(np.full(len(t), 0.5), abs=1e-12)


def test_a_heavier_vehicle_flying_a_straight_line_falls_below_it_open_loop():
    """On the line flight the plan's hover thrust holds 1 / s of the heavier weight: open loop the
    vehicle falls a t^2 / 2 below the line, from the plan's first node; the tracker gets the Q, R given."""
    from quadopt.lqr.tvlqr import gain_schedule
    plan = _line()
    s = 1.25
    a = V.gravity_m_s2 * (1 - 1 / s)
    Q, R = 2.0 * np.eye(12), 3.0 * np.eye(4)
    res = track(plan, 250.0, Mismatch(mass_scale=s), Q=Q, R=R, compiled=False)
    assert res.open_deviation_m == pytest.approx(0.5 * a * plan.t**2, rel=1e-9, abs=1e-15)
    assert res.open.x[0] == pytest.approx(plan.x[0], abs=0) and res.closed.x[0] == pytest.approx(plan.x[0], abs=0)
    assert len(res.open.t) == 5 * OPEN_LOOP_SUBSTEPS + 1
    assert np.allclose(res.schedule.K, gain_schedule(plan, 250.0, Q, R).K, rtol=1e-12, atol=0)


def test_the_open_loop_replays_an_euler_plan_in_its_own_angles():
    """No 123 <-> 121 switching: a plan starting within 1 deg of theta = 90 deg is refused (it would be NaN)."""
    from quadopt.errors import QuadoptError
    plan = _line()
    x = plan.x.copy()
    x[:, 7] = math.radians(89.5)
    with pytest.raises(QuadoptError, match="within 1 deg of the euler123 singularity"):
        open_loop(Plan(plan.t, x, plan.u, plan.model), compiled=False)


def _on_x(xs, dt=0.1):
    t = np.arange(len(xs)) * dt
    return t, np.column_stack([xs, np.zeros(len(xs)), np.zeros(len(xs))])


def test_a_visit_starts_at_the_tolerance_and_ends_where_the_plan_leaves_it():
    gate = [((1.0, 0.0, 0.0), 0.5)]
    # a node exactly 0.5 m away is inside: the visit is node 1 (the plan then leaves it)
    assert _plan_pass_times(_plan(*_on_x([0.0, 0.5, 0.0, 1.0]), gate)) == pytest.approx([0.1])
    # a node exactly 0.5 m away does not end the visit: its closest node is node 3
    assert _plan_pass_times(_plan(*_on_x([0.0, 0.9, 0.5, 1.0]), gate)) == pytest.approx([0.3])
    # the first visit (nodes 0, 1) is judged, not the closer second one (node 3)
    assert _plan_pass_times(_plan(*_on_x([0.9, 1.05, 1.3, 1.0]), [((1.0, 0.0, 0.0), 0.15)])) == pytest.approx([0.1])
    # a gate at the start is passed at t = 0
    assert _plan_pass_times(_plan(*_on_x([0.0, 1.0, 2.0]), [((0.0, 0.0, 0.0), 0.1)])) == pytest.approx([0.0])


def test_three_passes_of_one_gate_each_judged_between_the_midpoints():
    """Planned passes at 2, 5 and 8 s: the parts of the flight are t <= 3.5, 3.5..6.5 and >= 6.5 s
    (and the segments reaching into them); the flight's distance to the gate at each sample is y."""
    t = np.arange(11.0)
    y = np.array([1, 1, 1, 0.6, 1, 0.4, 1, 1, 0.5, 1, 1])
    flown = np.column_stack([np.zeros(11), y, np.zeros(11)])
    gate = ((0.0, 0.0, 0.0), 0.1)
    plan = _plan(t, np.zeros((11, 3)), [gate] * 3, (2.0, 5.0, 8.0))
    assert _passes(_traj(t, flown), plan) == pytest.approx([0.6, 0.4, 0.5], abs=1e-12)
