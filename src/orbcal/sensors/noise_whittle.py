"""The debiased Whittle likelihood's numerics: the periodogram, the exact expected
periodogram of a sampled Gauss-Markov, white rate and white phase term over a finite
segment, and the likelihood kernels (numba loops over the frequencies).

Used by :mod:`orbcal.sensors.noise_ml` (the model and the fit are described there).
Reference: Sykulski, Olhede, Guillaumin, Lilly, Early (2019), "The debiased Whittle
likelihood", Biometrika 106(2), 251–266.
"""

import math

import numpy as np

from orbcal._jit import jit

__all__ = ["periodogram", "expected_periodogram", "fourier_u", "gm_expected_periodogram", "whittle_kernel",
           "whittle_scores", "whittle_nll", "whittle_fisher_log_tau"]


def periodogram(y, dt):
    """Periodogram of one segment at the Fourier frequencies ``j = 1 … ⌊(L−1)/2⌋``.

    Parameters
    ----------
    y : ndarray, shape (L,)
        Rates (rad/s).
    dt : float
        Sample interval Δ (s).

    Returns
    -------
    I : ndarray, shape (⌊(L−1)/2⌋,)
        ``(Δ/L)|DFT(y)_j|²`` ((rad/s)²/Hz, two-sided: ``E I = S`` for a white record).
    """
    L = y.shape[0]
    m = (L - 1) // 2
    Y = np.fft.rfft(y - y.mean())[1:m + 1]
    return (dt / L) * (Y.real**2 + Y.imag**2)


def fourier_u(L):
    """``u_j = 1 − cos ω_j = 2 sin²(πj/L)`` at the Fourier frequencies ``j = 1 … ⌊(L−1)/2⌋``
    of a segment of L samples (without the cancellation of ``1 − cos`` at low frequency)."""
    m = (L - 1) // 2
    return 2.0 * np.sin(np.pi * np.arange(1, m + 1) / L) ** 2


@jit
def gm_expected_periodogram(u, lengths, dt, tau_c, out):
    """The expected periodogram of a unit-σ² sampled Gauss-Markov (AR(1), φ = e^{−Δ/τ_c}) over
    consecutive segments, written into ``out``.

    ``E I_j = Δ [(1 − φ²)/D − 2φ(1 − φ^L)((1 − φ)² − (1 + φ²)u_j)/(L D²)]``,
    ``D = (1 − φ)² + 2φu_j = |1 − φe^{−iω_j}|²``: the real part of the closed form of
    :func:`expected_periodogram`, written without its cancellations (1 − φ by ``expm1``).

    Parameters
    ----------
    u : ndarray, shape (n,)
        :func:`fourier_u` of each segment, concatenated.
    lengths : ndarray of int64, shape (n_seg,)
        The segments' sample counts L (``Σ ⌊(L−1)/2⌋ = n``).
    dt, tau_c : float
        Δ and τ_c (s).
    out : ndarray, shape (n,)
        Per unit σ² ((rad/s)²/Hz per rad²/s²).
    """
    x = dt / tau_c
    om = -math.expm1(-x)  # 1 − φ
    phi = math.exp(-x)
    a = om * om
    b = om * (1.0 + phi)  # 1 − φ²
    c = 1.0 + phi * phi
    k = 0
    for s in range(lengths.shape[0]):
        L = lengths[s]
        m = (L - 1) // 2
        e = 2.0 * phi * (-math.expm1(-L * x)) / L
        for j in range(k, k + m):
            D = a + 2.0 * phi * u[j]
            out[j] = dt * (b / D - e * (a - c * u[j]) / (D * D))
        k += m


def expected_periodogram(L, dt, tau_c):
    """The expected periodograms of the three unit terms over a segment of L samples.

    Exact for the sampled process (Fejér leakage and aliasing included):
    ``E I_j = Δ [c(0) + 2 Re Σ_{τ=1}^{L−1} (1 − τ/L) c(τ) e^{−iω_jτ}]``, ω_j = 2πj/L, with the
    autocovariance c of each term; for the AR(1) (c = φ^τ) in closed form,
    ``Σ_{τ=0}^{L−1} (1 − τ/L) z^τ = 1/(1−z) − z(1 − z^L)/(L(1−z)²)``, z = φe^{−iω}, whose real
    part :func:`gm_expected_periodogram` evaluates.

    Parameters
    ----------
    L : int
    dt : float
        Δ (s).
    tau_c : float
        Correlation time (s).

    Returns
    -------
    g_gm, g_white, g_phase : ndarray, shape (⌊(L−1)/2⌋,)
        Per unit σ² (rad²/s²), unit N² (rad²/s) and unit Q² (rad²), in (rad/s)²/Hz per unit.
    """
    m = (L - 1) // 2
    w = 2.0 * np.pi * np.arange(1, m + 1) / L
    g_gm = np.empty(m)
    gm_expected_periodogram(fourier_u(L), np.array([L], np.int64), float(dt), float(tau_c), g_gm)
    g_white = np.ones(m)
    # rate (u_k − u_{k−1})/Δ: c(0) = 2Q²/Δ², c(1) = −Q²/Δ²
    g_phase = (2.0 / dt) * (1.0 - (1.0 - 1.0 / L) * np.cos(w))
    return g_gm, g_white, g_phase


