"""The vectorised quaternion algebra against independent oracles.

Oracles: ``scipy.spatial.transform.Rotation`` and ``Slerp`` (Hamilton, scalar first with
``scalar_first=True``), high-precision ``decimal`` series for the small-angle forms, and
the group axioms. Inputs (hypothesis, derandomised) include near-identity rotations
(1e-12 rad) and rotations within 1e-12 rad of 180°.
"""

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from orbcal.attitude import (
    attitude_error,
    dcm_from_quat,
    qconj,
    qmul,
    qnormalize,
    quat_exp,
    quat_from_dcm,
    quat_log,
    rotate,
    sign_continuous,
    slerp,
    slerp_series,
)

PROPERTY = settings(derandomize=True, max_examples=200, deadline=None, database=None)

EPS = np.finfo(float).eps  # 2.2e-16
TOL_Q = 8 * EPS  # quaternion components: 1.8e-15 (an angle of 3.6e-15 rad = 7e-10 arcsec)
TOL_RAD = 1e-15 * 8  # rotation vectors and rotated unit vectors (rad): 8e-15 rad = 1.6e-9 arcsec
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


# ---------------------------------------------------------------- strategies
@st.composite
def unit_vectors(draw):
    v = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    n = np.linalg.norm(v)
    return v / n if n > 1e-3 else np.array([0.0, 0.0, 1.0])


angles = st.one_of(
    st.floats(0.0, math.pi),
    st.floats(-12.0, -3.0).map(lambda e: 10.0**e),  # near identity
    st.floats(-12.0, -3.0).map(lambda e: math.pi - 10.0**e),  # near 180°
    st.sampled_from([0.0, 1e-6, math.pi]),
)


@st.composite
def rotvecs(draw):
    """Rotation vectors (rad) with |phi| in [0, pi]."""
    return draw(unit_vectors()) * draw(angles)


@st.composite
def unit_quats(draw):
    """Unit quaternions of either sign: general, near identity and near 180°."""
    general = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(4)])
    if draw(st.booleans()) and np.linalg.norm(general) > 1e-3:
        q = general / np.linalg.norm(general)
    else:
        q = Rotation.from_rotvec(draw(rotvecs())).as_quat(scalar_first=True)
    return q if draw(st.booleans()) else -q


def rot(q):
    return Rotation.from_quat(q, scalar_first=True)


def same_rotation(q1, q2, atol=TOL_Q):
    """``q1`` and ``q2`` equal up to the sign (the same attitude)."""
    q1, q2 = np.asarray(q1), np.asarray(q2)
    return min(np.max(np.abs(q1 - q2)), np.max(np.abs(q1 + q2))) <= atol


def angle_between(q1, q2):
    """The angle (rad) of the rotation from ``q1`` to ``q2``, by scipy."""
    return (rot(q1).inv() * rot(q2)).magnitude()


# ---------------------------------------------------------------- against scipy
@PROPERTY
@given(unit_quats(), unit_quats())
def test_qmul_is_scipy_composition(a, b):
    # scipy: (r_a * r_b).apply(v) == r_a.apply(r_b.apply(v)), i.e. a ⊗ b
    assert same_rotation(qmul(a, b), (rot(a) * rot(b)).as_quat(scalar_first=True))


@PROPERTY
@given(unit_quats())
def test_qconj_is_scipy_inverse(q):
    assert same_rotation(qconj(q), rot(q).inv().as_quat(scalar_first=True))


@PROPERTY
@given(unit_quats(), unit_vectors())
def test_rotate_is_scipy_apply(q, v):
    np.testing.assert_allclose(rotate(q, v), rot(q).apply(v), rtol=0, atol=TOL_RAD)


@PROPERTY
@given(unit_quats())
def test_dcm_is_scipy_matrix(q):
    np.testing.assert_allclose(dcm_from_quat(q), rot(q).as_matrix(), rtol=0, atol=TOL_Q)


@PROPERTY
@given(unit_quats())
def test_quat_from_dcm_round_trip_and_scipy(q):
    q_back = quat_from_dcm(dcm_from_quat(q))
    assert q_back[0] >= 0.0
    assert same_rotation(q_back, q)
    assert same_rotation(quat_from_dcm(rot(q).as_matrix()), q)
    assert same_rotation(quat_from_dcm(rot(q).as_matrix()),
                         Rotation.from_matrix(rot(q).as_matrix()).as_quat(scalar_first=True))


