"""Attitude kinds and the named state layout: the slices partition the state, level attitudes are
elementary yaw rotations, the kinematics agree with finite differences of the DCM, and the singularity
predicate is where the Euler rate maps divide by zero."""

import ast
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import quadopt
from quadopt import rotations
from quadopt.attitude import EULER, EULER121, EULER123, KINDS, QUATERNION, attitude_kind
from quadopt.dynamics import build_model
from quadopt.errors import QuadoptError
from quadopt.simulation import simulate
from quadopt.state_layout import layout_of_names, state_layout
from quadopt.vehicle import load_vehicle

V = load_vehicle("fpv250")
ALL = list(KINDS.values())
angle = st.floats(-math.pi, math.pi)
rate = st.floats(-5.0, 5.0)
unit4 = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1)


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _attitude(kind, raw3, q4):
    """Attitude states of `kind` from hypothesis draws: three angles, or a quaternion of norm 1."""
    if kind is QUATERNION:
        return np.asarray(q4, float) / np.linalg.norm(q4)
    return np.asarray(raw3, float)


def test_unknown_kind_lists_the_valid_ones():
    with pytest.raises(QuadoptError, match="unknown attitude kind 'euler312'; valid: euler123, euler121, quaternion"):
        attitude_kind("euler312")
    with pytest.raises(QuadoptError, match="valid: euler123, euler121, quaternion"):
        build_model(V, "quat")


@pytest.mark.parametrize("kind", ALL, ids=lambda k: k.name)
def test_the_layout_partitions_the_state_and_matches_the_model(kind):
    lay = state_layout(kind)
    index = np.arange(lay.nx)
    covered = np.concatenate([index[s] for s in lay.groups().values()])
    assert np.array_equal(covered, index)  # every state exactly once, in order
    assert lay.names[lay.attitude] == kind.state_names and lay.names[lay.rates] == ("p", "q", "r")
    m = build_model(V, kind.name)
    assert m.f.size1_in(0) == lay.nx and m.state_names == lay.names and m.layout is lay
    assert layout_of_names(m.state_names) is lay
    # split is the inverse of concatenation, for one state, for samples, and symbolically
    x = np.random.default_rng(0).normal(size=(5, lay.nx))
    assert np.array_equal(np.concatenate(lay.split(x[0])), x[0])
    assert np.array_equal(np.concatenate(lay.split(x), axis=1), x)
    xs = ca.SX.sym("x", lay.nx)
    same = ca.Function("s", [xs], [ca.vertcat(*lay.split(xs)) - xs])
    assert np.all(np.array(same(x[1])) == 0)


@pytest.mark.parametrize("kind", [EULER123, QUATERNION], ids=lambda k: k.name)
def test_the_hover_state_is_level_heading_north(kind):
    m = build_model(V, kind.name)
    x = m.x_hover((1.0, 2.0, -3.0))
    assert np.array_equal(np.asarray(m.attitude_dcm(x)), np.eye(3))
    pos, vel, _, pqr = m.layout.split(x)
    assert np.array_equal(pos, [1, 2, -3]) and not vel.any() and not pqr.any()


