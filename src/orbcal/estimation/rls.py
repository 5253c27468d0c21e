"""Recursive least squares for a linear model with vector measurements.

Model: ``y_k = H_k x + v_k``, ``v_k ~ N(0, R_k)``, ``x`` constant (or slowly varying, with a
forgetting factor ``λ <= 1``). The estimate after ``k`` samples minimises

    J_k(x) = Σ_{j<=k} λ^{k-j} (y_j − H_j x)ᵀ R_j⁻¹ (y_j − H_j x) + λ^k (x − x_0)ᵀ P_0⁻¹ (x − x_0)

(Haykin, *Adaptive Filter Theory*, ch. 10; Simon, *Optimal State Estimation* (2006) §3.1).
One step (filterpy-style symbols):

    P⁻ = P / λ                      (forgetting)
    S  = H P⁻ Hᵀ + R                (innovation covariance)
    K  = P⁻ Hᵀ S⁻¹                  (gain)
    x  = x + K (y − H x)            (update)
    P  = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ   (Joseph form)

Without a prior (``P0=None``) the recursion starts from the exact batch solution of the
first samples that make the information matrix well conditioned, so that with ``λ = 1`` it
equals batch weighted least squares on all the data (tested to 1e-10).
"""

from dataclasses import dataclass

import numpy as np

from orbcal._jit import jit

__all__ = ["RLSResult", "rls", "rls_kernel", "batch_wls"]


@jit
def rls_kernel(H, y, R, lam, x, P, k0, x_hist, p_hist):
    """The RLS time loop (numba): updates ``x`` (n,) and ``P`` (n, n) in place.

    Parameters
    ----------
    H : ndarray, shape (N, m, n)
    y : ndarray, shape (N, m)
    R : ndarray, shape (N, m, m)
        Measurement covariances (symmetric positive definite).
    lam : float
        Forgetting factor, ``0 < lam <= 1``.
    x, P : ndarray, shapes (n,), (n, n)
        Estimate and covariance before sample ``k0``; overwritten.
    k0 : int
        First sample to process.
    x_hist : ndarray, shape (N, n)
        Filled with the estimate after each sample ``k >= k0``.
    p_hist : ndarray, shape (N, n)
        Filled with the diagonal of ``P`` after each sample ``k >= k0``.
    """
    N = H.shape[0]
    n = H.shape[2]
    ident = np.eye(n)
    for k in range(k0, N):
        Hk = H[k]
        Pm = P / lam
        PHt = Pm @ Hk.T
        S = Hk @ PHt + R[k]
        K = np.linalg.solve(S, PHt.T).T  # K = P⁻ Hᵀ S⁻¹ (S symmetric)
        r = y[k] - Hk @ x
        x += K @ r
        A = ident - K @ Hk
        P[:, :] = A @ Pm @ A.T + K @ R[k] @ K.T
        P[:, :] = 0.5 * (P + P.T)
        for i in range(n):
            x_hist[k, i] = x[i]
            p_hist[k, i] = P[i, i]


def batch_wls(H, y, R=None, weights=None):
    """Batch weighted least squares on the same data (the oracle RLS must equal).

    Parameters
    ----------
    H : ndarray, shape (N, m, n)
    y : ndarray, shape (N, m)
    R : ndarray, shape (N, m, m), optional (identity)
    weights : ndarray, shape (N,), optional
        Scalar weights (e.g. ``λ^{N-1-k}``).

    Returns
    -------
    x : ndarray, shape (n,)
    P : ndarray, shape (n, n)
        ``(Σ w Hᵀ R⁻¹ H)⁻¹``.
    """
    H, y, R = _check(H, y, R)
    w = np.ones(len(H)) if weights is None else np.asarray(weights, float)
    Ri = np.linalg.inv(R)
    HtRi = np.einsum("kmi,kmj->kij", H, Ri)
    info = np.einsum("k,kij,kjl->il", w, HtRi, H)
    rhs = np.einsum("k,kij,kj->i", w, HtRi, y)
    P = np.linalg.inv(info)
    return P @ rhs, P