@pytest.mark.parametrize("eps", [0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-3])
@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [-1, 2, 0.5]])
def test_quat_from_dcm_near_180(axis, eps):
    # Shepperd's branch choice keeps the division well-conditioned where q0 -> 0.
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    q = Rotation.from_rotvec((math.pi - eps) * axis).as_quat(scalar_first=True)
    q_back = quat_from_dcm(Rotation.from_quat(q, scalar_first=True).as_matrix())
    assert same_rotation(q_back, q)
    np.testing.assert_allclose(dcm_from_quat(q_back), rot(q).as_matrix(), rtol=0, atol=TOL_Q)


@PROPERTY
@given(rotvecs())
def test_quat_exp_is_scipy_from_rotvec(phi):
    q_ref = Rotation.from_rotvec(phi).as_quat(scalar_first=True)
    np.testing.assert_allclose(quat_exp(phi), q_ref, rtol=0, atol=TOL_Q)
    assert abs(np.linalg.norm(quat_exp(phi)) - 1.0) <= 2 * EPS


@PROPERTY
@given(unit_quats())
def test_quat_log_is_scipy_as_rotvec(q):
    phi = quat_log(q)
    assert np.linalg.norm(phi) <= math.pi + 4 * EPS  # the shorter way round
    if np.linalg.norm(phi) < math.pi - 1e-7:
        np.testing.assert_allclose(phi, rot(q).as_rotvec(), rtol=0, atol=TOL_RAD)
    else:  # at 180° the sign of the axis is a free choice: compare the rotations
        assert angle_between(Rotation.from_rotvec(phi).as_quat(scalar_first=True), q) <= TOL_RAD


@PROPERTY
@given(rotvecs())
def test_log_of_exp_is_identity(phi):
    assume(np.linalg.norm(phi) < math.pi)  # at exactly pi, -phi is an equal answer
    np.testing.assert_allclose(quat_log(quat_exp(phi)), phi, rtol=0, atol=TOL_RAD)


@PROPERTY
@given(unit_quats())
def test_exp_of_log_is_identity(q):
    assert same_rotation(quat_exp(quat_log(q)), q)


@PROPERTY
@given(unit_quats())
def test_log_of_q_and_minus_q_equal(q):
    assume(q[0] != 0.0)  # exactly 180°: +pi and -pi about the axis are both right
    np.testing.assert_array_equal(quat_log(q), quat_log(-q))


@PROPERTY
@given(unit_quats(), st.sampled_from([0.25, 0.999, 1.001, 3.0]))
def test_log_does_not_depend_on_the_norm(q, c):
    # The rotation angle 2 atan2(|v|, q0) is scale-free; a clip of q0 to [-1, 1] broke it.
    np.testing.assert_allclose(quat_log(c * q), quat_log(q), rtol=0, atol=TOL_RAD)


# ---------------------------------------------------------------- small angles
getcontext().prec = 50


def _sin_cos_half_decimal(phi):
    """(sin(a/2)/a, cos(a/2)) of a = |phi| by Taylor series in 50-digit decimal (a <= 1e-2)."""
    a = sum(Decimal(p) * Decimal(p) for p in phi).sqrt()
    x = a / 2
    s, c, term_s, term_c = Decimal(0), Decimal(0), x, Decimal(1)
    for n in range(12):
        s += term_s
        c += term_c
        term_s *= -x * x / ((2 * n + 2) * (2 * n + 3))
        term_c *= -x * x / ((2 * n + 1) * (2 * n + 2))
    return s / a, c


SMALL_ANGLES = [1e-15, 1e-12, 1e-9, 3e-7, 9.999e-7, 1e-6, 1.0001e-6, 3e-6, 1e-4, 1e-3, 1e-2]


@pytest.mark.parametrize("a", SMALL_ANGLES)
def test_small_angle_exp_and_log_accurate(a):
    phi = a * np.array([0.6, -0.48, 0.64])
    k, c = _sin_cos_half_decimal(phi)
    q = quat_exp(phi)
    assert abs(q[0] - float(c)) <= EPS
    for i in range(3):
        exact = k * Decimal(phi[i])
        assert abs(Decimal(q[i + 1]) - exact) <= Decimal(1e-15) * abs(exact)
    # log back from the correctly rounded quaternion: relative 1e-15
    q_exact = np.array([float(c)] + [float(k * Decimal(p)) for p in phi])
    phi_back = quat_log(q_exact)
    np.testing.assert_allclose(phi_back, phi, rtol=1e-15, atol=0)