@jit
def _whittle(I, g, g_phase, theta, fit_phase, G, F, want_nll, want_scores):
    """The one loop of :func:`whittle_kernel`, :func:`whittle_scores` and :func:`whittle_nll`.
    Local accumulators (each sums in the order the axes and frequencies come: the same
    numbers whatever is asked for); G and F are written only when ``want_scores``."""
    n_ax, n = I.shape
    p = theta.shape[0]
    if want_scores:
        for k in range(p):
            G[k] = 0.0
            for m in range(p):
                F[k, m] = 0.0
    stride = 2 if fit_phase else 1
    nll = 0.0
    g0 = 0.0
    f00 = 0.0
    t0 = theta[0]
    for a in range(n_ax):
        kn = 1 + a * stride
        kq = kn + 1
        tn = theta[kn]
        tq = theta[kq] if fit_phase else 0.0
        gn = gq = f0n = fnn = f0q = fnq = fqq = 0.0
        for j in range(n):
            S = t0 * g[j] + tn
            if fit_phase:
                S += tq * g_phase[j]
            if S < 1e-300:
                S = 1e-300
            x = I[a, j] / S
            if want_nll:
                nll += math.log(S) + x
            if want_scores:
                r = (1.0 - x) / S
                w = 1.0 / (S * S)
                gj = g[j]
                g0 += r * gj
                gn += r
                f00 += gj * gj * w
                f0n += gj * w
                fnn += w
                if fit_phase:
                    hj = g_phase[j]
                    gq += r * hj
                    f0q += gj * hj * w
                    fnq += hj * w
                    fqq += hj * hj * w
        if want_scores:
            G[kn] = gn
            F[0, kn] = f0n
            F[kn, kn] = fnn
            if fit_phase:
                G[kq] = gq
                F[0, kq] = f0q
                F[kn, kq] = fnq
                F[kq, kq] = fqq
    if want_scores:
        G[0] = g0
        F[0, 0] = f00
        for k in range(p):
            for m in range(k + 1, p):
                if F[k, m] == 0.0:
                    F[k, m] = F[m, k]
                else:
                    F[m, k] = F[k, m]
    return nll


@jit
def whittle_kernel(I, g, g_phase, theta, fit_phase, G, F):
    """Whittle's −ln L of the axes' periodograms ``I`` (n_axes, n) under
    ``E I_a = θ_0 g + θ_N,a + θ_Q,a g_phase`` (θ = [σ², N²_0, (Q²_0,) N²_1, …]), its gradient
    ``G`` (p,) and Fisher information ``F`` (p, p) in θ, written into ``G`` and ``F``.

    ``−ln L = Σ_a Σ_j ln S_aj + I_aj/S_aj``; ``∂/∂θ_k = Σ (1/S − I/S²) b_k``;
    ``F_kl = Σ b_k b_l / S²`` (Whittle; b_k the basis of θ_k)."""
    return _whittle(I, g, g_phase, theta, fit_phase, G, F, True, True)


@jit
def whittle_scores(I, g, g_phase, theta, fit_phase, G, F):
    """:func:`whittle_kernel`'s ``G`` and ``F`` alone (no logarithms: a scoring step needs
    no −ln L); the same numbers."""
    _whittle(I, g, g_phase, theta, fit_phase, G, F, False, True)


@jit
def whittle_nll(I, g, g_phase, theta, fit_phase):
    """:func:`whittle_kernel`'s −ln L alone; the same number."""
    G = np.zeros(1)
    F = np.zeros((1, 1))
    return _whittle(I, g, g_phase, theta, fit_phase, G, F, True, False)


def whittle_fisher_log_tau(I, g, dg, g_phase, theta, fit_phase):
    """Whittle's Fisher information of ``(σ², ln τ_c, N²_0, (Q²_0,) N²_1, …)``: the kernel's
    in θ, bordered by the row of ``∂E I/∂ln τ_c = dg`` (``σ² ∂g/∂ln τ_c``, given).

    Returns
    -------
    F : ndarray, shape (p + 1, p + 1)
        ``F_kl = Σ_aj ∂_k E I_aj ∂_l E I_aj / E I_aj²``, p = θ.size.
    """
    p = theta.size + 1
    Ft = np.zeros((p - 1, p - 1))
    whittle_scores(I, g, g_phase, theta, fit_phase, np.zeros(p - 1), Ft)
    F = np.zeros((p, p))
    idx = np.r_[0, 2:p]
    F[np.ix_(idx, idx)] = Ft
    # the ln τ_c row: Σ_j (∂E I/∂ln τ_c)(∂E I/∂θ_k)/S²
    stride = 2 if fit_phase else 1
    for a in range(I.shape[0]):
        kn = 1 + a * stride
        S = np.maximum(theta[0] * g + theta[kn] + (theta[kn + 1] * g_phase if fit_phase else 0.0), 1e-300)
        w = dg / S**2
        F[1, 1] += dg @ w
        F[1, 0] += g @ w
        F[1, kn + 1] += np.sum(w)
        if fit_phase:
            F[1, kn + 2] += g_phase @ w
    F[:, 1] = F[1, :]
    return F
