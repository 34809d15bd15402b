"""quadopt.lqr.law: u = input(allocate(wrench(u_ref) - K delta)) in every input kind, checked by
reading the command back through the model's own input path, and the column-major gain layout of
the scheduled law. Cheap (no simulation)."""

import numpy as np
import pytest

from quadopt import build_model, load_vehicle, propulsion
from quadopt.lqr.errorstate import error_functions
from quadopt.lqr.law import flatten_gains, hover_law, scheduled_law, thrust_to_input

V = load_vehicle("fpv250")
KINDS = ["thrust", "omega_sq", "pwm", "wrench"]


def _gain(rng):
    """A gain small enough that the commands stay inside the rotor limits (no desaturation)."""
    return rng.uniform(-0.05, 0.05, (4, 12))


def _states(m, rng):
    x_ref = m.x_hover(position=(1.0, -2.0, -3.0), yaw=0.4)
    x = x_ref.copy()
    x[:6] += rng.uniform(-0.3, 0.3, 6)
    x[-3:] += rng.uniform(-0.3, 0.3, 3)
    return x, x_ref


@pytest.mark.parametrize("inputs", KINDS)
@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_the_command_read_back_is_the_allocated_wrench(attitude, inputs):
    """Inside the limits the law's command makes exactly wrench(u_ref) - K delta: read back through
    the model's wrench and per-rotor thrust paths, whatever the input kind."""
    m = build_model(V, attitude, inputs)
    local, _ = error_functions(m)
    rng = np.random.default_rng(4)
    u_ref = m.u_hover * 1.02 if inputs != "wrench" else m.u_hover + np.array([0.1, 0.01, -0.01, 0.005])
    for _ in range(3):
        K = _gain(rng)
        x, x_ref = _states(m, rng)
        wrench = np.array(m.wrench(u_ref)).ravel() - K @ np.array(local(x, x_ref)).ravel()
        thrust = propulsion.allocation_matrix(V) @ wrench
        assert np.all(thrust > V.thrust_min_N) and np.all(thrust < V.thrust_max_N)  # no desaturation here
        u = np.array(hover_law(m, K)(x, x_ref, u_ref)).ravel()
        assert np.array(m.wrench(u)).ravel() == pytest.approx(wrench, rel=1e-9, abs=1e-12)
        assert np.array(m.rotor_thrust(u)).ravel() == pytest.approx(thrust, rel=1e-9)
        # the scheduled law with the same gain, flattened, is the same law
        u2 = np.array(scheduled_law(m)(x, x_ref, u_ref, flatten_gains(K[None])[0])).ravel()
        assert u2 == pytest.approx(u, rel=1e-12, abs=1e-12)


def test_thrust_to_input_in_each_kind_from_the_seed_relations():
    """Per-rotor thrust T -> T (N), omega^2 = T / c (eq. 2.36), the pwm of eq. 2.38, [T, l, m, n] = M T."""
    t = np.array([0.7, 0.8, 0.9, 1.0])
    c = propulsion.thrust_coeff_N_per_rad2(V)
    got = {k: np.array(thrust_to_input(build_model(V, "euler123", k), t)).ravel() for k in KINDS}
    assert np.array_equal(got["thrust"], t)
    assert got["omega_sq"] == pytest.approx(t / c, rel=1e-14)
    assert got["pwm"] == pytest.approx(np.array(propulsion.thrust_to_pwm(V, t)).ravel(), rel=1e-14)
    assert got["wrench"] == pytest.approx(propulsion.mixer_matrix(V) @ t, rel=1e-14)
    assert got["wrench"][0] == pytest.approx(t.sum(), rel=1e-14)  # the collective thrust adds up


def test_the_laws_follow_the_control_law_convention():
    m = build_model(V, "euler123", "thrust")
    law = hover_law(m, np.zeros((4, 12)))
    assert (law.name(), law.name_in(), law.name_out()) == ("lqr_law", ["x", "x_ref", "u_ref"], ["u"])
    s = scheduled_law(m)
    assert (s.name(), s.name_in(), s.name_out()) == ("tvlqr_law", ["x", "x_ref", "u_ref", "K"], ["u"])
    assert s.size_in(3) == (48, 1) and s.size_in(0) == (12, 1) and s.size_out(0) == (4, 1)


def test_flattened_gains_are_column_major():
    """Row k holds K_k column by column: entry 4 j + i is K_k[i, j] (input i, error j)."""
    K = np.arange(2 * 4 * 12).reshape(2, 4, 12)
    rows = flatten_gains(K)
    assert rows.shape == (2, 48) and rows.dtype == float
    for k in range(2):
        for i in range(4):
            for j in range(12):
                assert rows[k, 4 * j + i] == K[k, i, j]
    # as a casadi reshape reads it: the scheduled law with a gain that moves only the thrust (row 0)
    # on the down position error (column 2) pushes up by K[0, 2] per m below the reference
    m = build_model(V, "euler123", "wrench")
    K1 = np.zeros((4, 12))
    K1[0, 2] = -0.5  # 0.5 N more thrust per m below the reference (z grows downwards)
    x = m.x_hover(position=(0.0, 0.0, 0.1))
    u = np.array(scheduled_law(m)(x, m.x_hover(), m.u_hover, flatten_gains(K1[None])[0])).ravel()
    assert u == pytest.approx([V.weight_N + 0.05, 0, 0, 0], abs=1e-12)
