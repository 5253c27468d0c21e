"""The debiased Whittle likelihood's numerics: the periodogram, the exact expected
periodogram of a sampled Gauss-Markov, white rate and white phase term over a finite
segment, and the likelihood kernel (a numba loop over the frequencies).

Used by :mod:`orbcal.sensors.noise_ml` (the model and the fit are described there).
Reference: Sykulski, Olhede, Guillaumin, Lilly, Early (2019), "The debiased Whittle
likelihood", Biometrika 106(2), 251–266.
"""

import math

import numpy as np

from orbcal._jit import jit

__all__ = ["periodogram", "expected_periodogram", "whittle_kernel"]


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


def expected_periodogram(L, dt, tau_c):
    """The expected periodograms of the three unit terms over a segment of L samples.

    Exact for the sampled process (Fejér leakage and aliasing included):
    ``E I_j = Δ [c(0) + 2 Re Σ_{τ=1}^{L−1} (1 − τ/L) c(τ) e^{−iω_jτ}]``, ω_j = 2πj/L, with the
    autocovariance c of each term; for the AR(1) (c = φ^τ) in closed form,
    ``Σ_{τ=0}^{L−1} (1 − τ/L) z^τ = 1/(1−z) − z(1 − z^L)/(L(1−z)²)``, z = φe^{−iω}.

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
    phi = math.exp(-dt / tau_c)
    z = phi * np.exp(-1j * w)
    one_z = 1.0 - z
    s = 1.0 / one_z - z * (1.0 - phi**L) / (L * one_z**2)  # z^L = φ^L at the Fourier frequencies
    g_gm = dt * (2.0 * s.real - 1.0)
    g_white = np.ones(m)
    # rate (u_k − u_{k−1})/Δ: c(0) = 2Q²/Δ², c(1) = −Q²/Δ²
    g_phase = (2.0 / dt) * (1.0 - (1.0 - 1.0 / L) * np.cos(w))
    return g_gm, g_white, g_phase


@jit
def whittle_kernel(I, g, g_phase, theta, fit_phase, G, F):
    """Whittle's −ln L of the axes' periodograms ``I`` (n_axes, n) under
    ``E I_a = θ_0 g + θ_N,a + θ_Q,a g_phase`` (θ = [σ², N²_0, (Q²_0,) N²_1, …]), its gradient
    ``G`` (p,) and Fisher information ``F`` (p, p) in θ, written into ``G`` and ``F``.

    ``−ln L = Σ_a Σ_j ln S_aj + I_aj/S_aj``; ``∂/∂θ_k = Σ (1/S − I/S²) b_k``;
    ``F_kl = Σ b_k b_l / S²`` (Whittle; b_k the basis of θ_k)."""
    n_ax, n = I.shape
    p = theta.shape[0]
    for k in range(p):
        G[k] = 0.0
        for m in range(p):
            F[k, m] = 0.0
    stride = 2 if fit_phase else 1
    nll = 0.0
    for a in range(n_ax):
        kn = 1 + a * stride
        kq = kn + 1
        for j in range(n):
            S = theta[0] * g[j] + theta[kn]
            if fit_phase:
                S += theta[kq] * g_phase[j]
            if S < 1e-300:
                S = 1e-300
            x = I[a, j] / S
            nll += math.log(S) + x
            r = (1.0 - x) / S
            w = 1.0 / (S * S)
            gj = g[j]
            G[0] += r * gj
            G[kn] += r
            F[0, 0] += gj * gj * w
            F[0, kn] += gj * w
            F[kn, kn] += w
            if fit_phase:
                hj = g_phase[j]
                G[kq] += r * hj
                F[0, kq] += gj * hj * w
                F[kn, kq] += hj * w
                F[kq, kq] += hj * hj * w
    for k in range(p):
        for m in range(k + 1, p):
            if F[k, m] == 0.0:
                F[k, m] = F[m, k]
            else:
                F[m, k] = F[k, m]
    return nll
