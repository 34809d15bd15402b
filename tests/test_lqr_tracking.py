"""TVLQR tracking of solved flights (quadopt.lqr.tvlqr, quadopt.lqr.tracking) and the thrust reserve."""

import json

import numpy as np
import pytest

from quadopt import build_model, load_vehicle
from quadopt.errors import QuadoptError
from quadopt.lqr import Mismatch, hover_lqr
from quadopt.lqr.tracking import track
from quadopt.lqr.tvlqr import Plan, gain_schedule, load_plan, plan_from_solution, resample

V = load_vehicle("fpv250")


def _hover_plan(attitude="euler123", duration=4.0, n=40):
    m = build_model(V, attitude, "thrust")
    t = np.linspace(0, duration, n + 1)
    return Plan(t, np.tile(m.x_hover((1.0, -2.0, -3.0)), (n + 1, 1)), np.tile(m.u_hover, (n, 1)), m)


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_gain_schedule_of_a_long_hover_converges_to_the_stationary_dare_gain(attitude):
    """Far from the end of the horizon the backward Riccati recursion reaches the fixed point of
    the DARE: K_0 equals the hover LQR gain at the same rate."""
    from quadopt.lqr import bryson_from_vehicle
    b = bryson_from_vehicle(V)  # the hover weights, given to both designs
    Q, R = b.Q, b.R
    sched = gain_schedule(_hover_plan(attitude), 250.0, Q, R)
    K_inf = hover_lqr(V, 250.0, Q, R, attitude=attitude)[0].K
    assert np.linalg.norm(sched.K[0] - K_inf) <= 1e-8 * np.linalg.norm(K_inf)
    assert sched.K.shape == (1000, 4, 12) and sched.t[1] == pytest.approx(0.004)
    # the default weights for tracking are the vehicle file's [control.tracking] ones (5 cm)
    assert bryson_from_vehicle(V, "tracking").state_max[0] == 0.05


def test_resampled_plan_lies_on_the_plan_and_averages_its_inputs():
    m = build_model(V, "euler123", "thrust")
    t = np.array([0.0, 0.01, 0.03])
    u = np.array([m.u_hover * 1.1, m.u_hover * 0.9])
    x = np.tile(m.x_hover(), (3, 1))
    tk, xk, uk = resample(Plan(t, x, u, m), 200.0)  # steps of 5 ms: [0, 5), [5, 10), [10, 15) ...
    assert np.allclose(tk, [0, 0.005, 0.01, 0.015, 0.02, 0.025])
    assert np.allclose(uk[0], u[0]) and np.allclose(uk[2], u[1])
    # vertical: constant acceleration a = g - 4 T / m from rest over 5 ms
    a = V.gravity_m_s2 - 4 * u[0, 0] / V.mass_kg
    assert xk[1, 5] == pytest.approx(a * 0.005, rel=1e-12) and xk[1, 2] == pytest.approx(0.5 * a * 0.005**2, rel=1e-9)
    with pytest.raises(QuadoptError, match="rate must be > 0"):
        resample(Plan(t, x, u, m), 0.0)


@pytest.fixture(scope="module")
def hop_reserved():
    from quadopt.ocp import solve
    from quadopt.ocp.spec import load_problem
    return solve(load_problem("hop").with_changes(thrust_reserve=0.15))


def test_thrust_reserve_keeps_the_plan_inside_the_reduced_range(hop_reserved):
    lo, hi = V.thrust_min_N, V.thrust_max_N
    U = hop_reserved.U
    assert hop_reserved.success
    assert U.min() >= lo + 0.15 * (hi - lo) - 1e-6 and U.max() <= hi - 0.15 * (hi - lo) + 1e-6
    assert U.max() == pytest.approx(hi - 0.15 * (hi - lo), abs=1e-4)  # a min-time plan uses all it may
    assert hop_reserved.final_time_s > 1.33  # slower than the unreserved optimum, T* ~ 1.326 s


def test_hop_with_a_15_percent_reserve_flown_10_percent_heavier_stays_within_5_cm(hop_reserved, tmp_path):
    plan = plan_from_solution(hop_reserved)
    res = track(plan, 250.0, Mismatch(mass_scale=1.1))
    assert res.closed_deviation_m.max() < 0.05
    assert res.open_deviation_m.max() > 10 * res.closed_deviation_m.max()  # open loop, for comparison
    assert np.all(res.closed.u >= V.thrust_min_N) and np.all(res.closed.u <= V.thrust_max_N)
    # the same plan read back from its result folder tracks identically
    hop_reserved.save(tmp_path / "hop")
    again = track(load_plan(tmp_path / "hop"), 250.0, Mismatch(mass_scale=1.1), compiled=False)
    assert np.allclose(again.closed.x, res.closed.x, atol=1e-9)


def test_missing_or_corrupt_result_folders_are_bad_input(tmp_path, hop_reserved):
    with pytest.raises(QuadoptError, match="result folder not found"):
        load_plan(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(QuadoptError, match="solution.npz: missing"):
        load_plan(tmp_path / "empty")
    out = hop_reserved.save(tmp_path / "bad")
    (out / "solution.npz").write_bytes(b"not a zip")
    with pytest.raises(QuadoptError, match="solution.npz: corrupt"):
        load_plan(out)
    out = hop_reserved.save(tmp_path / "bad2")
    (out / "summary.json").write_text(json.dumps({"model": "x"}))
    with pytest.raises(QuadoptError, match="summary.json: corrupt"):
        load_plan(out)


@pytest.mark.slow
def test_circuit_with_reserve_and_gate_margin_is_flown_through_every_gate_in_closed_loop():
    """The circuit planned with a 15 % thrust reserve and gate_margin_m = 0.05 (the gates planned at
    0.25 m instead of 0.3 m: 5 cm left for the tracker), tracked at 250 Hz: every one of the 20 original 0.3 m gates is
    passed in closed loop with the true mass and with mass +10 %; open loop the heavier vehicle
    misses them (for comparison)."""
    from quadopt.ocp import solve
    from quadopt.ocp.spec import load_problem

    spec = load_problem("circuit")
    sol = solve(spec.with_changes(thrust_reserve=0.15, gate_margin_m=0.05))
    assert sol.success and all(p["tolerance_m"] == 0.3 for p in sol.passes)  # accepted at the gates' 0.3 m
    plan = plan_from_solution(sol)
    assert [tol for _, tol in plan.waypoints] == [0.3] * 20
    for mass_scale in (1.0, 1.1):
        res = track(plan, 250.0, Mismatch(mass_scale=mass_scale))
        assert np.all(res.closed_passes_m <= res.tolerances_m), (mass_scale, res.closed_passes_m)
    assert np.sum(res.open_passes_m <= res.tolerances_m) < len(spec.waypoints)
