"""Figures of an optimal flight: 3D path (with waypoints and obstacles), states against time, rotor
commands against their limits, and the solver's convergence. PNG by default."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

if not os.environ.get("DISPLAY"):
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..fileio import save_figure as _save_atomic  # noqa: E402
from ..state_layout import state_layout  # noqa: E402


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


def plot_states(sol):
    layout = state_layout(sol.attitude)
    unit = f" ({layout.kind.unit})" if layout.kind.unit else ""
    groups = [("position (m)", layout.position), ("body velocity (m/s)", layout.velocity),
              ("attitude" + unit, layout.attitude), ("body rates (rad/s)", layout.rates)]
    fig, axes = plt.subplots(len(groups), 1, figsize=(8, 9), sharex=True)
    for ax, (label, sl) in zip(axes, groups):
        for i in range(sl.start, sl.stop):
            ax.plot(sol.t, sol.X[:, i], label=sol.state_names[i])
        ax.set_ylabel(label)
        ax.legend(fontsize=7, ncol=4, loc="best")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(f"{sol.problem}: states")
    return fig


def plot_rotors(sol):
    fig, ax = plt.subplots(figsize=(8, 4))
    t = np.append(sol.t[:-1], sol.t[-1])
    for i in range(sol.rotor_thrust_N.shape[1]):
        ax.step(t, np.append(sol.rotor_thrust_N[:, i], sol.rotor_thrust_N[-1, i]), where="post",
                label=f"rotor {i + 1}")
    lo, hi = sol.thrust_limits_N
    for v in (lo, hi):
        ax.axhline(v, color="k", ls="--", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("rotor thrust (N)")
    ax.set_title(f"{sol.problem}: rotor commands and limits [{lo:g}, {hi:g}] N")
    ax.legend(fontsize=8, ncol=4)
    ax.grid(alpha=0.3)
    return fig


def plot_convergence(sol):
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
    a2.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return fig


def plot_resimulation(sol):
    """The acceptance check (`quadopt.ocp.acceptance`): per-interval error of the re-simulation
    restarted at every node (the verdict, against its tolerance) and the open-loop replay's distance
    from the nodes (information: an open-loop unstable vehicle drifts however fine the grid)."""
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
    """Write every figure in PLOTS as `<out_dir>/<name>.<fmt>`; `show` opens windows afterwards."""
    out = Path(out_dir)
    paths = [_save(fn(sol), out / f"{name}.{fmt}", keep_open=show) for name, fn in PLOTS.items()]
    if show:
        plt.show()
    return paths
