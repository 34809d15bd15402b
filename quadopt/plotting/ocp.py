"""Figures of an optimal flight: 3D path (with waypoints and obstacles), states against time, rotor
commands against their limits, and the solver's convergence. PNG by default.

Conventions: NED positions are drawn as north, east and altitude (-z, up); attitude as Euler-123
roll, pitch and yaw in degrees whatever the model's attitude states (quaternion components only on
request). This module never picks a matplotlib backend: the CLI does, or the notebook.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from .. import propulsion
from ..fileio import save_figure as _save_atomic
from ..simulation import Trajectory
from ..state_layout import state_layout
from ..vehicle import load_vehicle


def _save(fig, path: Path, keep_open: bool) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    _save_atomic(fig, path)
    if not keep_open:
        plt.close(fig)
    return path


def _equal_axes_3d(ax, P: np.ndarray) -> None:
    """Same scale on all three axes (a cube around the points P (n, 3)): unequal autoscaling turns a
    4 cm sideways drift of a straight hop into a loop."""
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 0.5)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_path(sol):
    """3D path (NED drawn with altitude up: x north, y east, -z up), nodes and re-simulated path,
    with a top view and a side view beside it, where waypoint tolerance circles can be read true
    (a 3D perspective makes a waypoint on the path look off it)."""
    fig = plt.figure(figsize=(13, 6), constrained_layout=True)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.2, 1))
    ax = fig.add_subplot(grid[:, 0], projection="3d")
    top, side = fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    X = sol.X
    R = sol.resim_X
    views = ((top, 0, 1, 1, "y east (m)"), (side, 0, 2, -1, "altitude -z (m)"))
    ax.plot(X[:, 0], X[:, 1], -X[:, 2], "o", ms=2, label="NLP nodes")
    if R is not None:
        ax.plot(R[:, 0], R[:, 1], -R[:, 2], "-", lw=1, label="re-simulated from every node")
    for view, i, j, sign, ylabel in views:
        view.plot(X[:, i], sign * X[:, j], "o", ms=2)
        if R is not None:
            view.plot(R[:, i], sign * R[:, j], "-", lw=1)
        view.set_xlabel("x north (m)")
        view.set_ylabel(ylabel)
        view.set_aspect("equal", adjustable="datalim")
        view.grid(alpha=0.3)
    ends = ((0, "o", "tab:green", "start"), (-1, "s", "tab:red", "end"))
    for k, marker, colour, label in ends:
        ax.scatter([X[k, 0]], [X[k, 1]], [-X[k, 2]], marker=marker, s=50, color=colour, label=label, zorder=5)
        for view, i, j, sign, _ in views:
            view.plot(X[k, i], sign * X[k, j], marker, color=colour, ms=7, zorder=5)
    for k, wp in enumerate(sol.waypoints):
        p = wp.position_m
        ax.scatter([p[0]], [p[1]], [-p[2]], marker="*", s=80, color="tab:red",
                   label="waypoints" if k == 0 else None)
        for view, i, j, sign, _ in views:
            view.add_patch(plt.Circle((p[i], sign * p[j]), wp.tolerance_m, fill=False, color="tab:red", lw=0.8))
            view.plot(p[i], sign * p[j], "*", color="tab:red", ms=6)
    u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
    zlo, zhi = -X[:, 2].min() - 1, -X[:, 2].max() + 1
    for ob in sol.obstacles:
        r, c = ob.radius_m, ob.center_m
        if ob.kind == "sphere":
            ax.plot_wireframe(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                              -c[2] - r * np.cos(v), color="grey", lw=0.4)
            side.add_patch(plt.Circle((c[0], -c[2]), r, color="grey", alpha=0.4))
        else:
            th, zz = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(zlo, zhi, 2))
            ax.plot_wireframe(c[0] + r * np.cos(th), c[1] + r * np.sin(th), zz, color="grey", lw=0.4)
        top.add_patch(plt.Circle((c[0], c[1]), r, color="grey", alpha=0.4))
    ax.set_xlabel("x north (m)")
    ax.set_ylabel("y east (m)")
    ax.set_zlabel("altitude -z (m)")
    _equal_axes_3d(ax, np.column_stack([X[:, 0], X[:, 1], -X[:, 2]]))
    top.set_title("top view" + (" (circles: waypoint tolerance)" if sol.waypoints else ""))
    side.set_title("side view")
    fig.suptitle(f"{sol.problem}: T = {sol.final_time_s:.3f} s")
    ax.legend(loc="upper left", fontsize=8)
    return fig


def flight(sol) -> Trajectory:
    """The solution's nodes as a `Trajectory`: times (s), states in the model's order (NED position,
    body velocity, attitude, body rates), for its attitude conversions (Euler 123 in rad, DCM R_v^b)."""
    return Trajectory(sol.t, sol.X, sol.U, tuple(sol.state_names), tuple(sol.input_names))


def inertial_velocity(sol) -> np.ndarray:
    """Velocity in the NED frame (m/s, (N+1, 3)): the body velocity u, v, w rotated by R_b^v."""
    R = flight(sol).dcm()  # R_v^b per node
    return np.einsum("kji,kj->ki", R, sol.X[:, state_layout(sol.attitude).velocity])


def plot_states(sol, quaternion: bool = False):
    """States against time: position (north, east, altitude), inertial velocity and ground speed,
    body velocity, roll/pitch/yaw (deg, Euler 123 for every attitude model), body rates (deg/s).
    `quaternion=True` adds the quaternion components of a quaternion model."""
    t = sol.t
    layout = state_layout(sol.attitude)
    v_ned = inertial_velocity(sol)
    angles = np.degrees(np.unwrap(flight(sol).euler123(), axis=0))
    panels = [
        ("position (m)", [(sol.X[:, 0], "north x"), (sol.X[:, 1], "east y"), (-sol.X[:, 2], "altitude -z")]),
        ("inertial velocity (m/s)", [(v_ned[:, 0], "north"), (v_ned[:, 1], "east"), (-v_ned[:, 2], "up (-down)"),
                                     (np.hypot(v_ned[:, 0], v_ned[:, 1]), "ground speed"),
                                     (np.linalg.norm(v_ned, axis=1), "speed")]),
        ("body velocity (m/s)", [(sol.X[:, layout.velocity][:, i], n) for i, n in enumerate(("u fwd", "v right", "w down"))]),
        ("attitude (deg)", [(angles[:, i], n) for i, n in enumerate(("roll phi", "pitch theta", "yaw psi"))]),
    ]
    rates = sol.X[:, layout.rates]
    panels.append(("body rates (deg/s)", [(np.degrees(rates[:, i]), n) for i, n in enumerate("pqr")]))
    if quaternion and not layout.kind.sequence:  # a quaternion model: its own components on request
        att = sol.X[:, layout.attitude]
        panels.append(("quaternion (-)", [(att[:, i], n) for i, n in enumerate(layout.kind.state_names)]))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.0 * len(panels) + 1), sharex=True,
                             constrained_layout=True)
    for ax, (label, curves) in zip(axes, panels):
        for y, name in curves:
            ax.plot(t, y, label=name)
        ax.set_ylabel(label)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(f"{sol.problem}: states ({sol.attitude} model; attitude shown as Euler 123)")
    return fig


def rotor_views(sol) -> dict:
    """Per-rotor thrust (N), speed (rpm), pwm (us) and shaft power (W) over the intervals, each with the
    vehicle's limits: name -> (values (N, n_rotors), (lower, upper), unit)."""
    v = load_vehicle(sol.model_file)
    thrust = np.asarray(sol.rotor_thrust_N, float)
    lo, hi = sol.thrust_limits_N
    positive = np.maximum(thrust, 0.0)
    return {
        "thrust": (thrust, (lo, hi), "N"),
        "speed": (propulsion.thrust_to_rpm(v, positive), tuple(propulsion.thrust_to_rpm(v, np.array([lo, hi]))), "rpm"),
        "pwm": (propulsion.thrust_to_pwm(v, positive), (v.pwm_min_us, v.pwm_max_us), "us"),
        "shaft power": (propulsion.shaft_power_W(v, positive), tuple(propulsion.shaft_power_W(v, np.array([lo, hi]))), "W"),
    }


