"""The rate history the ``δM`` Jacobian is evaluated on (an estimate of the *true* rate).

A linearised filter that multiplies ``δM`` by the measured (noisy) rate believes that the
gyro's noise is rotation: in a hold, the gyro-integrated angle random walk, which the star
tracker does not see, then looks like information about ``M`` (an errors-in-variables
effect), and columns of ``M`` that no rotation excites come out with a small σ on a wrong
value. Two steps keep the Jacobian on the true rate:

1. the filtered rate of the previous pass (the gyro plus the attitude corrections: pinned
   to the star tracker at low frequencies), averaged over ``window`` seconds;
2. each component shrunk to zero where it is not significant: ``w ← w max(0, 1 −
   (k σ_r / w̄)²)`` with ``w̄`` the rate averaged over ``detect`` seconds and ``σ_r`` the
   noise of that average (robust, from differences of consecutive window means). Real
   rotation is untouched to ``(kσ_r/w)²`` (1e-6 in a slew); a hold gives exactly 0.

Memory: everything is computed from the cumulative integral of the rate (one (Ng, 3)
array) into the result (one more); the detection average is formed on the fly
(:func:`shrink_from_cumulative`), so a week of 10 Hz gyro needs 2 × 145 MB here.
"""

import numpy as np

from orbcal._jit import jit
from orbcal.calibration.joint import _batch_kernels as _k
from orbcal.calibration.joint.status import ACCEPTED, INIT
from orbcal.estimation.robust import robust_sigma

__all__ = ["moving_average", "shrink_insignificant", "shrink_from_cumulative", "filtered_rate", "jacobian_rates",
           "gyro_jacobian_rates", "gyro_layout", "jacobian_rates_pair", "interp3", "SHRINK_K", "WINDOW_S",
           "DETECT_S"]

SHRINK_K = 4.0
WINDOW_S = 1.0
DETECT_S = 10.0


@jit
def _window(t_g, tm, window, a, b):
    """The window of ``window`` seconds centred on ``tm``, clipped to ``t_g``: the intervals
    ``a``, ``b`` holding its ends (searched forward from the previous ones: a two-pointer sweep),
    the ends' fractions ``fa``, ``fb`` in them and its width. Returns ``(a, b, fa, fb, width)``."""
    n = t_g.shape[0]
    lo, hi = tm - 0.5 * window, tm + 0.5 * window
    if lo < t_g[0]:
        lo = t_g[0]
    if hi > t_g[n - 1]:
        hi = t_g[n - 1]
    while a < n - 2 and t_g[a + 1] <= lo:
        a += 1
    while b < n - 2 and t_g[b + 1] <= hi:
        b += 1
    fa = (lo - t_g[a]) / (t_g[a + 1] - t_g[a])
    fb = (hi - t_g[b]) / (t_g[b + 1] - t_g[b])
    return a, b, fa, fb, hi - lo


@jit
def _window_value(cum, a, b, fa, fb, width, k):
    """Component ``k`` of the mean rate over a window of :func:`_window` from the cumulative ``cum``."""
    ca = cum[a, k] + (cum[a + 1, k] - cum[a, k]) * fa
    cb = cum[b, k] + (cum[b + 1, k] - cum[b, k]) * fb
    return (cb - ca) / width if width > 0.0 else 0.0


@jit
def _window_mean(t_g, cum, t_m, window, out):
    """``out[i] = (C(t_m + W/2) − C(t_m − W/2)) / width`` with ``C`` the piecewise-linear
    cumulative ``cum`` at ``t_g``, windows clipped to the data (two-pointer sweep)."""
    a, b = 0, 0
    for i in range(t_m.shape[0]):
        a, b, fa, fb, width = _window(t_g, t_m[i], window, a, b)
        for k in range(3):
            out[i, k] = _window_value(cum, a, b, fa, fb, width, k)


@jit
def _cumulative(t_g, f, per_interval, cum):
    """``cum[i] = ∫_{t_0}^{t_i} f dt``: ``f`` constant per interval, or samples (trapezoidal)."""
    for k in range(3):
        cum[0, k] = 0.0
    for i in range(1, t_g.shape[0]):
        h = t_g[i] - t_g[i - 1]
        for k in range(3):
            v = f[i - 1, k] if per_interval else 0.5 * (f[i - 1, k] + f[i, k])
            cum[i, k] = cum[i - 1, k] + v * h


def _midpoints(t_g, per_interval):
    return 0.5 * (t_g[1:] + t_g[:-1]) if per_interval else t_g


def moving_average(t_g, f, window, *, per_interval=True):
    """Centred time average over ``window`` (s); returns it and the cumulative integral.

    ``per_interval``: ``f`` (Ng−1, 3) is constant over each interval of ``t_g`` (Ng,) and
    the result is at the interval midpoints; else ``f`` (Ng, 3) are samples at ``t_g``
    (trapezoidal) and the result is at ``t_g``.
    """
    cum = np.empty((t_g.size, 3))
    _cumulative(t_g, np.ascontiguousarray(f, dtype=float), per_interval, cum)
    t_m = _midpoints(t_g, per_interval)
    out = np.empty((t_m.size, 3))
    _window_mean(t_g, cum, t_m, float(window), out)
    return out, cum


