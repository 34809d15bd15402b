"""The `quadopt` command: a thin layer that parses, loads, calls the library and writes results.

Each sub-command lives in its own module with `register(subparsers)`; the module's handler returns
an exit code. User mistakes (QuadoptError) print one line `error: ...` and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..errors import QuadoptError

# Sub-command modules, in the order `quadopt --help` lists them.
COMMAND_MODULES = ("models", "simulate", "solve", "track", "lqr", "export", "calibrate", "sweep", "bench",
                   "cache")


DESCRIPTION = ("quadopt: quadrotor models, simulation, C export and optimal flights from one CasADi model. "
               "Run `quadopt COMMAND --help` for a command's options.")
EPILOG = """examples:
  quadopt models                                   list the vehicle files
  quadopt model show fpv250                        parameters with provenance, hover thrust/rpm/pwm
  quadopt simulate loop                            a pitch loop through 90 deg (results/simulate/loop)
  quadopt list                                     the optimal-control problems
  quadopt solve hop --plot                         minimum-time hop, plots in results/solve/hop
  quadopt solve flip --plot --animate              ... and a GIF of the attitude along the path
  quadopt export-c --model fpv250 --target stm32f4 --out build/fpv250_c
  quadopt calibrate models/bench/fpv250-synthetic.csv --model fpv250 --out models/fpv250-calibrated.toml
  quadopt bench hop                                speed against an in-process baseline
  quadopt cache info                               the compiled-C cache on this machine

exit codes: 0 success, 1 the solver or simulation failed (reason printed), 2 bad input"""


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one line, like every other user mistake (exit 2)."""

    def error(self, message):
        self.exit(2, f"error: {message} (see `{self.prog} --help`)\n")


def _version() -> str:
    """`quadopt X (casadi Y, python Z)`: the versions that decide the numbers and the compiled code."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    from .. import __version__
    try:
        casadi = version("casadi")
    except PackageNotFoundError:
        casadi = "not installed"
    return f"quadopt {__version__} (casadi {casadi}, python {platform.python_version()})"


def build_parser() -> argparse.ArgumentParser:
    """The `quadopt` argument parser: one subcommand per module in `COMMAND_MODULES`."""
    parser = _Parser(prog="quadopt", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f".{name}", __name__).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run `quadopt ARGV...` (default: sys.argv); returns the exit code: 0 done, 1 solver failure,
    2 bad input (a one-line `error:` message, no traceback), 130 Ctrl-C."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except QuadoptError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except MemoryError:  # the size checks (quadopt.limits) estimate; this is the backstop
        print("error: out of memory; see the README's resource limits", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        sys.stdout = open(os.devnull, "w")
        return 0


if __name__ == "__main__":
    sys.exit(main())
