"""quadopt.lqr.riccati on systems whose LQR solution is known in closed form: the scalar CARE and
DARE, a double integrator, Q = 0; and the weight checks with their messages. Cheap (no model)."""

import math

import numpy as np
import pytest

from quadopt.errors import QuadoptError
from quadopt.lqr.riccati import care, check_weights, dare


@pytest.mark.parametrize("a, b, q, r", [(0.7, 2.0, 3.0, 0.5), (-1.5, 0.5, 2.0, 4.0), (0.0, 1.0, 1.0, 1.0)])
def test_scalar_care_gain_and_closed_loop_pole(a, b, q, r):
    """x' = a x + b u, cost q x^2 + r u^2: p = r (a + sqrt(a^2 + b^2 q / r)) / b^2, k = b p / r, and
    the closed loop a - b k = -sqrt(a^2 + b^2 q / r)."""
    res = care(np.array([[a]]), np.array([[b]]), [[q]], [[r]])
    root = math.sqrt(a * a + b * b * q / r)
    p = r * (a + root) / b**2
    assert res.P[0, 0] == pytest.approx(p, rel=1e-12)
    assert res.K[0, 0] == pytest.approx(b * p / r, rel=1e-12)
    assert res.closed_loop_eigenvalues[0] == pytest.approx(-root, rel=1e-12)
    assert res.riccati_residual < 1e-13 and res.stable and res.discrete is False and res.rate_hz is None
    assert np.array_equal(res.A, [[a]]) and np.array_equal(res.B, [[b]])
    assert np.array_equal(res.Q, [[q]]) and np.array_equal(res.R, [[r]])


@pytest.mark.parametrize("a, b, q, r", [(1.1, 1.0, 1.0, 1.0), (0.5, 2.0, 3.0, 0.25), (-0.9, 0.3, 1.0, 2.0)])
def test_scalar_dare_gain_and_closed_loop_pole(a, b, q, r):
    """x+ = a x + b u: p solves b^2 p^2 + (r (1 - a^2) - b^2 q) p - q r = 0 (positive root),
    k = a b p / (r + b^2 p), closed loop a - b k = a r / (r + b^2 p)."""
    c1 = r * (1 - a * a) - b * b * q
    p = (-c1 + math.sqrt(c1 * c1 + 4 * b * b * q * r)) / (2 * b * b)
    res = dare(np.array([[a]]), np.array([[b]]), [[q]], [[r]], rate_hz=250.0)
    assert res.P[0, 0] == pytest.approx(p, rel=1e-12)
    assert res.K[0, 0] == pytest.approx(a * b * p / (r + b * b * p), rel=1e-12)
    assert res.closed_loop_eigenvalues[0] == pytest.approx(a * r / (r + b * b * p), rel=1e-12)
    assert res.riccati_residual < 1e-13 and res.stable and res.discrete is True and res.rate_hz == 250.0
    assert np.array_equal(res.A, [[a]]) and np.array_equal(res.B, [[b]])
    assert np.array_equal(res.Q, [[q]]) and np.array_equal(res.R, [[r]])


def test_double_integrator_care_in_closed_form():
    """x'' = u with Q = I, R = 1: P = [[sqrt3, 1], [1, sqrt3]], K = [1, sqrt3] (both poles at
    (-sqrt3 +- i) / 2)."""
    s3 = math.sqrt(3.0)
    res = care(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.eye(2), [[1.0]])
    assert np.allclose(res.P, [[s3, 1.0], [1.0, s3]], rtol=0, atol=1e-12)
    assert np.array_equal(res.P, res.P.T)  # symmetric exactly, not to rounding
    assert np.allclose(res.K, [[1.0, s3]], rtol=0, atol=1e-12)
    assert np.allclose(np.sort_complex(res.closed_loop_eigenvalues), [(-s3 - 1j) / 2, (-s3 + 1j) / 2], atol=1e-12)
    assert res.riccati_residual < 1e-13


