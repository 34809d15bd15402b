"""Rotations: properties (hypothesis), finite-difference checks of the rate maps, round trips,
singularities, symbolic == numeric, and the seed's printed equations (with its errata)."""
import itertools
import os

import casadi as ca
import numpy as np
import pytest
from hypothesis import given as _given
from hypothesis import settings
from hypothesis import strategies as st

from quadopt import rotations as rot

# per-test settings (no global profile, which would leak into other test modules);
# QUADOPT_HYPOTHESIS_EXAMPLES=2000 for a thorough run (about 2 minutes)
_EXAMPLES = int(os.environ.get("QUADOPT_HYPOTHESIS_EXAMPLES", "40"))


def given(*args, **kwargs):
    def deco(f):
        return settings(max_examples=_EXAMPLES, deadline=None)(_given(*args, **kwargs)(f))
    return deco

PI = np.pi
ang = st.floats(-PI, PI, allow_nan=False)
angles3 = st.tuples(ang, ang, ang).map(np.array)
# Euler angles in the principal domains, kept 1e-3 rad away from the singularities
angles123 = st.tuples(ang, st.floats(-PI / 2 + 1e-3, PI / 2 - 1e-3), ang).map(np.array)
angles121 = st.tuples(ang, st.floats(1e-3, PI - 1e-3), ang).map(np.array)
rates3 = st.tuples(*[st.floats(-5, 5)] * 3).map(np.array)
quats = (st.tuples(*[st.floats(-1, 1)] * 4).map(np.array)
         .filter(lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q)))

DCM = {"123": rot.euler123_to_dcm, "121": rot.euler121_to_dcm}
BODY_RATES = {"123": rot.body_rates_matrix_123, "121": rot.body_rates_matrix_121}
EULER_RATES = {"123": rot.euler_rates_matrix_123, "121": rot.euler_rates_matrix_121}
RATES = {"123": rot.euler123_rates, "121": rot.euler121_rates}
TO_EULER = {"123": rot.dcm_to_euler123, "121": rot.dcm_to_euler121}


def wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def vee(W):
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def body_rates_fd(dcm_of_t, h=1e-6):
    """[w]x = -Rdot R^T for R = R_v^b (Rdot = -[w]x R), Rdot by central differences."""
    R = dcm_of_t(0.0)
    Rdot = (dcm_of_t(h) - dcm_of_t(-h)) / (2 * h)
    W = -Rdot @ R.T
    return W, vee(W)


# ---------------------------------------------------------------------------------------------
# DCMs
# ---------------------------------------------------------------------------------------------
@given(angles3)
def test_dcms_are_proper_orthonormal(a):
    for R in (rot.euler123_to_dcm(a), rot.euler121_to_dcm(a), rot.rot_x(a[0]), rot.rot_y(a[1]),
              rot.rot_z(a[2])):
        assert R.shape == (3, 3)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


