"""`quadopt simulate NAME|FILE [--out DIR] [--show]`: run a scenario, write trajectory and plot."""

from __future__ import annotations

import argparse

import json
from pathlib import Path

from ..fileio import check_result_dir, result_set
from ..scenario import list_scenarios, load_scenario
from ..simulation import simulate
from .listing import each_loaded


def register(sub) -> None:
    """Add `quadopt simulate` (with the closed-loop options of `quadopt.cli.recover`) to the
    subcommands `sub`."""
    p = sub.add_parser("simulate", help="simulate a named scenario or a scenario file",
                       epilog="examples:\n"
                              "  quadopt simulate --list                        the scenarios\n"
                              "  quadopt simulate loop                          a pitch loop (results/simulate/loop)\n"
                              "  quadopt simulate hover-step --json\n"
                              "  quadopt simulate --controller lqr --tilt-deg 45 --offset-m 1,0,0 --mass-scale 1.15\n"
                              "      hover LQR recovering from a 45 deg roll, 1 m off, 15 % heavier",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", default="loop",
                   help="scenario name or .toml path (default: loop); `--list` shows the names")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit (a broken file is reported on stderr and skipped)")
    p.add_argument("--out", default=None, help="output folder (default: results/simulate/STEM, STEM the scenario "
                                               "file's name without .toml)")
    p.add_argument("--force", action="store_true",
                   help="replace a result in the output folder that another scenario file wrote")
    p.add_argument("--vm", action="store_true", help="run the loop in the casadi VM instead of compiled C")
    p.add_argument("--show", action="store_true", help="open the plot in a window")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    from .recover import register_options
    register_options(p)
    p.set_defaults(handler=_run)


def _run(args) -> int:
    if args.controller != "none":  # closed loop from a disturbance (quadopt/cli/recover.py)
        from .recover import run_controller
        return run_controller(args)
    if args.list:
        for name, _, scenario in each_loaded(list_scenarios(), load_scenario, "scenario"):
            print(f"{name:14s} {scenario.description}")
        return 0
    scenario = load_scenario(args.scenario)
    model = scenario.model()
    x0, inputs = scenario.x0(model), scenario.input_schedule(model)
    # input checked: now the folder, named after the scenario file, written as one set (see the README)
    out = Path(args.out or Path("results") / "simulate" / Path(scenario.path).stem)
    source = str(Path(scenario.path).resolve())
    check_result_dir(out, source=source, force=args.force, known=("trajectory.npz", "trajectory.csv", "trajectory.png"))
    traj = simulate(model, x0, scenario.duration_s, scenario.step_s, inputs=inputs, method=scenario.method,
                    substeps=scenario.substeps, switching=scenario.switching, compiled=not args.vm)
    import matplotlib

    if not args.show:
        matplotlib.use("Agg")  # files only: the CLI, not the library, picks the backend
    from ..plotting.simulation import plot_trajectory, save_figure

    with result_set(out, source=source, command="simulate") as tmp:
        traj.save(tmp / "trajectory.npz")
        traj.save(tmp / "trajectory.csv")
        fig = plot_trajectory(traj, f"{scenario.name}: {scenario.description}",
                              input_limits=(model.u_lb, model.u_ub), input_unit=model.input_units[0])
        if args.show:
            import matplotlib.pyplot as plt

            plt.show()
        save_figure(fig, tmp / "trajectory.png")
    png = out / "trajectory.png"
    summary = {"scenario": scenario.name, "model": model.vehicle.name, "steps": len(traj.t) - 1,
               "final_position_m": traj.x[-1, :3].tolist(), "switch_times_s": traj.switch_times.tolist(),
               "output_dir": str(out)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{scenario.name}: {len(traj.t) - 1} steps of {scenario.step_s} s, "
              f"{len(traj.switch_times)} Euler-sequence switches at {[round(float(t), 3) for t in traj.switch_times]} s")
        print(f"final position {traj.x[-1, :3].round(4).tolist()} m (NED)")
        print(f"wrote {out / 'trajectory.npz'}, {out / 'trajectory.csv'}, {png}")
    return 0
