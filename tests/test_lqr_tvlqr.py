"""quadopt.lqr.tvlqr without a solve: plans from solution-like objects and from result folders written
by hand in the documented format (solution.npz: t, X, U, state_names, input_names; summary.json:
model, attitude, problem, passes), the resampling grid, and the Riccati recursion's end conditions
(P_S = 0 gives K = 0 at the last step; one step back it is the one-step optimum). Cheap."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from quadopt import build_model, load_vehicle
from quadopt.errors import QuadoptError
from quadopt.lqr.linearise import error_dynamics, zoh
from quadopt.lqr.tvlqr import Plan, gain_schedule, load_plan, plan_from_solution, plan_states, resample

V = load_vehicle("fpv250")


def _plan(attitude="euler123", inputs="thrust", n=4, dt=0.01):
    m = build_model(V, attitude, inputs)
    t = np.arange(n + 1) * dt
    return Plan(t, np.tile(m.x_hover((1.0, -2.0, -3.0)), (n + 1, 1)), np.tile(m.u_hover, (n, 1)), m)


@pytest.mark.parametrize("inputs", ["thrust", "omega_sq", "pwm", "wrench"])
def test_a_plan_from_a_solution_rebuilds_its_model_from_the_names(inputs):
    m = build_model(V, "quaternion", inputs)
    t = np.array([0.0, 0.5, 1.0])
    wps = [SimpleNamespace(position_m=np.array([1.0, 2.0, 3.0]), tolerance_m=0.25)]
    sol = SimpleNamespace(t=t, X=np.tile(m.x_hover(), (3, 1)), U=np.tile(m.u_hover, (2, 1)), model_file=V.path,
                          attitude="quaternion", input_names=m.input_names, waypoints=wps,
                          passes=[{"time_s": 0.5}], problem="mine")
    plan = plan_from_solution(sol)
    assert (plan.model.inputs, plan.model.attitude, plan.model.vehicle.name) == (inputs, "quaternion", "fpv250")
    assert np.array_equal(plan.t, t) and np.array_equal(plan.x, sol.X) and np.array_equal(plan.u, sol.U)
    assert plan.waypoints == (((1.0, 2.0, 3.0), 0.25),) and plan.name == "mine" and plan.pass_times_s == (0.5,)
    # lower-case arrays win, an unknown pass time drops them all, the model given is used as it is
    sol.x, sol.u, sol.passes = sol.X + 1.0, sol.U * 0.5, [{"time_s": None}]
    plan = plan_from_solution(sol, model=m)
    assert plan.model is m and np.array_equal(plan.x, sol.X + 1.0) and np.array_equal(plan.u, sol.U * 0.5)
    assert plan.pass_times_s is None
    bare = plan_from_solution(SimpleNamespace(t=t, X=sol.X, U=sol.U), model=m)
    ints = plan_from_solution(SimpleNamespace(t=[0, 1, 2], X=np.zeros((3, m.nx), int), U=np.ones((2, m.nu), int)), model=m)
    assert ints.t.dtype == ints.x.dtype == ints.u.dtype == np.float64  # SI values, whatever the caller's types
    assert (bare.waypoints, bare.name, bare.pass_times_s) == ((), "plan", None)


def test_unknown_input_names_are_refused():
    sol = SimpleNamespace(t=[0, 1], X=np.zeros((2, 12)), U=np.zeros((1, 4)), model_file=V.path, attitude="euler123",
                          input_names=("volts1", "volts2", "volts3", "volts4"))
    with pytest.raises(QuadoptError) as err:
        plan_from_solution(sol)
    assert str(err.value) == ("inputs ['volts1', 'volts2', 'volts3', 'volts4'] are none of the input kinds "
                              "wrench, thrust, omega_sq, pwm")


def _folder(tmp, plan, summary=None, **arrays):
    tmp.mkdir(exist_ok=True)
    data = dict(t=plan.t, X=plan.x, U=plan.u, state_names=np.array(plan.model.state_names),
                input_names=np.array(plan.model.input_names))
    data.update(arrays)
    np.savez(tmp / "solution.npz", **data)
    info = {"model": str(V.path), "attitude": plan.model.attitude, "problem": "mine"} if summary is None else summary
    (tmp / "summary.json").write_text(json.dumps(info))
    return tmp


def test_a_result_folder_reads_back_as_the_plan(tmp_path):
    plan = _plan("quaternion", "pwm")
    got = load_plan(_folder(tmp_path / "r", plan))
    assert (got.model.attitude, got.model.inputs, got.name) == ("quaternion", "pwm", "mine")
    assert np.array_equal(got.t, plan.t) and np.array_equal(got.x, plan.x) and np.array_equal(got.u, plan.u)
    assert (got.waypoints, got.pass_times_s) == ((), None)
    one = load_plan(_folder(tmp_path / "one", _plan(n=1)))  # a single interval is a plan
    assert len(one.t) == 2 and one.u.shape == (1, 4)
    nameless = load_plan(_folder(tmp_path / "nameless", plan, {"model": str(V.path), "attitude": "quaternion"}))
    assert nameless.name == "nameless"  # the folder's name when the summary has none


def test_waypoints_come_from_the_named_problem_when_the_passes_match(tmp_path):
    from quadopt.ocp.spec import load_problem
    gates = load_problem("circuit").waypoints
    plan = _plan()
    passes = [{"time_s": 0.001 * i} for i in range(len(gates))]
    summary = {"model": str(V.path), "attitude": "euler123", "problem": "circuit", "passes": passes}
    got = load_plan(_folder(tmp_path / "a", plan, summary), waypoints_from_problem=True)
    assert got.waypoints == tuple((tuple(w.position_m), float(w.tolerance_m)) for w in gates)
    assert got.pass_times_s == tuple(p["time_s"] for p in passes)
    assert load_plan(tmp_path / "a").waypoints == ()  # only when asked
    unknown_time = dict(summary, passes=passes[:-1] + [{"time_s": None}])
    got = load_plan(_folder(tmp_path / "b", plan, unknown_time), waypoints_from_problem=True)
    assert len(got.waypoints) == len(gates) and got.pass_times_s is None
    for other in (dict(summary, passes=passes[:-1]), dict(summary, problem="no-such-problem")):
        assert load_plan(_folder(tmp_path / "c", plan, other), waypoints_from_problem=True).waypoints == ()


def test_each_kind_of_damaged_result_folder_is_named(tmp_path):
    plan = _plan()
    with pytest.raises(QuadoptError) as err:
        load_plan(tmp_path / "none")
    assert str(err.value) == f"{tmp_path / 'none'}: result folder not found"
    (tmp_path / "half").mkdir()
    np.savez(tmp_path / "half" / "solution.npz", t=plan.t)
    with pytest.raises(QuadoptError) as err:
        load_plan(tmp_path / "half")
    assert str(err.value) == f"{tmp_path / 'half' / 'summary.json'}: missing (not a `quadopt solve` result folder)"
    for summary in ({"attitude": "euler123"}, {"model": str(V.path)}, ["model"]):
        with pytest.raises(QuadoptError) as err:
            load_plan(_folder(tmp_path / "s", plan, summary))
        assert str(err.value).startswith(f"{tmp_path / 's' / 'summary.json'}: corrupt, expected JSON with keys "
                                         "'model' and 'attitude' (")
    (tmp_path / "s" / "summary.json").write_text("{")
    with pytest.raises(QuadoptError, match="summary.json: corrupt"):
        load_plan(tmp_path / "s")
    expected = (f"{tmp_path / 'd' / 'solution.npz'}: corrupt: expected t (N+1,) increasing, X (N+1, 12), U (N, 4) "
                "finite, states x y z u v w phi theta psi p q r")
    bad_x = plan.x.copy()
    bad_x[1, 3] = math.nan
    bad_u = plan.u.copy()
    bad_u[0, 0] = math.inf
    for arrays in ({"t": plan.t[::-1]}, {"t": np.array([0.0, 0.01, 0.01, 0.02, 0.03])}, {"X": plan.x[:, :11]},
                   {"X": plan.x[:-1]}, {"U": plan.u[:-1]}, {"X": bad_x}, {"U": bad_u},
                   {"state_names": np.array(plan.model.state_names[::-1])},
                   {"t": plan.t[:1], "X": plan.x[:1], "U": plan.u[:0]}):
        with pytest.raises(QuadoptError) as err:
            load_plan(_folder(tmp_path / "d", plan, **arrays))
        assert str(err.value) == expected, arrays
    np.savez(tmp_path / "d" / "solution.npz", t=plan.t, X=plan.x)  # no U
    with pytest.raises(QuadoptError, match=r"solution.npz: corrupt \(KeyError"):
        load_plan(tmp_path / "d")


def test_plan_states_integrate_from_the_node_that_starts_each_interval():
    """At a node the plan's own state; inside an interval (and past the end, in the last one) the
    state integrated under that interval's input: a climb at a = 4 T / m - g from rest."""
    m = build_model(V, "euler123", "thrust")
    t = np.array([0.0, 0.1, 0.2])
    up = m.u_hover * 1.2
    a = V.gravity_m_s2 - 4 * up[0] / V.mass_kg  # NED: negative, upwards
    x = np.tile(m.x_hover(), (3, 1))
    x[1, 2], x[1, 5] = 0.5 * a * 0.01, a * 0.1  # node 1 as the climb left it (z to within an offset)
    plan = Plan(t, x, np.array([up, up]), m)
    got = plan_states(plan, [0.0, 0.05, 0.1, 0.15, 0.25])
    assert got.shape == (5, 12) and np.array_equal(got[[0, 2]], x[:2])
    assert got[1, 5] == pytest.approx(a * 0.05, rel=1e-12) and got[1, 2] == pytest.approx(0.5 * a * 0.05**2, rel=1e-9)
    assert got[3, 5] == pytest.approx(a * 0.15, rel=1e-12)
    assert got[4, 5] == pytest.approx(a * 0.25, rel=1e-12)  # past t_N: the last interval's input is held
    assert plan_states(plan, 0.05).shape == (1, 12)


