"""`quadopt solve NAME|FILE [...]` and `quadopt list [--json]`: optimal flights from problem files."""

from __future__ import annotations

import json
import sys
from pathlib import Path


_STATUS_HELP = {
    "Maximum_Iterations_Exceeded": "IPOPT hit its iteration limit",
    "Infeasible_Problem_Detected": "IPOPT found the problem locally infeasible (conflicting bounds or "
                                   "conditions the vehicle cannot meet?)",
    "Restoration_Failed": "IPOPT could not restore feasibility from the current point",
    "Search_Direction_Becomes_Too_Small": "IPOPT stopped making progress",
    "Invalid_Number_Detected": "a function returned NaN or Inf",
    "User_Requested_Stop": "the solve was interrupted",
    "Waypoint_Missed_On_Resimulation": "IPOPT solved, but the re-simulated path misses a waypoint "
                                       "(passes in summary.json); the grid is probably too coarse for the "
                                       "re-simulation to follow the NLP: raise --intervals",
}


def register(sub) -> None:
    p = sub.add_parser("solve", help="solve a named optimal-control problem or a problem file",
                       description="Solve a named optimal-control problem (see `quadopt list`) or a problem "
                                   "file, re-simulate the optimal inputs with a fine integrator, and write "
                                   "solution.npz, states.csv, inputs.csv and summary.json (and plots).",
                       epilog="exit codes: 0 solved; 1 the solver failed (the reason is printed and the last "
                              "iterate saved); 2 bad input")
    p.add_argument("problem", help="problem name (see `quadopt list`) or path to a .toml file")
    p.add_argument("--intervals", type=int, default=None,
                   help="number of shooting intervals N (default: the problem file's grid.intervals)")
    p.add_argument("--model", default=None, help="vehicle file (or name) replacing the problem's")
    p.add_argument("--solver", default="ipopt", choices=["ipopt", "fatrop"], help="NLP solver (default ipopt; fatrop for problems without waypoints)")
    p.add_argument("--out", default=None, help="output folder (default: results/solve/NAME)")
    p.add_argument("--plot", action="store_true", help="write PNG plots into the output folder")
    p.add_argument("--show", action="store_true", help="open the plots in a window")
    p.add_argument("--animate", action="store_true", help="write animation.gif: the vehicle's attitude along the path")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.set_defaults(handler=_solve)

    p = sub.add_parser("list", help="list the optimal-control problems")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object name -> {description, file, attitude, model (the same, its version-1 name), shadows "
                        "(files of the same name later in the search path)}; a broken file gives "
                        "{file, error, broken: true}")
    p.set_defaults(handler=_list)


def _list(args) -> int:
    """Every problem in the search path; a broken file is reported on its own line (stderr) and
    skipped, a name found in several folders is marked with the files it shadows."""
    from ..errors import QuadoptError
    from ..ocp.spec import list_problem_files, load_problem

    found, broken = {}, {}
    for name, (path, *shadowed) in list_problem_files().items():
        try:
            spec = load_problem(path)
        except QuadoptError as e:
            broken[name] = {"file": str(path), "error": str(e)}
            continue
        found[name] = {"description": spec.description, "file": str(path), "attitude": spec.attitude,
                       "model": spec.attitude,
                       "shadows": [str(p) for p in shadowed]}
    if args.json:
        print(json.dumps({**found, **{n: {**b, "broken": True} for n, b in broken.items()}}, indent=2))
    else:
        for name, info in found.items():
            mark = f"  [{info['file']} shadows {', '.join(info['shadows'])}]" if info["shadows"] else ""
            print(f"{name:12s} {info['description']}{mark}")
    for name, info in broken.items():
        print(f"warning: problem '{name}' skipped: {info['error']}", file=sys.stderr)
    return 0


def _solve(args) -> int:
    from ..fileio import output_dir
    from ..ocp.solution import RESIM_WARN_M
    from ..ocp.solve import build_problem
    from ..ocp.spec import load_problem

    spec = load_problem(args.problem)
    progress = not args.json
    prob = build_problem(spec, intervals=args.intervals, vehicle=args.model, solver=args.solver,
                         progress=True)
    out = output_dir(args.out or Path("results") / "solve" / spec.name)  # all input checked: now the folder
    if progress:
        print(f"solving {prob.spec.name}: N = {prob.spec.intervals}, {prob.spec.model} model, "
              f"{prob.tr.layout.n_w} variables", file=sys.stderr)
    sol = prob.solve()
    sol.save(out)
    pngs = []
    if args.plot or args.show or args.animate:
        import matplotlib

        if not args.show:
            matplotlib.use("Agg")  # files only: the CLI, not the library, picks the backend
    if args.plot or args.show:
        from ..plotting.ocp import plot_solution
        pngs = plot_solution(sol, out, show=args.show)
    if args.animate:
        from ..plotting.animation import animate_solution
        pngs.append(animate_solution(sol, out / "animation.gif"))
    summary = sol.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{sol.problem}: {sol.status} ({sol.return_status}) after {sol.iterations} iterations "
              f"in {sol.solve_time_s:.3f} s")
        print(f"  final time {sol.final_time_s:.4f} s, energy {sol.energy_J:.2f} J, objective {sol.objective:.6g}")
        print(f"  re-simulation: max position error {sol.max_resimulation_error_m:.2e} m")
        if sol.success and sol.max_resimulation_error_m > RESIM_WARN_M:
            print(f"warning: the re-simulated flight departs from the NLP path by more than "
                  f"{RESIM_WARN_M} m: refine the grid (--intervals) or the substeps", file=sys.stderr)
        if getattr(sol, "passes", None):  # waypoint flights (quadopt.ocp.waypoints)
            n_ok = sum(p["passed"] for p in sol.passes)
            laps = ", ".join(f"{v:.4f}" for v in sol.lap_times_s[-1:])
            print(f"  waypoints passed in order on the re-simulated path: {n_ok} of {len(sol.passes)}"
                  + (f"; last lap {laps} s" if laps else ""))
        print(f"  wrote {out}/solution.npz, states.csv, inputs.csv, summary.json"
              + (f", {len(pngs)} plots" if pngs else ""))
    if not sol.success:
        why = _STATUS_HELP.get(sol.return_status, sol.return_status)
        print(f"error: {sol.problem} not solved: {why}; the last iterate is saved in {out}", file=sys.stderr)
        return 1
    return 0
