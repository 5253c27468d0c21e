"""Rest and motion intervals found in the data from the rate profile.

Rule (documented in ``docs/paper_methods.md``): the gyro rate is averaged over a moving
window of ``window_s`` (default 10 s) from the increments, the current drift estimate is
removed, and a gyro time is *moving* where the norm of that rate exceeds

    threshold = max(rest_rate, 8 σ_v / √window_s)

(``rest_rate`` = 1e-4 rad/s ≈ 0.006 °/s by default; ``σ_v`` the gyro's angle random walk, so
that the averaged noise never crosses it). Near a gyro gap the state is unknown and counted
as moving. The moving average flags motion about half a window before it starts and after
it ends, so rest intervals are conservative and motion intervals include a little rest at
both ends.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ["Segments", "find_segments", "runs", "intersect_intervals"]


@dataclass(frozen=True)
class Segments:
    """Rest and motion in a record.

    t : (N,) gyro times (s); rate_S : (N, 3) moving-average rate in S with the drift
    removed (rad/s); moving : (N,) bool; rest, motion : (R, 2), (M, 2) intervals
    ``[t_start, t_end]`` (s); threshold : the rate threshold used (rad/s).
    """

    t: np.ndarray
    rate_S: np.ndarray
    moving: np.ndarray
    rest: np.ndarray
    motion: np.ndarray
    threshold: float
    window_s: float


def runs(mask):
    """Index ranges ``[(i0, i1), ...]`` (inclusive) of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def intersect_intervals(a, b):
    """Intersection of two sorted lists of disjoint intervals (K, 2)."""
    out = []
    i = j = 0
    a = np.asarray(a, float).reshape(-1, 2)
    b = np.asarray(b, float).reshape(-1, 2)
    while i < len(a) and j < len(b):
        lo = max(a[i, 0], b[j, 0])
        hi = min(a[i, 1], b[j, 1])
        if hi > lo:
            out.append((lo, hi))
        if a[i, 1] < b[j, 1]:
            i += 1
        else:
            j += 1
    return np.array(out, float).reshape(-1, 2)


def find_segments(t_g, phi_S, b_S, *, window_s=10.0, rest_rate=1e-4, arw=None):
    """Classify a record into rest and motion (module docstring).

    Parameters
    ----------
    t_g : ndarray, shape (N,)
    phi_S : ndarray, shape (N, 3)
        Raw gyro increments resolved in S (rad).
    b_S : ndarray, shape (3,) or (N, 3)
        Drift estimate in S (rad/s), constant or a history (NaN rows take the first value).
    window_s : float
    rest_rate : float
        Smallest threshold (rad/s).
    arw : float, optional
        Gyro angle random walk (rad/√s) for the noise part of the threshold.

    Returns
    -------
    Segments
    """
    t = np.asarray(t_g, float)
    theta = np.cumsum(phi_S, axis=0)
    lo_t = np.clip(t - 0.5 * window_s, t[0], t[-1])
    hi_t = np.clip(t + 0.5 * window_s, t[0], t[-1])
    span = np.maximum(hi_t - lo_t, 1e-9)
    rate = np.empty_like(theta)
    for i in range(3):
        rate[:, i] = (np.interp(hi_t, t, theta[:, i]) - np.interp(lo_t, t, theta[:, i])) / span
    b = np.asarray(b_S, float)
    if b.ndim == 2:
        b = b.copy()
        good = np.all(np.isfinite(b), axis=1)
        first = np.flatnonzero(good)
        b[~good] = b[first[0]] if len(first) else 0.0
    rate -= b
    thr = float(rest_rate)
    if arw is not None and np.isfinite(arw):
        thr = max(thr, 8.0 * float(arw) / np.sqrt(window_s))
    moving = np.linalg.norm(rate, axis=1) > thr
    dt = np.diff(t)
    gaps = np.flatnonzero(dt > 5.0 * np.median(dt))
    for g in gaps:  # unknown near a gyro gap
        moving |= (t >= t[g] - 0.5 * window_s) & (t <= t[g + 1] + 0.5 * window_s)
    rest = [(t[a], t[b]) for a, b in runs(~moving) if b > a]
    motion = [(t[a], t[b]) for a, b in runs(moving)]
    return Segments(t=t, rate_S=rate, moving=moving, rest=np.array(rest, float).reshape(-1, 2),
                    motion=np.array(motion, float).reshape(-1, 2), threshold=thr, window_s=float(window_s))
