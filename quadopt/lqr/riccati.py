"""LQR gains from scipy's Riccati solvers (continuous CARE and discrete DARE), with the checks of
the weights and the residual the result carries."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import QuadoptError


@dataclass(frozen=True)
class LqrResult:
    """An LQR design. u = u_ref - K delta (delta: quadopt.lqr.errorstate). `P` solves the Riccati
    equation, `closed_loop_eigenvalues` are those of A - B K (continuous: real part < 0; discrete:
    modulus < 1), `riccati_residual` is the Riccati equation's residual norm divided by ||P||.
    `rate_hz` (Hz) of a discrete design, else None."""

    K: np.ndarray
    P: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    riccati_residual: float
    discrete: bool
    rate_hz: float | None = None

    @property
    def stable(self) -> bool:
        """True when every closed-loop eigenvalue of A - B K has a negative real part (continuous) or a
        modulus below 1 (discrete, at rate_hz in Hz)."""
        ev = self.closed_loop_eigenvalues
        return bool(np.all(np.abs(ev) < 1) if self.discrete else np.all(ev.real < 0))


def check_weights(Q, R, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Q (n x n) symmetric positive semi-definite, R (m x m) symmetric positive definite, else a
    QuadoptError saying which."""
    Q, R = np.atleast_2d(np.asarray(Q, float)), np.atleast_2d(np.asarray(R, float))
    for name, W, size in (("Q", Q, n), ("R", R, m)):
        if W.shape != (size, size) or not np.all(np.isfinite(W)):
            raise QuadoptError(f"{name} must be a finite {size}x{size} matrix, got shape {W.shape}")
        if not np.allclose(W, W.T, rtol=0, atol=1e-12 * max(1.0, np.abs(W).max())):
            raise QuadoptError(f"{name} must be symmetric")
    q_min, r_min = np.linalg.eigvalsh(Q).min(), np.linalg.eigvalsh(R).min()
    if q_min < -1e-12 * max(1.0, np.abs(Q).max()):
        raise QuadoptError(f"Q must be positive semi-definite; its smallest eigenvalue is {q_min:.4g}")
    if r_min <= 0:
        raise QuadoptError(f"R must be positive definite; its smallest eigenvalue is {r_min:.4g}")
    return Q, R


def care(A, B, Q, R) -> LqrResult:
    """Continuous-time LQR: P solves A'P + PA - PBR^-1B'P + Q = 0, K = R^-1 B'P."""
    Q, R = check_weights(Q, R, A.shape[0], B.shape[1])
    P = _solve(scipy.linalg.solve_continuous_are, A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    res = A.T @ P + P @ A - P @ B @ K + Q
    return LqrResult(K, P, A, B, Q, R, np.linalg.eigvals(A - B @ K), _scaled(res, P), discrete=False)


def dare(Ad, Bd, Q, R, rate_hz: float | None = None) -> LqrResult:
    """Discrete-time LQR: P solves A'PA - P - A'PB (R + B'PB)^-1 B'PA + Q = 0,
    K = (R + B'PB)^-1 B'PA; u_k = -K x_k. `rate_hz` (Hz), the rate Ad, Bd were discretised at, is kept
    in the result."""
    Q, R = check_weights(Q, R, Ad.shape[0], Bd.shape[1])
    P = _solve(scipy.linalg.solve_discrete_are, Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    res = Ad.T @ P @ Ad - P - Ad.T @ P @ Bd @ K + Q
    return LqrResult(K, P, Ad, Bd, Q, R, np.linalg.eigvals(Ad - Bd @ K), _scaled(res, P), discrete=True,
                     rate_hz=rate_hz)


def _solve(solver, A, B, Q, R) -> np.ndarray:
    try:
        P = solver(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise QuadoptError(f"the Riccati equation has no stabilising solution ({e}); check that every "
                           "unstable mode is controllable and penalised by Q") from None
    return 0.5 * (P + P.T)


def _scaled(residual: np.ndarray, P: np.ndarray) -> float:
    return float(np.linalg.norm(residual) / max(np.linalg.norm(P), 1e-300))