# ---------------------------------------------------------------- slerp
@PROPERTY
@given(unit_quats(), unit_quats(), st.floats(0.0, 1.0))
def test_slerp_is_scipy_slerp(q_a, q_b, tau):
    assume(angle_between(q_a, q_b) < math.pi - 1e-6)  # at 180° the way round is a choice
    assert same_rotation(slerp(q_a, q_b, 0.0), q_a)
    assert same_rotation(slerp(q_a, q_b, 1.0), q_b)
    ref = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([q_a, q_b]), scalar_first=True))
    for t in (0.5, tau):
        assert same_rotation(slerp(q_a, q_b, t), ref([t]).as_quat(scalar_first=True)[0], atol=1e-14)
    q_mid = slerp(q_a, q_b, 0.5)
    assert abs(angle_between(q_a, q_mid) - angle_between(q_mid, q_b)) <= 1e-14


@PROPERTY
@given(st.lists(st.floats(0.01, 10.0), min_size=1, max_size=12), st.data())
def test_slerp_series_hits_samples_and_matches_scipy(steps, data):
    t_src = np.cumsum(np.array([0.0] + steps))
    q_src = np.stack([data.draw(unit_quats()) for _ in t_src])
    assume(all(angle_between(q_src[i], q_src[i + 1]) < math.pi - 1e-6 for i in range(len(t_src) - 1)))
    q_at = slerp_series(t_src, q_src, t_src)
    for q1, q2 in zip(q_at, q_src, strict=True):
        assert same_rotation(q1, q2, atol=1e-14)
    t_mid = 0.5 * (t_src[1:] + t_src[:-1])
    ref = Slerp(t_src, Rotation.from_quat(q_src, scalar_first=True))(t_mid).as_quat(scalar_first=True)
    for q1, q2 in zip(slerp_series(t_src, q_src, t_mid), ref, strict=True):
        assert same_rotation(q1, q2, atol=1e-14)
    # outside the samples the end attitudes are held
    q_out = slerp_series(t_src, q_src, np.array([t_src[0] - 5.0, t_src[-1] + 5.0]))
    assert same_rotation(q_out[0], q_src[0], atol=1e-14)
    assert same_rotation(q_out[1], q_src[-1], atol=1e-14)


def test_slerp_series_single_sample_is_held():
    q = quat_exp([0.1, -0.2, 0.3])
    out = slerp_series([5.0], [q], [0.0, 5.0, 9.0])
    assert out.shape == (3, 4)
    np.testing.assert_allclose(out, np.tile(q, (3, 1)), rtol=0, atol=TOL_Q)


# ---------------------------------------------------------------- sign continuity
@PROPERTY
@given(st.lists(st.booleans(), min_size=1, max_size=60), unit_quats(), rotvecs())
def test_sign_continuous_removes_any_flip_pattern(flips, q0, phi):
    n = len(flips)
    step = quat_exp(phi / 8.0)  # at most 22.5° between samples
    q = [q0]
    for _ in range(n - 1):
        q.append(qmul(q[-1], step))
    q = np.stack(q)
    q = sign_continuous(q)  # the reference: a series without flips
    s = np.where(flips, -1.0, 1.0)
    fixed = sign_continuous(q * s[:, None])
    np.testing.assert_array_equal(fixed, s[0] * q)  # one global sign, the first sample's
    assert np.all(np.einsum("ij,ij->i", fixed[1:], fixed[:-1]) >= 0.0)


# ---------------------------------------------------------------- group axioms
@PROPERTY
@given(unit_quats(), unit_quats(), unit_quats())
def test_group_axioms(a, b, c):
    np.testing.assert_allclose(qmul(qmul(a, b), c), qmul(a, qmul(b, c)), rtol=0, atol=TOL_Q)
    np.testing.assert_array_equal(qmul(a, IDENTITY), a)
    np.testing.assert_array_equal(qmul(IDENTITY, a), a)
    np.testing.assert_allclose(qmul(a, qconj(a)), IDENTITY, rtol=0, atol=TOL_Q)
    np.testing.assert_allclose(qmul(qconj(a), a), IDENTITY, rtol=0, atol=TOL_Q)
    np.testing.assert_allclose(qconj(qmul(a, b)), qmul(qconj(b), qconj(a)), rtol=0, atol=TOL_Q)
    assert abs(np.linalg.norm(qmul(a, b)) - 1.0) <= 4 * EPS


