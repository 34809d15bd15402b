"""`quadopt track NAME|FILE|RESULT_DIR [...]`: fly a solved flight with TVLQR in closed-loop
simulation with model mismatch, against the open-loop replay of its inputs."""

from __future__ import annotations

import argparse

import json
import sys
from pathlib import Path


def register(sub) -> None:
    """Add `quadopt track` to the subcommands `sub`."""
    p = sub.add_parser("track", help="track a solved flight with TVLQR in closed-loop simulation",
                       description="Solve a problem (name or file), or read a `quadopt solve` result folder, and "
                                   "fly it with time-varying LQR at a discrete control rate on the nonlinear "
                                   "model with mismatch; the open-loop replay of the planned inputs is reported "
                                   "beside it. Writes summary.json, closed_loop.npz (and plots) to --out.",
                       epilog="examples:\n"
                              "  quadopt track hop --reserve 0.15 --mass-scale 1.1 --plot\n"
                              "      solve the hop with a 15 % thrust reserve, fly it 10 % heavier\n"
                              "  quadopt track results/solve/hop --wind-N 0,0.5,0 --motor-tau-s 0.02 --json\n"
                              "      a saved `quadopt solve` result, in a 0.5 N wind with a motor lag\n"
                              "  quadopt track circuit --reserve 0.15 --gate-margin 0.05\n"
                              "      plan every gate 5 cm inside its tolerance, room for the tracker\n\n"
                              "exit codes: 0 tracked (every waypoint passed in closed loop); 1 the solve failed or "
                              "the closed loop missed a waypoint; 2 bad input",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("flight", help="problem name, problem file (.toml) or result folder (with solution.npz)")
    p.add_argument("--rate", type=float, default=250.0, help="control rate in Hz (default 250)")
    p.add_argument("--mass-scale", type=float, default=1.0, help="flown mass / file mass (default 1)")
    p.add_argument("--inertia-scale", type=float, default=1.0, help="flown inertia / file inertia (default 1)")
    p.add_argument("--wind-N", default="0,0,0", help="constant wind force X,Y,Z in N, NED (default 0,0,0)")
    p.add_argument("--motor-tau-s", type=float, default=0.0, help="first-order motor lag in s (default 0: none)")
    p.add_argument("--reserve", type=float, default=None,
                   help="thrust reserve for the plan, replacing the problem's thrust_reserve (problems only)")
    p.add_argument("--gate-margin", type=float, default=None, metavar="M",
                   help="plan every waypoint pass M metres inside its tolerance_m (room for the tracker), "
                        "replacing the problem's gate_margin_m (waypoint problems only)")
    p.add_argument("--out", default=None, help="output folder (default results/track/NAME)")
    p.add_argument("--plot", action="store_true", help="write tracking_path/error/rotors.png")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.set_defaults(handler=_run)


def parse_vector(text: str, option: str, n: int = 3) -> tuple:
    """'X,Y,Z' -> a tuple of n floats (QuadoptError naming the option otherwise)."""
    import math

    from ..errors import QuadoptError
    try:
        v = tuple(float(s) for s in text.split(","))
    except ValueError:
        v = ()
    if len(v) != n or not all(math.isfinite(c) for c in v):
        raise QuadoptError(f"{option}: expected {n} comma-separated numbers, got {text!r}")
    return v


def _plan(args):
    """(plan, name, solve failure message or None)."""
    from ..errors import QuadoptError
    from ..lqr.tvlqr import load_plan, plan_from_solution
    from ..ocp.solve import build_problem
    from ..ocp.spec import load_problem

    path = Path(args.flight)
    if path.is_dir() or (path.suffix != ".toml" and (path / "solution.npz").exists()):
        for option, value in (("--reserve", args.reserve), ("--gate-margin", args.gate_margin)):
            if value is not None:
                raise QuadoptError(f"{option}: applies to a problem that is solved here, not to a result folder")
        return load_plan(path, waypoints_from_problem=True), None
    if path.suffix != ".toml" and ("/" in args.flight or args.flight.startswith(".")):
        raise QuadoptError(f"{path}: result folder not found")
    spec = load_problem(args.flight)
    if args.reserve is not None:
        if not 0 <= args.reserve < 0.5:
            raise QuadoptError(f"--reserve: expected a number in [0, 0.5), got {args.reserve}")
        spec = spec.with_changes(thrust_reserve=args.reserve)
    if args.gate_margin is not None:
        spec = _with_gate_margin(spec, args.gate_margin)
    sol = build_problem(spec, progress=not args.json).solve()
    if not sol.success:
        return None, f"{spec.name} not solved ({sol.return_status}); nothing to track"
    return plan_from_solution(sol), None


def _with_gate_margin(spec, margin_m: float):
    """`spec` planned with waypoint passes `margin_m` (m) inside their tolerance (QuadoptError naming
    --gate-margin if the problem has no waypoints or a tolerance leaves no room for it)."""
    import math

    from ..errors import QuadoptError
    from ..ocp.constraints import planning_margin_m

    if not spec.waypoints:
        raise QuadoptError(f"--gate-margin: applies to waypoint problems; {spec.name} has no [[waypoints]]")
    room_m = min(w.tolerance_m for w in spec.waypoints) - planning_margin_m(spec.with_changes(gate_margin_m=0.0))
    if not (math.isfinite(margin_m) and 0 <= margin_m < room_m):
        raise QuadoptError(f"--gate-margin: expected a margin in [0, {room_m:g}) m (the smallest waypoint "
                           f"tolerance_m less the re-simulation's margin), got {margin_m:g}")
    return spec.with_changes(gate_margin_m=margin_m)


def _run(args) -> int:
    import numpy as np

    from ..fileio import atomic_write, output_dir
    from ..lqr import Mismatch
    from ..lqr.tracking import track

    mismatch = Mismatch(args.mass_scale, args.inertia_scale, parse_vector(args.wind_N, "--wind-N"),
                        args.motor_tau_s)
    if not (np.isfinite(args.rate) and args.rate > 0):
        from ..errors import QuadoptError
        raise QuadoptError(f"--rate: expected a control rate > 0 Hz, got {args.rate}")
    plan, failure = _plan(args)
    if failure:
        print(f"error: {failure}", file=sys.stderr)
        return 1
    out = output_dir(args.out or Path("results") / "track" / plan.name)
    res = track(plan, args.rate, mismatch)
    summary = res.summary()
    summary["output_dir"] = str(out)
    atomic_write(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    res.closed.save(out / "closed_loop.npz")
    pngs = []
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")  # files only: the CLI, not the library, picks the backend
        from ..plotting.tracking import plot_tracking
        pngs = plot_tracking(res, out, f"{plan.name}, TVLQR at {args.rate:g} Hz, mass x{args.mass_scale:g}")
    c, o = summary["closed_loop"], summary["open_loop"]
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{plan.name}: tracked at {args.rate:g} Hz for {summary['duration_s']:.3f} s; mass x{args.mass_scale:g}, "
              f"inertia x{args.inertia_scale:g}, wind {list(mismatch.wind_N)} N, motor lag {args.motor_tau_s:g} s")
        for label, d in (("closed loop (TVLQR)", c), ("open loop (planned inputs)", o)):
            line = f"  {label}: largest deviation {d['max_deviation_m']:.4f} m, final {d['final_deviation_m']:.4f} m"
            if d["waypoints"]:
                line += f", waypoints passed {d['waypoints_passed']} of {d['waypoints']} (worst " \
                        f"{max(d['waypoint_passes_m']):.3f} m)"
            print(line)
        print(f"  wrote {out}/summary.json, closed_loop.npz" + (f", {len(pngs)} plots" if pngs else ""))
    if c["waypoints"] and c["waypoints_passed"] < c["waypoints"] or not np.all(np.isfinite(res.closed.x)):
        print(f"error: the closed loop did not fly {plan.name} (waypoints passed {c['waypoints_passed']} of "
              f"{c['waypoints']})", file=sys.stderr)
        return 1
    return 0
