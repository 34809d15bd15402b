"""`quadopt bench [NAME ...] [--json] [--repeat K]`: speed figures, each with its baseline run in the
same process. Benchmarks live in the library (`quadopt.bench_*` modules, a `BENCHMARKS` registry of
name -> function returning a list of figures {name, value, unit, note}); this is only the runner."""

from __future__ import annotations

import argparse

import importlib
import json
import sys

from ..errors import QuadoptError

BENCH_MODULES = ("quadopt.bench_codegen", "quadopt.bench_ocp", "quadopt.bench_waypoints", "quadopt.bench_sweep")


def registry() -> dict:
    """Benchmark name -> function, merged from the `BENCHMARKS` of every `BENCH_MODULES` module."""
    found = {}
    for name in BENCH_MODULES:
        found.update(importlib.import_module(name).BENCHMARKS)
    return found


def register(sub) -> None:
    """Add `quadopt bench` to the subcommands `sub`."""
    p = sub.add_parser("bench", help="measure speed (medians, ratios against an in-process baseline)",
                       epilog="examples:\n"
                              "  quadopt bench --list             the benchmarks and what each measures\n"
                              "  quadopt bench hop                minimum-time hop against the plain-Opti baseline\n"
                              "  quadopt bench host-sim --json    one JSON object with every figure",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("names", nargs="*", help="benchmarks to run (default: all); --list shows them")
    p.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    p.add_argument("--json", action="store_true", help="print one JSON object with every figure")
    p.set_defaults(handler=_run)


def _run(args) -> int:
    benchmarks = registry()
    if args.list:
        for name, fn in benchmarks.items():
            print(f"{name:18s} {(fn.__doc__ or '').strip().splitlines()[0] if fn.__doc__ else ''}")
        return 0
    names = args.names or list(benchmarks)
    unknown = [n for n in names if n not in benchmarks]
    if unknown:
        raise QuadoptError(f"unknown benchmark '{unknown[0]}'; valid: {', '.join(benchmarks)}")
    results = {}
    for name in names:
        if not args.json:
            print(f"[{name}] running...", file=sys.stderr, flush=True)
        figures = benchmarks[name]()
        results[name] = figures
        if not args.json:
            for f in figures:
                value = f["value"]
                shown = "n/a" if value is None else (f"{value:.4g}" if isinstance(value, float) else str(value))
                print(f"  {f['name']:44s} {shown:>12s} {f.get('unit', ''):10s} {f.get('note', '')}")
    if args.json:
        print(json.dumps(results, indent=2))
    return 0