@given(quats)
def test_quaternion_dcm_is_proper_orthonormal(q):
    R = rot.quat_to_dcm(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


def test_elementary_rotations_are_frame_rotations():
    # rotating the frame by +90 deg about z: the old x axis has components (0, -1, 0) in the new one
    np.testing.assert_allclose(rot.rot_z(PI / 2) @ [1, 0, 0], [0, -1, 0], atol=1e-16)
    np.testing.assert_allclose(rot.rot_y(PI / 2) @ [0, 0, 1], [-1, 0, 0], atol=1e-16)
    np.testing.assert_allclose(rot.rot_x(PI / 2) @ [0, 1, 0], [0, 0, -1], atol=1e-16)


@given(angles3)
def test_123_dcm_equals_printed_eq_2_8_and_its_transpose_eq_2_9(a):
    ph, th, ps = a
    s, c = np.sin, np.cos
    eq_2_8 = np.array([
        [c(th) * c(ps), c(th) * s(ps), -s(th)],
        [s(ph) * s(th) * c(ps) - c(ph) * s(ps), s(ph) * s(th) * s(ps) + c(ph) * c(ps), s(ph) * c(th)],
        [c(ph) * s(th) * c(ps) + s(ph) * s(ps), c(ph) * s(th) * s(ps) - s(ph) * c(ps), c(ph) * c(th)]])
    eq_2_9 = np.array([
        [c(th) * c(ps), s(ph) * s(th) * c(ps) - c(ph) * s(ps), c(ph) * s(th) * c(ps) + s(ph) * s(ps)],
        [c(th) * s(ps), s(ph) * s(th) * s(ps) + c(ph) * c(ps), c(ph) * s(th) * s(ps) - s(ph) * c(ps)],
        [-s(th), s(ph) * c(th), c(ph) * c(th)]])
    R = rot.euler123_to_dcm(a)
    np.testing.assert_allclose(R, eq_2_8, atol=1e-15)
    np.testing.assert_allclose(R.T, eq_2_9, atol=1e-15)


@given(angles3)
def test_121_dcm_equals_printed_eq_2_13(a):
    ph, th, ps = a
    s, c = np.sin, np.cos
    eq_2_13 = np.array([
        [c(th), s(ps) * s(th), -c(ps) * s(th)],
        [s(ph) * s(th), c(ph) * c(ps) - s(ph) * c(th) * s(ps), c(ph) * s(ps) + s(ph) * c(th) * c(ps)],
        [c(ph) * s(th), -s(ph) * c(ps) - c(th) * c(ph) * s(ps), -s(ph) * s(ps) + c(th) * c(ph) * c(ps)]])
    np.testing.assert_allclose(rot.euler121_to_dcm(a), eq_2_13, atol=1e-15)


# ---------------------------------------------------------------------------------------------
# rate maps
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seq", ["123", "121"])
@given(a=angles3, ad=rates3)
def test_body_rate_matrix_agrees_with_finite_difference_of_dcm(seq, a, ad):
    W, w_fd = body_rates_fd(lambda t: DCM[seq](a + t * ad))
    np.testing.assert_allclose(W, -W.T, atol=1e-8)           # -Rdot R^T is skew: formula is right
    np.testing.assert_allclose(BODY_RATES[seq](a) @ ad, w_fd, atol=1e-8)


@given(q=quats, w=rates3)
def test_quat_rate_agrees_with_finite_difference_of_dcm(q, w):
    qdot = rot.quat_rate(q, w)
    assert abs(q @ qdot) < 1e-14                             # tangent to the unit sphere
    _, w_fd = body_rates_fd(lambda t: rot.quat_to_dcm(q + t * qdot))
    np.testing.assert_allclose(w_fd, w, atol=1e-8)


@pytest.mark.parametrize("seq,angles", [("123", angles123), ("121", angles121)])
def test_inverse_rate_maps_invert(seq, angles):
    @given(a=angles, w=rates3)
    def check(a, w):
        B, E = BODY_RATES[seq](a), EULER_RATES[seq](a)
        np.testing.assert_allclose(E @ B, np.eye(3), atol=1e-9 * np.linalg.cond(B))
        np.testing.assert_allclose(B @ RATES[seq](a, w), w, atol=1e-9 * np.linalg.cond(B))
    check()


@given(angles123)
def test_123_inverse_rate_matrix_equals_printed_eq_2_18(a):
    ph, th, _ = a
    s, c, t, sec = np.sin, np.cos, np.tan, lambda x: 1 / np.cos(x)
    eq_2_18 = np.array([[1, s(ph) * t(th), c(ph) * t(th)],
                        [0, c(ph), -s(ph)],
                        [0, s(ph) * sec(th), c(ph) * sec(th)]])
    np.testing.assert_allclose(rot.euler_rates_matrix_123(a), eq_2_18, rtol=1e-12, atol=1e-12)


@given(angles3)
def test_123_body_rate_matrix_has_corrected_entry(a):
    ph, th, _ = a
    B = rot.body_rates_matrix_123(a)
    assert B[2, 1] == pytest.approx(-np.sin(ph), abs=1e-15)   # seed eq. 2.11 prints +sin(phi)
    expected = np.array([[1, 0, -np.sin(th)],
                         [0, np.cos(ph), np.sin(ph) * np.cos(th)],
                         [0, -np.sin(ph), np.cos(ph) * np.cos(th)]])
    np.testing.assert_allclose(B, expected, atol=1e-15)


@given(angles3)
def test_121_body_rate_matrix_has_corrected_third_column(a):
    ph, th, _ = a
    B = rot.body_rates_matrix_121(a)
    np.testing.assert_allclose(B[:, 2], [np.cos(th), np.sin(ph) * np.sin(th), np.cos(ph) * np.sin(th)],
                               atol=1e-15)
    np.testing.assert_allclose(B[:, :2], [[1, 0], [0, np.cos(ph)], [0, -np.sin(ph)]], atol=1e-15)


# ---------------------------------------------------------------------------------------------
# conversions and round trips
# ---------------------------------------------------------------------------------------------
@given(angles123)
def test_123_angles_dcm_round_trip(a):
    np.testing.assert_allclose(wrap(rot.dcm_to_euler123(rot.euler123_to_dcm(a)) - a), 0, atol=1e-9)


@given(angles121)
def test_121_angles_dcm_round_trip(a):
    np.testing.assert_allclose(wrap(rot.dcm_to_euler121(rot.euler121_to_dcm(a)) - a), 0, atol=1e-9)


@pytest.mark.parametrize("seq", ["123", "121"])
@given(a=angles3)
def test_dcm_angles_dcm_round_trip_anywhere(seq, a):
    # any angles, also outside the principal domain: the DCM is reproduced
    R = DCM[seq](a)
    e = TO_EULER[seq](R)
    np.testing.assert_allclose(DCM[seq](e), R, atol=1e-13)
    lo, hi = (-PI / 2, PI / 2) if seq == "123" else (0, PI)
    assert lo - 1e-15 <= e[1] <= hi + 1e-15                  # principal branch
    assert np.all(np.abs(e) <= PI + 1e-15)


@pytest.mark.parametrize("seq,a", [
    ("123", [0.3, PI / 2, 0.7]), ("123", [0.3, -PI / 2, 0.7]), ("123", [-2.0, PI / 2, 2.5]),
    ("121", [0.3, 0.0, 0.7]), ("121", [0.3, PI, 0.7]), ("121", [2.9, 0.0, 1.0])])
def test_dcm_to_euler_at_the_singularity_reproduces_the_dcm(seq, a):
    R = DCM[seq](np.array(a))
    e = TO_EULER[seq](R)
    assert np.all(np.isfinite(e)) and e[2] == 0.0               # convention: third angle := 0
    np.testing.assert_allclose(DCM[seq](e), R, atol=1e-12)


@given(angles123)
def test_123_to_121_and_back(a):
    b = rot.euler123_to_euler121(a)
    np.testing.assert_allclose(rot.euler121_to_dcm(b), rot.euler123_to_dcm(a), atol=1e-13)
    np.testing.assert_allclose(wrap(rot.euler121_to_euler123(b) - a), 0, atol=1e-10)


@given(angles121)
def test_121_to_123_and_back(a):
    b = rot.euler121_to_euler123(a)
    np.testing.assert_allclose(rot.euler123_to_dcm(b), rot.euler121_to_dcm(a), atol=1e-13)
    np.testing.assert_allclose(wrap(rot.euler123_to_euler121(b) - a), 0, atol=1e-10)


def test_pitch_up_90_deg_is_regular_in_121():
    # the reason for 121: theta = 90 deg is singular for 123 but not for 121
    R = rot.euler123_to_dcm([0.0, PI / 2, 0.0])
    b = rot.dcm_to_euler121(R)
    assert rot.singularity_margin(R, "121") == pytest.approx(1.0)
    np.testing.assert_allclose(rot.euler121_to_dcm(b), R, atol=1e-15)


@given(quats)
def test_quaternion_dcm_round_trip_and_sign_ambiguity(q):
    R = rot.quat_to_dcm(q)
    np.testing.assert_allclose(rot.quat_to_dcm(-q), R, atol=1e-15)
    q2 = rot.dcm_to_quat(R)
    assert q2[0] >= 0 and np.linalg.norm(q2) == pytest.approx(1.0, abs=1e-14)
    assert min(np.linalg.norm(q2 - q), np.linalg.norm(q2 + q)) < 1e-12


@pytest.mark.parametrize("axis", range(3))
def test_dcm_to_quat_half_turns_use_the_robust_branches(axis):
    # trace = -1, qw = 0: the naive qw-branch divides by zero here
    for sym in (False, True):
        q = np.zeros(4)
        q[1 + axis] = 1.0
        R = rot.quat_to_dcm(q)
        if sym:
            Rs = ca.SX.sym("R", 3, 3)
            got = np.array(ca.Function("f", [Rs], [rot.dcm_to_quat(Rs)])(R)).ravel()
        else:
            got = rot.dcm_to_quat(R)
        assert min(np.linalg.norm(got - q), np.linalg.norm(got + q)) < 1e-15


@given(a=angles3)
def test_euler123_quaternion_matches_dcm(a):
    q = rot.euler123_to_quat(a)
    np.testing.assert_allclose(rot.quat_to_dcm(q), rot.euler123_to_dcm(a), atol=1e-14)
    np.testing.assert_allclose(rot.euler123_to_dcm(rot.quat_to_euler123(q)),
                               rot.euler123_to_dcm(a), atol=1e-13)


@given(qa=quats, qb=quats)
def test_quaternion_product_composes_rotations(qa, qb):
    # R_b^v(a ⊗ b) = R_b^v(a) R_b^v(b), so R_v^b(a ⊗ b) = R_v^b(b) R_v^b(a)
    np.testing.assert_allclose(rot.quat_to_dcm(rot.quat_multiply(qa, qb)),
                               rot.quat_to_dcm(qb) @ rot.quat_to_dcm(qa), atol=1e-14)


def test_quat_to_dcm_normalises():
    q = np.array([0.9, 0.1, -0.3, 0.2])
    np.testing.assert_allclose(rot.quat_to_dcm(1.73 * q), rot.quat_to_dcm(q / np.linalg.norm(q)),
                               atol=1e-15)


# ---------------------------------------------------------------------------------------------
# singularities
# ---------------------------------------------------------------------------------------------
@given(angles3)
def test_singularity_margin_is_cos_theta_and_sin_theta1(a):
    assert rot.singularity_margin(rot.euler123_to_dcm(a), "123") == pytest.approx(abs(np.cos(a[1])), abs=1e-15)
    assert rot.singularity_margin(rot.euler121_to_dcm(a), "121") == pytest.approx(abs(np.sin(a[1])), abs=1e-15)


def blown_up(M):
    """Non-finite entries (exact zero divisor) or a condition number beyond 1e14."""
    return not np.all(np.isfinite(M)) or np.linalg.cond(M) > 1e14


@pytest.mark.parametrize("seq,theta", [("123", PI / 2), ("123", -PI / 2), ("121", 0.0), ("121", PI)])
def test_margin_zero_and_inverse_rate_map_singular(seq, theta):
    a = np.array([0.4, theta, -1.1])
    assert rot.singularity_margin(DCM[seq](a), seq) < 1e-15
    assert blown_up(EULER_RATES[seq](a))                     # sec / csc of the pitch
    assert np.linalg.cond(BODY_RATES[seq](a)) > 1e14         # B loses rank there
    a_ok = a + np.array([0, 0.3, 0]) * (-1 if theta > 0 else 1)
    assert rot.singularity_margin(DCM[seq](a_ok), seq) > 0.29
    assert np.linalg.cond(EULER_RATES[seq](a_ok)) < 100


def test_unknown_sequence_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown Euler sequence '313'; valid: '123', '121'"):
        rot.singularity_margin(np.eye(3), "313")


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="3 elements"):
        rot.euler123_to_dcm([1.0, 2.0])
    with pytest.raises(ValueError, match="3x3"):
        rot.dcm_to_euler123(np.eye(2))