@settings(max_examples=30, deadline=None)
@given(st.floats(-10.0, 10.0))
def test_a_level_attitude_is_the_elementary_yaw_rotation(yaw):
    for kind in ALL:  # eq. 2.4, whatever the parametrisation (121 too, singular or not)
        np.testing.assert_allclose(kind.dcm(kind.level(yaw)), rotations.rot_z(yaw), atol=2e-15)
    assert np.array_equal(EULER121.dcm(EULER121.level(0.0)), np.eye(3))


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(ALL), st.tuples(angle, angle, angle), unit4, st.tuples(rate, rate, rate))
def test_attitude_rates_agree_with_finite_differences_of_the_dcm(kind, raw, q, pqr):
    """d/dt R_v^b = -[omega]x R_v^b (rotations docstring): the kinematics of every kind, checked by
    moving the attitude states along their derivative and differencing the DCM."""
    att = _attitude(kind, raw, q)
    assume(float(kind.singularity_margin(att)) > 0.2)
    pqr = np.array(pqr)
    att_dot = np.asarray(kind.rates(att, pqr), float).ravel()
    h = 1e-6
    dR = (kind.dcm(att + h * att_dot) - kind.dcm(att - h * att_dot)) / (2 * h)
    np.testing.assert_allclose(dR, -_skew(pqr) @ kind.dcm(att), atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(unit4, st.floats(0.5, 1.5), st.tuples(rate, rate, rate), st.floats(0.0, 3.0))
def test_quaternion_stabilisation_only_moves_the_norm(q, scale, pqr, k):
    q = scale * np.asarray(q) / np.linalg.norm(q)
    qdot = QUATERNION.rates(q, pqr, k)
    n2 = q @ q
    # q . (q (x) (0, w)) = 0, so d|q|^2/dt = 2 k (1 - |q|^2) |q|^2 exactly, and zero on the unit sphere.
    assert 2 * q @ qdot == pytest.approx(2 * k * (1 - n2) * n2, abs=1e-12)
    u = q / np.sqrt(n2)
    np.testing.assert_allclose(QUATERNION.rates(u, pqr, k), QUATERNION.rates(u, pqr, 0.0), atol=1e-14)
    np.testing.assert_allclose(QUATERNION.dcm(QUATERNION.normalised(q)), QUATERNION.dcm(q), atol=1e-14)
    assert np.linalg.norm(QUATERNION.normalised(q)) == pytest.approx(1, abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(ALL), unit4)
def test_from_dcm_and_to_quaternion_keep_the_rotation(kind, q):
    R = rotations.quat_to_dcm(np.asarray(q))
    att = kind.from_dcm(R)
    np.testing.assert_allclose(kind.dcm(att), R, atol=1e-12)
    np.testing.assert_allclose(rotations.quat_to_dcm(kind.to_quaternion(att)), R, atol=1e-12)
    e = rotations.dcm_to_euler123(R)
    np.testing.assert_allclose(kind.dcm(kind.from_euler123(e)), R, atol=1e-12)


_exact_121_singular = st.tuples(angle, st.just(0.0), angle)  # R_y(0) = I: |sin theta1| is exactly 0


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(ALL), st.one_of(st.tuples(angle, angle, angle), _exact_121_singular), unit4)
def test_the_singularity_predicate_is_where_the_margin_is_zero(kind, raw, q):
    att = _attitude(kind, raw, q)
    R = kind.dcm(att)
    if kind is QUATERNION:  # never singular, even where an Euler sequence is
        assert not kind.near_singularity(att) and not kind.near_singularity(rotations.dcm_to_quat(
            rotations.euler123_to_dcm([0.3, math.pi / 2, 0.1])))
        return
    assert kind.near_singularity(att) == (rotations.singularity_margin(R, kind.sequence) == 0)
    if kind is EULER121 and raw[1] == 0.0:
        assert kind.near_singularity(att)


@settings(max_examples=80, deadline=None)
@given(st.floats(0.0, math.pi), st.floats(0.1, 30.0), angle, angle)
def test_near_singularity_is_the_angle_within_the_margin(middle, within_deg, first, third):
    """euler123 is singular at theta = ±90 deg (margin |cos theta|), euler121 at theta1 = 0, 180 deg
    (margin |sin theta1|): `near_singularity(within_deg)` is that distance in degrees."""
    theta1 = middle
    theta = middle - math.pi / 2
    d123 = 90.0 - abs(math.degrees(theta))
    d121 = min(math.degrees(theta1), 180.0 - math.degrees(theta1))
    for kind, d, mid in ((EULER123, d123, theta), (EULER121, d121, theta1)):
        assume(abs(d - within_deg) > 1e-6)
        assert kind.near_singularity([first, mid, third], within_deg) == (d <= within_deg)


def test_continuous_removes_the_jumps_and_keeps_every_rotation():
    t = np.linspace(0, 1, 200)
    angles = np.column_stack([6 * t, 0.4 * np.sin(3 * t), -9 * t])  # yaw winds past ±pi
    wrapped = np.angle(np.exp(1j * angles))
    for kind in (EULER123, EULER121):
        np.testing.assert_allclose(kind.continuous(wrapped), angles, atol=1e-12)
    q = np.array([rotations.euler123_to_quat(a) for a in angles])
    flipped = q * np.random.default_rng(3).choice([-1.0, 1.0], size=(len(q), 1))
    smooth = QUATERNION.continuous(flipped)
    assert np.all(np.einsum("ij,ij->i", smooth[1:], smooth[:-1]) > 0)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", smooth, q)), 1, atol=1e-12)  # +-q: same rotation


