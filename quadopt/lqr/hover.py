"""Hover LQR from the vehicle file: trim, linearise in error coordinates, discretise, solve."""

from __future__ import annotations

import numpy as np

from ..dynamics import Model, build_model
from ..errors import QuadoptError
from ..vehicle import Vehicle
from .linearise import check_controllable, error_dynamics, zoh
from .riccati import LqrResult, care, dare
from .trim import hover_trim
from .weights import bryson_from_vehicle


def wrench_model(model_or_vehicle, attitude: str = "euler123") -> Model:
    """The wrench-input model LQR is designed on (same vehicle and attitude kind): inputs [T, l, m, n]
    (N, N·m, body FRD)."""
    if isinstance(model_or_vehicle, Vehicle):
        return build_model(model_or_vehicle, attitude, "wrench")
    m = model_or_vehicle
    return m if m.inputs == "wrench" else build_model(m.vehicle, m.attitude, "wrench")


def design(A: np.ndarray, B: np.ndarray, Q, R, rate_hz: float | None) -> LqrResult:
    """Continuous LQR (rate_hz None) or discrete LQR at rate_hz (Hz; exact ZOH of A, B over 1 / rate_hz s),
    A, B in error coordinates (12 errors: m, m/s, rad, rad/s) and wrench inputs (N, N·m)."""
    check_controllable(A, B)
    if rate_hz is None:
        return care(A, B, Q, R)
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise QuadoptError(f"the control rate must be > 0 Hz, got {rate_hz}")
    Ad, Bd = zoh(A, B, 1.0 / rate_hz)
    check_controllable(Ad, Bd, discrete=True)
    return dare(Ad, Bd, Q, R, rate_hz=rate_hz)


def hover_lqr(model_or_vehicle, rate_hz: float | None = 250.0, Q=None, R=None, attitude: str = "euler123",
              position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> tuple[LqrResult, Model, np.ndarray, np.ndarray]:
    """LQR about hover at `position` (m, NED), heading `yaw` (rad), on wrench inputs [T, l, m, n].

    Q (12 x 12) and R (4 x 4) default to Bryson's rule from the vehicle file's `[control]` table.
    rate_hz: control rate (Hz) for the discrete design (exact ZOH), or None for continuous time.
    Returns (result, wrench model, x_trim, u_trim) with u = u_trim - K delta.
    """
    m = wrench_model(model_or_vehicle, attitude)
    if Q is None or R is None:
        b = bryson_from_vehicle(m.vehicle)
        Q = b.Q if Q is None else Q
        R = b.R if R is None else R
    tr = hover_trim(m, position, yaw)
    A, B = (np.array(M) for M in error_dynamics(m)(tr.x, tr.u))
    return design(A, B, Q, R, rate_hz), m, tr.x, tr.u