# ---------------------------------------------------------------------------------------------
# one code path: symbolic (SX and MX) evaluation equals numeric evaluation
# ---------------------------------------------------------------------------------------------
def _sym_args(sym, shapes):
    return [sym.sym(f"a{i}", *s) for i, s in enumerate(shapes)]


CASES = [  # (function, argument shapes, extra non-array arguments)
    (rot.rot_x, [(1, 1)], ()), (rot.rot_y, [(1, 1)], ()), (rot.rot_z, [(1, 1)], ()),
    (rot.euler123_to_dcm, [(3, 1)], ()), (rot.euler121_to_dcm, [(3, 1)], ()),
    (rot.body_rates_matrix_123, [(3, 1)], ()), (rot.euler_rates_matrix_123, [(3, 1)], ()),
    (rot.body_rates_matrix_121, [(3, 1)], ()), (rot.euler_rates_matrix_121, [(3, 1)], ()),
    (rot.euler123_rates, [(3, 1), (3, 1)], ()), (rot.euler121_rates, [(3, 1), (3, 1)], ()),
    (rot.dcm_to_euler123, [(3, 3)], ()), (rot.dcm_to_euler121, [(3, 3)], ()),
    (rot.euler123_to_euler121, [(3, 1)], ()), (rot.euler121_to_euler123, [(3, 1)], ()),
    (rot.quat_multiply, [(4, 1), (4, 1)], ()), (rot.quat_to_dcm, [(4, 1)], ()),
    (rot.dcm_to_quat, [(3, 3)], ()), (rot.euler123_to_quat, [(3, 1)], ()),
    (rot.quat_to_euler123, [(4, 1)], ()), (rot.quat_rate, [(4, 1), (3, 1)], ()),
    (rot.singularity_margin, [(3, 3)], ("123",)), (rot.singularity_margin, [(3, 3)], ("121",)),
]


