"""The gyro calibration applied: ``ω_S = M⁻¹(ω*_G − b)``, the inverse of the contract's
model ``ω*_G = M ω_S + b`` (``../shared/interface.md``, "The model that is calibrated").

One function for every estimator and for the bound: on rates sampled at instants or on the
mean rates of intervals (:func:`correct_rates`), on angle increments
(:func:`correct_increments`, ``φ_S = M⁻¹(φ_G − b Δt)``), and one numba twin for a kernel's
time loop (:func:`correct_into`); for a unit of N gyros the least-squares rate of the channels
present in each row (:func:`correct_unit`, ``M⁺ = (MᵀM)⁻¹Mᵀ``).
"""

import numpy as np

from orbcal._jit import jit

__all__ = ["correct_rates", "correct_increments", "correct_into", "correct_unit"]


def _apply(Minv, X):
    """``X @ Minv.T`` for ``X`` (N, 3), by columns (numpy's matmul is slow for this shape)."""
    out = np.empty_like(X)
    for r in range(3):
        out[:, r] = Minv[r, 0] * X[:, 0] + Minv[r, 1] * X[:, 1] + Minv[r, 2] * X[:, 2]
    return out


def correct_rates(omega_G, b_G, Minv):
    """``ω_S = M⁻¹(ω*_G − b)`` row by row.

    Parameters
    ----------
    omega_G : ndarray, shape (N, 3)
        Measured rates in G (rad/s): samples at instants, or the mean rates of intervals.
    b_G : array_like, shape (3,)
        Bias in G (rad/s).
    Minv : ndarray, shape (3, 3)
        ``M⁻¹`` (maps G to S).

    Returns
    -------
    ndarray, shape (N, 3)
        The rates in the star-tracker frame S (rad/s).
    """
    return _apply(np.asarray(Minv, float), np.asarray(omega_G, float) - np.asarray(b_G, float))


def correct_increments(t, phi_G, b_G, Minv):
    """``φ_S[k] = M⁻¹(φ_G[k] − b Δt_k)`` (rad) with ``Δt_k = t[k] − t[k−1]`` (``Δt_0 = 0``).

    ``t`` (N,) s; ``phi_G`` (N, 3) rad, the rotation vector over ``(t[k−1], t[k]]`` in G;
    ``b_G`` (3,) rad/s; ``Minv`` (3, 3). Returns (N, 3) rad in S.
    """
    t = np.asarray(t, float)
    h = np.zeros(t.size)
    h[1:] = np.diff(t)
    return _apply(np.asarray(Minv, float), np.asarray(phi_G, float) - np.asarray(b_G, float) * h[:, None])


@jit
def correct_into(Minv, w_G, b_G, out):
    """``out = M⁻¹ (w_G − b_G)`` for one rate (3,) (the kernels' twin of :func:`correct_rates`)."""
    x, y, z = w_G[0] - b_G[0], w_G[1] - b_G[1], w_G[2] - b_G[2]
    for r in range(3):
        out[r] = Minv[r, 0] * x + Minv[r, 1] * y + Minv[r, 2] * z


def correct_unit(omega_G, b, M):
    """``ω_S = M⁺(ω* − b)``, the unweighted least-squares rate of the N channels, row by row
    (``M⁻¹`` and :func:`correct_rates` for a triad).

    In a row where some channels are NaN (missing) the rate is the least-squares fit of the
    others; it is NaN where those cannot determine the three components. ``omega_G`` (n, N)
    or (N,) rad/s, ``b`` (N,) rad/s, ``M`` (N, 3); returns (n, 3) or (3,) rad/s in S.
    """
    M = np.asarray(M, float)
    w = np.asarray(omega_G, dtype=float)
    one = w.ndim == 1
    M_pinv = np.linalg.pinv(M)  # (3, N); M⁻¹ for a triad
    y = np.atleast_2d(w) - np.asarray(b, float)
    out = correct_rates(np.atleast_2d(w), b, M_pinv) if M.shape[0] == 3 else y @ M_pinv.T
    for k in np.flatnonzero(~np.isfinite(y).all(axis=1)):
        ok = np.isfinite(y[k])
        Mk = M[ok]
        if Mk.shape[0] < M.shape[1] or np.linalg.matrix_rank(Mk) < M.shape[1]:
            out[k] = np.nan
        else:
            out[k] = np.linalg.lstsq(Mk, y[k, ok], rcond=None)[0]
    return out[0] if one else out
