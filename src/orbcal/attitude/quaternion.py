"""Vectorised quaternion algebra on ``(..., 4)`` float arrays, Hamilton, scalar first.

See ``orbcal.conventions``. References: Markley & Crassidis (2014), ch. 2 (eqs. 2.82-2.95).
"""

import numpy as np

__all__ = [
    "qmul", "qconj", "qnormalize", "rotate", "dcm_from_quat", "quat_from_dcm",
    "quat_exp", "quat_log", "attitude_error", "sign_continuous", "slerp", "slerp_series",
]

_SMALL = 1e-6  # below this angle (rad) the series forms are exact to double precision


def _as_quat(q, name="q"):
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"Expected {name} to have shape (..., 4), got {q.shape}")
    return q


def _as_vec(v, name="v"):
    v = np.asarray(v, dtype=float)
    if v.shape[-1:] != (3,):
        raise ValueError(f"Expected {name} to have shape (..., 3), got {v.shape}")
    return v


def qmul(a, b):
    """Hamilton product ``a ⊗ b``.

    Parameters
    ----------
    a, b : array_like, shape (..., 4)
        Scalar-first quaternions (broadcast against each other).

    Returns
    -------
    ndarray, shape (..., 4)
        ``q_XZ = qmul(q_XY, q_YZ)``.
    """
    a = _as_quat(a, "a")
    b = _as_quat(b, "b")
    a0, a1, a2, a3 = np.moveaxis(a, -1, 0)
    b0, b1, b2, b3 = np.moveaxis(b, -1, 0)
    return np.stack([
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    ], axis=-1)