def _numeric_input(shape, rng):
    if shape == (3, 3):                                       # a DCM, covering all Shepperd branches
        return rot.euler123_to_dcm(rng.uniform(-PI, PI, 3))
    if shape == (4, 1):
        q = rng.normal(size=4)
        return q / np.linalg.norm(q)
    return rng.uniform(-1.4, 1.4, shape[0]) if shape[0] > 1 else float(rng.uniform(-PI, PI))


@pytest.mark.parametrize("sym", [ca.SX, ca.MX], ids=["SX", "MX"])
@pytest.mark.parametrize("fn,shapes,extra", CASES, ids=lambda c: getattr(c, "__name__", None))
def test_symbolic_equals_numeric(sym, fn, shapes, extra):
    args = _sym_args(sym, shapes)
    out = fn(*args, *extra)
    assert isinstance(out, sym)
    F = ca.Function("F", args, [out])
    rng = np.random.default_rng(7)
    for _ in range(20):
        vals = [_numeric_input(s, rng) for s in shapes]
        num = fn(*vals, *extra)
        assert isinstance(num, (float, np.ndarray))
        # same operations; SX may reassociate a product, so allow a few ulp
        np.testing.assert_allclose(np.squeeze(np.array(F(*vals))), np.squeeze(num),
                                   rtol=4e-16 * 4, atol=1e-15)