@jit
def interp3(x, xp, fp, out):
    """``out[:, k] = np.interp(x, xp, fp[:, k])`` (k < 3, ``xp`` increasing, ``x`` in any order,
    fastest ascending): numpy's arithmetic (ends held, a node's own value, ``slope (x − x_j) + f_j``,
    from the other end when that is NaN)."""
    n = xp.shape[0]
    j = 0
    for i in range(x.shape[0]):
        xv = x[i]
        if xv != xv:
            for k in range(3):
                out[i, k] = xv
            continue
        if xv < xp[j]:  # behind the guess: bisect for the last node <= x
            lo, hi = 0, j
            while lo < hi:
                mid = (lo + hi) // 2
                if xp[mid] <= xv:
                    lo = mid + 1
                else:
                    hi = mid
            j = lo - 1 if lo > 0 else 0
        while j + 1 < n and xp[j + 1] <= xv:
            j += 1
        if xv < xp[0]:
            for k in range(3):
                out[i, k] = fp[0, k]
        elif j == n - 1 or xp[j] == xv:
            for k in range(3):
                out[i, k] = fp[j, k]
        else:
            for k in range(3):
                slope = (fp[j + 1, k] - fp[j, k]) / (xp[j + 1] - xp[j])
                r = slope * (xv - xp[j]) + fp[j, k]
                if r != r:
                    r = slope * (xv - xp[j + 1]) + fp[j + 1, k]
                    if r != r and fp[j, k] == fp[j + 1, k]:
                        r = fp[j, k]
                out[i, k] = r


def _window_noise(t_g, cum, detect):
    """Robust σ (3,) of a ``detect``-second mean rate, from consecutive window means."""
    edges = np.arange(t_g[0], t_g[-1], detect)
    if edges.size < 8:
        return np.zeros(3)
    c_e = np.empty((edges.size, 3))
    interp3(edges, t_g, cum, c_e)  # np.interp of each column
    means = np.diff(c_e, axis=0) / detect
    d = np.diff(means, axis=0)
    return robust_sigma(d) / np.sqrt(2.0)


def shrink_insignificant(t_g, f, *, window=WINDOW_S, detect=DETECT_S, k=SHRINK_K, per_interval=True):
    """``f`` averaged over ``window`` and shrunk where insignificant (see the module doc);
    returns it and the noise σ_r (3,) of the ``detect``-second mean."""
    cum = np.empty((t_g.size, 3))
    _cumulative(t_g, np.ascontiguousarray(f, dtype=float), per_interval, cum)
    return shrink_from_cumulative(t_g, cum, window=window, detect=detect, k=k, per_interval=per_interval)


def shrink_from_cumulative(t_g, cum, *, window=WINDOW_S, detect=DETECT_S, k=SHRINK_K, per_interval=True):
    """:func:`shrink_insignificant` from the rate's cumulative integral ``cum`` (Ng, 3) at
    ``t_g`` (rad; ``cum[0] = 0``): the ``window`` average at the interval midpoints
    (``per_interval``) or at ``t_g``, shrunk; and σ_r (3,)."""
    sig = _window_noise(t_g, cum, detect)
    n_out = t_g.size - 1 if per_interval else t_g.size
    w = np.empty((n_out, 3))
    _mean_shrunk(t_g, cum, per_interval, float(window), float(detect), (k * sig) ** 2, w)
    return w, sig


@jit
def _shrunk_value(cum, a, b, fa, fb, width, a2, b2, fa2, fb2, width2, thr2, c):
    """Component ``c`` of the ``window`` mean shrunk by the ``detect`` mean (the windows of :func:`_window`)."""
    w = _window_value(cum, a, b, fa, fb, width, c)
    wd = _window_value(cum, a2, b2, fa2, fb2, width2, c)
    d2 = wd * wd
    return w * ((1.0 - thr2[c] / d2) if d2 > thr2[c] else 0.0)


@jit
def _mean_shrunk(t_g, cum, per_interval, window, detect, thr2, out):
    """``out[i] = w[i] max(0, 1 − thr2 / w_det[i]²)`` per component, ``w`` and ``w_det`` the
    ``window`` and ``detect`` means of :func:`_window_mean` at the same instants (its
    arithmetic, two sweeps side by side; no ``w_det`` array)."""
    a, b, a2, b2 = 0, 0, 0, 0
    for i in range(out.shape[0]):
        tm = 0.5 * (t_g[i + 1] + t_g[i]) if per_interval else t_g[i]
        a, b, fa, fb, width = _window(t_g, tm, window, a, b)
        a2, b2, fa2, fb2, width2 = _window(t_g, tm, detect, a2, b2)
        for c in range(3):
            out[i, c] = _shrunk_value(cum, a, b, fa, fb, width, a2, b2, fa2, fb2, width2, thr2, c)


