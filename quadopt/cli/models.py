"""`quadopt models` and `quadopt model show NAME|FILE [--json]`."""

from __future__ import annotations

import argparse

import json
import sys

from ..vehicle import list_vehicles, load_vehicle
from ..vehicle_report import vehicle_report
from .listing import each_loaded


def register(sub) -> None:
    """Add `quadopt models` and `quadopt model show` to the subcommands `sub`."""
    p = sub.add_parser("models", help="list the vehicle files (a broken file is reported on stderr and skipped)",
                       epilog="examples:\n"
                              "  quadopt models                   name and file of every vehicle\n"
                              "  quadopt models --json            the same as a JSON object",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="print a JSON object name -> file")
    p.set_defaults(handler=_list)

    p = sub.add_parser("model", help="inspect a vehicle",
                       epilog="example:\n  quadopt model show fpv250        parameters with provenance, hover thrust/rpm/pwm",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = actions.add_parser("show", help="print parameters and derived figures",
                              epilog="examples:\n"
                                     "  quadopt model show fpv250\n"
                                     "  quadopt model show models/fpv250.toml --json",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    show.add_argument("vehicle", help="vehicle name (see `quadopt models`) or path to a .toml file")
    show.add_argument("--json", action="store_true", help="machine-readable output")
    show.set_defaults(handler=_show)


def _list(args) -> int:
    found = list_vehicles()
    if args.json:
        print(json.dumps({name: str(path) for name, path in found.items()}, indent=2))
        return 0
    for name, path, vehicle in each_loaded(found, load_vehicle, "vehicle"):
        print(f"{name:12s} {vehicle.description}  ({path})")
    return 0


def _show(args) -> int:
    report = vehicle_report(load_vehicle(args.vehicle))
    for warning in report["warnings"]:  # stderr in both modes; --json also carries them in "warnings"
        print(f"warning: {report['file']}: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{report['name']}: {report['description']}")
    print(f"  file: {report['file']}")
    print("  parameters:")
    for key, entry in report["parameters"].items():
        print(f"    {key:32s} {entry['value']!s:40s} {entry['source']}")
    print("  derived:")
    for key, value in report["derived"].items():
        note = report["out_of_range"].get(key)
        shown = "n/a" if value is None else f"{value:.6g}"
        print(f"    {key:32s} {shown}" + (f"  <- {note}" if note else ""))
    return 0
