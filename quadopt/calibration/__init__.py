"""Rotor calibration from bench data (seed §2.4, Figs. 2.6-2.9): read a CSV of pwm, rpm, thrust and
torque, fit the rotor constants with confidence intervals, compare with eq. 2.38, and write a
calibrated vehicle file. `synthetic` makes reproducible made-up bench data with a known truth."""

from pathlib import Path

from .bench import COLUMNS, BenchData, CalibrationError, read_bench_csv, write_bench_csv
from .fit import Coefficient, LinearFit, fit_linear
from .model_file import calibrated_vehicle_data, write_calibrated_vehicle
from .rotor import RPM_MAPS, RotorCalibration, RpmMap, calibrate

SAMPLE_BENCH = "bench/fpv250-synthetic.csv"


def sample_bench_path() -> Path:
    """The shipped synthetic bench file (models/bench/fpv250-synthetic.csv) in the first model folder
    that has it (see `quadopt.vehicle.models_dirs`)."""
    from ..vehicle import models_dirs

    for d in models_dirs():
        if (d / SAMPLE_BENCH).is_file():
            return d / SAMPLE_BENCH
    raise CalibrationError(f"{SAMPLE_BENCH}: not found in the model folders")


__all__ = ["SAMPLE_BENCH", "sample_bench_path", "COLUMNS", "BenchData", "CalibrationError", "read_bench_csv", "write_bench_csv", "Coefficient",
           "LinearFit", "fit_linear", "calibrated_vehicle_data", "write_calibrated_vehicle", "RPM_MAPS",
           "RotorCalibration", "RpmMap", "calibrate"]