def qconj(q):
    """Conjugate ``[q0, -q1, -q2, -q3]`` (the inverse of a unit quaternion): ``q_YX``."""
    q = _as_quat(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def qnormalize(q):
    """Unit quaternion along ``q``, shape (..., 4)."""
    q = _as_quat(q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def dcm_from_quat(q_XY):
    """Direction-cosine matrix ``C_XY`` of ``q_XY`` (``v_X = C_XY @ v_Y``), shape (..., 3, 3)."""
    q = qnormalize(_as_quat(q_XY, "q_XY"))
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    C = np.empty(q.shape[:-1] + (3, 3))
    C[..., 0, 0] = 1 - 2 * (q2 * q2 + q3 * q3)
    C[..., 0, 1] = 2 * (q1 * q2 - q0 * q3)
    C[..., 0, 2] = 2 * (q1 * q3 + q0 * q2)
    C[..., 1, 0] = 2 * (q1 * q2 + q0 * q3)
    C[..., 1, 1] = 1 - 2 * (q1 * q1 + q3 * q3)
    C[..., 1, 2] = 2 * (q2 * q3 - q0 * q1)
    C[..., 2, 0] = 2 * (q1 * q3 - q0 * q2)
    C[..., 2, 1] = 2 * (q2 * q3 + q0 * q1)
    C[..., 2, 2] = 1 - 2 * (q1 * q1 + q2 * q2)
    return C


def quat_from_dcm(C_XY):
    """Unit quaternion ``q_XY`` (scalar part >= 0) of a rotation matrix, shape (..., 4).

    Shepperd's method: pick the largest of ``4 q_i^2`` for a well-conditioned division.
    """
    C = np.asarray(C_XY, dtype=float)
    if C.shape[-2:] != (3, 3):
        raise ValueError(f"Expected C_XY to have shape (..., 3, 3), got {C.shape}")
    tr = C[..., 0, 0] + C[..., 1, 1] + C[..., 2, 2]
    d = np.stack([tr, C[..., 0, 0], C[..., 1, 1], C[..., 2, 2]], axis=-1)
    k = np.argmax(d, axis=-1)
    q = np.empty(C.shape[:-2] + (4,))
    c = {(i, j): C[..., i, j] for i in range(3) for j in range(3)}
    cand = [
        np.stack([1 + tr, c[2, 1] - c[1, 2], c[0, 2] - c[2, 0], c[1, 0] - c[0, 1]], axis=-1),
        np.stack([c[2, 1] - c[1, 2], 1 + 2 * c[0, 0] - tr, c[0, 1] + c[1, 0], c[0, 2] + c[2, 0]], axis=-1),
        np.stack([c[0, 2] - c[2, 0], c[0, 1] + c[1, 0], 1 + 2 * c[1, 1] - tr, c[1, 2] + c[2, 1]], axis=-1),
        np.stack([c[1, 0] - c[0, 1], c[0, 2] + c[2, 0], c[1, 2] + c[2, 1], 1 + 2 * c[2, 2] - tr], axis=-1),
    ]
    for i in range(4):
        sel = k == i
        q[sel] = cand[i][sel]
    q = qnormalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def rotate(q_XY, v_Y):
    """``v_X = q_XY ⊗ [0, v_Y] ⊗ conj(q_XY)``, shape (..., 3)."""
    q = _as_quat(q_XY, "q_XY")
    v = _as_vec(v_Y, "v_Y")
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_exp(phi):
    """Unit quaternion of the rotation vector ``phi`` (rad), shape (..., 3) -> (..., 4).

    ``q = [cos(|φ|/2), sin(|φ|/2) φ/|φ|]``, with the Taylor series below 1e-6 rad.
    """
    phi = _as_vec(phi, "phi")
    a = np.linalg.norm(phi, axis=-1, keepdims=True)
    half = 0.5 * a
    small = a < _SMALL
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(small, 0.5 - a * a / 48.0, np.sin(half) / np.where(small, 1.0, a))
    return np.concatenate([np.cos(half), k * phi], axis=-1)


def quat_log(q):
    """Rotation vector (rad) of a unit quaternion, the shorter way round: shape (..., 3).

    Inverse of :func:`quat_exp`; ``q`` and ``-q`` give the same result.
    """
    q = _as_quat(q)
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    w = q[..., :1]  # no clipping: atan2 needs none, and a clip made the result depend on |q|
    ang = 2.0 * np.arctan2(s, w)
    small = s < _SMALL
    # Both branches are evaluated: feed each only its own values, or the series overflows
    # (a RuntimeWarning) where q0 is tiny, i.e. near 180°.
    w_small = np.where(small, w, 1.0)
    s_small = np.where(small, s, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(small, 2.0 / w_small * (1.0 - s_small * s_small / (3.0 * w_small * w_small)),
                     ang / np.where(small, 1.0, s))
    return k * q[..., 1:]


def attitude_error(q_XR, q_XB):
    """Small-angle attitude error ``δθ = log(conj(q_XR) ⊗ q_XB)`` (rad), resolved in R.

    Zero when the attitudes agree, whichever their signs; ``q_XB = q_XR ⊗ exp(δθ)``.
    """
    q_XR = _as_quat(q_XR, "q_XR")
    q_XB = _as_quat(q_XB, "q_XB")
    return quat_log(qmul(qconj(q_XR), q_XB))


def sign_continuous(q):
    """The series ``q`` (N, 4) with signs flipped so that consecutive rows have dot >= 0."""
    q = np.array(_as_quat(q), dtype=float, copy=True)
    if q.ndim != 2 or len(q) == 0:
        return q
    d = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.concatenate([[1.0], np.cumprod(np.where(d < 0, -1.0, 1.0))])
    return q * flips[:, None]


def slerp(q_a, q_b, tau):
    """Spherical linear interpolation from ``q_a`` (tau=0) to ``q_b`` (tau=1), the short way."""
    q_a = _as_quat(q_a, "q_a")
    q_b = _as_quat(q_b, "q_b")
    tau = np.asarray(tau, dtype=float)[..., None]
    d = np.sum(q_a * q_b, axis=-1, keepdims=True)
    q_b = np.where(d < 0, -q_b, q_b)
    dq = qmul(qconj(q_a), q_b)
    return qnormalize(qmul(q_a, quat_exp(tau * quat_log(dq))))


def slerp_series(t_src, q_src, t):
    """Attitude at times ``t`` by SLERP between the samples ``(t_src, q_src)``.

    Parameters
    ----------
    t_src : ndarray, shape (N,)
        Strictly increasing sample times (s).
    q_src : ndarray, shape (N, 4)
        Attitudes at ``t_src`` (any signs).
    t : ndarray, shape (K,)
        Query times; outside ``[t_src[0], t_src[-1]]`` the end samples are held.
    """
    t_src = np.asarray(t_src, dtype=float)
    t = np.asarray(t, dtype=float)
    q_src = _as_quat(q_src, "q_src")
    if t_src.ndim != 1 or len(t_src) == 0 or q_src.shape != t_src.shape + (4,):
        raise ValueError(
            f"Expected t_src of shape (N,) and q_src of shape (N, 4) with N >= 1, "
            f"got {t_src.shape} and {q_src.shape}"
        )
    if len(t_src) == 1:  # one sample: hold it (there is nothing to interpolate)
        return np.broadcast_to(qnormalize(q_src[0]), t.shape + (4,)).copy()
    q_src = sign_continuous(q_src)
    i = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, len(t_src) - 2)
    span = t_src[i + 1] - t_src[i]
    tau = np.clip((t - t_src[i]) / span, 0.0, 1.0)
    return slerp(q_src[i], q_src[i + 1], tau)
