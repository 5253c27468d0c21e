"""Each scalar numba kernel equals its vectorised twin in ``orbcal.attitude`` to 1e-15.

The twins are themselves checked against scipy in ``test_quaternion.py``; here the
question is only whether the hand-written scalar forms (and their small-angle branches)
give the same numbers. Inputs: unit quaternions of either sign (incl. near identity and
near 180°) and rotation vectors from 1e-12 rad to pi.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orbcal.attitude import (
    attitude_error,
    dcm_from_quat,
    qconj,
    qmul,
    qnormalize,
    quat_exp,
    quat_log,
    rotate,
)
from orbcal.attitude import kernels as K

PROPERTY = settings(derandomize=True, max_examples=200, deadline=None, database=None)
TOL = 1e-15  # quaternion components, unit-vector components; rad for rotation vectors


@st.composite
def unit_vectors(draw):
    v = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    n = np.linalg.norm(v)
    return v / n if n > 1e-3 else np.array([1.0, 0.0, 0.0])


angles = st.one_of(
    st.floats(0.0, math.pi),
    st.floats(-12.0, -3.0).map(lambda e: 10.0**e),
    st.floats(-12.0, -3.0).map(lambda e: math.pi - 10.0**e),
    st.sampled_from([0.0, 9.999999e-7, 1e-6, 1.000001e-6, math.pi]),  # the series threshold
)


@st.composite
def rotvecs(draw):
    return draw(unit_vectors()) * draw(angles)


@st.composite
def unit_quats(draw):
    q = quat_exp(draw(rotvecs()))
    return q if draw(st.booleans()) else -q


def close(a, b, tol=TOL):
    np.testing.assert_allclose(a, b, rtol=0, atol=tol)


@PROPERTY
@given(unit_quats(), unit_quats())
def test_qmul_into(a, b):
    out = np.empty(4)
    K.qmul_into(a, b, out)
    close(out, qmul(a, b))


@PROPERTY
@given(unit_quats())
def test_qconj_into(q):
    out = np.empty(4)
    K.qconj_into(q, out)
    np.testing.assert_array_equal(out, qconj(q))


@PROPERTY
@given(unit_quats(), st.floats(1e-3, 1e3))
def test_qnormalize_inplace(q, scale):
    q_raw = scale * q
    q_k = q_raw.copy()
    K.qnormalize_inplace(q_k)
    close(q_k, qnormalize(q_raw))


@PROPERTY
@given(unit_quats(), unit_vectors())
def test_rotate_into(q, v):
    out = np.empty(3)
    K.rotate_into(q, v, out)
    close(out, rotate(q, v))


@PROPERTY
@given(unit_quats(), unit_vectors())
def test_rotate_inv_into(q, v):
    out = np.empty(3)
    K.rotate_inv_into(q, v, out)
    close(out, rotate(qconj(q), v))
    close(out, dcm_from_quat(q).T @ v, tol=4 * TOL)


@PROPERTY
@given(unit_quats())
def test_dcm_into(q):
    C = np.empty((3, 3))
    K.dcm_into(q, C)
    close(C, dcm_from_quat(q))


@PROPERTY
@given(rotvecs())
def test_qexp_into(phi):
    out = np.empty(4)
    K.qexp_into(phi, out)
    close(out, quat_exp(phi))


@PROPERTY
@given(unit_quats())
def test_qlog_into(q):
    out = np.empty(3)
    K.qlog_into(q, out)
    if abs(q[0]) > 0.0:
        close(out, quat_log(q))
    else:  # exactly 180°: either sign of the axis is right
        assert min(np.abs(out - quat_log(q)).max(), np.abs(out + quat_log(q)).max()) <= TOL


@PROPERTY
@given(unit_quats(), rotvecs(), st.booleans())
def test_qerror_into(q_XR, dtheta, flip):
    q_XB = qmul(q_XR, quat_exp(dtheta)) * (-1.0 if flip else 1.0)
    out = np.empty(3)
    K.qerror_into(q_XR, q_XB, out)
    ref = attitude_error(q_XR, q_XB)
    if np.linalg.norm(ref) < math.pi - 1e-9:
        close(out, ref)
    else:  # at 180° the sign of the axis is a free choice
        assert min(np.abs(out - ref).max(), np.abs(out + ref).max()) <= TOL


@PROPERTY
@given(unit_quats(), rotvecs())
def test_qpropagate_inplace(q, phi):
    q_k = q.copy()
    K.qpropagate_inplace(q_k, phi)
    close(q_k, qnormalize(qmul(q, quat_exp(phi))))


@pytest.mark.parametrize("a", [1e-15, 1e-12, 1e-9, 3e-7, 9.999e-7, 1e-6, 1.0001e-6, 1e-4])
def test_small_angle_branches_agree_relatively(a):
    # Absolute 1e-15 says nothing about a 1e-9 rad rotation: compare relative to its size.
    phi = a * np.array([0.6, -0.48, 0.64])
    q = np.empty(4)
    K.qexp_into(phi, q)
    np.testing.assert_allclose(q, quat_exp(phi), rtol=1e-15, atol=0)
    out = np.empty(3)
    K.qlog_into(q, out)
    np.testing.assert_allclose(out, quat_log(q), rtol=1e-15, atol=0)
    np.testing.assert_allclose(out, phi, rtol=1e-15, atol=0)
    q_XR = quat_exp([0.3, -1.2, 2.0])
    q_XB = qmul(q_XR, q)
    K.qerror_into(q_XR, q_XB, out)
    ref = attitude_error(q_XR, q_XB)
    np.testing.assert_allclose(out, ref, rtol=1e-15, atol=0)
    np.testing.assert_allclose(out, phi, rtol=0, atol=4e-16)  # the product's rounding


def test_dcm_exp_neg_is_the_transpose_of_the_rotation_matrix():
    """exp(−[φ×]) = C(exp(φ))ᵀ, for small and large angles."""
    from scipy.spatial.transform import Rotation

    from orbcal.attitude.kernels import dcm_exp_neg_into

    rng = np.random.default_rng(9)
    for scale in (1e-9, 1e-5, 1e-3, 0.5, 3.0):
        phi = rng.standard_normal(3) * scale
        C = np.zeros((3, 3))
        dcm_exp_neg_into(phi, C)
        assert np.allclose(C, Rotation.from_rotvec(phi).as_matrix().T, rtol=0, atol=1e-15)


def test_coning_increment_is_exact_for_a_constant_rate_and_second_order_otherwise():
    from orbcal.attitude.kernels import coning_increment_into

    w = np.array([0.1, -0.2, 0.3])
    phi = np.zeros(3)
    coning_increment_into(w, w, 0.5, phi)
    assert np.allclose(phi, w * 0.5, rtol=0, atol=1e-17)
    w0, w1 = np.array([0.3, 0.0, 0.0]), np.array([0.3, 0.2, 0.0])
    coning_increment_into(w0, w1, 0.1, phi)
    assert phi[2] == pytest.approx(0.1**2 / 12 * (0.3 * 0.2))  # the coning term, about z
