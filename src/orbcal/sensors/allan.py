"""Allan deviation of a rate record: how the gyro's noise model is characterised.

For white rate noise of density ``N`` (the ARW, rad/√s) ``σ(τ) = N/√τ``; for a rate random
walk of density ``K`` (rad/s^1.5) ``σ(τ) = K √(τ/3)`` (IEEE Std 952, Annex C).
"""

import numpy as np

__all__ = ["allan_deviation", "arw_from_allan", "rrw_from_allan"]


def allan_deviation(rate, dt, taus=None):
    """Overlapping Allan deviation of a uniformly sampled rate series.

    Parameters
    ----------
    rate : ndarray, shape (N,) or (N, k)
        Rate samples (rad/s).
    dt : float
        Sample interval (s).
    taus : ndarray, optional
        Averaging times (s); default: 40 log-spaced cluster sizes from ``dt`` to ``N dt / 9``.

    Returns
    -------
    taus : ndarray, shape (m,)
    adev : ndarray, shape (m,) or (m, k)
    """
    rate = np.asarray(rate, float)
    n = rate.shape[0]
    theta = np.concatenate([np.zeros((1,) + rate.shape[1:]), np.cumsum(rate, axis=0) * dt])
    if taus is None:
        ms = np.unique(np.round(np.logspace(0, np.log10(max(n // 9, 1)), 40)).astype(int))
    else:
        ms = np.unique(np.maximum(1, np.round(np.asarray(taus, float) / dt).astype(int)))
    ms = ms[2 * ms < n]
    out = []
    for m in ms:
        d = theta[2 * m:] - 2 * theta[m:-m] + theta[:-2 * m]
        out.append(np.sqrt(0.5 * np.mean(d * d, axis=0)) / (m * dt))
    return ms * dt, np.array(out)


def arw_from_allan(taus, adev, tau_max=10.0):
    """ARW (rad/√s): the mean of ``σ(τ) √τ`` over the white-noise region ``τ <= tau_max``."""
    taus = np.asarray(taus, float)
    sel = taus <= max(tau_max, taus[0])
    adev = np.asarray(adev, float)
    root_tau = np.sqrt(taus[sel]) if adev.ndim == 1 else np.sqrt(taus[sel])[:, None]
    return np.mean(adev[sel] * root_tau, axis=0)


def rrw_from_allan(taus, adev, tau_min, arw=0.0):
    """RRW (rad/s^1.5) from ``τ >= tau_min``: the mean of ``sqrt(3 (σ² − N²/τ)/τ)``, the white
    part ``N = arw`` removed."""
    taus = np.asarray(taus, float)
    adev = np.asarray(adev, float)
    sel = taus >= tau_min
    t = taus[sel] if adev.ndim == 1 else taus[sel][:, None]
    return np.mean(np.sqrt(np.maximum(adev[sel] ** 2 - arw**2 / t, 0.0) * 3.0 / t), axis=0)
