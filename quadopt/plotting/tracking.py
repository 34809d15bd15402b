"""Figures of a tracked flight: planned against flown path in 3D, tracking error against time, and
the rotor commands against their limits."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt  # the backend is the caller's choice (the CLI picks Agg)
import numpy as np

from ..fileio import save_figure


def _equal_3d(ax, P: np.ndarray) -> None:
    centre, half = P.mean(axis=0), max(np.ptp(P, axis=0).max() / 2, 0.5)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(-centre[2] - half, -centre[2] + half)


def plot_tracking(result, out_dir, title: str = "") -> list[Path]:
    """Write tracking_path.png, tracking_error.png, tracking_rotors.png for a TrackResult; altitude
    is -z (NED); rotor commands are in the plan's input kind with its limits dashed."""
    out = Path(out_dir)
    plan, closed, open_ = result.plan, result.closed, result.open
    files = []

    fig = plt.figure(figsize=(8, 7), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    for P, style, label in ((plan.x[:, :3], "k--", "planned"), (closed.x[:, :3], "b-", "flown, TVLQR"),
                            (open_.x[:, :3], "r:", "flown, open loop")):
        ax.plot(P[:, 0], P[:, 1], -P[:, 2], style, lw=1.2, label=label)
    for pos, _ in plan.waypoints:
        ax.scatter(pos[0], pos[1], -pos[2], color="g", s=20)
    ax.set_xlabel("north x (m)")
    ax.set_ylabel("east y (m)")
    ax.set_zlabel("altitude -z (m)")
    _equal_3d(ax, plan.x[:, :3])
    ax.legend(loc="upper left")
    ax.set_title(title)
    files.append(save_figure(fig, out / "tracking_path.png"))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
    ax.semilogy(closed.t, np.maximum(result.closed_deviation_m, 1e-6), label="TVLQR")
    ax.semilogy(open_.t[::max(1, (len(open_.t) - 1) // (len(plan.t) - 1))],
                np.maximum(result.open_deviation_m, 1e-6), "r:", label="open loop")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position error from the plan (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title)
    files.append(save_figure(fig, out / "tracking_error.png"))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
    m = plan.model
    for i in range(closed.u.shape[1]):
        ax.step(closed.t[:-1], closed.u[:, i], where="post", lw=0.8, label=m.input_names[i])
    for lim in (m.u_lb.min(), m.u_ub.max()):
        ax.axhline(lim, color="k", ls="--", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"command ({m.input_units[0]})")
    ax.legend(ncol=4, fontsize=8)
    ax.set_title((title + ": " if title else "") + "rotor commands and limits")
    files.append(save_figure(fig, out / "tracking_rotors.png"))
    plt.close(fig)
    return files
