"""Angular rate from star-tracker quaternions: local polynomial fits on the attitude.

For a centre sample ``c`` and the samples ``j`` within ``±window/2`` of it (never across a
gap), the attitude relative to a local reference is the rotation vector
``θ_j = log(conj(q_R) ∘ q_IS,j)`` (rad, in S at ``t_c``). The reference is first the centre
sample, then the attitude the first fit gives at ``t_c``: a noisy reference would leak
``ω × n_c`` into the rate. A polynomial of degree ``d``
(1 or 2) in ``τ = t_j − t_c`` is fitted to each component by least squares; its slope at
``τ = 0`` is ``ω_S(t_c)``, because ``dθ/dτ|₀ = ω_S`` for ``q̇ = ½ q ∘ ω`` (a Savitzky-Golay
derivative, generalised to irregular sampling). The free intercept absorbs the noise of the
reference sample itself.

The slope is a linear combination ``ω̂ = Σ c_j θ_j`` with ``Σ c_j = 0``. Its noise:

- white star noise ``σ_i`` per S axis: ``var ω̂_i = σ_i² Σ c_j²`` (``white_factor``);
- applied to a random walk of intensity ``q`` (a gyro-propagated attitude with ARW
  ``σ_v``, ``q = σ_v²``): ``var = q Σ_k Δt_k (Σ_{j>=k} c_j)²`` (``walk_factor``).

For a uniform window of ``n`` samples at interval ``Δt`` the white factor is
``12/(n(n²−1)Δt²)``, so the default 10 s window at 5 Hz turns 5″ of noise into
``≈ 1.2e-6 rad/s``. A window that loses more than half its span to a gap or to an end of
the record, or is lopsided, gives no rate (it is left out).
"""

from dataclasses import dataclass

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import qpropagate_inplace

__all__ = ["StarRates", "star_rates", "local_rate_kernel", "window_bounds", "tile_centres"]


@jit
def local_rate_kernel(t, q, centres, lo, hi, degree, rate, white, walk):
    """Slope of a degree-``degree`` fit to ``log(conj(q_c) ∘ q_j)`` over ``j ∈ [lo, hi)``.

    Parameters
    ----------
    t : ndarray, shape (N,)
    q : ndarray, shape (N, 4)
        Unit quaternions ``q_IS`` (any signs).
    centres, lo, hi : ndarray of int, shape (K,)
        Centre index and the half-open sample range of each window.
    degree : int
        1 or 2.
    rate : ndarray, shape (K, 3)
        Out: the slope (rad/s, in S at the centre).
    white, walk : ndarray, shape (K,)
        Out: the white-noise and random-walk variance factors (see the module docstring).
    """
    K = centres.shape[0]
    p = degree + 1
    for m in range(K):
        c = centres[m]
        a, e = lo[m], hi[m]
        n = e - a
        th = np.empty((n, 3))
        tau = np.empty(n)
        for j in range(n):
            tau[j] = t[a + j] - t[c]
        scale = max(tau[n - 1] - tau[0], 1e-12)
        V = np.empty((n, p))
        for j in range(n):
            x = tau[j] / scale
            V[j, 0] = 1.0
            for i in range(1, p):
                V[j, i] = V[j, i - 1] * x
        W = np.ascontiguousarray(np.linalg.solve(V.T @ V, V.T))  # (p, n): the LS operator
        cw = W[1] / scale  # slope weights c_j (1/s)
        qr = q[c].copy()
        for it in range(2):  # pass 2 re-references to the fitted attitude at the centre
            qc0, qc1, qc2, qc3 = qr[0], -qr[1], -qr[2], -qr[3]
            for j in range(n):
                b = q[a + j]
                d0 = qc0 * b[0] - qc1 * b[1] - qc2 * b[2] - qc3 * b[3]
                d1 = qc0 * b[1] + qc1 * b[0] + qc2 * b[3] - qc3 * b[2]
                d2 = qc0 * b[2] - qc1 * b[3] + qc2 * b[0] + qc3 * b[1]
                d3 = qc0 * b[3] + qc1 * b[2] - qc2 * b[1] + qc3 * b[0]
                if d0 < 0.0:
                    d0, d1, d2, d3 = -d0, -d1, -d2, -d3
                s = np.sqrt(d1 * d1 + d2 * d2 + d3 * d3)
                k = 2.0 if s < 1e-12 else 2.0 * np.arctan2(s, d0) / s
                th[j, 0] = k * d1
                th[j, 1] = k * d2
                th[j, 2] = k * d3
            if it == 0:
                a0 = np.zeros(3)  # fitted rotation vector at τ = 0
                for j in range(n):
                    for i in range(3):
                        a0[i] += W[0, j] * th[j, i]
                qpropagate_inplace(qr, a0)
        for i in range(3):
            acc = 0.0
            for j in range(n):
                acc += cw[j] * th[j, i]
            rate[m, i] = acc
        s2 = 0.0
        for j in range(n):
            s2 += cw[j] * cw[j]
        white[m] = s2
        tail = 0.0
        rw = 0.0
        for j in range(n - 1, 0, -1):
            tail += cw[j]
            rw += (tau[j] - tau[j - 1]) * tail * tail
        walk[m] = rw


