"""`quadopt simulate --controller lqr`: the hover LQR recovering from a disturbance given on the
command line (a tilt and a position offset), in closed-loop simulation at a discrete rate."""

from __future__ import annotations

import json
import math
from pathlib import Path


def register_options(p) -> None:
    """Add the closed-loop options (--controller, --tilt-deg, --offset-m, --rate, ...) to the
    `quadopt simulate` parser `p`."""
    g = p.add_argument_group("closed loop (--controller lqr)")
    g.add_argument("--controller", default="none", choices=["none", "lqr"],
                   help="none: the scenario's input schedule; lqr: hover LQR recovering from --tilt-deg/--offset-m")
    g.add_argument("--tilt-deg", type=float, default=45.0, help="initial roll (deg, default 45)")
    g.add_argument("--offset-m", default="1,0,0", help="initial position X,Y,Z from the hover point (m, NED; "
                   "default 1,0,0)")
    g.add_argument("--rate", type=float, default=250.0, help="control rate (Hz, default 250)")
    g.add_argument("--duration", type=float, default=5.0, help="simulated time (s, default 5)")
    g.add_argument("--mass-scale", type=float, default=1.0, help="flown mass / file mass (default 1)")


def run_controller(args) -> int:
    """`quadopt simulate --controller lqr`: fly the hover LQR from --tilt-deg of roll and --offset-m
    (NED) off the hover point; writes trajectory.npz/.csv/.png to --out and returns the exit code."""
    import numpy as np

    from ..attitude import SINGULARITY_MARGIN_DEG
    from ..errors import QuadoptError
    from ..fileio import output_dir
    from ..lqr import Mismatch, closed_loop, hover_law, hover_lqr
    from ..scenario import load_scenario
    from .track import parse_vector

    scenario = load_scenario(args.scenario)
    model = scenario.model()
    kind = model.attitude_kind
    if kind.near_singularity(kind.level(), SINGULARITY_MARGIN_DEG):
        raise QuadoptError(f"{scenario.name}: --controller lqr needs an attitude kind regular at hover "
                           f"(euler123 or quaternion), not {model.attitude} (hover is its singularity)")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise QuadoptError(f"--duration: expected a time > 0 s, got {args.duration}")
    offset = parse_vector(args.offset_m, "--offset-m")
    mismatch = Mismatch(mass_scale=args.mass_scale)
    res, *_ = hover_lqr(model.vehicle, args.rate, attitude=model.attitude)
    x0 = model.x_hover(offset)
    tilt = np.array([math.radians(args.tilt_deg), 0.0, 0.0])
    i = model.index(kind.state_names[0])
    x0[i:i + kind.size] = np.asarray(kind.from_euler123(tilt), float).ravel()
    steps = round(args.duration * args.rate)
    out = output_dir(args.out or Path("results") / "simulate" / f"{scenario.name}-lqr")
    traj = closed_loop(model, hover_law(model, res.K), x0, steps / args.rate, args.rate, mismatch=mismatch,
                       compiled=not args.vm)
    traj.save(out / "trajectory.npz")
    traj.save(out / "trajectory.csv")
    import matplotlib

    if not args.show:
        matplotlib.use("Agg")  # files only: the CLI, not the library, picks the backend
    from ..plotting.simulation import plot_trajectory, save_figure

    fig = plot_trajectory(traj, f"{scenario.name}: hover LQR at {args.rate:g} Hz from {args.tilt_deg:g} deg roll, "
                          f"offset {list(offset)} m", input_limits=(model.u_lb, model.u_ub),
                          input_unit=model.input_units[0])
    if args.show:
        import matplotlib.pyplot as plt

        plt.show()
    png = save_figure(fig, out / "trajectory.png")
    pos_err = float(np.linalg.norm(traj.x[-1, :3]))
    att_err = float(np.degrees(np.abs(traj.euler123()[-1])).max())
    summary = {"scenario": scenario.name, "model": model.vehicle.name, "controller": "lqr", "rate_hz": args.rate,
               "steps": len(traj.t) - 1, "final_position_error_m": pos_err, "final_attitude_error_deg": att_err,
               "max_abs_input": float(np.abs(traj.u).max()), "output_dir": str(out)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{scenario.name}: hover LQR at {args.rate:g} Hz, {len(traj.t) - 1} steps, from {args.tilt_deg:g} deg roll "
              f"and offset {list(offset)} m: after {traj.t[-1]:g} s {pos_err:.4f} m and {att_err:.3f} deg from hover")
        print(f"wrote {out / 'trajectory.npz'}, {out / 'trajectory.csv'}, {png}")
    return 0 if np.all(np.isfinite(traj.x)) else 1
