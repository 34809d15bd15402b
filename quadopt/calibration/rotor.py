"""Fit a rotor's constants to bench data (seed §2.4, Figs. 2.6-2.9).

- thrust against rotor speed, through the origin: T = c w^2 (N, w in rad/s), the seed's c (eq. 2.36);
- torque likewise: Q = a w^2 (N·m); the vehicle file keeps a / c as `motor.torque_to_thrust_m`;
- rpm against pwm: affine, or quadratic, above a dead band where the rotor stands (rpm = 0);
- thrust and torque against pwm by composing the two (Figs. 2.8, 2.9).

The thrust fit is compared with the dynamic thrust formula, eq. 2.38 (`quadopt.propulsion`), for the
propeller of the vehicle file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import propulsion
from ..vehicle import Vehicle
from .bench import BenchData, CalibrationError
from .fit import Coefficient, LinearFit, derived, fit_linear

RAD_S_PER_RPM = 1.0 / propulsion.RPM_PER_RAD_S
RPM_MAPS = ("auto", "affine", "quadratic")
NOISE_SIGMAS = 4.0  # a reading this many noise deviations below zero is negative, not noise


@dataclass(frozen=True)
class RpmMap:
    """rpm = r0 + s (pwm - pwm_ref) [+ k2 (pwm - pwm_ref)^2] above the dead band, 0 below its edge."""

    fit: LinearFit
    pwm_ref_us: float
    dead_band_edge_us: float | None  # pwm where the fitted map reaches 0 rpm; None: not in the data range
    kind: str

    def rpm(self, pwm_us):
        """Rotor speed (rpm) at `pwm_us` (us) from the fitted map, 0 in the dead band."""
        d = np.asarray(pwm_us, float) - self.pwm_ref_us
        rpm = sum(b * d**i for i, b in enumerate(self.fit.beta))
        return np.maximum(rpm, 0.0)

    @property
    def curvature_rpm_per_us2(self) -> float:
        """The quadratic term (rpm/us^2); 0 for an affine map."""
        return float(self.fit.beta[2]) if self.kind == "quadratic" else 0.0


@dataclass(frozen=True)
class RotorCalibration:
    """Everything fitted from one bench file for one vehicle file: thrust T = c w^2 (c in N/(rad/s)^2),
    torque Q = a w^2 (a in N·m/(rad/s)^2), their ratio a / c (m) and the rpm-pwm map (rpm against us);
    units also in each Coefficient."""

    bench: BenchData
    vehicle: Vehicle
    thrust: LinearFit | None  # coefficient "c" (N/(rad/s)^2)
    torque: LinearFit | None  # coefficient "a" (N·m/(rad/s)^2)
    rpm_map: RpmMap | None
    torque_to_thrust: Coefficient | None  # a / c (m)
    notes: tuple[str, ...] = field(default=())

    @property
    def c_eq238(self) -> float:
        """Eq. 2.38's static c (N/(rad/s)^2) for the vehicle's propeller."""
        return propulsion.eq238_thrust_coeff_N_per_rpm2(self.vehicle) * propulsion.RPM_PER_RAD_S**2

    def thrust_from_rpm(self, rpm):
        """Fitted thrust (N) at `rpm`."""
        return self.thrust.beta[0] * (np.asarray(rpm, float) * RAD_S_PER_RPM) ** 2

    def torque_from_rpm(self, rpm):
        """Fitted torque (N·m) at `rpm` (from a, or from kappa c when only thrust was measured)."""
        a = self.torque.beta[0] if self.torque is not None else self.torque_to_thrust.value * self.thrust.beta[0]
        return a * (np.asarray(rpm, float) * RAD_S_PER_RPM) ** 2

    def eq238_thrust_N(self, rpm):
        """Eq. 2.38 at zero airspeed for the vehicle's propeller (N)."""
        return propulsion.dynamic_thrust_N(np.asarray(rpm, float), self.vehicle.propeller_diameter_in,
                                           self.vehicle.propeller_pitch_in)

    def report(self) -> dict:
        """A JSON-ready summary: coefficients with their intervals (each with its unit), residual
        standard deviations (N, N*m), the eq. 2.38 comparison."""
        out: dict = {"bench": self.bench.path, "vehicle": self.vehicle.path, "rows": self.bench.n_rows,
                     "coefficients": {}, "residual_std": {}, "notes": list(self.notes)}
        for fit, unit in ((self.thrust, "N"), (self.torque, "N*m")):
            if fit is not None:
                for c in fit.coefficients:
                    out["coefficients"][c.name] = c.as_dict()
                out["residual_std"][fit.coefficients[0].name] = {"value": fit.residual_std, "unit": unit}
        if self.torque_to_thrust is not None:
            out["coefficients"]["torque_to_thrust_m"] = self.torque_to_thrust.as_dict()
        if self.rpm_map is not None:
            for c in self.rpm_map.fit.coefficients:
                out["coefficients"][c.name] = c.as_dict()
            out["rpm_map"] = {"kind": self.rpm_map.kind, "pwm_ref_us": self.rpm_map.pwm_ref_us,
                              "dead_band_edge_us": self.rpm_map.dead_band_edge_us}
            out["residual_std"]["rpm"] = {"value": self.rpm_map.fit.residual_std, "unit": "rpm"}
        if self.thrust is not None:
            c = self.thrust["c"]
            rpm = self.bench.rpm
            out["eq238"] = {"c": self.c_eq238, "unit": "N/(rad/s)^2", "fit_over_eq238": c.value / self.c_eq238,
                            "ci_covers_eq238": c.covers(self.c_eq238),
                            "rms_residual_N": float(np.sqrt(np.mean((self.bench.thrust_N - self.eq238_thrust_N(rpm))**2)))}
        return out


