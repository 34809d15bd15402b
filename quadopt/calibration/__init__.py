"""Rotor calibration from bench data (seed §2.4, Figs. 2.6-2.9): read a CSV of pwm, rpm, thrust and
torque, fit the rotor constants with confidence intervals, compare with eq. 2.38, and write a
calibrated vehicle file. `synthetic` makes reproducible made-up bench data with a known truth."""

from .bench import COLUMNS, BenchData, CalibrationError, read_bench_csv, write_bench_csv
from .fit import Coefficient, LinearFit, fit_linear
from .model_file import calibrated_vehicle_data, write_calibrated_vehicle
from .rotor import RPM_MAPS, RotorCalibration, RpmMap, calibrate

__all__ = ["COLUMNS", "BenchData", "CalibrationError", "read_bench_csv", "write_bench_csv", "Coefficient",
           "LinearFit", "fit_linear", "calibrated_vehicle_data", "write_calibrated_vehicle", "RPM_MAPS",
           "RotorCalibration", "RpmMap", "calibrate"]
