"""`quadopt sweep SWEEP.toml [--scheduler ADDRESS] [--workers N] [--out DIR]`: run a design sweep or
Monte-Carlo study on Dask (quadopt.sweep); thin: parse, load, call, report."""

from __future__ import annotations

import argparse

import sys

from ..errors import QuadoptError


def register(sub) -> None:
    """Add `quadopt sweep` to the subcommands `sub`."""
    p = sub.add_parser("sweep", help="run a parameter sweep on Dask (local cluster by default)",
                       epilog="examples:\n"
                              "  quadopt sweep hop-mass-tw --workers 2       problems/sweeps/hop-mass-tw.toml, local cluster\n"
                              "  quadopt sweep problems/sweeps/hop-monte-carlo.toml --scheduler tcp://10.0.0.5:8786",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", help="sweep file, or the name of one in problems/sweeps/")
    p.add_argument("--scheduler", default=None,
                   help="an existing Dask scheduler, tcp://host:8786 or tls://... (Dask's own configuration "
                        "and security settings apply); default: a local cluster on 127.0.0.1")
    p.add_argument("--workers", type=int, default=None, help="local cluster: worker processes (default: one per core)")
    p.add_argument("--out", default=None, help="output folder (default: results/sweep/NAME); a rerun resumes it")
    p.set_defaults(handler=_sweep)


def _sweep(args) -> int:
    try:
        import dask.distributed  # noqa: F401
        import pandas  # noqa: F401
    except ImportError:
        from ..sweep import EXTRA_HINT
        raise QuadoptError(EXTRA_HINT) from None
    import matplotlib

    matplotlib.use("Agg")  # files only: the CLI, not the library, picks the backend
    from ..fileio import output_dir
    from ..sweep import load_sweep, run
    if args.workers is not None and args.workers < 1:
        raise QuadoptError(f"--workers: expected an integer >= 1, got {args.workers}")
    if args.workers is not None and args.scheduler is not None:
        raise QuadoptError("--workers sizes the local cluster; an external --scheduler has its own workers")
    sweep = load_sweep(args.sweep)  # every sample validated before any task starts
    out = output_dir(args.out or f"results/sweep/{sweep.name}")
    from ..sweep.store import OK
    from ..sweep.tracking import PlanFailed
    try:
        table = run(sweep, out=out, scheduler=args.scheduler, workers=args.workers, progress_stream=sys.stderr)
    except PlanFailed as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    bad = int((~table["status"].isin(OK)).sum()) if len(table) else 0
    line = f"{len(table)} rows, {bad} not {'tracked' if sweep.tracking else 'solved'}"
    if sweep.tracking and len(table) and ({"max_deviation_m", "within_tolerance"} & set(table)):
        within = table["within_tolerance"] == 1 if "within_tolerance" in table else \
            table["max_deviation_m"] <= sweep.tracking["within_m"]
        line += f"; max deviation within {sweep.tracking['within_m']:g} m in {int(within.sum())} of {len(table)} samples"
    print(f"{line}; {out}")
    return 1 if bad else 0
