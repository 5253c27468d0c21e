"""The Cramér-Rao bound of a general unit's parameters ``[b (N), vec M (3N), α, τ]``.

As for the triad (:mod:`orbcal.calibration.joint.crlb`): the covariance of the unit filter
(:func:`~orbcal.calibration.joint.unit.run_pass`, the data's values do not enter it) run
along the *true* rates, with the parity information of the gyros added
(:func:`~orbcal.calibration.joint.unit.parity_information`), and the working prior's
information subtracted, ``J = P⁻¹ − P₀⁻¹``. The one rule of
:mod:`orbcal.calibration.joint.parameters` marks the undetermined parameters (σ = inf);
the others' bound is the inverse of their information with the undetermined ones known to
the prior (the Schur complement).
"""

from dataclasses import dataclass

import numpy as np

from orbcal.calibration.joint.parameters import posterior_sigma, undetermined
from orbcal.calibration.joint.unit import (
    _combine,
    parity_information,
    run_pass,
    unit_model,
    unit_parameter_names,
    unit_prior,
)

__all__ = ["UnitBound", "unit_bound", "unit_bound_for_result"]


@dataclass(frozen=True)
class UnitBound:
    """The bound: ``sigma`` (n_par,), ``cov``, the ``information`` ``J`` (no prior), the
    rule's ``prior_ratio`` and ``undetermined`` (bool), the parameter ``names``."""

    sigma: np.ndarray
    cov: np.ndarray
    information: np.ndarray
    prior_ratio: np.ndarray
    undetermined: np.ndarray
    names: list

    def sigma_of(self, name):
        return float(self.sigma[self.names.index(name)])


def unit_bound(ds, M, omega_S, *, estimate_latency=False, um=None) -> UnitBound:
    """The bound for the samples of ``ds`` along the true rate history.

    Parameters
    ----------
    ds : Dataset
        Its gyro and star times, channel masks, heads and noise specs.
    M : array_like (N, 3)
        The (true) gyro matrix.
    omega_S : array_like (Ng, 3)
        The true angular velocity in S (rad/s) at the gyro sample times (for increments at
        the interval midpoints, (Ng − 1, 3)).
    estimate_latency : bool
        Include τ.
    """
    um = unit_model(ds) if um is None else um
    N = um.N
    w = np.asarray(omega_S, float)
    w_mid = 0.5 * (w[1:] + w[:-1]) if w.shape[0] == um.t_g.size else w
    w_mid = np.ascontiguousarray(w_mid)
    prior = unit_prior(um, estimate_latency)
    M = np.asarray(M, float)
    res = run_pass(um, np.zeros(N), M, np.zeros((um.K - 1, 3)), um.tau0, estimate_latency, None, prior, np.inf,
                   w_j=w_mid)
    cov = res.cov
    if N > 3:
        Jp, hp = parity_information(um, M, np.zeros(N), w_mid)
        _, cov = _combine(res.dp, cov, Jp, hp, prior)
    Cw = cov / np.outer(prior, prior)
    Jw = np.linalg.inv(0.5 * (Cw + Cw.T)) - np.eye(prior.size)  # prior-whitened information
    J = Jw / np.outer(prior, prior)
    sig_post = posterior_sigma(J, prior)
    und = undetermined(sig_post, prior)
    det = ~und
    out = np.zeros_like(J)
    if det.any():
        S = Jw[np.ix_(det, det)]
        if und.any():
            B = Jw[np.ix_(det, und)]
            S = S - B @ np.linalg.solve(Jw[np.ix_(und, und)] + np.eye(int(und.sum())), B.T)
        out[np.ix_(det, det)] = np.linalg.inv(0.5 * (S + S.T)) * np.outer(prior[det], prior[det])
    out[und, und] = np.inf
    names = unit_parameter_names(N, um.head_ids[1:], estimate_latency)
    return UnitBound(np.sqrt(np.diag(out)), out, J, sig_post / prior, und, names)


def unit_bound_for_result(ds, result) -> UnitBound:
    """The bound along the *estimated* rates of a unit calibration ``result`` (its ``M``, ``b``):
    the least-squares rate of the channels present, averaged over a second and shrunk to zero
    where insignificant (as the batch's Jacobian rate, so that holds do not fake information),
    with the latency when ``result`` estimated it."""
    from orbcal.calibration.joint.rates import shrink_insignificant
    from orbcal.calibration.joint.unit import _corrected, _gains

    um = unit_model(ds)
    M = np.asarray(result.M, float)
    w_mid = _corrected(um, _gains(um, M)[0], np.asarray(result.bias_G, float))[2]
    w, _ = shrink_insignificant(um.t_g, w_mid)
    return unit_bound(ds, M, w, estimate_latency=result.star_latency_s is not None, um=um)