def test_tuple_of_symbols_is_accepted():
    ph, th, ps = ca.SX.sym("phi"), ca.SX.sym("theta"), ca.SX.sym("psi")
    R = rot.euler123_to_dcm((ph, th, ps))
    F = ca.Function("F", [ph, th, ps], [R])
    np.testing.assert_array_equal(np.array(F(0.1, 0.2, 0.3)), rot.euler123_to_dcm((0.1, 0.2, 0.3)))


# ---------------------------------------------------------------------------------------------
# Shepperd's branches: every one of them, numeric and symbolic
# ---------------------------------------------------------------------------------------------
def _same_rotation(q1, q2):
    return min(np.linalg.norm(q1 - q2), np.linalg.norm(q1 + q2))


_R_SYM = ca.SX.sym("R", 3, 3)
_DCM_TO_QUAT_SX = ca.Function("dcm_to_quat", [_R_SYM], [rot.dcm_to_quat(_R_SYM)])


def test_the_quaternion_of_the_issue_round_trips():
    # (0.5, 0.5, 0, sqrt 0.5): |qz| is the largest component, so R22 is the largest diagonal entry
    q = np.array([0.5, 0.5, 0.0, np.sqrt(0.5)])
    q /= np.linalg.norm(q)
    R = rot.quat_to_dcm(q)
    assert _same_rotation(rot.dcm_to_quat(R), q) < 1e-12
    assert _same_rotation(np.array(_DCM_TO_QUAT_SX(R)).ravel(), q) < 1e-12