def test_euler121_has_no_hover_state_heading_north():
    m = build_model(V, "euler121")
    with pytest.raises(QuadoptError, match=r"no euler121 hover state at yaw = 0 deg.*euler121 singularity "
                                           r"\(theta1 = 0 or ±180 deg.*divide by sin theta1"):
        m.x_hover()
    with pytest.raises(QuadoptError, match="yaw = 180 deg"):
        m.x_hover(yaw=math.pi)
    x = m.x_hover(yaw=0.5)  # level with heading 0.5 rad: theta1 = 0.5, far from the singularity
    np.testing.assert_allclose(m.attitude_dcm(x), rotations.rot_z(0.5), atol=1e-15)


def test_simulate_refuses_a_start_on_a_singularity_it_cannot_leave():
    m121 = build_model(V, "euler121")
    level = m121.layout.pack(position=(0, 0, -1))  # theta1 = 0: the first step was NaN, silently
    with pytest.raises(QuadoptError, match=r"x0: theta1 = 0 deg is within 1 deg of the euler121 singularity"):
        simulate(m121, level, 0.1, 0.01)
    ok = simulate(m121, m121.x_hover((0, 0, -1), yaw=0.5), 0.1, 0.01)
    assert np.all(np.isfinite(ok.x)) and np.abs(ok.x - ok.x[0]).max() < 1e-9  # hover stays put

    m123 = build_model(V, "euler123")
    up = m123.layout.pack(attitude=[0.1, math.pi / 2, 0.2])
    with pytest.raises(QuadoptError, match=r"theta = 90 deg .* euler123 singularity .*switching=True"):
        simulate(m123, up, 0.1, 0.01, switching=False)
    assert np.all(np.isfinite(simulate(m123, up, 0.1, 0.01).x))  # switching starts it in 121 angles


def _quadopt_imports(path: Path) -> set[str]:
    """Modules of the package that `path` imports anywhere (module level, functions, TYPE_CHECKING)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = node.module or ""
            out |= {base} if base else {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("quadopt"):
            out.add(node.module.split(".", 1)[-1])
    return out


def test_attitude_propulsion_and_vehicle_depend_one_way():
    pkg = Path(quadopt.__file__).parent
    assert _quadopt_imports(pkg / "attitude.py") == {"rotations", "errors"}
    assert _quadopt_imports(pkg / "state_layout.py") == {"attitude", "errors"}
    assert _quadopt_imports(pkg / "propulsion.py") == set()  # the vehicle loader uses propulsion, not back
    assert "propulsion" in _quadopt_imports(pkg / "vehicle.py")
    assert set(EULER) == set(rotations.SEQUENCES)


@pytest.mark.parametrize("sym", [ca.SX, ca.MX], ids=["SX", "MX"])
def test_symbolic_quaternion_stabilisation_has_the_analytic_norm_rate(sym):
    # the models use the symbolic branch: d|q|^2/dt = 2 k (1 - |q|^2) |q|^2 there too
    q, w, k = sym.sym("q", 4), sym.sym("w", 3), sym.sym("k")
    F = ca.Function("qdot", [q, w, k], [QUATERNION.rates(q, w, k)])
    rng = np.random.default_rng(5)
    for scale, gain in ((0.8, 0.5), (1.3, 2.0), (1.0, 3.0)):
        qv = rng.normal(size=4)
        qv *= scale / np.linalg.norm(qv)
        pqr = rng.uniform(-2, 2, 3)
        qdot = np.array(F(qv, pqr, gain)).ravel()
        n2 = qv @ qv
        assert 2 * qv @ qdot == pytest.approx(2 * gain * (1 - n2) * n2, abs=1e-12)
        np.testing.assert_allclose(qdot - gain * (1 - n2) * qv, rotations.quat_rate(qv, pqr), atol=1e-14)


def test_layout_slices_and_names_of_every_kind():
    for kind in ALL:
        lay = state_layout(kind.name)
        n = kind.size
        assert (lay.position, lay.velocity, lay.attitude, lay.rates) == (
            slice(0, 3), slice(3, 6), slice(6, 6 + n), slice(6 + n, 9 + n))
        assert lay.nx == 9 + n and len(lay.names) == lay.nx
        assert lay.index("p") == 6 + n and lay.index("x") == 0
        assert layout_of_names(lay.names) is lay
        with pytest.raises(QuadoptError, match=r"unknown state 'nope'; valid: x, y, z, u, v, w"):
            lay.index("nope")
    with pytest.raises(QuadoptError, match="no attitude kind has the states x y z"):
        layout_of_names(("x", "y", "z"))
