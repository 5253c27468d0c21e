"""The measured overlapping Allan deviation of a gyro record: allantools' deviation over
gap-free segments, Greenhall's equivalent degrees of freedom and the χ² interval.

No I/O; the fit of its terms is :mod:`orbcal.sensors.noise_id`.
"""

import functools
import math
from dataclasses import dataclass

import allantools
import numpy as np

__all__ = ["AllanCurve", "allan_curve"]

_CI68 = math.erf(1.0 / math.sqrt(2.0))


@dataclass(frozen=True)
class AllanCurve:
    """A measured overlapping Allan deviation with its χ² confidence interval.

    Attributes
    ----------
    tau : ndarray, shape (m,)
        Averaging times (s).
    adev : ndarray, shape (m,)
        Overlapping Allan deviation (rad/s).
    edf : ndarray, shape (m,)
        Equivalent degrees of freedom (Greenhall's, summed over the segments), for the
        noise type ``alpha``.
    lo, hi : ndarray, shape (m,)
        The 68.3 % χ² interval of the deviation (rad/s).
    alpha : ndarray of int, shape (m,)
        Noise exponent assumed for the EDF (0 white FM, −1 flicker, −2 RW, 2 white PM).
    n_phase : tuple of int
        Phase points of each gap-free segment; ``tau0`` (s) the sample interval.
    weights : ndarray, shape (n_segments, m)
        Each segment's share of the second differences at each τ.
    """

    tau: np.ndarray
    adev: np.ndarray
    edf: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    alpha: np.ndarray
    n_phase: tuple
    tau0: float
    weights: np.ndarray

    @property
    def avar(self):
        return self.adev**2

    def with_alpha(self, alpha):
        """The same curve with the EDF and interval recomputed for noise exponents ``alpha``."""
        return _finish(self.tau, self.adev, np.broadcast_to(alpha, self.tau.shape), self.n_phase, self.tau0,
                       self.weights)


@functools.lru_cache(maxsize=1 << 16)
def _edf_segment(alpha, m, n):
    """Greenhall's EDF of one segment of ``n`` phase points at τ = m τ0 for noise ``alpha``,
    remembered: the three axes of a record share their segments' lengths, and a refit asks
    again for the τ whose noise type did not change (thousands of segments: most of the cost)."""
    try:
        return allantools.edf_greenhall(alpha=alpha, d=2, m=m, N=n, overlapping=True)
    except NotImplementedError:  # white PM with fewer than 3 spans of 2τ: take flicker PM's
        return allantools.edf_greenhall(alpha=1, d=2, m=m, N=n, overlapping=True)


def _edf(alpha, m, n_phase, weights):
    """EDF of a weighted mean of independent segments' AVAR: ``1/EDF = Σ w_s²/EDF_s``."""
    inv = 0.0
    for n_s, w in zip(n_phase, weights, strict=True):
        if w > 0:
            inv += w * w / _edf_segment(int(alpha), int(m), int(n_s))
    return 1.0 / inv


def _finish(tau, adev, alpha, n_phase, tau0, weights):
    m = np.rint(tau / tau0).astype(int)
    edf = np.array([_edf(a, mi, n_phase, weights[:, j]) for j, (a, mi) in enumerate(zip(alpha, m, strict=True))], float)
    lo, hi = np.array([allantools.confidence_interval(a, e, ci=_CI68) for a, e in zip(adev, edf, strict=True)]).T
    return AllanCurve(tau=np.asarray(tau, float), adev=np.asarray(adev, float), edf=edf, lo=lo, hi=hi,
                      alpha=np.asarray(alpha, int), n_phase=tuple(int(n) for n in n_phase), tau0=float(tau0),
                      weights=np.asarray(weights, float))


def allan_curve(x, tau0, *, data_type="freq", alpha=0, min_edf=8.0):
    """The overlapping Allan deviation (``allantools.oadev``) of a uniformly sampled series,
    or of several gap-free segments of one (their AVAR averaged, weighted by their number
    of second differences at each τ), at octave τ.

    Parameters
    ----------
    x : ndarray, shape (n,), or sequence of such arrays
        Rates (rad/s) for ``data_type="freq"``, or integrated angles (rad) for ``"phase"``.
    tau0 : float
        Sample interval (s).
    alpha : int
        Noise exponent for the first EDF (refined by the fits).
    min_edf : float
        τ with fewer equivalent degrees of freedom are dropped (too uncertain to fit).

    Returns
    -------
    AllanCurve
    """
    segs = [np.asarray(x, float)] if np.ndim(x[0]) == 0 else [np.asarray(s, float) for s in x]
    n_phase = [s.size + 1 if data_type == "freq" else s.size for s in segs]
    m_all = 2 ** np.arange(int(np.log2(max(max(n_phase) // 4, 1))) + 1)
    num, cnt = np.zeros(m_all.size), np.zeros((len(segs), m_all.size))
    for k, s in enumerate(segs):
        if n_phase[k] < 4:
            continue
        tau, adev, _, ns = allantools.oadev(s, rate=1.0 / tau0, data_type=data_type, taus=m_all * tau0)
        j = np.searchsorted(m_all, np.rint(tau / tau0).astype(int))
        ok = np.isfinite(adev) & (ns > 0)
        num[j[ok]] += ns[ok] * adev[ok] ** 2
        cnt[k, j[ok]] = ns[ok]
    tot = cnt.sum(axis=0)
    use = (tot > 0) & (num > 0)
    tau = m_all[use] * tau0
    adev = np.sqrt(num[use] / tot[use])
    weights = cnt[:, use] / tot[use]
    curve = _finish(tau, adev, np.full(tau.shape, alpha), n_phase, tau0, weights)
    keep = curve.edf >= min_edf
    return _finish(tau[keep], adev[keep], curve.alpha[keep], n_phase, tau0, weights[:, keep])