def window_bounds(t, centres, window_s, gap_s):
    """Half-open index ranges ``[lo, hi)`` of the samples within ``±window_s/2`` of each
    centre and in the same gap-free run, and whether the window is usable."""
    t = np.asarray(t, float)
    centres = np.asarray(centres, np.int64)
    run_id = np.concatenate([[0], np.cumsum(np.diff(t) > gap_s)])
    run_start = np.searchsorted(run_id, run_id, side="left")
    run_end = np.searchsorted(run_id, run_id, side="right")
    tc = t[centres]
    lo = np.maximum(np.searchsorted(t, tc - 0.5 * window_s, side="left"), run_start[centres])
    hi = np.minimum(np.searchsorted(t, tc + 0.5 * window_s, side="right"), run_end[centres])
    span_lo = tc - t[lo]
    span_hi = t[hi - 1] - tc
    ok = (hi - lo >= 4) & (span_lo + span_hi >= 0.5 * window_s) & (span_lo >= 0.2 * window_s) \
        & (span_hi >= 0.2 * window_s)
    return lo, hi, ok


def tile_centres(t, window_s):
    """Centres of non-overlapping windows of ``window_s`` tiling the record (indices)."""
    t = np.asarray(t, float)
    edges = np.arange(t[0] + 0.5 * window_s, t[-1], window_s)
    idx = np.clip(np.searchsorted(t, edges), 0, len(t) - 1)
    return np.unique(idx)


@dataclass(frozen=True)
class StarRates:
    """Rates from :func:`star_rates`.

    t : (K,) centre times (s); omega_S : (K, 3) rate in S (rad/s); sigma : (K, 3) its 1σ
    from the star noise (NaN if unknown); white, walk : (K,) variance factors; centres,
    lo, hi : (K,) sample indices of the windows. Only usable windows are returned.
    """

    t: np.ndarray
    omega_S: np.ndarray
    sigma: np.ndarray
    white: np.ndarray
    walk: np.ndarray
    centres: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def star_rates(t, q_IS, *, window_s=10.0, degree=2, centres="all", star_sigma=None, gap_s=None):
    """Angular rate ``ω_S`` from star-tracker quaternions (see the module docstring).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s), strictly increasing, any spacing.
    q_IS : ndarray, shape (N, 4)
        Measured attitudes (any signs).
    window_s : float
        Full width of the local fit (s). Longer: less noise, more smoothing.
    degree : int
        1 (local line) or 2 (local parabola, unbiased at ramps in lopsided windows).
    centres : ``"all"``, ``"tiles"`` (non-overlapping windows) or ndarray of int
    star_sigma : ndarray (3,), optional
        Star noise per S axis (rad, 1σ) for the reported ``sigma``.
    gap_s : float, optional
        A time step longer than this is a gap (default 3x the median step).

    Returns
    -------
    StarRates
    """
    t = np.ascontiguousarray(t, float)
    q = np.ascontiguousarray(q_IS, float)
    if q.shape != t.shape + (4,) or t.ndim != 1 or len(t) < 4:
        raise ValueError(f"Expected t of shape (N,) and q_IS of shape (N, 4) with N >= 4, got {t.shape}, {q.shape}")
    if degree not in (1, 2):
        raise ValueError(f"Expected degree 1 or 2, got {degree}")
    if gap_s is None:
        gap_s = 3.0 * float(np.median(np.diff(t)))
    if isinstance(centres, str):
        c = np.arange(len(t)) if centres == "all" else tile_centres(t, window_s)
    else:
        c = np.asarray(centres, np.int64)
    lo, hi, ok = window_bounds(t, c, window_s, gap_s)
    ok &= hi - lo >= degree + 3
    c, lo, hi = c[ok], lo[ok], hi[ok]
    K = len(c)
    rate = np.zeros((K, 3))
    white = np.zeros(K)
    walk = np.zeros(K)
    if K:
        local_rate_kernel(t, q, c, lo, hi, int(degree), rate, white, walk)
    if star_sigma is None:
        sig = np.full((K, 3), np.nan)
    else:
        sig = np.sqrt(white)[:, None] * np.asarray(star_sigma, float)
    return StarRates(t=t[c], omega_S=rate, sigma=sig, white=white, walk=walk,
                     centres=c, lo=lo, hi=hi)
