"""Parity residual and gyro fault detection for a redundant unit (N > 3 gyros).

N gyros measure three rate components: ``ω*_G = M ω_S + b + n``. With ``V`` (N, N−3) an
orthonormal basis of the left null space of ``M`` (``Vᵀ M = 0``), the *parity residual*

    p = Vᵀ (ω* − b)            (N − 3 components, rad/s)

holds no rotation at all: it is ``Vᵀ n`` (the noise) plus whatever no rotation explains (a
failed or jumping gyro). Its expected covariance is ``Vᵀ diag(σ_i²) V`` with ``σ_i`` channel
i's rate noise (``σ_i = arw_i √(rate)`` for a rate sample, ``arw_i/√Δt`` for an interval's
mean rate). With the nominal ``M`` instead of the calibrated one, ``Vᵀ(M − H) ω`` leaks the
rotation in (≈ 1e-3 of the rate for 1e-3 errors): use the calibrated ``M`` and ``b`` when
there are.

Detection (:func:`detect_faults`): a sliding-window χ² test on the whitened parity
``z = L⁻¹ p`` (``L Lᵀ`` its covariance): the mean of the last ``window_s`` against the mean of
the ``baseline_s`` before it (so a constant bias or slow drift is no alarm),

    T_k = |z̄_recent − z̄_baseline|² / (1/w + 1/L)   ~ χ²(N − 3) without a fault,

an alarm when ``T_k`` exceeds the χ² quantile of ``false_alarm`` per sample. A step ``Δ`` in
channel j moves ``p`` by ``Δ V_jᵀ`` (row j of V): the channel is the one whose whitened parity
direction ``L⁻¹ V_jᵀ`` is most nearly parallel to the mean change (isolation needs N ≥ 5 —
with four gyros the parity is one number and every channel moves it along the same line:
the detection then names the candidates). After an alarm the isolated channel is left out
and the scan goes on with the others (while at least four remain). A channel that stops
(its samples missing to the end) is a fault at its first missing sample.
"""

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from orbcal._jit import jit

__all__ = ["parity_basis", "ParityResidual", "parity_residual", "GyroFault", "detect_faults", "fault_warnings",
           "parity_information"]


def parity_basis(M):
    """``V`` (N, N−3): an orthonormal basis of the left null space of ``M`` (N, 3), ``Vᵀ M = 0``
    (the last N − 3 left singular vectors)."""
    M = np.asarray(M, float)
    if M.ndim != 2 or M.shape[1] != 3 or M.shape[0] < 4:
        raise ValueError(f"Expected M to have shape (N, 3) with N >= 4, got {M.shape}")
    U, _, _ = np.linalg.svd(M, full_matrices=True)
    return U[:, 3:].copy()


@dataclass(frozen=True)
class ParityResidual:
    """The parity residual of a unit's samples.

    Attributes
    ----------
    t : ndarray (n,)
        Sample times (s; interval midpoints for increments).
    p : ndarray (n, N−3)
        ``Vᵀ(ω* − b)`` (rad/s) over all channels; NaN in rows where a channel is missing.
    V : ndarray (N, N−3)
        The parity basis.
    sigma : ndarray (N−3,)
        Expected 1σ of each component (rad/s).
    cov : ndarray (N−3, N−3)
        Its expected covariance (rad²/s²).
    channel_sigma : ndarray (N,)
        The rate noise of each channel used (rad/s), stated or estimated from the data.
    """

    t: np.ndarray
    p: np.ndarray
    V: np.ndarray
    sigma: np.ndarray
    cov: np.ndarray
    channel_sigma: np.ndarray

    @property
    def normalised_rms(self) -> np.ndarray:
        """RMS of ``p / sigma`` per component over the usable rows (≈ 1 when the noise fits)."""
        ok = np.isfinite(self.p).all(axis=1)
        return np.sqrt(np.mean((self.p[ok] / self.sigma) ** 2, axis=0))


def _channel_sigma(y, ok):
    """A robust rate-noise estimate per channel from second differences (``var(Δ²ω) = 6σ²`` of
    white noise; the motion is smooth at these lags), rad/s."""
    from orbcal.estimation.robust import robust_sigma

    s = np.empty(y.shape[1])
    for i in range(y.shape[1]):
        good = ok[:, i]
        d2 = np.diff(y[good, i], 2)
        s[i] = robust_sigma(d2) / np.sqrt(6.0) if d2.size > 10 else np.nan
    return s