def calibrate(bench: BenchData, vehicle: Vehicle, rpm_map: str = "auto") -> RotorCalibration:
    """Fit what the bench columns allow (see the module docstring); CalibrationError naming the file and
    column for missing columns, too few points, negative thrust or torque, rpm not rising with pwm."""
    if rpm_map not in RPM_MAPS:
        raise CalibrationError(f"rpm map '{rpm_map}': expected one of {', '.join(RPM_MAPS)}")
    path = bench.path
    if bench.rpm is None:
        raise CalibrationError(f"{path}: column 'rpm': expected rotor speeds (rpm) to fit against "
                               "(missing column)")
    if all(bench.column(n) is None for n in ("pwm_us", "thrust_N", "torque_N_m")):
        raise CalibrationError(f"{path}: column 'thrust_N': expected at least one of pwm_us, thrust_N, "
                               "torque_N_m beside rpm (missing columns)")
    if np.any(bench.rpm < 0):
        row = int(np.argmax(bench.rpm < 0)) + 1
        raise CalibrationError(f"{path}: column 'rpm', data row {row}: expected a speed >= 0, got {bench.rpm[row - 1]:g}")
    notes = [f"column '{n}' ignored (known columns: pwm_us, rpm, thrust_N, torque_N_m)"
             for n in bench.ignored_columns]
    thrust = _fit_square_law(bench, "thrust_N", "c", "N/(rad/s)^2", "thrust")
    torque = _fit_square_law(bench, "torque_N_m", "a", "N*m/(rad/s)^2", "torque")
    kappa = None
    if thrust is not None and torque is not None:
        a, c = torque["a"], thrust["c"]
        # Separate regressions with independent noise: the covariance of (a, c) is diagonal.
        cov = np.diag([a.std_error**2, c.std_error**2])
        kappa = derived("torque_to_thrust_m", a.value / c.value, "m",
                        np.array([1 / c.value, -a.value / c.value**2]), cov, min(thrust.dof, torque.dof))
    rmap = _fit_rpm_map(bench, vehicle.pwm_min_us, rpm_map) if bench.pwm_us is not None else None
    if rmap is not None and bench.pwm_us.max() < vehicle.pwm_max_us:
        notes.append(f"the pwm data ends at {bench.pwm_us.max():g} us, below the vehicle's pwm_max_us = "
                     f"{vehicle.pwm_max_us:g}: the rpm map is extrapolated there")
    return RotorCalibration(bench, vehicle, thrust, torque, rmap, kappa, tuple(notes))


