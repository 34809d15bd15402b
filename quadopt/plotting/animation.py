"""A GIF of an optimal flight: the vehicle's arms and nose drawn at its attitude along the 3D path
(matplotlib's FuncAnimation and PillowWriter). NED is drawn with altitude up; the vehicle is drawn
larger than life (a share of the path's extent) so that its attitude can be read."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter

from ..fileio import atomic_write
from ..vehicle import load_vehicle
from .ocp import _equal_axes_3d, flight

VEHICLE_SCALE = 0.12  # drawn arm length / the path's largest extent


def animate_solution(sol, path: str | os.PathLike, frames: int = 30, fps: int = 15, dpi: int = 80) -> Path:
    """Write a GIF of `sol` (a `quadopt.ocp` Solution) to `path` atomically: the vehicle's arms (body
    FRD) and thrust axis drawn at the NED position, altitude up, in axes of m; `frames` samples evenly
    spaced in node index, `fps` frames per second. Returns the path."""
    path = Path(path)
    vehicle = load_vehicle(sol.model_file)
    arms = np.array([r.position_m for r in vehicle.rotors])  # body FRD, m
    arm = np.abs(arms).max()
    nose = np.array([[0.0, 0.0, 0.0], [1.5 * arm, 0.0, 0.0]])  # body x (forward)
    thrust = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -arm]])  # body -z: the thrust direction
    R = flight(sol).dcm()  # R_v^b per node
    P = np.column_stack([sol.X[:, 0], sol.X[:, 1], -sol.X[:, 2]])  # north, east, up
    extent = max(float(np.ptp(P, axis=0).max()), 1.0)
    scale = VEHICLE_SCALE * extent / max(float(arm), 1e-9)
    up = np.diag([1.0, 1.0, -1.0])  # NED -> north, east, up

    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*P.T, color="0.6", lw=1)
    _equal_axes_3d(ax, P)
    ax.set_xlabel("x north (m)")
    ax.set_ylabel("y east (m)")
    ax.set_zlabel("altitude -z (m)")
    arm_lines = [ax.plot([], [], [], color="tab:blue", lw=2)[0] for _ in arms]
    nose_line, = ax.plot([], [], [], color="tab:red", lw=2, label="nose (body x)")
    thrust_line, = ax.plot([], [], [], color="tab:green", lw=2, label="thrust (body -z)")
    ax.legend(loc="upper left", fontsize=7)
    title = ax.set_title("")
    indices = np.unique(np.linspace(0, len(sol.t) - 1, frames).round().astype(int))

    def draw(k):
        to_world = up @ R[k].T * scale  # body -> NED (R_v^b transposed) -> drawn axes
        for line, arm in zip(arm_lines, arms):
            seg = np.vstack([P[k], P[k] + to_world @ arm])
            line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
        for line, body in ((nose_line, nose), (thrust_line, thrust)):
            seg = P[k] + (to_world @ body.T).T
            line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
        title.set_text(f"{sol.problem}: t = {sol.t[k]:.2f} s")
        return [*arm_lines, nose_line, thrust_line, title]

    anim = FuncAnimation(fig, draw, frames=indices, blit=False)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".gif")
    os.close(fd)
    try:
        anim.save(tmp, writer=PillowWriter(fps=fps), dpi=dpi)
        atomic_write(path, Path(tmp).read_bytes())
    finally:
        os.unlink(tmp)
        plt.close(fig)
    return path