def test_the_resampled_grid_covers_the_plan_without_a_period_of_rounding():
    plan = _plan(n=2, dt=0.01)  # T = 0.02 s
    for rate, steps in ((200.0, 4), (100.0, 2), (150.0, 3), (1e4 / 3, 67)):
        tk, xk, uk = resample(plan, rate)
        assert len(tk) == steps == math.ceil(round(0.02 * rate, 9)), rate
        assert tk == pytest.approx(np.arange(steps) / rate, abs=1e-15)
        assert xk.shape == (steps, 12) and uk.shape == (steps, 4)
    for rate in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(QuadoptError) as err:
            resample(plan, rate)
        assert str(err.value) == f"the control rate must be > 0 Hz, got {rate}"
    short = Plan(np.array([0.0, 1e-12]), plan.x[:2], plan.u[:1], plan.model)
    with pytest.raises(QuadoptError) as err:
        resample(short, 250.0)
    assert str(err.value) == "the control rate 250.0 Hz gives no step within the 1e-12 s plan"


def test_the_grid_starts_at_the_plans_start_and_slow_rates_have_steps():
    m = build_model(V, "euler123", "thrust")
    late = Plan(np.array([1.0, 1.01, 1.02]), np.tile(m.x_hover(), (3, 1)), np.tile(m.u_hover, (2, 1)), m)
    tk, _, _ = resample(late, 200.0)  # 0.02 s from t = 1 s: 4 steps from t = 1 s
    assert tk == pytest.approx([1.0, 1.005, 1.01, 1.015], abs=1e-15)
    assert len(resample(late, 50.0)[0]) == 1  # one period covers the plan
    assert len(resample(late, 0.5)[0]) == 1  # a rate below 1 Hz is a rate