@jit
def _mean_shrunk_pair(t_g, cum, cum2, window, detect, thr2, thr2_2, out, out2):
    """:func:`_mean_shrunk` (per interval) of two cumulatives at once: the windows found once."""
    a, b, a2, b2 = 0, 0, 0, 0
    for i in range(out.shape[0]):
        tm = 0.5 * (t_g[i + 1] + t_g[i])
        a, b, fa, fb, width = _window(t_g, tm, window, a, b)
        a2, b2, fa2, fb2, width2 = _window(t_g, tm, detect, a2, b2)
        for c in range(3):
            out[i, c] = _shrunk_value(cum, a, b, fa, fb, width, a2, b2, fa2, fb2, width2, thr2, c)
            out2[i, c] = _shrunk_value(cum2, a, b, fa, fb, width, a2, b2, fa2, fb2, width2, thr2_2, c)


@jit
def filtered_rate(t_g, w_mid, t_s, idx, resets, init, out):
    """``out = w_mid + δθ⁺_j / Δt_j`` over each gyro interval (by its midpoint) inside the
    star interval ``(t_s[idx[j−1]], t_s[idx[j]]]`` (no correction where the attitude restarted)."""
    j = 1
    m = idx.shape[0]
    for i in range(w_mid.shape[0]):
        tm = 0.5 * (t_g[i] + t_g[i + 1])
        while j < m and t_s[idx[j]] < tm:
            j += 1
        for k in range(3):
            out[i, k] = w_mid[i, k]
        if 0 < j < m and tm > t_s[idx[0]] and not init[idx[j]]:
            dt = t_s[idx[j]] - t_s[idx[j - 1]]
            for k in range(3):
                out[i, k] += resets[idx[j], k] / dt


def jacobian_rates(t_g, w_mid, t_s, prev):
    """The rate for the ``δM`` Jacobian: the previous pass's filtered rate, averaged and
    shrunk to zero where insignificant (module doc)."""
    f = w_mid
    if prev is not None:
        f = np.empty_like(prev.w_mid)
        filtered_rate(t_g, prev.w_mid, t_s, np.flatnonzero(prev.status >= ACCEPTED), prev.resets,
                       prev.status == INIT, f)
    w_j, _ = shrink_insignificant(t_g, f)
    return w_j


def jacobian_rates_pair(t_g, w_mid, t_s, prev, *, window=WINDOW_S, detect=DETECT_S, k=SHRINK_K):
    """``(jacobian_rates(t_g, w_mid, t_s, prev), jacobian_rates(t_g, w_mid, t_s, None))``, the
    second (``w_mid`` itself averaged and shrunk) in the same sweep over the windows: the same numbers."""
    if prev is None:
        w_j = jacobian_rates(t_g, w_mid, t_s, None)
        return w_j, w_j
    f = np.empty_like(prev.w_mid)
    filtered_rate(t_g, prev.w_mid, t_s, np.flatnonzero(prev.status >= ACCEPTED), prev.resets, prev.status == INIT, f)
    cum, cum2 = np.empty((t_g.size, 3)), np.empty((t_g.size, 3))
    _cumulative(t_g, f, True, cum)
    _cumulative(t_g, np.ascontiguousarray(w_mid, dtype=float), True, cum2)
    thr2, thr2_2 = (k * _window_noise(t_g, cum, detect)) ** 2, (k * _window_noise(t_g, cum2, detect)) ** 2
    w_j, w_t = np.empty((t_g.size - 1, 3)), np.empty((t_g.size - 1, 3))
    _mean_shrunk_pair(t_g, cum, cum2, float(window), float(detect), thr2, thr2_2, w_j, w_t)
    return w_j, w_t


def gyro_jacobian_rates(g, t_s, b, Minv, prev):
    """:func:`jacobian_rates` straight from the gyro (no (Ng−1, 3) rate array): the filtered
    rate of the previous pass at its correction (``prev.b_G``, ``prev.Minv``), or the rate
    corrected with ``(b, Minv)`` for the first pass; the same numbers."""
    data, off = gyro_layout(g)
    cum = np.empty((g.t.size, 3))
    if prev is None:
        none = np.empty(0, np.int64)
        _k.filtered_cumulative(g.t, data, off, b, Minv, t_s, none, np.empty((0, 3)), np.empty(0, np.bool_), cum)
    else:
        _k.filtered_cumulative(g.t, data, off, prev.b_G, prev.Minv, t_s, np.flatnonzero(prev.status >= ACCEPTED),
                               prev.resets, prev.status == INIT, cum)
    w_j, _ = shrink_from_cumulative(g.t, cum)
    return w_j


def gyro_layout(g):
    """``(data, off_b)`` as the kernels read the gyro: rate samples ``i``, ``i + 1`` of an
    interval, or an integrating gyro's interval mean rate ``i`` at both ends."""
    return g.data, (1 if g.kind == "rate" else 0)