@dataclass(frozen=True)
class RLSResult:
    """``x`` (n,) final estimate, ``P`` (n, n) its covariance, ``x_history`` (N, n) and
    ``sigma_history`` (N, n) after each sample (NaN before the recursion starts),
    ``k_start`` the first sample of the recursion (the batch start covers ``[0, k_start)``)."""

    x: np.ndarray
    P: np.ndarray
    x_history: np.ndarray
    sigma_history: np.ndarray
    k_start: int


def _check(H, y, R):
    H = np.ascontiguousarray(H, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    if H.ndim == 2:  # scalar measurements: (N, n)
        H = H[:, None, :]
    if y.ndim == 1:
        y = y[:, None]
    if H.ndim != 3 or y.shape != H.shape[:2]:
        raise ValueError(f"Expected H of shape (N, m, n) and y of shape (N, m), got {H.shape} and {y.shape}")
    N, m, _ = H.shape
    if R is None:
        R = np.broadcast_to(np.eye(m), (N, m, m))
    R = np.asarray(R, dtype=float)
    if R.shape == (m, m):
        R = np.broadcast_to(R, (N, m, m))
    if R.shape != (N, m, m):
        raise ValueError(f"Expected R of shape ({N}, {m}, {m}) or ({m}, {m}), got {R.shape}")
    return H, y, np.ascontiguousarray(R)


def rls(H, y, R=None, *, lam=1.0, x0=None, P0=None, cond_max=1e8) -> RLSResult:
    """Recursive least squares over all samples (the loop runs in :func:`rls_kernel`).

    Parameters
    ----------
    H : ndarray, shape (N, m, n) or (N, n)
        Measurement matrices.
    y : ndarray, shape (N, m) or (N,)
        Measurements.
    R : ndarray, shape (N, m, m) or (m, m), optional
        Measurement covariances; identity if omitted (then ``P`` is relative).
    lam : float
        Forgetting factor in ``(0, 1]``; ``1`` is ordinary (growing-memory) least squares.
    x0, P0 : ndarray, shapes (n,), (n, n), optional
        Prior. Without ``P0`` the recursion starts from the batch solution of the first
        samples whose information matrix has a condition number below ``cond_max``.

    Returns
    -------
    RLSResult
    """
    H, y, R = _check(H, y, R)
    N, m, n = H.shape
    if not 0.0 < lam <= 1.0:
        raise ValueError(f"Expected the forgetting factor in (0, 1], got {lam}")
    x_hist = np.full((N, n), np.nan)
    p_hist = np.full((N, n), np.nan)
    if P0 is not None:
        P = np.array(P0, dtype=float)
        x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
        k0 = 0
    else:
        x, P, k0 = _batch_start(H, y, R, lam, cond_max)
        if k0 == 0:
            raise ValueError("RLS: the data never make the information matrix well conditioned")
        x_hist[k0 - 1] = x
        p_hist[k0 - 1] = np.diag(P)
    rls_kernel(H, y, R, float(lam), x, P, k0, x_hist, p_hist)
    return RLSResult(x=x, P=P, x_history=x_hist, sigma_history=np.sqrt(np.abs(p_hist)), k_start=k0)


def _batch_start(H, y, R, lam, cond_max):
    """Exact (forgetting-weighted) batch solution of the shortest well-conditioned prefix."""
    N, _, n = H.shape
    Ri = np.linalg.inv(R)
    info = np.zeros((n, n))
    rhs = np.zeros(n)
    chunk = max(1, n)
    k = 0
    while k < N:
        hi = min(N, k + chunk)
        for j in range(k, hi):
            info = lam * info + H[j].T @ Ri[j] @ H[j]
            rhs = lam * rhs + H[j].T @ Ri[j] @ y[j]
        k = hi
        if np.linalg.cond(info) < cond_max:
            P = np.linalg.inv(info)
            return P @ rhs, 0.5 * (P + P.T), k
        chunk *= 2
    return np.zeros(n), np.eye(n), 0
