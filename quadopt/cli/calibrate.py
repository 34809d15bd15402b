"""`quadopt calibrate BENCH.csv --model NAME|FILE --out FILE.toml`: rotor constants from bench data."""

from __future__ import annotations

import json
import sys
from pathlib import Path

EXAMPLE = """example:
  quadopt calibrate models/bench/fpv250-synthetic.csv --model fpv250 --out models/fpv250-calibrated.toml

The CSV header names its columns: pwm_us, rpm, thrust_N, torque_N_m (rpm and at least one other;
`#` lines are comments). Fits T = c w^2 and Q = a w^2 through the origin, rpm against pwm (affine,
or quadratic above a dead band), compares c with eq. 2.38 for the model's propeller, prints each
coefficient with its 95 % confidence interval, writes the calibrated vehicle file and the plots
of the seed's Figs. 2.6-2.9 with residuals."""


def register(sub) -> None:
    """Add `quadopt calibrate` to the subcommands `sub`."""
    import argparse

    p = sub.add_parser("calibrate", help="fit rotor constants to bench data and write a calibrated vehicle file",
                       description="Fit a rotor's thrust, torque and rpm-pwm constants to bench data.",
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bench", help="bench CSV with columns pwm_us, rpm, thrust_N, torque_N_m (a subset will do)")
    p.add_argument("--model", required=True, help="vehicle name (see `quadopt models`) or .toml file whose "
                                                  "propeller and motor the bench measured")
    p.add_argument("--out", required=True, help="the calibrated vehicle file to write (.toml)")
    p.add_argument("--rpm-map", default="auto", choices=["auto", "affine", "quadratic"],
                   help="rpm-pwm map above the dead band (default auto: quadratic when its curvature is "
                        "significant at 95 %%, else affine)")
    p.add_argument("--plots", default=None, help="folder for the figures (default results/calibrate/NAME)")
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument("--json", action="store_true", help="print the fit report as one JSON object")
    p.set_defaults(handler=_run)


def _run(args) -> int:
    from ..calibration import calibrate, read_bench_csv, write_calibrated_vehicle
    from ..fileio import output_dir
    from ..vehicle import load_vehicle

    vehicle = load_vehicle(args.model)
    cal = calibrate(read_bench_csv(args.bench), vehicle, rpm_map=args.rpm_map)
    folder = None if args.no_plots else output_dir(args.plots or Path("results") / "calibrate" / Path(args.out).stem,
                                                   "--plots")  # checked before anything is written
    out = write_calibrated_vehicle(cal, args.out)
    report = cal.report()
    report["output"] = str(out)
    if folder is not None:
        import matplotlib

        matplotlib.use("Agg")  # files only: the CLI, not the library, picks the backend
        from ..fileio import save_figure
        from ..plotting.calibration import calibration_figures

        report["plots"] = [str(save_figure(fig, folder / f"{name}.png"))
                           for name, fig in calibration_figures(cal).items()]
    for note in cal.notes:
        print(f"note: {args.bench}: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{args.bench}: {report['rows']} rows, vehicle {vehicle.name}")
    for name, c in report["coefficients"].items():
        print(f"  {name:20s} {c['value']:12.6g} {c['unit']:14s} +- {c['std_error']:.3g} (1 sd), "
              f"{c['ci_level']:.0%} CI [{c['ci_low']:.6g}, {c['ci_high']:.6g}]")
    for name, r in report["residual_std"].items():
        print(f"  residual std of the {name} fit: {r['value']:.3g} {r['unit']}")
    if "rpm_map" in report and report["rpm_map"]["dead_band_edge_us"] is not None:
        print(f"  dead band: the rotor turns above {report['rpm_map']['dead_band_edge_us']:.1f} us "
              f"({report['rpm_map']['kind']} rpm map)")
    if "eq238" in report:
        e = report["eq238"]
        print(f"  eq. 2.38 for the {vehicle.propeller_diameter_in:g}x{vehicle.propeller_pitch_in:g} in propeller: "
              f"c = {e['c']:.6g} {e['unit']}; fit / eq. 2.38 = {e['fit_over_eq238']:.4f} "
              f"({'inside' if e['ci_covers_eq238'] else 'outside'} the fit's interval), "
              f"rms thrust residual of eq. 2.38 {e['rms_residual_N']:.3g} N")
    print(f"wrote {out}" + (f" and {len(report['plots'])} plots in {Path(report['plots'][0]).parent}"
                            if report.get("plots") else ""))
    return 0