def test_a_last_period_of_rounding_length_holds_the_last_input():
    """At 10 kHz a plan 2e-13 s longer than 200 periods has a 201st period of 2e-13 s: its input is
    the plan's last one, not a 0/0 average."""
    m = build_model(V, "euler123", "thrust")
    t = np.array([0.0, 0.01, 0.02 + 2e-13])
    plan = Plan(t, np.tile(m.x_hover(), (3, 1)), np.array([[1.0] * 4, [2.0] * 4]), m)
    tk, _, uk = resample(plan, 1e4)
    assert len(tk) == 201 and t[-1] - tk[-1] < 1e-12
    assert np.array_equal(uk[-1], plan.u[-1])


def test_resampled_states_integrate_with_the_substeps_asked_for():
    """Along a turning flight RK4 is not exact, so the substeps show; the default is 4."""
    m = build_model(V, "euler123", "thrust")
    x = m.x_hover()
    x[3], x[-1] = 2.0, 3.0  # forward at 2 m/s, yawing at 3 rad/s: a circle
    plan = Plan(np.array([0.0, 0.2]), np.vstack([x, x]), m.u_hover[None, :], m)
    xs = {s: resample(plan, 10.0, substeps=s)[1] for s in (1, 4, 16)}
    assert np.abs(xs[1] - xs[16]).max() > 1e-6 and np.abs(xs[4] - xs[16]).max() < np.abs(xs[1] - xs[16]).max() / 50
    assert np.array_equal(resample(plan, 10.0)[1], xs[4])
    at = [0.05, 0.15]
    ps = {s: plan_states(plan, at, substeps=s) for s in (1, 4, 16)}
    assert np.abs(ps[1] - ps[16]).max() > 1e-6 and np.abs(ps[4] - ps[16]).max() < np.abs(ps[1] - ps[16]).max() / 50
    assert np.array_equal(plan_states(plan, at), ps[4])


