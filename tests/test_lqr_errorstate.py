"""LQR error coordinates against closed forms: Euler differences wrapped to [-pi, pi), the quaternion
error as the rotation vector 2 sin(a/2) axis of conj(q_ref) (x) q in the reference's body axes, and
its retraction q_ref (x) [1, a/2] / |[1, a/2]|. Cheap (casadi Functions of 13 numbers)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from quadopt.lqr import errorstate
from quadopt.lqr.errorstate import ERROR_NAMES, N_ERROR, error_functions


@pytest.fixture(autouse=True)
def _built_in_each_test():
    """error_functions keeps its Functions per process; each test builds its own (a mutation run
    forks its workers from a process that built them already, which would hide a changed formula)."""
    getattr(errorstate._error_functions, "cache_clear", lambda: None)()


def _euler():
    return error_functions(SimpleNamespace(attitude="euler123", nx=12))


def _quat():
    return error_functions(SimpleNamespace(attitude="quaternion", nx=13))


def _q(angle, axis):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def _hamilton(a, b):  # scalar first, written out
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _state(q, rest=np.arange(1.0, 10.0)):
    """13 states: position and velocity from rest[:6], quaternion q, rates from rest[6:]."""
    return np.concatenate([rest[:6], q, rest[6:]])


def _ev(f, *args):
    return np.array(f(*args)).ravel()


def test_names_and_size():
    assert N_ERROR == len(ERROR_NAMES) == 12
    assert ERROR_NAMES[6:9] == ("att_x", "att_y", "att_z") and ERROR_NAMES[9:] == ("p", "q", "r")


@pytest.mark.parametrize("dphi, wrapped", [(0.5, 0.5), (3.5, 3.5 - 2 * math.pi), (-3.5, 2 * math.pi - 3.5),
                                           (math.pi, -math.pi), (-math.pi, -math.pi),
                                           (2 * math.pi + 0.25, 0.25), (-4 * math.pi - 0.25, -0.25)])
def test_euler_angle_differences_are_wrapped_to_minus_pi_pi(dphi, wrapped):
    local, retract = _euler()
    x_ref = np.array([1.0, 2, 3, 4, 5, 6, 0.1, -0.2, 0.3, 7, 8, 9])
    x = x_ref.copy()
    x[6] += dphi
    x[7] += dphi
    x[:6] += [10.0, -20, 30, 0.5, 0, -0.5]  # positions and velocities are not wrapped (10 m is 10 m)
    x[9:] += [7.0, -7.0, 100.0]  # nor the rates
    d = _ev(local, x, x_ref)
    assert d[:6] == pytest.approx([10.0, -20, 30, 0.5, 0, -0.5], abs=1e-12)
    assert d[6:8] == pytest.approx([wrapped, wrapped], abs=1e-12) and d[8] == pytest.approx(0.0, abs=1e-15)
    assert d[9:] == pytest.approx([7.0, -7.0, 100.0], abs=1e-12)
    assert _ev(retract, x_ref, d) == pytest.approx(x_ref + d, abs=0)


@pytest.mark.parametrize("angle", [0.3, -1.2, 2.5, math.pi - 1e-3])
@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, -2, 0.5)])
def test_quaternion_error_is_the_rotation_vector_in_the_reference_body_axes(angle, axis):
    local, _ = _quat()
    q_ref = _q(0.9, (0.2, 1.0, -0.4))
    q = _hamilton(q_ref, _q(angle, axis))  # the body turned by `angle` about `axis` of the reference body
    x_ref, x = _state(q_ref), _state(q, np.arange(1.0, 10.0) * 1.5)
    d = _ev(local, x, x_ref)
    unit = np.asarray(axis, float) / np.linalg.norm(axis)
    assert d[6:9] == pytest.approx(2 * math.sin(angle / 2) * unit, abs=1e-12)
    rest = np.arange(1.0, 10.0) * 0.5
    assert d[:6] == pytest.approx(rest[:6], abs=1e-12) and d[9:] == pytest.approx(rest[6:], abs=1e-12)
    assert _ev(local, _state(-q), x_ref)[6:9] == pytest.approx(d[6:9], abs=1e-12)  # -q: the same rotation


def test_quaternion_error_takes_the_shorter_rotation():
    """A turn of 270 deg about z is a turn of -90 deg: 2 sin(-45 deg) e_z, not 2 sin(135 deg) e_z."""
    local, _ = _quat()
    q_ref = _q(0.4, (1, 1, 0))
    d = _ev(local, _state(_hamilton(q_ref, _q(1.5 * math.pi, (0, 0, 1)))), _state(q_ref))
    assert d[6:9] == pytest.approx([0, 0, -math.sqrt(2)], abs=1e-12)


@pytest.mark.parametrize("theta", [0.2, -1.0, 2.0])
def test_retract_turns_the_reference_by_2_atan_of_half_the_error(theta):
    """[1, a/2] / |[1, a/2]| with a = 2 tan(theta/2) e is exactly the rotation by theta about e."""
    _, retract = _quat()
    q_ref = _q(-0.7, (0.3, -1.0, 2.0))
    e = np.array([2.0, -1.0, 2.0]) / 3.0
    delta = np.concatenate([[1.0, -2, 3, 0.1, 0.2, 0.3], 2 * math.tan(theta / 2) * e, [4.0, 5, 6]])
    x = _ev(retract, _state(q_ref), delta)
    assert x[6:10] == pytest.approx(_hamilton(q_ref, _q(theta, e)), abs=1e-12)
    assert np.linalg.norm(x[6:10]) == pytest.approx(1.0, abs=1e-15)
    rest = np.arange(1.0, 10.0)
    assert x[:6] == pytest.approx(rest[:6] + delta[:6], abs=1e-12)
    assert x[10:] == pytest.approx(rest[6:] + delta[9:], abs=1e-12)