def parity_residual(t, omega, M, b=None, ok=None, channel_sigma=None) -> ParityResidual:
    """The parity residual ``p = Vᵀ(ω* − b)`` of every row, and its expected σ.

    Parameters
    ----------
    t : array_like (n,)
        Sample times (s).
    omega : array_like (n, N)
        Measured channel rates (rad/s; interval mean rates for increments).
    M : array_like (N, 3)
        Gyro matrix (calibrated, or the nominal ``nominal_M``).
    b : array_like (N,), optional
        Bias (rad/s); default 0 (then the detector's baseline absorbs it).
    ok : array_like of bool (n, N), optional
        Usable entries (``GyroStream.rates_ok()``); rows with a missing channel get NaN.
    channel_sigma : array_like (N,), optional
        Rate noise 1σ of each channel (rad/s); default estimated from the data.
    """
    t = np.asarray(t, float)
    y = np.asarray(omega, float) - (0.0 if b is None else np.asarray(b, float))
    ok = np.isfinite(y) if ok is None else (np.asarray(ok, bool) & np.isfinite(y))
    V = parity_basis(M)
    p = np.where(ok, y, 0.0) @ V
    p[~ok.all(axis=1)] = np.nan
    if channel_sigma is None:
        channel_sigma = _channel_sigma(y, ok)
    cs = np.broadcast_to(np.asarray(channel_sigma, float), (y.shape[1],)).copy()
    cov = V.T @ np.diag(cs**2) @ V
    return ParityResidual(t, p, V, np.sqrt(np.diag(cov)), cov, cs)


@dataclass(frozen=True)
class GyroFault:
    """A detected gyro fault.

    Attributes
    ----------
    t : float
        Detection time (s): the first sample whose test fails (or the first missing sample).
    channel : int
        The isolated channel (0-based), or -1 when the parity cannot tell (four gyros).
    candidates : tuple of int
        The channels consistent with the parity change (one when isolated).
    kind : str
        ``"parity"`` (a jump or failure seen in the parity) or ``"stopped"`` (no samples).
    statistic : float
        The test statistic at detection (χ², N−3 dof), 0 for ``"stopped"``.
    size : float
        The estimated jump of the channel (rad/s): the change of the mean over the window
        after the detection against the baseline; NaN if unknown.
    """

    t: float
    channel: int
    candidates: tuple
    kind: str
    statistic: float
    size: float

    def describe(self) -> str:
        who = (f"gyro {self.channel + 1}" if self.channel >= 0 else
               "one of gyros " + ", ".join(str(c + 1) for c in self.candidates) + " (four gyros: not isolable)")
        if self.kind == "stopped":
            return f"parity: {who} stopped at t = {self.t:.3f} s (no samples from then on)"
        return (f"parity: fault of {who} detected at t = {self.t:.3f} s (χ² = {self.statistic:.1f}, "
                f"jump ≈ {self.size:.3g} rad/s)")


def _window_stat(z, w, L):
    """``T_k`` for every row (NaN rows count as breaks: the sums restart after them)."""
    n, d = z.shape
    good = np.isfinite(z).all(axis=1)
    zz = np.where(good[:, None], z, 0.0)
    c = np.vstack([np.zeros((1, d)), np.cumsum(zz, axis=0)])
    cg = np.concatenate([[0], np.cumsum(good)])
    T = np.full(n, np.nan)
    D = np.full((n, d), np.nan)
    k = np.arange(w + L - 1, n)
    a, m, e = k - w - L + 1, k - w + 1, k + 1
    full = (cg[e] - cg[a]) == w + L
    rec = (c[e] - c[m]) / w
    base = (c[m] - c[a]) / L
    diff = rec - base
    T[k[full]] = np.sum(diff[full] ** 2, axis=1) / (1.0 / w + 1.0 / L)
    D[k[full]] = diff[full]
    return T, D


def _stops(t, ok, min_missing_s):
    """``{channel: index}`` of channels missing from ``index`` to the end (for ≥ ``min_missing_s``)."""
    out = {}
    for i in range(ok.shape[1]):
        if ok[-1, i]:
            continue
        good = np.flatnonzero(ok[:, i])
        k0 = int(good[-1]) + 1 if good.size else 0
        if t[-1] - t[k0] >= min_missing_s:
            out[i] = k0
    return out


