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


# ------------------------------------------------------------------ other geometries (built in the test)


def _layout(positions, spins, **motor):
    """The fpv250 with its rotors moved to `positions` (x, y in m, FRD) and `spins` ('ccw' / 'cw'),
    motor values overridden by `motor` (key -> value)."""
    data = tomllib.loads((MODELS / "fpv250.toml").read_text())
    for r, (x, y), s in zip(data["rotors"], positions, spins):
        r["position_m"], r["spin"] = [x, y, 0.0], s
    for k, val in motor.items():
        data["motor"][k] = {"value": val, "source": "test"}
    return parse_vehicle(data, "layout.toml")


def _mixer_by_hand(positions, spins, kappa=KAPPA):
    """Eq. 2.36 for any layout: T = sum T_i, l = -sum y_i T_i, m = sum x_i T_i, n = kappa sum s_i T_i
    (s = +1 counter-clockwise seen from above), a row per wrench element."""
    return np.array([[1.0] * len(positions), [-y for _, y in positions], [x for x, _ in positions],
                     [kappa * (1 if s == "ccw" else -1) for s in spins]])


# the '+' layout with the front arm 1.5 times as long: the rotors share the collective unequally
# (rotor 2 1.5 d ahead balances rotor 4 d behind) and the roll/pitch parts are not symmetric
ASYM = [(0.0, -D), (1.5 * D, 0.0), (0.0, D), (-D, 0.0)]
SPINS = ["ccw", "cw", "ccw", "cw"]


def _asym(lo=LO):
    return _layout(ASYM, SPINS, thrust_min_N=lo)


def test_on_an_unequal_layout_a_feasible_wrench_is_the_exact_allocation():
    """Eq. 2.37 where no step has to give way (the roll/pitch part, then the collective, then yaw each
    fit within the limits): the thrusts are M^-1 wrench of the hand-written mixer. (A wrench the rotors
    could give need not be one of these: the collective is fitted before yaw is known.)"""
    Mh = _mixer_by_hand(ASYM, SPINS)
    for t_want in ([0.3, 1.9, 2.2, 0.5], [1.0, 0.6, 0.7, 1.2], [2.0, 0.9, 0.5, 1.6], [0.4, 2.1, 0.3, 1.5]):
        demand = Mh @ np.array(t_want)
        t, rest = _run(_asym(), demand)
        assert t == pytest.approx(np.linalg.solve(Mh, demand), abs=1e-12) and np.abs(rest).max() < 1e-12
    share = np.linalg.solve(Mh, [1.0, 0, 0, 0])  # the premise: the collective is not shared equally
    assert share == pytest.approx([0.25, 0.2, 0.25, 0.3], abs=1e-12)


@pytest.mark.parametrize("l, m", [(0.03, 0.02), (-0.03, 0.02), (0.02, -0.04), (-0.01, -0.03)])
def test_on_an_unequal_layout_thrust_gives_way_at_both_ends_and_roll_pitch_are_kept(l, m):
    """A collective beyond either end with a moment the rotors can give: roll and pitch exact, no yaw,
    every rotor within [LO, T_max], and the collective moved only as far as needed (one rotor sits at
    the limit it was pushed against: with every rotor's share of T positive, any more would break it)."""
    Mh = _mixer_by_hand(ASYM, SPINS)
    for T, limit in ((5 * TMAX, TMAX), (-1.0, LO)):
        t, rest = _run(_asym(), [T, l, m, 0.0])
        got = Mh @ t
        assert got[1:] == pytest.approx([l, m, 0.0], abs=1e-12)
        assert np.all(t >= LO - 1e-12) and np.all(t <= TMAX + 1e-12)
        assert np.abs(t - limit).min() < 1e-12, (T, t)
        assert rest == pytest.approx([T - got[0], 0, 0, 0], abs=1e-12)


