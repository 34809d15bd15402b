"""Ordinary least squares for models linear in their coefficients, with standard errors and
confidence intervals from the coefficients' covariance and Student's t (dof = n - p).

The covariance is the heteroscedasticity-consistent HC3 sandwich (MacKinnon & White 1985),
(X^T X)^-1 X^T diag(e_i^2 / (1 - h_i)^2) X (X^T X)^-1, not sigma^2 (X^T X)^-1: on a bench the rpm
reading's noise enters the thrust reading as dT/drpm * sd(rpm), which grows with rpm, and the plain
formula then gives 95 % intervals that cover the truth only about 90 % of the time
(tests/test_calibration.py measures the coverage)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, stats

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Coefficient:
    """A fitted coefficient with its standard error and a two-sided confidence interval (same unit)."""

    name: str
    value: float
    unit: str
    std_error: float
    ci: tuple[float, float]
    level: float = CONFIDENCE

    def covers(self, x: float) -> bool:
        """True when `x` lies inside the confidence interval."""
        return self.ci[0] <= x <= self.ci[1]

    def as_dict(self) -> dict:
        """JSON-ready: value, unit, std_error, ci_low, ci_high, ci_level."""
        return {"value": self.value, "unit": self.unit, "std_error": self.std_error,
                "ci_low": self.ci[0], "ci_high": self.ci[1], "ci_level": self.level}


@dataclass(frozen=True)
class LinearFit:
    """y ~ X @ beta fitted by least squares: coefficients, covariance, residuals y - X beta."""

    coefficients: tuple[Coefficient, ...]
    covariance: np.ndarray
    residuals: np.ndarray
    dof: int

    @property
    def beta(self) -> np.ndarray:
        """The fitted coefficients, in the order of the columns of X."""
        return np.array([c.value for c in self.coefficients])

    @property
    def residual_std(self) -> float:
        """Estimated noise standard deviation sqrt(RSS / dof), in the unit of y."""
        return float(np.sqrt(np.sum(self.residuals**2) / self.dof))

    @property
    def robust_residual_std(self) -> float:
        """Noise standard deviation from the median absolute residual (1.4826 MAD): a few bad
        readings do not inflate it, so they stand out against it."""
        return float(1.4826 * np.median(np.abs(self.residuals)))

    def __getitem__(self, name: str) -> Coefficient:
        return next(c for c in self.coefficients if c.name == name)


def fit_linear(X: np.ndarray, y: np.ndarray, names: list[str], units: list[str],
               level: float = CONFIDENCE) -> LinearFit:
    """Least-squares fit of y (n,) on the columns of X (n, p); needs n > p (checked by the caller)."""
    X = np.asarray(X, float).reshape(len(y), -1)
    beta, *_ = linalg.lstsq(X, y)
    residuals = y - X @ beta
    dof = len(y) - X.shape[1]
    bread = linalg.pinvh(X.T @ X)
    leverage = np.einsum("ij,jk,ik->i", X, bread, X)
    meat = (X * (residuals / (1.0 - leverage))[:, None] ** 2).T @ X
    covariance = bread @ meat @ bread
    se = np.sqrt(np.diag(covariance))
    t = stats.t.ppf(0.5 + level / 2, dof)
    coefficients = tuple(Coefficient(n, float(b), u, float(s), (float(b - t * s), float(b + t * s)), level)
                         for n, u, b, s in zip(names, units, beta, se))
    return LinearFit(coefficients, covariance, residuals, dof)


def derived(name: str, value: float, unit: str, gradient: np.ndarray, covariance: np.ndarray, dof: int,
            level: float = CONFIDENCE) -> Coefficient:
    """A function of fitted coefficients with its first-order (delta-method) standard error:
    var = g^T C g with g the gradient of the function at the estimate."""
    se = float(np.sqrt(max(gradient @ covariance @ gradient, 0.0)))
    t = stats.t.ppf(0.5 + level / 2, dof)
    return Coefficient(name, float(value), unit, se, (value - t * se, value + t * se), level)
