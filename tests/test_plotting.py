"""Figures: the library never picks a matplotlib backend; attitude is shown as Euler 123 in degrees
for every attitude model; inertial velocity is the body velocity rotated into NED; the animation is
a GIF with frames; CSV headers carry units."""

import os
import subprocess
import sys

import numpy as np
import pytest

from quadopt.dynamics import build_model
from quadopt.ocp.solution import Solution
from quadopt.simulation import simulate
from quadopt.vehicle import load_vehicle

V = load_vehicle("fpv250")


def test_importing_the_plotting_modules_keeps_the_backend():
    code = ("import matplotlib; import quadopt.plotting.ocp, quadopt.plotting.simulation, "
            "quadopt.plotting.calibration, quadopt.plotting.animation; print(matplotlib.get_backend())")
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"} | {"MPLBACKEND": "svg"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "svg"


def _solution(attitude: str) -> Solution:
    """A tumbling, drifting flight (unequal rotor thrusts) wrapped as a Solution."""
    model = build_model(V, attitude, "thrust")
    x0 = model.x_hover((1.0, -2.0, -5.0))
    x0[3:6] = (2.0, 1.0, -0.5)
    u = model.u_hover * np.array([1.03, 1.0, 0.98, 1.01])
    traj = simulate(model, x0, 0.8, 2e-3, inputs=u, compiled=False)
    n = len(traj.t) - 1
    return Solution(problem="drift", model_file=V.path, attitude=attitude, state_names=traj.state_names,
                    input_names=traj.input_names, t=traj.t, X=traj.x, U=traj.u, rotor_thrust_N=traj.u,
                    u_lb=model.u_lb, u_ub=model.u_ub, thrust_limits_N=(V.thrust_min_N, V.thrust_max_N),
                    objective=0.0, objective_terms={}, energy_J=0.0, success=True, return_status="x",
                    iterations=0, solve_time_s=0.0, build_time_s=0.0) if n else None


def test_every_attitude_model_is_drawn_as_the_same_euler_angles_in_degrees():
    import matplotlib
    matplotlib.use("Agg")
    from quadopt.plotting.ocp import flight, plot_states

    euler, quat = _solution("euler123"), _solution("quaternion")
    wrapped = np.angle(np.exp(1j * (flight(quat).euler123() - euler.X[:, 6:9])))
    assert np.abs(wrapped).max() < 1e-8 and np.ptp(euler.X[:, 6]) > 1.0  # a real tumble, the same angles
    fig = plot_states(quat)
    attitude_axis = next(a for a in fig.axes if a.get_ylabel() == "attitude (deg)")
    roll = attitude_axis.get_lines()[0].get_ydata()
    assert np.allclose(roll, np.degrees(np.unwrap(euler.X[:, 6])), atol=1e-6)
    assert not any("quaternion" in a.get_ylabel() for a in fig.axes)
    assert any("quaternion" in a.get_ylabel() for a in plot_states(quat, quaternion=True).axes)


def test_inertial_velocity_integrates_to_the_displacement():
    from quadopt.plotting.ocp import inertial_velocity

    sol = _solution("euler123")
    v = inertial_velocity(sol)
    displacement = np.trapezoid(v, sol.t, axis=0)
    assert np.allclose(displacement, sol.X[-1, :3] - sol.X[0, :3], atol=2e-5)


def test_rotor_views_have_limits_and_the_legend_beside_the_curves():
    import matplotlib
    matplotlib.use("Agg")
    from quadopt.plotting.ocp import plot_rotors, rotor_views

    sol = _solution("euler123")
    views = rotor_views(sol)
    assert list(views) == ["thrust", "speed", "pwm", "shaft power"]
    assert views["pwm"][1] == (V.pwm_min_us, V.pwm_max_us)
    fig = plot_rotors(sol)
    fig.canvas.draw()
    legend = fig.axes[0].get_legend().get_window_extent()
    assert legend.x0 >= fig.axes[0].get_window_extent().x1  # outside, to the right of the curves


def test_animation_is_a_gif_with_frames(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    from PIL import Image

    from quadopt.plotting.animation import animate_solution

    path = animate_solution(_solution("quaternion"), tmp_path / "a.gif", frames=5, dpi=40)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 5
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]


def test_csv_headers_carry_units(tmp_path):
    from quadopt.csvnames import header

    assert header(["t", "x", "w", "phi1", "qx", "r", "thrust2", "pwm1", "omega3_sq", "T", "n"]) == [
        "t_s", "x_m", "w_m_s", "phi1_rad", "qx", "r_rad_s", "thrust2_N", "pwm1_us", "omega3_sq_rad2_s2", "T_N", "n_N_m"]
    sol = _solution("euler123")
    sol.save(tmp_path)
    assert (tmp_path / "states.csv").read_text().splitlines()[0].startswith("t_s,x_m,y_m,z_m,u_m_s")
    assert (tmp_path / "inputs.csv").read_text().splitlines()[0] == "t_s,thrust1_N,thrust2_N,thrust3_N,thrust4_N"
    with pytest.raises(KeyError):
        header(["nonsense"])