@pytest.mark.parametrize("n", [10.0, -10.0, 0.05, -0.05])
def test_on_an_unequal_layout_yaw_is_given_up_first(n):
    """A yaw demand beyond what the rotors leave: T, l, m exact; n keeps its sign and is cut back only
    until a rotor reaches a limit; every rotor within its limits."""
    Mh = _mixer_by_hand(ASYM, SPINS)
    demand = np.array([W, 0.02, -0.01, n])
    assert not np.all((np.linalg.solve(Mh, demand) >= LO) & (np.linalg.solve(Mh, demand) <= TMAX))  # the premise
    t, rest = _run(_asym(), demand)
    got = Mh @ t
    assert got[:3] == pytest.approx(demand[:3], abs=1e-12)
    assert np.sign(got[3]) == np.sign(n) and abs(got[3]) < abs(n)
    assert np.all(t >= LO - 1e-12) and np.all(t <= TMAX + 1e-12)
    assert min(np.abs(t - LO).min(), np.abs(t - TMAX).min()) < 1e-12
    assert rest == pytest.approx([0, 0, 0, n - got[3]], abs=1e-12)


@pytest.mark.parametrize("spare", [(0.02, 0.09), (0.03, 0.05), (0.0, 0.09), (-0.02, -0.06)])
def test_a_rotor_the_collective_does_not_need_is_refused(spare):
    """Rotors 1, 3 at (-d, -/+a) and rotor 2 at (d, 0) carry pure thrust alone, 1/4, 1/2, 1/4 (the
    moments balance, and ccw 1/4 + 1/4 equals cw 1/2), so rotor 4 has no share of T at all; its share
    is zero up to round-off of either sign, and the method needs every share positive."""
    pos, spins = [(-D, -0.07), (D, 0.0), (-D, 0.07), spare], ["ccw", "cw", "ccw", "ccw"]
    Mh = _mixer_by_hand(pos, spins)
    assert Mh @ [0.25, 0.5, 0.25, 0.0] == pytest.approx([1, 0, 0, 0], abs=1e-15)  # the premise, by hand
    assert abs(np.linalg.solve(Mh, [0, 0, 0, 1])[3]) > 1  # rotor 4 does take part in yaw
    with pytest.raises(ValueError, match=r"^vehicle 'fpv250': prioritised desaturation needs every rotor to share "
                                         r"the collective thrust \(positive allocation of T\)$"):
        desaturation_function(_layout(pos, spins))


def test_a_rotor_that_takes_no_part_in_yaw_is_refused():
    """Rotors 1, 2, 3 on one line (x = c): thrusts (1, -2, 1) of them give no force and no moment and
    the yaw 4 kappa, so pure yaw needs nothing of rotor 4 (at x = -e): its yaw share is 0."""
    pos, spins = [(0.05, -0.09), (0.05, 0.0), (0.05, 0.09), (-0.1, 0.0)], SPINS
    Mh = _mixer_by_hand(pos, spins)
    assert Mh @ (np.array([1.0, -2.0, 1.0, 0.0]) / (4 * KAPPA)) == pytest.approx([0, 0, 0, 1], abs=1e-15)
    assert np.all(np.linalg.solve(Mh, [1.0, 0, 0, 0]) > 0.1)  # every rotor shares T: the first check passes
    with pytest.raises(ValueError, match=r"^vehicle 'fpv250': prioritised desaturation needs every rotor to take "
                                         r"part in the yaw moment$"):
        desaturation_function(_layout(pos, spins))


@pytest.mark.parametrize("scale, kappa", [(1.0, KAPPA), (1e-4, KAPPA), (1.0, 1e-6), (30.0, 0.5)])
def test_a_pitch_demand_never_reaches_the_rotors_on_the_roll_axis(scale, kappa):
    """Eq. 2.36: on the '+' layout rotors 1 and 3 (on the y axis) take no part in m, so within the
    limits their thrusts are the same, bit for bit, whatever the pitch demand: the pseudo-inverse's
    round-off there is a structural zero, whatever the arm length and kappa (it is judged relative to
    the allocation's own scale)."""
    d = D * scale
    pos = [(0.0, -d), (d, 0.0), (0.0, d), (-d, 0.0)]
    v = _layout(pos, SPINS, torque_to_thrust_m=kappa)
    f = desaturation_function(v)
    base = np.array(f(np.array([W, 0.0, 0.0, 0.0]))[0]).ravel()
    m_max = 0.8 * (TMAX - 0.0) * d  # t2 - t4 = m / d within the rotor range, clear of every limit at hover
    for m in np.linspace(-1, 1, 9) * m_max * 0.5:
        t = np.array(f(np.array([W, 0.0, m, 0.0]))[0]).ravel()
        assert t[0] == base[0] and t[2] == base[2], (m, t - base)
        assert t[1] - t[3] == pytest.approx(m / d, rel=1e-9)
