"""Prioritised desaturation against hand-computed allocations of the '+' fpv250 (l = d (T1 - T3),
m = d (T2 - T4), n = kappa (T1 - T2 + T3 - T4)), with an idle thrust > 0 so that the lower limit
enters every step, and on the 'x' layout. Cheap (one casadi Function per vehicle)."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from quadopt import propulsion
from quadopt.lqr.desaturation import desaturation_function
from quadopt.vehicle import load_vehicle, parse_vehicle

MODELS = Path(__file__).resolve().parent.parent / "models"
V = load_vehicle("fpv250")
TMAX, D, KAPPA, W = 2.35359, 0.088388, 0.0125, 0.340 * 9.80665
LO = 0.2  # N: an idle thrust for the tests below


def _with_idle(lo=LO):
    data = tomllib.loads((MODELS / "fpv250.toml").read_text())
    data["motor"]["thrust_min_N"] = {"value": lo, "source": "test"}
    return parse_vehicle(data, "idle.toml")


def _run(vehicle, wrench):
    thrust, rest = desaturation_function(vehicle)(np.asarray(wrench, float))
    return np.array(thrust).ravel(), np.array(rest).ravel()


def _wrench(t):
    """[T, l, m, n] of rotor thrusts t on the '+' layout, written out."""
    return np.array([t.sum(), D * (t[0] - t[2]), D * (t[1] - t[3]), KAPPA * (t[0] - t[1] + t[2] - t[3])])


@pytest.mark.parametrize("kappa", [KAPPA, 0.5])  # 0.5 m: yaw allocation entries below 1 (1 / (4 kappa))
def test_yaw_gives_way_last_and_keeps_its_sign(kappa):
    """At hover (m g / 4 = 0.834 N each) a yaw demand of 10 N m is far beyond the rotors: rotors 1, 3
    rise and 2, 4 fall until 2 and 4 reach 0, so n = kappa W; thrust, roll and pitch are untouched."""
    data = tomllib.loads((MODELS / "fpv250.toml").read_text())
    data["motor"]["torque_to_thrust_m"] = {"value": kappa, "source": "test"}
    v = parse_vehicle(data, "k.toml")
    for sign, up, down in ((1, [0, 2], [1, 3]), (-1, [1, 3], [0, 2])):
        t, rest = _run(v, [W, 0.0, 0.0, sign * 10.0])
        assert t[up] == pytest.approx([W / 2, W / 2], abs=1e-12) and t[down] == pytest.approx([0, 0], abs=1e-12)
        assert _wrench(t)[:3] == pytest.approx([W, 0, 0], abs=1e-12) and rest[3] == pytest.approx(
            sign * (10.0 - kappa * W), abs=1e-12)


def test_at_full_collective_the_roll_moment_is_kept():
    """Thrust gives way to roll: for [5 T_max, 0.05 N m, 0, 0] rotor 1 sits at T_max, rotor 3 at
    T_max - 0.05 / d and rotors 2, 4 halfway between, so l = 0.05 N m exactly and T = 4 T_max - 0.1 / d."""
    t, rest = _run(V, [5 * TMAX, 0.05, 0.0, 0.0])
    assert t == pytest.approx([TMAX, TMAX - 0.025 / D, TMAX - 0.05 / D, TMAX - 0.025 / D], abs=1e-12)
    assert _wrench(t) == pytest.approx([4 * TMAX - 0.1 / D, 0.05, 0, 0], abs=1e-12)


def test_the_function_interface_the_c_export_names():
    f = desaturation_function(V)
    assert f.name() == "desaturate" and f.name_in() == ["wrench"] and f.name_out() == ["thrust_N", "unallocated"]


def test_thrust_gives_way_into_the_range_the_rotors_have():
    t, rest = _run(V, [5 * TMAX, 0.0, 0.0, 0.0])
    assert t == pytest.approx([TMAX] * 4, abs=1e-12) and rest == pytest.approx([TMAX, 0, 0, 0], abs=1e-12)
    t, rest = _run(_with_idle(), [-1.0, 0.0, 0.0, 0.0])
    assert t == pytest.approx([LO] * 4, abs=1e-12) and rest == pytest.approx([-1.0 - 4 * LO, 0, 0, 0], abs=1e-12)


def test_with_an_idle_thrust_a_feasible_wrench_is_exact_and_roll_scales_to_the_range():
    idle = _with_idle()
    demand = _wrench(np.array([0.3, 1.9, 2.2, 0.5]))  # every rotor inside [0.2, 2.35359]
    t, rest = _run(idle, demand)
    assert t == pytest.approx([0.3, 1.9, 2.2, 0.5], abs=1e-12) and np.abs(rest).max() < 1e-12
    # A roll demand of 1 N m: the roll part is scaled until rotor 1 - rotor 3 spans [LO, TMAX], so
    # l = d (TMAX - LO); the collective then sits where both fit: rotors 1 and 3 at the ends, and
    # rotors 2 and 4 at the middle of the range, T = 2 (LO + TMAX).
    t, rest = _run(idle, [W, 1.0, 0.0, 0.0])
    mid = (LO + TMAX) / 2
    assert t == pytest.approx([TMAX, mid, LO, mid], abs=1e-12)
    assert _wrench(t) == pytest.approx([2 * (LO + TMAX), D * (TMAX - LO), 0, 0], abs=1e-12)
    assert rest == pytest.approx([W - 2 * (LO + TMAX), 1.0 - D * (TMAX - LO), 0, 0], abs=1e-12)
    # The same for a pitch demand (rotors 2 and 4) of the other sign.
    t, _ = _run(idle, [W, 0.0, -1.0, 0.0])
    assert t == pytest.approx([mid, LO, mid, TMAX], abs=1e-12)


def test_yaw_scaled_within_what_roll_and_thrust_leave_with_an_idle_thrust():
    """At T = 4 (LO + 0.5) with l = m = 0 every rotor sits at LO + 0.5: a large yaw demand moves two
    rotors down to LO, so n = kappa * 4 * 0.5 exactly."""
    idle = _with_idle()
    t, rest = _run(idle, [4 * (LO + 0.5), 0.0, 0.0, 5.0])
    assert t == pytest.approx([LO + 1.0, LO, LO + 1.0, LO], abs=1e-12)
    assert rest == pytest.approx([0, 0, 0, 5.0 - 2.0 * KAPPA], abs=1e-12)
    t, _ = _run(idle, [4 * (TMAX - 0.5), 0.0, 0.0, -5.0])  # near the top: two rotors reach TMAX
    assert t == pytest.approx([TMAX - 1.0, TMAX, TMAX - 1.0, TMAX], abs=1e-12)


def test_x_layout_allocates_a_feasible_wrench_exactly_and_keeps_limits():
    vx = load_vehicle("fpv250x")
    M = propulsion.mixer_matrix(vx)
    demand = M @ np.array([0.5, 1.0, 1.5, 0.9])
    t, rest = _run(vx, demand)
    assert t == pytest.approx([0.5, 1.0, 1.5, 0.9], abs=1e-12) and np.abs(rest).max() < 1e-12
    t, rest = _run(vx, [W, 1.0, 1.0, 0.0])  # roll and pitch together, beyond the rotors
    got = M @ t
    assert np.all(t >= -1e-12) and np.all(t <= TMAX + 1e-12)
    assert got[1] == pytest.approx(got[2], rel=1e-9) and got[1] > 0  # the direction of (l, m) is kept
    assert abs(got[3]) < 1e-12 and rest == pytest.approx(np.array([W, 1.0, 1.0, 0.0]) - got, abs=1e-12)


def test_a_rotor_that_would_push_down_for_pure_thrust_is_refused():
    """Rotor 4 moved to x = +2d, beside rotor 2: with no pitch moment, d T2 + 2 d T4 = 0, so pure thrust
    needs T4 = -T2 / 2 < 0, which no rotor gives; the method needs every rotor to share T."""
    data = tomllib.loads((MODELS / "fpv250.toml").read_text())
    data["rotors"][3]["position_m"] = [2 * D, 0.0, 0.0]
    odd = parse_vehicle(data, "odd.toml")
    assert propulsion.allocation_matrix(odd)[3, 0] < 0  # the premise, by the moment balance above
    with pytest.raises(ValueError, match=r"^vehicle 'fpv250': prioritised desaturation needs every rotor to share "
                                         r"the collective thrust \(positive allocation of T\)$"):
        desaturation_function(odd)
