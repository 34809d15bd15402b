"""`quadopt export-c --model NAME|FILE --target stm32f4|host --out DIR [--precision P] [--substeps M]`:
write the C99 export of a vehicle's model (quadopt.export.export_model) and say how to build it."""

from __future__ import annotations

import argparse

from pathlib import Path

from ..errors import QuadoptError
from ..dynamics import build_model
from ..export import ATTITUDES, DEFAULT_PRECISION, PARAMETERS, export_model
from ..export_lqr import CONTROLLERS, DEFAULT_RATE_HZ
from ..fileio import MARKER, check_result_dir, result_set
from ..integrators import discretise
from ..limits import fmt_bytes
from ..vehicle import load_vehicle


def register(sub) -> None:
    """Add `quadopt export-c` to the subcommands `sub`."""
    p = sub.add_parser("export-c", help="write the C99 export of a model (STM32F4 float, or host double)",
                       description="Write the C99 export of a vehicle's model (allocation, mixer, pwm map, "
                                   "dynamics and an RK4 step; float for the STM32F4, double for the host) "
                                   "with a Makefile, headers and a README, and say how to build it.",
                       epilog="examples:\n"
                              "  quadopt export-c --model fpv250 --out build/fpv250_c\n"
                              "      STM32F4 float package; then `make -C build/fpv250_c qemu` runs its loop on QEMU\n"
                              "  quadopt export-c --model fpv250 --controller lqr --rate 500 --out build/fpv250_lqr\n"
                              "      the hover LQR at 500 Hz in the loop (state -> wrench -> desaturation -> pwm)\n"
                              "  quadopt export-c --model fpv250 --target host --attitude quaternion --out build/fpv250_host\n"
                              "  quadopt export-c --track results/hop --out build/hop_c\n"
                              "      the TVLQR tracker of a solved flight (tables + track_step); `make qemu` flies it",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=None, help="vehicle name (see `quadopt models`) or path to a .toml file "
                   "(required unless --track gives the plan's)")
    p.add_argument("--target", choices=tuple(DEFAULT_PRECISION), default="stm32f4",
                   help="stm32f4 (Cortex-M4F, arm-none-eabi-gcc) or host (gcc); default stm32f4")
    p.add_argument("--out", required=True, help="output folder, written as one set: a previous export in it is "
                                                "replaced whole (build products included)")
    p.add_argument("--force", action="store_true",
                   help="replace an export in the output folder made from another vehicle file")
    p.add_argument("--precision", choices=("float", "double"), default=None,
                   help="default: float for stm32f4, double for host")
    p.add_argument("--substeps", type=int, default=1, help="RK4 substeps per step call (default 1)")
    p.add_argument("--attitude", choices=ATTITUDES, default=None,
                   help="euler123 (default, or the plan's with --track; status SINGULAR near theta = +-90 deg) "
                        "or quaternion (renormalised inside the step)")
    p.add_argument("--parameters", choices=PARAMETERS, default="baked",
                   help="baked (default: the vehicle's numbers as constants) or runtime (mass, inertia, torque "
                        "and thrust coefficients from a const struct passed to each call)")
    p.add_argument("--controller", choices=CONTROLLERS, default=None,
                   help="lqr: add <pkg>_lqr_hover, the hover LQR (state error -> wrench -> prioritised "
                        "desaturation -> rotor thrust -> pwm, K baked in)")
    p.add_argument("--track", default=None, metavar="RESULT_DIR",
                   help="a `quadopt solve` result folder: add <pkg>_track_step, its TVLQR schedule as const tables "
                        "(state error -> wrench -> desaturation -> pwm); the example firmware flies it")
    p.add_argument("--track-every", type=int, default=None, metavar="N",
                   help="a knot of the reference x*, u* every N control steps, linear in between (default: 1 "
                        "if the full-rate tables fit the 128 KiB flash budget, else the finest that fits)")
    p.add_argument("--gain-every", type=int, default=None, metavar="M",
                   help="a knot of the gain K every M control steps (default: N with --track-every, else 1 "
                        "if the full-rate tables fit, else 16)")
    p.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ,
                   help=f"control rate (Hz) the LQR and the tracker are designed for (default {DEFAULT_RATE_HZ:g})")
    p.add_argument("--no-cost", action="store_true",
                   help="skip measuring the instruction counts on the emulated STM32F405 (about 5 s; the "
                        "package README then says how to measure them)")
    p.set_defaults(handler=_run)