def _fit_square_law(bench: BenchData, column: str, name: str, unit: str, what: str) -> LinearFit | None:
    y = bench.column(column)
    if y is None:
        return None
    turning = bench.rpm > 0
    if turning.sum() < 3:
        raise CalibrationError(f"{bench.path}: column '{column}': expected at least 3 readings with the rotor "
                               f"turning (rpm > 0), got {int(turning.sum())}")
    omega_sq = (bench.rpm * RAD_S_PER_RPM) ** 2
    fit = fit_linear(omega_sq[:, None], y, [name], [unit])
    if fit.beta[0] <= 0:
        raise CalibrationError(f"{bench.path}: column '{column}': expected {what} >= 0 growing with rpm, but "
                               f"it falls as rpm rises (a reversed propeller or sensor axis?)")
    noise = fit.robust_residual_std
    low = y < -NOISE_SIGMAS * noise
    if np.any(low):
        row = int(np.argmax(low)) + 1
        raise CalibrationError(f"{bench.path}: column '{column}', data row {row}: expected {what} >= 0 (within "
                               f"the noise, {noise:.3g}), got {y[row - 1]:g}")
    return fit


def _fit_rpm_map(bench: BenchData, pwm_ref_us: float, kind: str) -> RpmMap:
    pwm, rpm = bench.pwm_us, bench.rpm
    turning = rpm > 0
    n_needed = 5 if kind == "quadratic" or kind == "auto" else 4
    if turning.sum() < n_needed:
        raise CalibrationError(f"{bench.path}: column 'pwm_us': expected at least {n_needed} readings with "
                               f"the rotor turning (rpm > 0) for a {'quadratic' if kind != 'affine' else 'affine'} "
                               f"rpm map, got {int(turning.sum())}")
    d = pwm[turning] - pwm_ref_us

    def fit(degree: int) -> LinearFit:
        names = ["rpm_at_pwm_ref", "rpm_per_us", "rpm_per_us2"][:degree + 1]
        units = ["rpm", "rpm/us", "rpm/us^2"][:degree + 1]
        return fit_linear(np.vander(d, degree + 1, increasing=True), rpm[turning], names, units)

    chosen = fit(2) if kind != "affine" else fit(1)
    if kind == "auto" and chosen["rpm_per_us2"].covers(0.0):
        chosen = fit(1)  # curvature not distinguishable from zero: the affine map
    degree = len(chosen.coefficients) - 1
    _check_rising(bench, chosen, pwm_ref_us, turning)
    edge = _zero_crossing(chosen.beta, pwm[turning].min() - pwm_ref_us)
    return RpmMap(chosen, pwm_ref_us, None if edge is None else pwm_ref_us + edge,
                  "quadratic" if degree == 2 else "affine")


def _check_rising(bench: BenchData, fit: LinearFit, pwm_ref_us: float, turning: np.ndarray) -> None:
    """rpm must rise with pwm: the fitted slope is positive across the turning range, and no reading
    (mean per pwm setting) falls below an earlier one by more than the noise."""
    beta = fit.beta
    lo, hi = bench.pwm_us[turning].min() - pwm_ref_us, bench.pwm_us[turning].max() - pwm_ref_us
    slopes = [beta[1] + (2 * beta[2] * x if len(beta) > 2 else 0.0) for x in (lo, hi)]
    settings = np.unique(bench.pwm_us)
    means = np.array([bench.rpm[bench.pwm_us == p].mean() for p in settings])
    tol = NOISE_SIGMAS * fit.robust_residual_std
    peak = np.maximum.accumulate(means)
    falls = np.flatnonzero(means < peak - tol)
    if falls.size or min(slopes) <= 0:
        if falls.size:
            i = falls[0]
            j = int(np.argmax(means[:i] >= peak[i]))
            detail = (f"it falls from {means[j]:.6g} rpm at {settings[j]:g} us to {means[i]:.6g} rpm at "
                      f"{settings[i]:g} us")
        else:
            detail = "the fitted map does not rise over the measured range"
        raise CalibrationError(f"{bench.path}: column 'rpm': expected rpm rising with pwm_us, but {detail}")


def _zero_crossing(beta: np.ndarray, d_lowest: float) -> float | None:
    """The largest root of the fitted map at or below the lowest turning pwm (the dead band edge,
    relative to pwm_ref), or None when the map is positive down to pwm_ref's side of the data."""
    roots = np.roots(beta[::-1])
    real = [float(r.real) for r in roots if abs(r.imag) < 1e-9 * max(1.0, abs(r.real)) and r.real <= d_lowest]
    if not real:
        return None
    edge = max(real)
    return edge if math.isfinite(edge) else None
