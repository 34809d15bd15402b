"""Figure of a simulated flight: 3D path, position, attitude and rotor commands against time.
Never picks a matplotlib backend (the CLI does, or the notebook)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..fileio import save_figure as _save_atomic
from ..simulation import Trajectory


def plot_trajectory(traj: Trajectory, title: str = "", input_limits=None, input_unit: str = ""):
    """Return a matplotlib Figure. Altitude is plotted as -z (NED). Dashed vertical lines mark the
    times of Euler 123 <-> 121 switches. `input_limits` = (lb, ub) draws the rotor limits."""
    fig = plt.figure(figsize=(13, 8), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.0, 1.1))
    ax3d = fig.add_subplot(grid[:, 0], projection="3d")
    pos = traj.position()
    ax3d.plot(pos[:, 0], pos[:, 1], -pos[:, 2], lw=1.5)
    ax3d.scatter(*pos[0, :2], -pos[0, 2], color="g", label="start")
    ax3d.scatter(*pos[-1, :2], -pos[-1, 2], color="r", label="end")
    ax3d.set_xlabel("north x (m)")
    ax3d.set_ylabel("east y (m)")
    ax3d.set_zlabel("altitude -z (m)", labelpad=2)
    ax3d.set_box_aspect(None, zoom=0.85)  # room for the z label inside the 3D panel
    ax3d.legend(loc="upper left")
    centre, half = pos.mean(axis=0), max(np.ptp(pos, axis=0).max() / 2, 0.5)
    ax3d.set_xlim(centre[0] - half, centre[0] + half)
    ax3d.set_ylim(centre[1] - half, centre[1] + half)
    ax3d.set_zlim(-centre[2] - half, -centre[2] + half)

    ax_pos, ax_att, ax_u = (fig.add_subplot(grid[i, 1]) for i in range(3))
    for i, label in enumerate(("x", "y", "altitude -z")):
        ax_pos.plot(traj.t, pos[:, i] * (-1 if i == 2 else 1), label=label)
    ax_pos.set_ylabel("position (m)")
    angles = np.degrees(traj.euler123())
    for i, label in enumerate(("roll phi", "pitch theta", "yaw psi")):
        ax_att.plot(traj.t, angles[:, i], label=label)
    ax_att.set_ylabel("Euler 123 (deg)")
    t_u = traj.t[:-1]
    for i, name in enumerate(traj.input_names):
        ax_u.step(t_u, traj.u[:, i], where="post", label=name)
    if input_limits is not None:
        for limit in input_limits:
            ax_u.axhline(float(np.max(limit)), color="k", ls=":", lw=1)
    ax_u.set_ylabel(f"rotor command ({input_unit})" if input_unit else "input")
    ax_u.set_xlabel("time (s)")
    for ax in (ax_pos, ax_att, ax_u):
        for k, ts in enumerate(traj.switch_times):
            ax.axvline(ts, color="gray", ls="--", lw=1, label="123<->121 switch" if k == 0 else None)
        if traj.sequence.size:
            ax.fill_between(traj.t, 0, 1, where=traj.sequence == "121", transform=ax.get_xaxis_transform(),
                            color="orange", alpha=0.12, label="121 sequence active")
        ax.legend(fontsize=8, loc="best")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Save atomically (`quadopt.fileio.save_figure`) and close the figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _save_atomic(fig, path)
    plt.close(fig)
    return path