def _largest_at(k, q):
    """q with its largest-magnitude component swapped into place k (then Shepperd picks branch k)."""
    q = np.array(q)
    j = int(np.argmax(np.abs(q)))
    q[[j, k]] = q[[k, j]]
    return k, q


dominant = st.tuples(st.integers(0, 3), quats).map(lambda a: _largest_at(*a))


@given(dominant)
def test_dcm_to_quat_is_exact_on_every_branch(kq):
    k, q = kq
    q = q / np.linalg.norm(q)
    assert abs(q[k]) == np.abs(q).max()
    R = rot.quat_to_dcm(q)
    for got in (rot.dcm_to_quat(R), np.array(_DCM_TO_QUAT_SX(R)).ravel()):
        assert got[0] >= 0 and np.linalg.norm(got) == pytest.approx(1.0, abs=1e-14)
        assert _same_rotation(got, q) < 1e-12


@pytest.mark.parametrize("k", range(4))
def test_dcm_to_quat_each_branch_at_a_quarter_turn(k):
    # rotations by 90 deg about x, y, z (and identity): qw = cos 45 deg ties with one vector part;
    # plus half turns about the diagonal axes where a vector part dominates
    axis = np.eye(3)[k - 1] if k else np.zeros(3)
    q = np.concatenate([[np.cos(PI / 4) if k else 1.0], np.sin(PI / 4) * axis])
    R = rot.quat_to_dcm(q)
    assert _same_rotation(rot.dcm_to_quat(R), q) < 1e-14
    n = np.array([1.0, 2.0, 3.0])
    n = np.roll(n, k)                                 # the largest vector part is n's last entry, rolled
    qh = np.concatenate([[0.2], n / np.linalg.norm(n) * np.sqrt(1 - 0.04)])
    assert _same_rotation(rot.dcm_to_quat(rot.quat_to_dcm(qh)), qh) < 1e-14


# ---------------------------------------------------------------------------------------------
# the singularity margin is clamped to [0, 1]
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seq", ["123", "121"])
def test_singularity_margin_is_clamped_to_one_for_a_slightly_unnormalised_dcm(seq):
    # rounding can give |cos theta| = sqrt(R00^2 + R01^2) > 1; the margin never exceeds 1
    R = 1.01 * rot.euler123_to_dcm([0.2, 0.0, 0.4]) if seq == "123" else 1.01 * rot.euler121_to_dcm([0.2, PI / 2, 0.4])
    assert rot.singularity_margin(R, seq) == 1.0
    R_sym = ca.SX.sym("R", 3, 3)
    F = ca.Function("m", [R_sym], [rot.singularity_margin(R_sym, seq)])
    assert float(F(R)) == 1.0
    half = rot.euler123_to_dcm([0.0, PI / 3, 0.0]) if seq == "123" else rot.euler121_to_dcm([0.0, PI / 6, 0.0])
    assert rot.singularity_margin(half, seq) == pytest.approx(0.5, abs=1e-15)


