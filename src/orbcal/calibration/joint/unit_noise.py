"""A gyro unit's noise levels re-estimated from a pass's residuals, for the unit batch and the unit EKF.

Where ``meta.json`` is silent (``UnitModel.noise_source``: a head's ``star_sigma_<id>``
``"estimated"``, ``gyro_rrw`` ``"assumed 0"`` without a Gauss-Markov term), the levels after a
pass (:func:`refine_unit_noise`):

- each such head's star σ (rad, about its own axes) from the lag-1 autocovariance of its
  gyro-compensated increments (:func:`~orbcal.calibration.joint.noise.star_sigma_from_residuals`
  on the gyro-only attitude chain of the processed samples, taken to the head's frame with the
  pass's ``α̂_k``), plus for a rate gyro the trapezoid's shared-sample term
  ``diag(C_kᵀ G Σ_v Gᵀ C_k) Δt/4`` (``G`` of the most common channel pattern); a head's value is
  replaced when it changed by more than :data:`SIGMA_CHANGE` (2 %) on some axis;
- the RRW from the reference head's residual growth
  (:func:`~orbcal.calibration.joint.noise.rrw_from_residuals`): the walk in S ``σ²`` gives every
  channel ``σ_u² = σ² / (tr(G Gᵀ)/3)``; ``noise_source`` records the fit (``gyro_rrw_fit``).

:func:`noise_stages` runs an estimator's pass and these refinements in turn, at most
:data:`MAX_STAGES` (3) passes: the star σ while it changes, the RRW after the first pass only
(the triad's rule, ``docs/batch.md``).
"""

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from orbcal.attitude.quaternion import qmul
from orbcal.calibration.joint import noise as _n
from orbcal.calibration.joint.status import ACCEPTED
from orbcal.calibration.joint.unit import _gains, _head_frames

__all__ = ["Residuals", "estimated_levels", "refine_unit_noise", "noise_stages", "MAX_STAGES", "SIGMA_CHANGE"]

MAX_STAGES = 3  # passes at most (the first with the provisional levels)
SIGMA_CHANGE = 0.02  # a head's star σ is replaced (and the pass run again) when it changed by more than this


class Residuals(NamedTuple):
    """What a pass leaves for the re-estimation.

    ``q_pred``, ``q_post`` (Ns, 4): the attitude of the reference head's frame S before and after
    each star sample (between them the gyro only); ``status`` (Ns,) int8 (``>= ACCEPTED``: on the
    chain; ``REJECTED``: on it, but no residual); ``t_s`` (Ns,) s the samples' instants; ``span``
    (s) of the accepted samples; the pass's ``alpha`` (K−1, 3) rad and ``M`` (N, 3).
    """

    q_pred: np.ndarray
    q_post: np.ndarray
    status: np.ndarray
    t_s: np.ndarray
    span: float
    alpha: np.ndarray
    M: np.ndarray


def estimated_levels(um):
    """``(heads, rrw)``: the indices of the heads whose star σ is to be re-estimated, and whether the RRW is."""
    heads = [h for h in range(um.K) if um.noise_source.get(f"star_sigma_{um.head_ids[h]}") == "estimated"]
    return heads, um.noise_source.get("gyro_rrw") == "assumed 0" and not um.gauss_markov


def _chain(res: Residuals):
    """``(idx, Π)``: the samples on the chain and the gyro-only attitude along them (4 each)."""
    idx = np.flatnonzero(res.status >= ACCEPTED)
    Pi = np.empty((idx.size, 4))
    _n._chain(res.q_pred, res.q_post, idx, Pi)
    return idx, Pi


def refine_unit_noise(um, res: Residuals, heads, rrw):
    """``(um, changed)``: ``um`` (a :class:`~orbcal.calibration.joint.unit.UnitModel`) with the star
    σ of ``heads`` and, if ``rrw``, the RRW re-estimated from the pass ``res`` (the module
    docstring); ``changed``: whether a level changed enough for another pass."""
    changed = False
    idx, Pi = _chain(res)
    q_SS, C, _ = _head_frames(um, res.alpha)
    Gs, GQ = _gains(um, res.M)
    p0 = int(np.bincount(um.pat).argmax())  # the most common channel pattern
    dt = float(np.median(np.diff(um.t_g)))
    sig = um.star_sigma.copy()
    for h in heads:
        m = np.flatnonzero(um.head[idx] == h)
        Pk = np.ascontiguousarray(qmul(Pi[m], q_SS[h]))  # the gyro's attitude of head h's frame
        s_h = _n.star_sigma_from_residuals(res.t_s[idx[m]], um.q_meas[idx[m]], Pk, Pk, res.status[idx[m]], 0.0,
                                           dt, False)
        if s_h is None:
            continue
        if um.kind == "rate":  # the trapezoid shares the gyro sample at the star time (noise.py)
            s_h = np.sqrt(s_h**2 + np.diag(C[h].T @ GQ[p0] @ C[h]) * dt / 4.0)
        if np.max(np.abs(s_h / sig[h] - 1.0)) > SIGMA_CHANGE:
            sig[h], changed = s_h, True
    um = replace(um, star_sigma=sig)
    if rrw:
        m = np.flatnonzero(um.head[idx] == 0)
        arw_S = float(np.sqrt(np.trace(GQ[p0]) / 3.0))
        u_S, q, sq = _n.rrw_from_residuals(res.t_s[idx[m]], um.q_meas[idx[m]], Pi[m], Pi[m], res.status[idx[m]],
                                           um.star_sigma[0], arw_S, res.span)
        src = {**um.noise_source, "gyro_rrw": "estimated", "gyro_rrw_fit": {"rrw_squared": q, "sigma": sq}}
        um = replace(um, noise_source=src)
        if u_S > 0:  # the walk in S is G diag(σ_u²) Gᵀ: one σ_u for every channel
            g2 = float(np.trace(Gs[p0] @ Gs[p0].T) / 3.0)
            um, changed = replace(um, rrw=np.full(um.N, np.sqrt(q / g2))), True
    return um, changed


def noise_stages(um, run, max_stages=MAX_STAGES):
    """An estimator's passes with the levels re-estimated in between (the module docstring).

    ``run(um, last)`` runs one pass with the levels of ``um`` (``last``: the previous pass's
    outcome, None for the first) and returns ``(outcome, residuals)``, ``residuals`` a
    :class:`Residuals`. Returns ``(um, outcome, passes)``: the levels (with their ``noise_source``),
    the last pass's outcome and the number of passes. Stated levels: exactly one pass.
    """
    heads, rrw = estimated_levels(um)
    last = None
    for stage in range(1, max_stages + 1):
        last, res = run(um, last)
        if stage == max_stages or not (heads or rrw):
            break
        um, changed = refine_unit_noise(um, res, heads, rrw and stage == 1)
        if not changed:
            break
    return um, last, stage
