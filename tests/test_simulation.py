"""Simulation: the 123<->121 switch through theta = 90°, agreement with DOP853, saved trajectories."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadopt import rotations
from quadopt.dynamics import build_model
from quadopt.errors import ProblemError, QuadoptError
from quadopt.scenario import load_scenario
from quadopt.simulation import simulate
from quadopt.vehicle import load_vehicle

V = load_vehicle("fpv250")


def _loop(model, dt=1e-3):
    x0 = model.x_hover((0, 0, -10))
    x0[model.index("q")] = 2 * np.pi  # one pitch revolution per second
    x0[model.index("p")], x0[model.index("r")] = 0.3, -0.2  # off-axis rates: not a planar loop
    return simulate(model, x0, 1.0, dt, inputs=np.full(4, 1.2))


def test_pitch_loop_through_90_deg_matches_the_quaternion_model():
    euler = _loop(build_model(V, "euler123", "thrust"))
    quat = _loop(build_model(V, "quaternion", "thrust"))
    assert len(euler.switch_times) >= 2 and set(euler.sequence) == {"123", "121"}
    assert np.abs(euler.position() - quat.position()).max() < 1e-6
    # The attitude agrees as a rotation (q and -q are the same).
    qe, qq = euler.quaternions(), quat.quaternions()
    assert np.minimum(np.abs(qe - qq).max(1), np.abs(qe + qq).max(1)).max() < 1e-6


def test_switching_is_what_keeps_the_euler_model_accurate_near_90_deg():
    model = build_model(V, "euler123", "thrust")
    switched = _loop(model)
    free = simulate(model, switched.x[0], 1.0, 1e-3, inputs=np.full(4, 1.2), switching=False)
    quat = _loop(build_model(V, "quaternion", "thrust"))
    err_switched = np.abs(switched.position() - quat.position()).max()
    err_free = np.abs(free.position() - quat.position())
    # tan(theta) blows up near 90 deg: stepping across it costs orders of magnitude in accuracy.
    assert not np.all(np.isfinite(err_free)) or np.nanmax(err_free) > 100 * err_switched


@pytest.mark.parametrize("theta_deg", [90.0, 80.0, -89.0])
def test_a_start_near_theta_90_begins_in_121_and_matches_the_quaternion_model(theta_deg):
    """No step is taken in 123 angles near their singularity, even the first one."""
    x0 = build_model(V, "euler123", "thrust").x_hover((0, 0, -10))
    x0[6:9] = [0.2, np.radians(theta_deg), -0.1]
    x0[9:12] = [0.5, 1.0, -0.3]
    models = {k: build_model(V, k, "thrust") for k in ("euler123", "quaternion")}
    xq = np.concatenate([x0[:6], np.asarray(rotations.euler123_to_quat(x0[6:9]), float).ravel(), x0[9:]])
    e = simulate(models["euler123"], x0, 0.2, 1e-3, inputs=np.full(4, 1.0))
    q = simulate(models["quaternion"], xq, 0.2, 1e-3, inputs=np.full(4, 1.0))
    assert e.sequence[0] == "121"
    np.testing.assert_allclose(e.quaternions()[0] * np.sign(e.quaternions()[0] @ xq[6:10]), xq[6:10], atol=1e-12)
    assert np.abs(e.position() - q.position()).max() < 1e-9


def test_state_is_continuous_across_a_switch():
    traj = _loop(build_model(V, "euler123", "thrust"))
    q = traj.quaternions()
    steps = np.minimum(np.linalg.norm(np.diff(q, axis=0), axis=1), np.linalg.norm(q[1:] + q[:-1], axis=1))
    switch = np.isin(traj.t[1:], traj.switch_times)
    # A switch changes the angles, not the rotation: the quaternion moves no more than in any step.
    assert steps[switch].max() <= 1.01 * steps[~switch].max()
    jumps = np.abs(np.diff(traj.x[:, :6], axis=0))
    assert jumps[switch].max() <= 1.01 * jumps[~switch].max()


def test_rk4_agrees_with_dop853_on_the_model():
    m = build_model(V, "quaternion", "thrust")
    u = np.array([0.9, 0.8, 0.85, 0.82])
    x0 = m.x_hover((0, 0, -2))
    x0[10:] = [0.5, -0.3, 0.2]
    traj = simulate(m, x0, 0.5, 2e-4, inputs=u)
    ref = solve_ivp(lambda t, x: np.array(m.f(x, u)).ravel(), (0, 0.5), x0, method="DOP853",
                    rtol=1e-13, atol=1e-13)
    assert np.allclose(traj.x[-1], ref.y[:, -1], rtol=1e-10, atol=1e-10)


def test_control_law_runs_inside_the_loop():
    import casadi as ca

    m = build_model(V, "euler123", "thrust")
    x, xr, ur = ca.SX.sym("x", 12), ca.SX.sym("x_ref", 12), ca.SX.sym("u_ref", 4)
    # Altitude hold on w only: thrust = u_ref + k (w - w_ref) (w > 0 is sinking in NED); no reference
    # given: x_ref and u_ref are the hover trim.
    k = 0.5
    law = ca.Function("law", [x, xr, ur], [ur + k * (x[5] - xr[5]) * ca.DM.ones(4)])
    x0 = m.x_hover((0, 0, -1))
    x0[5] = 1.0
    traj = simulate(m, x0, 0.5, 1e-3, control_law=law)
    assert np.allclose(traj.u, m.u_hover + k * traj.x[:-1, 5:6], atol=1e-12)
    # u is held over each step, so w' = -(4 k / m) w_k: w_{k+1} = (1 - 4 k h / m) w_k exactly.
    assert traj.x[-1, 5] == pytest.approx((1 - 4 * k * 1e-3 / V.mass_kg) ** 500, rel=1e-9)


def test_compiled_loop_equals_a_python_loop_of_the_model_step():
    """The whole compiled loop (time-varying steps, a control law with a per-step reference and
    per-step data p) against an explicit Python loop over the VM step Function."""
    import casadi as ca

    from quadopt.integrators import discretise

    m = build_model(V, "quaternion", "thrust")
    n, rng = 40, np.random.default_rng(5)
    x, xr, ur, p = ca.SX.sym("x", 13), ca.SX.sym("x_ref", 13), ca.SX.sym("u_ref", 4), ca.SX.sym("p", 1)
    gain = rng.uniform(-0.05, 0.05, (4, 13))
    law = ca.Function("law", [x, xr, ur, p], [ur - gain @ (x - xr) + 0.1 * ca.sin(p)])
    x0 = m.x_hover((0, 0, -1))
    ref = np.hstack([x0 + rng.uniform(-0.1, 0.1, (n, 13)), m.u_hover + rng.uniform(-0.1, 0.1, (n, 4)),
                     rng.uniform(0, 1, (n, 1))])
    steps = rng.uniform(0.005, 0.02, n)
    traj = simulate(m, x0, None, steps, control_law=law, reference=ref, compiled=True)
    F = discretise(m.f, "rk4", 1)
    xk, tk = ca.DM(x0), 0.0
    for k in range(n):
        uk = law(xk, ref[k, :13], ref[k, 13:17], ref[k, 17:])
        assert np.allclose(traj.u[k], np.array(uk).ravel(), rtol=1e-12, atol=1e-13)
        xk, tk = F(xk, uk, steps[k]), tk + steps[k]
        assert np.allclose(traj.x[k + 1], np.array(xk).ravel(), rtol=1e-12, atol=1e-13)
    assert traj.t[-1] == pytest.approx(steps.sum())
    vm = simulate(m, x0, None, steps, control_law=law, reference=ref, compiled=False)
    assert np.allclose(vm.x, traj.x, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_trajectory_round_trips_through_files(tmp_path, suffix):
    traj = _loop(build_model(V, "euler123", "thrust"), dt=1e-2)
    path = traj.save(tmp_path / f"traj{suffix}")
    if suffix == ".npz":
        data = np.load(path)
        assert np.array_equal(data["x"], traj.x) and list(data["sequence"]) == list(traj.sequence)
    else:
        rows = np.genfromtxt(path, delimiter=",", skip_header=1, usecols=range(1 + 12))
        assert np.array_equal(rows[:, 1:], traj.x)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind
    with pytest.raises(QuadoptError, match=r"\.npz or \.csv"):
        traj.save(tmp_path / "traj.txt")


def test_scenario_errors_name_file_and_key(tmp_path):
    bad = tmp_path / "s.toml"
    bad.write_text('schema_version = 1\nname = "s"\ndescription = "d"\nvehicle = "fpv250"\n'
                   'attitude = "euler123"\ninputs = "thrust"\nduration_s = -1.0\nstep_s = 0.01\nmethod = "rk4"\n')
    with pytest.raises(ProblemError, match=r"s\.toml: key 'duration_s'"):
        load_scenario(bad)
    bad.write_text(bad.read_text().replace("-1.0", "1.0").replace('"euler123"', '"euler999"'))
    with pytest.raises(ProblemError, match=r"unknown attitude kind 'euler999'; valid: euler123"):
        load_scenario(bad)
    with pytest.raises(ProblemError, match=r"unknown scenario 'nope'; known: .*loop"):
        load_scenario("nope")


def test_cli_simulate_writes_trajectory_and_plot(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "quadopt", "simulate", "loop", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert {"trajectory.npz", "trajectory.csv", "trajectory.png"} <= {p.name for p in tmp_path.iterdir()}
    assert "4 Euler-sequence switches" in proc.stdout