def plot_rotors(sol):
    """Rotor thrust, rpm, pwm and shaft power against time, limits dashed, legend beside the curves."""
    views = rotor_views(sol)
    fig, axes = plt.subplots(len(views), 1, figsize=(9, 8), sharex=True, constrained_layout=True)
    t = np.append(sol.t[:-1], sol.t[-1])
    for ax, (name, (values, limits, unit)) in zip(axes, views.items()):
        for i in range(values.shape[1]):
            ax.step(t, np.append(values[:, i], values[-1, i]), where="post", label=f"rotor {i + 1}")
        for k, limit in enumerate(limits):
            ax.axhline(limit, color="k", ls="--", lw=0.8, label="limits" if k == 0 else None)
        ax.set_ylabel(f"{name} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    axes[-1].set_xlabel("t (s)")
    lo, hi = sol.thrust_limits_N
    axes[0].set_title(f"{sol.problem}: rotor commands, thrust limits [{lo:g}, {hi:g}] N; "
                      f"energy {sol.energy_J:.1f} J")
    return fig


def plot_convergence(sol):
    """The solver's per-iteration history against iteration: the objective (the weighted sum of the
    problem's terms, e.g. the final time in seconds), primal and dual infeasibility and the barrier
    parameter (log scale)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    h = sol.history
    it = np.arange(len(h.get("obj", [])))
    a1.plot(it, h.get("obj", []), ".-")
    a1.set_ylabel("objective")
    a1.set_title(f"{sol.problem}: {sol.solver} ({sol.iterations} iterations, {sol.return_status})")
    if not it.size:
        a1.text(0.5, 0.5, f"{sol.solver} reports no per-iteration history", ha="center",
                transform=a1.transAxes)
    for key, label in (("inf_pr", "primal infeasibility"), ("inf_du", "dual infeasibility"), ("mu", "barrier mu")):
        vals = np.asarray(h.get(key, []), float)
        if vals.size:
            a2.semilogy(it, np.maximum(vals, 1e-20), label=label)
    a2.set_xlabel("iteration")
    a2.set_ylabel("infeasibility, barrier (log)")
    if a2.get_legend_handles_labels()[0]:  # nothing to label when the solver reported no history
        a2.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return fig


def plot_resimulation(sol):
    """The acceptance check (`quadopt.ocp.acceptance`): per-interval error of the re-simulation
    restarted at every node (m, the verdict, against its tolerance) and the open-loop replay's distance
    from the nodes (m; information: an open-loop unstable vehicle drifts however fine the grid)."""
    from ..ocp.acceptance import RESIM_TOL_M
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    if sol.interval_error_m is not None and len(sol.interval_error_m):
        a1.semilogy(sol.t[1:], np.maximum(sol.interval_error_m, 1e-16), ".", ms=3, label="per interval")
    a1.axhline(RESIM_TOL_M, color="r", lw=1, label=f"tolerance {RESIM_TOL_M} m")
    a1.set_ylabel("error at the next node (m)")
    a1.set_title(f"{sol.problem}: re-simulated from every node, max {sol.max_resimulation_error_m:.2e} m")
    a1.legend(fontsize=8)
    if sol.open_loop_X is not None and len(sol.open_loop_X):
        M = (len(sol.open_loop_X) - 1) // (len(sol.t) - 1)
        d = np.linalg.norm(sol.open_loop_X[::M, 0:3] - sol.X[:, 0:3], axis=1)
        a2.semilogy(sol.t, np.maximum(d, 1e-16), "-")
    a2.set_ylabel("open-loop drift (m)")
    a2.set_xlabel("t (s)")
    a2.set_title(f"open loop from x0: {sol.open_loop_drift_m:.2e} m (information, not a verdict)", fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


PLOTS = {"path": plot_path, "states": plot_states, "rotors": plot_rotors, "convergence": plot_convergence,
         "resimulation": plot_resimulation}


def plot_solution(sol, out_dir, show: bool = False, fmt: str = "png") -> list[Path]:
    """Write every figure in PLOTS as `<out_dir>/<name>.<fmt>` (NED drawn with altitude up, SI units,
    angles in deg); `show` opens windows afterwards."""
    out = Path(out_dir)
    paths = [_save(fn(sol), out / f"{name}.{fmt}", keep_open=show) for name, fn in PLOTS.items()]
    if show:
        plt.show()
    return paths
