"""Scalar quaternion kernels (numba) for the inner time loops.

Each takes 1-D float64 arrays (``q``: 4, ``v``: 3) and writes into ``out`` where a result
is an array, so that the loops allocate nothing. Same convention as
:mod:`orbcal.attitude.quaternion` (Hamilton, scalar first); ``tests/attitude/test_kernels.py``
checks each against its vectorised twin, ``tests/attitude/test_jit_off.py`` with the JIT off.
"""

import math

from orbcal._jit import jit

__all__ = [
    "qmul_into", "qconj_into", "qnormalize_inplace", "rotate_into", "rotate_inv_into",
    "dcm_into", "qexp_into", "qlog_into", "qerror_into", "qpropagate_inplace",
    "dcm_exp_neg_into", "coning_increment_into",
]


@jit
def qmul_into(a, b, out):
    """``out = a ⊗ b`` (Markley & Crassidis 2014, eq. 2.82a). ``out`` may not alias ``a``/``b``."""
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]


@jit
def qconj_into(q, out):
    """``out = conj(q)``."""
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]


@jit
def qnormalize_inplace(q):
    """Scale ``q`` to unit norm."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q[0] /= n
    q[1] /= n
    q[2] /= n
    q[3] /= n


@jit
def rotate_into(q, v, out):
    """``out = C(q) v``: a vector given in Y resolved in X, for ``q = q_XY``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    # t = 2 u × v ; out = v + w t + u × t
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    out[0] = v[0] + w * tx + (y * tz - z * ty)
    out[1] = v[1] + w * ty + (z * tx - x * tz)
    out[2] = v[2] + w * tz + (x * ty - y * tx)


@jit
def rotate_inv_into(q, v, out):
    """``out = C(q)ᵀ v``: a vector given in X resolved in Y, for ``q = q_XY``."""
    w, x, y, z = q[0], -q[1], -q[2], -q[3]
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    out[0] = v[0] + w * tx + (y * tz - z * ty)
    out[1] = v[1] + w * ty + (z * tx - x * tz)
    out[2] = v[2] + w * tz + (x * ty - y * tx)


@jit
def dcm_into(q, C):
    """``C = C_XY`` (3x3) of the unit quaternion ``q = q_XY``."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    C[0, 0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    C[0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    C[0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    C[1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    C[1, 1] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    C[1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    C[2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    C[2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    C[2, 2] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)


@jit
def qexp_into(phi, out):
    """``out = exp(φ)``: the unit quaternion of the rotation vector ``φ`` (rad)."""
    a = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if a < 1e-6:
        k = 0.5 - a * a / 48.0
    else:
        k = math.sin(0.5 * a) / a
    out[0] = math.cos(0.5 * a)
    out[1] = k * phi[0]
    out[2] = k * phi[1]
    out[3] = k * phi[2]


@jit
def qlog_into(q, out):
    """``out = log(q)``: the rotation vector (rad) of ``q``, the shorter way round."""
    sgn = 1.0 if q[0] >= 0.0 else -1.0
    w = sgn * q[0]
    x, y, z = sgn * q[1], sgn * q[2], sgn * q[3]
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-6:
        k = 2.0 / w * (1.0 - s * s / (3.0 * w * w))
    else:
        k = 2.0 * math.atan2(s, w) / s
    out[0] = k * x
    out[1] = k * y
    out[2] = k * z


@jit
def qerror_into(q_XR, q_XB, out):
    """``out = log(conj(q_XR) ⊗ q_XB)``: attitude error of B against R, resolved in R."""
    a0, a1, a2, a3 = q_XR[0], -q_XR[1], -q_XR[2], -q_XR[3]
    b0, b1, b2, b3 = q_XB[0], q_XB[1], q_XB[2], q_XB[3]
    d0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    d1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    d2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    d3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    sgn = 1.0 if d0 >= 0.0 else -1.0
    w = sgn * d0
    x, y, z = sgn * d1, sgn * d2, sgn * d3
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-6:
        k = 2.0 / w * (1.0 - s * s / (3.0 * w * w))
    else:
        k = 2.0 * math.atan2(s, w) / s
    out[0] = k * x
    out[1] = k * y
    out[2] = k * z


@jit
def qpropagate_inplace(q, phi):
    """``q ← q ⊗ exp(φ)``: right-multiply by the rotation of the body-frame increment ``φ``.

    The exact step of ``dq/dt = 0.5 q ⊗ [0, ω]`` for ``φ = ω Δt`` at constant ω.
    """
    a = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if a < 1e-6:
        k = 0.5 - a * a / 48.0
    else:
        k = math.sin(0.5 * a) / a
    e0 = math.cos(0.5 * a)
    e1, e2, e3 = k * phi[0], k * phi[1], k * phi[2]
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    q[0] = q0 * e0 - q1 * e1 - q2 * e2 - q3 * e3
    q[1] = q0 * e1 + q1 * e0 + q2 * e3 - q3 * e2
    q[2] = q0 * e2 - q1 * e3 + q2 * e0 + q3 * e1
    q[3] = q0 * e3 + q1 * e2 - q2 * e1 + q3 * e0
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q[0] /= n
    q[1] /= n
    q[2] /= n
    q[3] /= n


@jit
def dcm_exp_neg_into(phi, C):
    """``C = exp(−[φ×]) = I − s[φ×] + c[φ×]²`` (Rodrigues; ``s = sin a/a``, ``c = (1 − cos a)/a²``).

    The DCM that carries a vector resolved in a frame to the same frame rotated by ``φ``:
    the transition of an attitude error over a step with body rotation ``φ``.
    """
    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if a2 < 1e-8:
        s = 1.0 - a2 / 6.0
        c = 0.5 - a2 / 24.0
    else:
        a = math.sqrt(a2)
        s = math.sin(a) / a
        c = (1.0 - math.cos(a)) / a2
    x, y, z = phi[0], phi[1], phi[2]
    C[0, 0] = 1.0 + c * (x * x - a2)
    C[1, 1] = 1.0 + c * (y * y - a2)
    C[2, 2] = 1.0 + c * (z * z - a2)
    C[0, 1] = s * z + c * x * y
    C[1, 0] = -s * z + c * x * y
    C[0, 2] = -s * y + c * x * z
    C[2, 0] = s * y + c * x * z
    C[1, 2] = s * x + c * y * z
    C[2, 1] = -s * x + c * y * z


@jit
def coning_increment_into(w0, w1, h, phi):
    """Rotation vector of a step of ``h`` with the rate linear from ``w0`` to ``w1``: the
    trapezoid plus the coning term ``h²/12 w0 × w1`` (second order in ``h``)."""
    hh = h * h / 12.0
    phi[0] = 0.5 * (w0[0] + w1[0]) * h + hh * (w0[1] * w1[2] - w0[2] * w1[1])
    phi[1] = 0.5 * (w0[1] + w1[1]) * h + hh * (w0[2] * w1[0] - w0[0] * w1[2])
    phi[2] = 0.5 * (w0[2] + w1[2]) * h + hh * (w0[0] * w1[1] - w0[1] * w1[0])