def test_unknown_or_unhashable_sequence_raises_value_error():
    for bad in ("313", None, ["123"]):
        with pytest.raises(ValueError, match=r"unknown Euler sequence .*; valid: '123', '121'"):
            rot.singularity_margin(np.eye(3), bad)


# ---------------------------------------------------------------------------------------------
# input validation: shapes, row vectors, mixed symbols and floats
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [ca.DM.zeros(2, 1), ca.SX.sym("a", 4), ca.SX.sym("a", 3, 3), ca.DM.ones(3, 2),
                                 np.zeros(4), [ca.SX.sym("a"), 0.0]])
def test_three_vectors_of_the_wrong_size_raise(bad):
    with pytest.raises(ValueError, match=r"Euler 123 angles must have 3 elements, got"):
        rot.euler123_to_dcm(bad)


def test_wrong_size_messages_name_the_argument():
    with pytest.raises(ValueError, match=r"body rates pqr must have 3 elements, got 2"):
        rot.euler123_rates(np.zeros(3), [1.0, 2.0])
    with pytest.raises(ValueError, match=r"quaternion must have 4 elements, got 3"):
        rot.quat_to_dcm([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"quaternion b must have 4 elements, got shape \(3, 1\)"):
        rot.quat_multiply([1.0, 0, 0, 0], ca.SX.sym("b", 3))
    with pytest.raises(ValueError, match=r"a DCM must be 3x3, got shape \(3, 1\)"):
        rot.dcm_to_quat(ca.SX.sym("R", 3))
    with pytest.raises(ValueError, match=r"a DCM must be 3x3, got shape \(9,\)"):
        rot.dcm_to_euler121(np.zeros(9))


@pytest.mark.parametrize("kind", [ca.DM, ca.SX])
def test_row_vectors_are_read_as_columns(kind):
    a = np.array([0.3, -0.4, 1.2])
    w = np.array([0.5, -1.0, 2.0])
    if kind is ca.DM:
        got = rot.euler123_rates(ca.DM(a).T, ca.DM(w).T)
    else:
        s = ca.SX.sym("a", 1, 3)
        v = ca.SX.sym("w", 1, 3)
        out = rot.euler123_rates(s, v)
        assert out.shape == (3, 1)
        got = np.array(ca.Function("f", [s, v], [out])(a[None, :], w[None, :])).ravel()
    np.testing.assert_allclose(np.asarray(got).ravel(), rot.euler123_rates(a, w), rtol=1e-15, atol=1e-16)


def test_numpy_rows_columns_and_nested_lists_are_read_as_the_vector():
    """Any vector-like: a (1, 3) or (3, 1) numpy array, or a nested list, is the vector it holds."""
    a, w = np.array([0.3, -0.4, 1.2]), np.array([0.5, -1.0, 2.0])
    want = rot.euler123_rates(a, w)
    for aa, ww in ((a[None, :], w[:, None]), (a[:, None], w[None, :]), ([a.tolist()], [[v] for v in w]),
                   ([[v] for v in a], [w.tolist()])):
        np.testing.assert_allclose(rot.euler123_rates(aa, ww), want, rtol=1e-15, atol=1e-16)
    np.testing.assert_allclose(rot.euler123_to_dcm([a.tolist()]), rot.euler123_to_dcm(a), rtol=1e-15, atol=1e-16)


def test_mixed_symbols_and_floats():
    th = ca.SX.sym("theta")
    R = rot.euler123_to_dcm([0.1, th, 0.3])
    assert isinstance(R, ca.SX) and R.shape == (3, 3)
    np.testing.assert_allclose(np.array(ca.Function("f", [th], [R])(0.2)), rot.euler123_to_dcm([0.1, 0.2, 0.3]),
                               atol=1e-16)
    # a DCM given as nested lists of symbols and numbers
    c, s = ca.SX.sym("c"), ca.SX.sym("s")
    Rz = [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]
    e = rot.dcm_to_euler123(Rz)
    assert isinstance(e, ca.SX)
    got = np.array(ca.Function("f", [c, s], [e])(np.cos(0.7), np.sin(0.7))).ravel()
    np.testing.assert_allclose(got, [0.0, 0.0, 0.7], atol=1e-15)
    # a symbolic angle and numeric rates
    q = rot.quat_rate(ca.SX.sym("q", 4), [0.1, 0.2, 0.3])
    assert isinstance(q, ca.SX) and q.shape == (4, 1)


def test_numeric_results_are_numpy_arrays_and_floats():
    assert isinstance(rot.singularity_margin(np.eye(3), "123"), float)
    assert rot.euler123_to_dcm([0.1, 0.2, 0.3]).shape == (3, 3)
    assert rot.dcm_to_quat(np.eye(3)).shape == (4,)
    assert rot.euler123_rates([0.1, 0.2, 0.3], [1, 2, 3]).shape == (3,)
    np.testing.assert_array_equal(rot.rot_x(0.0), np.eye(3))


@pytest.mark.parametrize("fn,args,message", [
    (rot.euler121_to_dcm, ([1.0, 2.0],), "Euler 121 angles must have 3 elements"),
    (rot.euler123_to_quat, ([1.0],), "Euler 123 angles must have 3 elements"),
    (rot.body_rates_matrix_121, (np.zeros(4),), "Euler 121 angles must have 3 elements"),
    (rot.euler_rates_matrix_123, (np.zeros(2),), "Euler 123 angles must have 3 elements"),
    (rot.euler121_rates, (np.zeros(3), np.zeros(4)), "body rates pqr must have 3 elements"),
    (rot.quat_rate, (np.array([1.0, 0, 0, 0]), np.zeros(2)), "body rates pqr must have 3 elements"),
    (rot.quat_rate, (np.zeros(3), np.zeros(3)), "quaternion a must have 4 elements"),
    (rot.quat_multiply, (np.zeros(4), np.zeros(5)), "quaternion b must have 4 elements"),
    (rot.quat_to_euler123, (np.zeros(3),), "quaternion must have 4 elements"),
    (rot.euler121_to_euler123, (np.zeros(2),), "Euler 121 angles must have 3 elements"),
    (rot.euler123_to_euler121, (np.zeros(2),), "Euler 123 angles must have 3 elements"),
    (rot.singularity_margin, (np.zeros((2, 3)), "123"), r"a DCM must be 3x3, got shape \(2, 3\)"),
], ids=lambda v: v.__name__ if callable(v) else v.replace("\\", "") if isinstance(v, str) else None)
# (no backslash in an id: mutmut passes ids back to pytest, which cannot find an escaped one)
def test_each_function_names_the_argument_of_the_wrong_size(fn, args, message):
    with pytest.raises(ValueError, match=message):
        fn(*args)


# Components (0.6, 0, sqrt 0.28, 0.6) in every order and sign: one component is 0, so the branch
# of that component has radicand 0, while an off-diagonal DCM entry (0.72) exceeds the trace and
# every diagonal entry. Reading an off-diagonal entry in place of a diagonal one picks that branch.
_ADVERSARIAL = sorted({tuple(s * v for s, v in zip(signs, perm))
                       for perm in itertools.permutations((0.6, 0.0, np.sqrt(0.28), 0.6))
                       for signs in ((1, 1, 1, 1), (1, -1, 1, 1), (1, 1, -1, 1), (1, 1, 1, -1))})


@pytest.mark.parametrize("q", _ADVERSARIAL)
def test_dcm_to_quat_with_a_zero_component_and_large_off_diagonal_entries(q):
    q = np.array(q)
    R = rot.quat_to_dcm(q)
    assert _same_rotation(rot.dcm_to_quat(R), q) < 1e-12
    assert _same_rotation(np.array(_DCM_TO_QUAT_SX(R)).ravel(), q) < 1e-12


def test_a_numeric_nested_list_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"a DCM must be 3x3, got shape \(2, 2\)"):
        rot.dcm_to_euler123([[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(rot.dcm_to_euler123([[1, 0, 0], [0, 1, 0], [0, 0, 1]]), np.zeros(3), atol=0)