# ---------------------------------------------------------------- broadcasting
def test_broadcasting_shapes_and_values():
    rng = np.random.default_rng(20240601)
    A = qnormalize(rng.normal(size=(5, 1, 4)))
    B = qnormalize(rng.normal(size=(3, 4)))
    V = rng.normal(size=(3, 3))
    P = rng.normal(size=(2, 7, 3))
    AB = qmul(A, B)
    assert AB.shape == (5, 3, 4)
    assert np.array_equal(AB[4, 2], qmul(A[4, 0], B[2]))
    assert rotate(B[0], V).shape == (3, 3)
    assert np.allclose(rotate(B[0], V)[1], rotate(B[0], V[1]), rtol=0, atol=TOL_RAD)
    assert rotate(A, V).shape == (5, 3, 3)
    assert dcm_from_quat(AB).shape == (5, 3, 3, 3)
    assert np.array_equal(dcm_from_quat(AB)[1, 2], dcm_from_quat(AB[1, 2]))
    assert quat_from_dcm(dcm_from_quat(AB)).shape == (5, 3, 4)
    assert quat_exp(P).shape == (2, 7, 4)
    assert quat_log(quat_exp(P)).shape == (2, 7, 3)
    assert attitude_error(A, B).shape == (5, 3, 3)
    assert slerp(B[0], B[1], np.linspace(0.0, 1.0, 11)).shape == (11, 4)
    assert slerp(B, B[::-1], 0.3).shape == (3, 4)
    assert slerp_series([0.0, 1.0, 2.0], B, np.linspace(-1, 3, 9)).shape == (9, 4)
    assert qconj(A).shape == (5, 1, 4)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: qmul([1.0, 0.0, 0.0], IDENTITY), r"Expected a to have shape \(\.\.\., 4\), got \(3,\)"),
        (lambda: qmul(IDENTITY, np.ones((2, 5))), r"Expected b to have shape \(\.\.\., 4\), got \(2, 5\)"),
        (lambda: qconj([1.0, 0.0, 0.0]), r"Expected q to have shape \(\.\.\., 4\), got \(3,\)"),
        (lambda: qnormalize(np.ones(3)), r"Expected q to have shape \(\.\.\., 4\), got \(3,\)"),
        (lambda: rotate([1.0, 0.0, 0.0], [1.0, 0.0, 0.0]), r"Expected q_XY to have shape \(\.\.\., 4\)"),
        (lambda: rotate(IDENTITY, np.ones(4)), r"Expected v_Y to have shape \(\.\.\., 3\), got \(4,\)"),
        (lambda: dcm_from_quat(np.ones(3)), r"Expected q_XY to have shape \(\.\.\., 4\), got \(3,\)"),
        (lambda: quat_from_dcm(np.eye(4)), r"Expected C_XY to have shape \(\.\.\., 3, 3\), got \(4, 4\)"),
        (lambda: quat_exp(np.ones(4)), r"Expected phi to have shape \(\.\.\., 3\), got \(4,\)"),
        (lambda: quat_log(np.ones(3)), r"Expected q to have shape \(\.\.\., 4\), got \(3,\)"),
        (lambda: attitude_error(np.ones(3), IDENTITY), r"Expected q_XR to have shape \(\.\.\., 4\)"),
        (lambda: attitude_error(IDENTITY, np.ones(3)), r"Expected q_XB to have shape \(\.\.\., 4\)"),
        (lambda: sign_continuous(np.ones((5, 3))), r"Expected q to have shape \(\.\.\., 4\), got \(5, 3\)"),
        (lambda: slerp(np.ones(3), IDENTITY, 0.5), r"Expected q_a to have shape \(\.\.\., 4\)"),
        (lambda: slerp(IDENTITY, np.ones(3), 0.5), r"Expected q_b to have shape \(\.\.\., 4\)"),
        (lambda: slerp_series([0.0, 1.0], np.ones((3, 4)), [0.5]), r"q_src of shape \(N, 4\).*\(3, 4\)"),
        (lambda: slerp_series([], np.ones((0, 4)), [0.5]), r"N >= 1"),
    ],
)
def test_bad_shapes_raise_value_error_naming_the_shape(call, message):
    with pytest.raises(ValueError, match=message):
        call()