def test_inputs_are_averaged_over_each_control_period():
    """Inputs 1.0 over [0, 3 ms) then 2.0 over [3, 10 ms), sampled every 2 ms: the averages are 1,
    (1 + 2) / 2 = 1.5, 2, 2, 2 (the last period reaches the end)."""
    m = build_model(V, "euler123", "thrust")
    t = np.array([0.0, 0.003, 0.01])
    plan = Plan(t, np.tile(m.x_hover(), (3, 1)), np.array([[1.0] * 4, [2.0] * 4]), m)
    tk, _, uk = resample(plan, 500.0)
    assert len(tk) == 5 and uk[:, 0] == pytest.approx([1.0, 1.5, 2.0, 2.0, 2.0], rel=1e-12)


def test_the_riccati_recursion_ends_at_q_final():
    """With P_S = 0 the last gain is 0 (nothing left to gain); one step earlier P = Q gives the
    one-step optimum K = (R + B'QB)^-1 B'QA of the exact discrete model."""
    plan = _plan("euler123", "thrust", n=4, dt=0.01)
    Q, R = np.diag(np.linspace(1.0, 12.0, 12)), np.diag([1.0, 2.0, 3.0, 4.0])
    s = gain_schedule(plan, 100.0, Q, R, Q_final=np.zeros((12, 12)))
    assert s.K.shape == (4, 4, 12) and np.abs(s.K[-1]).max() == 0
    w = build_model(V, "euler123", "wrench")
    A, B = zoh(*(np.array(M) for M in error_dynamics(w)(plan.x[0], [V.weight_N, 0, 0, 0])), 0.01)
    one_step = np.linalg.solve(R + B.T @ Q @ B, B.T @ Q @ A)
    assert np.allclose(s.K[-2], one_step, rtol=1e-7, atol=1e-9 * np.abs(one_step).max())
    # default Q_final is Q: the last gain is then the one-step optimum
    assert np.allclose(gain_schedule(plan, 100.0, Q, R).K[-1], one_step, rtol=1e-7, atol=1e-9 * np.abs(one_step).max())
    # each row of the reference is [x_ref, u_ref, K column-major]
    ref = s.reference
    assert ref.shape == (4, 12 + 4 + 48) and np.array_equal(ref[:, :12], s.x_ref) and np.array_equal(ref[:, 12:16], s.u_ref)
    assert all(ref[k, 16 + 4 * j + i] == s.K[k, i, j] for k in range(4) for i in range(4) for j in range(12))
    assert s.rate_hz == 100.0 and np.array_equal(s.t, np.arange(4) / 100.0)


def test_tracking_weights_default_to_the_vehicle_files_tracking_table():
    from quadopt.lqr import bryson_from_vehicle
    plan = _plan(n=2)
    b = bryson_from_vehicle(V, "tracking")
    default = gain_schedule(plan, 100.0)
    assert np.allclose(default.K, gain_schedule(plan, 100.0, b.Q, b.R).K, rtol=1e-12, atol=0)
    # one weight given, the other Bryson's: the given one is used
    Q2, R2 = 4.0 * b.Q, 4.0 * b.R
    assert np.allclose(gain_schedule(plan, 100.0, Q=Q2).K, gain_schedule(plan, 100.0, Q2, b.R).K, rtol=1e-12, atol=0)
    assert np.allclose(gain_schedule(plan, 100.0, R=R2).K, gain_schedule(plan, 100.0, b.Q, R2).K, rtol=1e-12, atol=0)
    assert not np.allclose(gain_schedule(plan, 100.0, Q=Q2).K, default.K, rtol=1e-3)
    assert not np.allclose(gain_schedule(plan, 100.0, R=R2).K, default.K, rtol=1e-3)
    assert gain_schedule(plan).rate_hz == 250.0  # the signature's default rate
    with pytest.raises(QuadoptError):
        gain_schedule(plan, 100.0, Q_final=-np.eye(12))
