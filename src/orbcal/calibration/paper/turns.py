"""Single-axis turns found in the data from the rate profile.

Each motion interval of :mod:`~orbcal.calibration.paper.windows` is examined with its
moving-average rate ``ω(t)`` (in S, drift removed):

1. the turn axis ``u`` is the principal eigenvector of ``Σ ω ωᵀ Δt`` (signed so that the
   turn is positive about it);
2. the interval is split where ``u·ω`` changes sign (a reversal), so that a ``+360°, −360°``
   pair without a hold between gives two turns;
3. a piece is a single-axis turn when, wherever ``|ω|`` exceeds 30 % of its peak, ``ω`` is
   within ``axis_tol_deg`` of ``u``, and its angle ``∫ u·ω dt`` is at least ``min_angle``.

The comparison windows of a turn (where the star tracker is averaged before and after it)
are the ``pad_s`` seconds of rest next to it, or ``2 s`` either side of a reversal.
"""

from dataclasses import dataclass

import numpy as np

from orbcal.units import DEG

__all__ = ["Turn", "find_turns"]


@dataclass(frozen=True)
class Turn:
    """A single-axis turn: ``[t_start, t_end]`` (s), axis ``u_S`` (unit, in S), angle (rad,
    by the gyro), and the pre/post comparison windows ``(t0, t1)``."""

    t_start: float
    t_end: float
    u_S: np.ndarray
    angle: float
    pre: tuple
    post: tuple


def _axis(w, dt):
    F = np.einsum("k,ki,kj->ij", dt, w, w)
    _, vec = np.linalg.eigh(F)
    u = vec[:, -1]
    if np.sum(w @ u * dt) < 0:
        u = -u
    return u


def find_turns(seg, *, min_angle=30.0 * DEG, axis_tol_deg=3.0, pad_s=30.0, reversal_pad_s=2.0):
    """Single-axis turns (module docstring) from :class:`~orbcal.calibration.paper.windows.Segments`.

    Returns
    -------
    turns : list of Turn
    rejected : list of dict
        The motion pieces that are not usable turns, with the reason.
    """
    t = seg.t
    dt = np.concatenate([[0.0], np.diff(t)])
    turns, rejected = [], []
    motion = seg.motion
    for m, (a, b) in enumerate(motion):
        i0, i1 = np.searchsorted(t, [a, b], side="left")
        idx = np.arange(i0, min(i1 + 1, len(t)))
        if len(idx) < 3:
            continue
        w = seg.rate_S[idx]
        u = _axis(w, dt[idx])
        proj = w @ u
        # split at reversals: sign changes of u·ω where the rate is well above threshold
        strong = np.abs(proj) > 3 * seg.threshold
        sgn = np.sign(proj)
        cuts = []
        last = None
        for k in np.flatnonzero(strong):
            if last is not None and sgn[k] != sgn[last]:
                z = last + np.argmin(np.abs(proj[last:k + 1]))
                cuts.append(z)
            last = k
        bounds = [0] + cuts + [len(idx) - 1]
        prev_end = motion[m - 1, 1] if m > 0 else -np.inf
        next_start = motion[m + 1, 0] if m + 1 < len(motion) else np.inf
        for p in range(len(bounds) - 1):
            i0, i1 = bounds[p], bounds[p + 1]
            wi = w[i0:i1 + 1]
            di = dt[idx[i0:i1 + 1]]
            ta, tb = float(t[idx[i0]]), float(t[idx[i1]])
            if len(wi) < 3:
                continue
            ui = _axis(wi, di)
            nrm = np.linalg.norm(wi, axis=1)
            big = nrm > 0.3 * nrm.max()
            cosang = np.abs(wi[big] @ ui) / nrm[big]
            dev = np.degrees(np.arccos(np.clip(cosang.min(), -1, 1))) if big.any() else 90.0
            angle = float(np.sum((wi @ ui) * di))
            info = {"t_start": ta, "t_end": tb, "axis_S": ui, "angle": angle, "axis_deviation_deg": dev}
            if dev > axis_tol_deg:
                rejected.append({**info, "reason": "not a single-axis turn"})
                continue
            if abs(angle) < min_angle:
                rejected.append({**info, "reason": "angle below min_angle"})
                continue
            pre = (max(ta - pad_s, prev_end), ta) if p == 0 else (ta - reversal_pad_s, ta)
            post = (tb, min(tb + pad_s, next_start)) if p == len(bounds) - 2 else (tb, tb + reversal_pad_s)
            turns.append(Turn(t_start=ta, t_end=tb, u_S=ui, angle=angle, pre=pre, post=post))
    return turns, rejected