def detect_faults(t, omega, M, b=None, ok=None, channel_sigma=None, *, window_s=1.0, baseline_s=30.0,
                  false_alarm=1e-9, min_missing_s=1.0):
    """Faults in a unit's samples from its parity residual (the module docstring).

    Parameters
    ----------
    t, omega, M, b, ok, channel_sigma
        As :func:`parity_residual` (``M`` the calibrated matrix when there is one).
    window_s, baseline_s : float
        The recent window and the baseline before it (s).
    false_alarm : float
        Probability of a false alarm per sample (sets the χ² threshold).
    min_missing_s : float
        A channel missing for at least this long up to the end of the data has "stopped".

    Returns
    -------
    list of GyroFault
        In time order. The scan runs over segments of a constant set of channels: a stopped
        channel leaves it at its stop, an isolated faulty one at its detection.
    """
    t = np.asarray(t, float)
    y = np.asarray(omega, float)
    M = np.asarray(M, float)
    N = y.shape[1]
    b = np.zeros(N) if b is None else np.asarray(b, float)
    okb = np.isfinite(y) if ok is None else (np.asarray(ok, bool) & np.isfinite(y))
    if channel_sigma is None:
        channel_sigma = _channel_sigma(y - b, okb)
    cs = np.broadcast_to(np.asarray(channel_sigma, float), (N,)).copy()
    dt = float(np.median(np.diff(t)))
    w = max(1, int(round(window_s / dt)))
    L = max(2, int(round(baseline_s / dt)))
    stops = _stops(t, okb, min_missing_s)
    faults = [GyroFault(float(t[k]), i, (i,), "stopped", 0.0, float("nan")) for i, k in stops.items()]
    active = np.ones(N, bool)
    s, n = 0, t.size
    while s < n and active.sum() >= 4:
        pending = [k for i, k in stops.items() if active[i] and k > s]
        e = min(pending) if pending else n
        for i, k in stops.items():
            if active[i] and k <= s:
                active[i] = False
        if active.sum() < 4:
            break
        sub = np.flatnonzero(active)
        r = parity_residual(t[s:e], y[s:e, sub], M[sub], b[sub], okb[s:e, sub], cs[sub])
        Lc = np.linalg.cholesky(r.cov)
        z = np.linalg.solve(Lc, r.p.T).T
        T, D = _window_stat(z, w, L)
        hit = np.flatnonzero(T > chi2.isf(false_alarm, r.V.shape[1]))
        if not hit.size:
            s = e
            continue
        k = int(hit[0])
        dirs = np.linalg.solve(Lc, r.V.T)  # (d, n_active): each channel's whitened parity direction
        dvec = D[k]
        norms = np.linalg.norm(dirs, axis=0)
        cosang = np.abs(dirs.T @ dvec) / (norms * np.linalg.norm(dvec))
        best = int(np.argmax(cosang))
        k_after = min(k + w, T.size - 1)  # the window just after the change: the whole jump
        d_after = D[k_after] if np.isfinite(D[k_after]).all() else dvec
        size = float(dirs[:, best] @ d_after / norms[best] ** 2)
        if r.V.shape[1] == 1:
            ch, cands = -1, tuple(int(c) for c in sub)
        else:
            ch, cands = int(sub[best]), (int(sub[best]),)
        faults.append(GyroFault(float(t[s + k]), ch, cands, "parity", float(T[k]), size))
        if ch >= 0:
            active[ch] = False
            s = s + k + 1
        else:
            s = s + k + w  # the next test windows lie after the change
    faults.sort(key=lambda f: f.t)
    return faults


def fault_warnings(faults) -> list:
    """One warning line per fault (time and channel), for ``calibration.json``."""
    return [f.describe() for f in faults]


