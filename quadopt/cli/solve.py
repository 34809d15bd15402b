"""`quadopt solve NAME|FILE [...]` and `quadopt list [--json]`: optimal flights from problem files."""

from __future__ import annotations

import argparse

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
    "fatrop_stalled": "fatrop stopped printing iterations (it can loop inside one iteration) and was ended; "
                      "the saved point is the start guess: try --solver ipopt (the default solver does this "
                      "by itself)",
    "Stopped_Wandering": "IPOPT was stopped wandering (the stage lines say why) and the continuation from a "
                         "coarser grid did not solve either",
    "Waypoint_Missed_On_Resimulation": "the solver solved, but the path re-simulated from every node misses "
                                       "a waypoint (passes in summary.json): raise --intervals",
    "Resimulation_Error_Above_Tolerance": "the solver solved, but re-simulated from its node some interval "
                                          "ends farther from the next node than the tolerance: the grid does "
                                          "not resolve the flight; raise --intervals or the substeps",
}


def register(sub) -> None:
    """Add `quadopt solve` and `quadopt list` to the subcommands `sub`."""
    p = sub.add_parser("solve", help="solve a named optimal-control problem or a problem file",
                       description="Solve a named optimal-control problem (see `quadopt list`) or a problem "
                                   "file, re-simulate the optimal inputs with a fine integrator, and write "
                                   "solution.npz, states.csv, inputs.csv and summary.json (and plots).",
                       epilog="examples:\n"
                              "  quadopt solve hop --plot                minimum-time hop, plots in results/solve/hop\n"
                              "  quadopt solve circuit --solver ipopt --refine --json\n"
                              "  quadopt solve problems/flip.toml --intervals 80 --plot --animate\n\n"
                              "exit codes: 0 solved; 1 the solver failed (the reason is printed and the last "
                              "iterate saved); 2 bad input",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("problem", help="problem name (see `quadopt list`) or path to a .toml file")
    p.add_argument("--intervals", type=int, default=None,
                   help="number of shooting intervals N (default: the problem file's grid.intervals)")
    p.add_argument("--model", default=None, help="vehicle file (or name) replacing the problem's")
    # "auto" is quadopt.ocp.solve.DEFAULT_SOLVER (not imported here: --help stays fast; a test checks)
    p.add_argument("--solver", default="auto", choices=["auto", "ipopt", "fatrop"],
                   help="NLP solver (default auto: fatrop, or ipopt for waypoint flights and problems fatrop "
                        "cannot take; a fatrop failure is solved again by ipopt, with a notice; README, Solvers)")
    p.add_argument("--out", default=None, help="output folder (default: results/solve/STEM, STEM the problem "
                                               "file's name without .toml)")
    p.add_argument("--force", action="store_true",
                   help="replace a result in the output folder that another problem file wrote")
    p.add_argument("--plot", action="store_true", help="write PNG plots into the output folder")
    p.add_argument("--show", action="store_true", help="open the plots in a window")
    p.add_argument("--animate", action="store_true", help="write animation.gif: the vehicle's attitude along the path")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument("--refine", action="store_true",
                   help="when the re-simulation check fails, re-solve on a grid twice as fine (warm-started "
                        "from the interpolated solution) until it passes or --refine-rounds is reached")
    p.add_argument("--refine-rounds", type=int, default=3, metavar="R",
                   help="the most refinement rounds with --refine (default 3)")
    p.add_argument("--reallocate", type=int, default=None, metavar="R",
                   help="waypoint flights: the most rounds of re-allocating the nodes to the segments in "
                        "proportion to their solved durations, each re-solved warm-started (default "
                        "%(default)s: the strategy's own, quadopt.ocp.strategy.REALLOCATE_ROUNDS; 0 for none)")
    p.add_argument("--starts", type=int, default=1, metavar="K",
                   help="waypoint flights: solve from K guesses (headings turned by 90 deg, K <= 4) and keep the "
                        "best accepted flight (default 1)")
    p.set_defaults(handler=_solve)

    p = sub.add_parser("list", help="list the optimal-control problems",
                       epilog="examples:\n"
                              "  quadopt list                     name and description of every problem\n"
                              "  quadopt list --json              with files, models and shadowed files",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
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


# What a solve folder may hold without a `.quadopt-result.json` (written by an older quadopt).
SOLVE_FILES = ("solution.npz", "states.csv", "inputs.csv", "summary.json", "*.png", "animation.gif", "interrupted")
INTERRUPTED_DIR = "interrupted"


def _report_round(r, prob, sol) -> None:
    print(f"refine round {r}: N = {prob.tr.N}, {sol.status} ({sol.return_status}), max interval error "
          f"{sol.max_resimulation_error_m:.2e} m, objective {sol.objective:.6g}, {sol.iterations} iterations",
          file=sys.stderr, flush=True)


def _solve_flight(prob, args, progress: bool):
    from ..ocp.strategy import REALLOCATE_ROUNDS, solve_flight
    rounds = REALLOCATE_ROUNDS if args.reallocate is None else args.reallocate
    report = (lambda stage: print(stage.line(), file=sys.stderr, flush=True)) if progress else None
    return solve_flight(prob, reallocate=rounds, starts=args.starts, report=report)


def _solve(args) -> int:
    from ..errors import ProblemError
    from ..fileio import check_result_dir, result_set
    from ..interrupt import SolveInterrupted
    from ..ocp.acceptance import RESIM_TOL_M
    from ..ocp.solve import build_problem, solve_refined
    from ..ocp.spec import load_problem

    if args.refine_rounds < 0:
        raise ProblemError(f"--refine-rounds: expected an integer >= 0, got {args.refine_rounds}")
    if args.reallocate is not None and args.reallocate < 0:
        raise ProblemError(f"--reallocate: expected an integer >= 0, got {args.reallocate}")
    if not 1 <= args.starts <= 4:
        raise ProblemError(f"--starts: expected an integer from 1 to 4, got {args.starts}")
    spec = load_problem(args.problem)
    source = str(Path(spec.path).resolve())
    progress = not args.json
    prob = build_problem(spec, intervals=args.intervals, vehicle=args.model, solver=args.solver,
                         progress=True)
    # all input checked: now the folder, named after the problem file (see the README)
    out = Path(args.out or Path("results") / "solve" / Path(spec.path).stem)
    check_result_dir(out, source=source, force=args.force, known=SOLVE_FILES)
    if progress:
        print(f"solving {prob.spec.name}: N = {prob.spec.intervals}, {prob.spec.model} model, "
              f"{prob.tr.layout.n_w} variables, {prob.solver_name}", file=sys.stderr, flush=True)
    try:
        if args.refine:
            sol = solve_refined(prob, args.refine_rounds, _report_round)
        elif prob.plan is not None:  # a waypoint flight: the staged strategy
            sol = _solve_flight(prob, args, progress)
        else:
            sol = prob.solve()
    except SolveInterrupted as e:
        if e.solution is not None:
            _save_interrupted(e.solution, out, source)
        raise
    pngs = []
    try:
        with result_set(out, source=source, command="solve") as tmp:
            sol.save(tmp, as_dir=out)
            if args.plot or args.show or args.animate:
                if progress:
                    print(f"plotting {sol.problem}", file=sys.stderr, flush=True)
                pngs = _plot(sol, tmp, args)
    except KeyboardInterrupt:  # while writing or plotting: the set is discarded, the data kept aside
        _save_interrupted(sol, out, source)
        raise
    summary = sol.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{sol.problem}: {sol.status} ({sol.return_status}) after {sol.iterations} iterations "
              f"in {sol.solve_time_s:.3f} s ({sol.solver})")
        print(f"  final time {sol.final_time_s:.4f} s, energy {sol.energy_J:.2f} J, objective {sol.objective:.6g}")
        print(f"  re-simulation from every node: max error {sol.max_resimulation_error_m:.2e} m per interval "
              f"(tolerance {RESIM_TOL_M} m); open-loop drift from x0 {sol.open_loop_drift_m:.2e} m "
              f"(information, not a verdict)")
        if sol.passes:  # waypoint flights (quadopt.ocp.waypoints)
            n_ok = sum(p["passed"] for p in sol.passes)
            laps = ", ".join(f"{v:.4f}" for v in sol.lap_times_s[-1:])
            print(f"  waypoints passed in order on the node-restarted path: {n_ok} of {len(sol.passes)}"
                  + (f"; last lap {laps} s" if laps else ""))
        print(f"  wrote {out}/solution.npz, states.csv, inputs.csv, summary.json"
              + (f", {len(pngs)} plots" if pngs else ""))
    if not sol.success:
        why = _STATUS_HELP.get(sol.return_status, sol.return_status)
        print(f"error: {sol.problem} not solved: {why}; the last iterate is saved in {out}", file=sys.stderr)
        return 1
    return 0


def _plot(sol, folder, args) -> list:
    """The plots (and the animation) of `sol` written into `folder`."""
    try:
        import matplotlib

        if not args.show:
            matplotlib.use("Agg")  # files only: the CLI, not the library, picks the backend
        from ..plotting.ocp import plot_solution
        from ..plotting.animation import animate_solution
    except ImportError as e:  # Ctrl-C while a C extension (matplotlib's Agg) initialises
        cause = e.__cause__ or e.__context__
        if isinstance(cause, KeyboardInterrupt):
            raise KeyboardInterrupt from None
        raise
    pngs = plot_solution(sol, folder, show=args.show) if (args.plot or args.show) else []
    if args.animate:
        pngs.append(animate_solution(sol, Path(folder) / "animation.gif"))
    return pngs


def _save_interrupted(sol, out: Path, source: str) -> None:
    """The solve Ctrl-C stopped, saved as its own set in OUT/interrupted/; OUT's own set is kept."""
    from ..fileio import MARKER, atomic_write, read_marker, result_set
    from ..interrupt import INTERRUPTED_GUESS_STATUS

    where = out / INTERRUPTED_DIR
    out.mkdir(parents=True, exist_ok=True)
    if read_marker(out) is None and not any(p.name != INTERRUPTED_DIR for p in out.iterdir()):
        # a new folder: record whose it is, as an incomplete set (a complete one replaces it whole)
        atomic_write(out / MARKER,
                     (json.dumps({"command": "solve", "source": source, "complete": False}) + "\n").encode())
    with result_set(where, source=source, command="solve", complete=False) as tmp:
        sol.save(tmp, as_dir=where)
    if sol.return_status == INTERRUPTED_GUESS_STATUS:
        what = (f"{sol.solver} exposes no iterate mid-solve (it had run {sol.iterations} iterations), so the "
                f"start guess, not an iterate, is saved in")
    else:
        what = f"the last iterate ({sol.iterations} iterations, {sol.return_status}) is saved in"
    print(f"interrupted: {what} {where}/; any earlier result in {out}/ is unchanged", file=sys.stderr, flush=True)
