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
        Averaging times (s); default: about 10 per decade from ``dt`` to ``N dt / 9``.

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


def arw_from_allan(taus, adev):
    """ARW estimate (rad/√s): the mean of ``σ(τ)√τ`` over the white-noise region ``τ <= 10 s``."""
    sel = taus <= max(10.0, taus[0])
    return np.mean(adev[sel] * np.sqrt(taus[sel])[:, None] if adev.ndim > 1 else adev[sel] * np.sqrt(taus[sel]), axis=0)


def rrw_from_allan(taus, adev, tau_min):
    """RRW estimate (rad/s^1.5) from the ``+½`` slope region ``τ >= tau_min``: mean of ``σ √(3/τ)``."""
    sel = taus >= tau_min
    f = np.sqrt(3.0 / taus[sel])
    return np.mean(adev[sel] * (f[:, None] if adev.ndim > 1 else f), axis=0)