# The RK4 step is unrolled over its substeps (about 650 casadi instructions each for the fpv250).
# Measured: the export with --substeps 10 (about 6,700 instructions in all) is 45 kB of Cortex-M4F code
# (arm-none-eabi-size), 6.7 bytes per instruction, so 150,000 instructions fill the 1 MB flash of an
# STM32F405/407; gcc's time also grows faster than linearly with a function's size.
MAX_STEP_INSTRUCTIONS = 150_000
# What an export folder may hold without a `.quadopt-result.json` (written by an older quadopt, maybe built).
EXPORT_FILES = ("Makefile", "README.md", "include", "src", "example", "firmware", "lib*.a")


def _run(args) -> int:
    if args.substeps < 1:
        raise QuadoptError(f"--substeps must be >= 1, got {args.substeps}")
    if not (args.rate > 0 and args.rate < float("inf")):
        raise QuadoptError(f"--rate must be a positive number of Hz, got {args.rate:g}")
    plan = None
    if args.track is not None:  # a bad result folder is reported before any folder is created
        from ..lqr.tvlqr import load_plan
        plan = load_plan(args.track)
        args.model = args.model or plan.model.vehicle.path
        args.attitude = args.attitude or plan.model.attitude
        for opt, v in (("--track-every", args.track_every), ("--gain-every", args.gain_every)):
            if v is not None and v < 1:
                raise QuadoptError(f"{opt} must be >= 1 control steps, got {v}")
    if args.model is None:
        raise QuadoptError("--model is required (or --track RESULT_DIR, whose plan names the vehicle)")
    args.attitude = args.attitude or "euler123"
    vehicle = load_vehicle(args.model)  # a bad vehicle is reported before any folder is created
    if plan is not None:
        from ..export_track import plan_for
        plan_for(plan, vehicle, args.attitude)
    one = discretise(build_model(vehicle, args.attitude, "thrust").f, "rk4", 1).n_instructions()
    if one * args.substeps > MAX_STEP_INSTRUCTIONS:
        raise QuadoptError(f"--substeps {args.substeps}: the unrolled step would be about {one * args.substeps:.3g} "
                           f"instructions (~{fmt_bytes(6.7 * one * args.substeps)} of Cortex-M4F code), more than "
                           f"the limit of {MAX_STEP_INSTRUCTIONS} (1 MB of STM32F4 flash): at most "
                           f"{MAX_STEP_INSTRUCTIONS // one} substeps; call the step more often instead")
    # the package is written as one set (quadopt.fileio.result_set): a rerun leaves nothing of the
    # previous export (nor its build products) beside it, an interrupted one leaves the previous whole
    out, source = Path(args.out), str(Path(vehicle.path).resolve())
    check_result_dir(out, source=source, force=args.force, known=EXPORT_FILES)
    with result_set(out, source=source, command="export-c") as tmp:
        pkg = export_model(args.model, tmp, target=args.target, precision=args.precision, substeps=args.substeps,
                           attitude=args.attitude, parameters=args.parameters,
                           measure_cost=False if args.no_cost else None, controller=args.controller,
                           controller_rate_hz=args.rate, track=plan, track_every=args.track_every,
                           track_gain_every=args.gain_every)
        files = sorted(p.relative_to(tmp) for p in tmp.rglob("*") if p.is_file() and p.name != MARKER)
    print(f"wrote {pkg.package_name} ({args.attitude}, {pkg.precision} precision, target {pkg.target}) to {out}/:")
    for f in files:
        print(f"  {f}")
    print("functions: " + ", ".join(s.c_name for s in pkg.symbols) + f"  (docs: {out}/README.md, include/*.h)")
    cc = "gcc" if pkg.target == "host" else "arm-none-eabi-gcc"
    print(f"build:  make -C {out}        # -> {out}/lib{pkg.package_name}.a with {cc}; "
          f"`make -C {out} example` builds example/main")
    return 0