def test_residual_is_relative_to_P_and_zero_when_nothing_is_penalised():
    """Q = 0 on a stable system: u = 0 is optimal, P = 0, K = 0, and the residual is 0 (not 0/0)."""
    res = care(np.array([[-1.0, 0.0], [0.0, -2.0]]), np.eye(2), np.zeros((2, 2)), np.eye(2))
    assert np.array_equal(res.P, np.zeros((2, 2))) and np.array_equal(res.K, np.zeros((2, 2)))
    assert res.riccati_residual == 0.0
    # A large Q: the residual is divided by ||P|| (about 1e6), so it stays at rounding level.
    big = care(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 1e12 * np.eye(2), [[1.0]])
    assert np.linalg.norm(big.P) > 1e6 and big.riccati_residual < 1e-12


def test_an_unstabilisable_pair_is_reported_as_such():
    for solve, a in ((care, 1.0), (dare, 2.0)):  # unstable (Re > 0 / |a| > 1), and no input reaches it
        with pytest.raises(QuadoptError, match=r"^the Riccati equation has no stabilising solution \(.*\); check "
                                               r"that every unstable mode is controllable and penalised by Q$"):
            solve(np.array([[a]]), np.array([[0.0]]), [[1.0]], [[1.0]])


def test_weight_checks_and_their_messages():
    Q, R = check_weights(np.eye(2, dtype=int), 3, 2, 1)  # scalars and integers become float matrices
    assert Q.dtype == R.dtype == float and np.array_equal(R, [[3.0]]) and np.array_equal(Q, np.eye(2))
    check_weights(np.zeros((2, 2)), [[1.0]], 2, 1)  # Q = 0 is positive semi-definite
    check_weights(np.diag([1.0, -1e-13]), [[1.0]], 2, 1)  # rounding below 0 is still semi-definite
    check_weights(np.array([[1.0, 1e-13], [0.0, 1.0]]), [[1.0]], 2, 1)  # asymmetric by rounding only
    for Q, R, message in [
        (np.eye(3), [[1.0]], "Q must be a finite 2x2 matrix, got shape (3, 3)"),
        (np.eye(2), np.eye(2), "R must be a finite 1x1 matrix, got shape (2, 2)"),
        (np.diag([1.0, np.inf]), [[1.0]], "Q must be a finite 2x2 matrix, got shape (2, 2)"),
        (np.eye(2), [[np.nan]], "R must be a finite 1x1 matrix, got shape (1, 1)"),
        (np.array([[1.0, 1e-6], [0.0, 1.0]]), [[1.0]], "Q must be symmetric"),
        (np.array([[2.0, 1.0 + 1e-6], [1.0, 2.0]]), [[1.0]], "Q must be symmetric"),  # 1e-6 relative, not rounding
        (np.diag([1.0, -1e-6]), [[1.0]], "Q must be positive semi-definite; its smallest eigenvalue is -1e-06"),
        (np.eye(2), [[0.0]], "R must be positive definite; its smallest eigenvalue is 0"),
        (np.eye(2), [[-2.0]], "R must be positive definite; its smallest eigenvalue is -2"),
    ]:
        with pytest.raises(QuadoptError) as err:
            check_weights(Q, R, 2, 1)
        assert str(err.value) == message
    R2 = np.array([[1.0, 1e-6], [0.0, 1.0]])
    with pytest.raises(QuadoptError, match="^R must be symmetric$"):
        check_weights(np.eye(2), R2, 2, 2)
    # The symmetry tolerance scales with the largest entry (1e-12 relative): 1e6 * I with a 1e-7 asymmetry is fine.
    check_weights(np.array([[1e6, 1e-7], [0.0, 1e6]]), [[1.0]], 2, 1)
    check_weights(np.diag([1e6, -1e-7]), [[1.0]], 2, 1)