@jit
def _pattern_sums(data, b, w_j, rate, inv, n_pat, Phi, Y):
    """Per channel pattern ``p``: ``Phi[p] = Σ φ_k φ_kᵀ`` (4, 4) and ``Y[p] = Σ (ω*_k − b) φ_kᵀ``
    (N, 4) over the samples of that pattern, ``φ_k = [1, ω̃_k]``; ``ω̃`` at a rate sample is the
    mean of the Jacobian rates ``w_j`` (Ng−1, 3) of the intervals beside it."""
    n, N = data.shape
    m = w_j.shape[0]
    f = np.empty(4)
    for p in range(n_pat):
        for a in range(4):
            for c in range(4):
                Phi[p, a, c] = 0.0
            for c in range(N):
                Y[p, c, a] = 0.0
    f[0] = 1.0
    for k in range(n):
        if rate:
            lo = k - 1 if k > 0 else 0
            hi = k if k < m else m - 1
            for a in range(3):
                f[1 + a] = 0.5 * (w_j[lo, a] + w_j[hi, a])
        else:
            for a in range(3):
                f[1 + a] = w_j[k, a]
        p = inv[k]
        # f[0] = 1 (a product with it is exact: dropped) and Phi symmetric (f_a f_c = f_c f_a,
        # the same sums): its upper triangle here, mirrored below
        Phi[p, 0, 0] += 1.0
        for a in range(1, 4):
            Phi[p, 0, a] += f[a]
            for c in range(a, 4):
                Phi[p, a, c] += f[a] * f[c]
        for c in range(N):
            y = data[k, c] - b[c]
            Y[p, c, 0] += y
            for a in range(1, 4):
                Y[p, c, a] += y * f[a]
    for p in range(n_pat):
        for a in range(1, 4):
            for c in range(a):
                Phi[p, a, c] = Phi[p, c, a]


def parity_information(um, M, b, w_j):
    """The information the gyros' parity equations carry about ``[b, vec M]`` (4N), and its
    vector, at the linearisation point ``(b, M)``.

    The least-squares rate ``G(ω* − b)`` is what the filter integrates; the rest of the N
    measurements, the parity ``z_k = uᵀ(ω*_k − b)`` (``u`` the σ-weighted left null space of
    ``M``'s usable rows, so ``uᵀ M = 0`` and ``z`` has unit covariance), is a direct measurement
    ``z_k = uᵀ(δb + δM ω_k) + noise`` independent of the filter's (``G Σ u = 0``). With
    ``φ_k = [1, ω̃_k]`` and per-channel parameters ``[b_i, m_i]`` its information is
    ``(u uᵀ) ⊗ Σ_k φ_k φ_kᵀ`` and its vector ``u Σ_k z_k φ_kᵀ`` per channel pattern — without it
    the parity part of ``b`` and ``M`` (``Vᵀ b``, ``Vᵀ M``) would be known to the prior only.

    ``um`` is a :class:`~orbcal.calibration.joint.unit.UnitModel`, ``w_j`` (Ng−1, 3) the
    Jacobian rate (rad/s, S). Returns ``(J, h)``, shape (4N, 4N) and (4N,), in the layout
    ``[b, vec M]``.
    """
    N = um.N
    dt = float(np.median(np.diff(um.t_g)))
    sig = np.maximum(um.arw, 1e-300) / np.sqrt(dt)  # a channel sample's rate noise
    masks, inv = um.row_masks()
    Phi, Y = np.empty((len(masks), 4, 4)), np.empty((len(masks), N, 4))
    _pattern_sums(um.data, np.ascontiguousarray(b, float), np.ascontiguousarray(w_j, float), um.kind == "rate",
                  np.ascontiguousarray(inv, np.int64), len(masks), Phi, Y)
    Jc = np.zeros((N, 4, N, 4))
    hc = np.zeros((N, 4))
    for p, c in enumerate(masks):
        d = int(c.sum()) - 3
        if d <= 0:
            continue
        ch = np.flatnonzero(c)
        U = np.linalg.svd(M[ch] / sig[ch, None], full_matrices=True)[0]
        u = U[:, 3:] / sig[ch, None]  # (|c|, d)
        uu = u @ u.T
        Jc[np.ix_(ch, range(4), ch, range(4))] += uu[:, None, :, None] * Phi[p][None, :, None, :]
        hc[ch] += uu @ Y[p][ch]
    perm = np.empty((N, 4), int)
    perm[:, 0] = np.arange(N)
    perm[:, 1:] = N + 3 * np.arange(N)[:, None] + np.arange(3)[None, :]
    J = np.zeros((4 * N, 4 * N))
    h = np.zeros(4 * N)
    pi = perm.ravel()
    J[np.ix_(pi, pi)] = Jc.reshape(4 * N, 4 * N)
    h[pi] = hc.ravel()
    return J, h
