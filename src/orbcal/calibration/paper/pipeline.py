"""The seed paper's calibration in its order: observer → scale factor → geometric.

1. Zero drift by the observer (eq. 6) averaged over its steady state; the accumulated
   attitude error as a cross-check (reported, not used).
2. Scale factors from the turns, with the observer's bias removed.
3. Misalignment by the geometric method, with the bias and scale factors removed.
4. A second pass of 2-3 with the first pass's ``δK`` and ``δΨ`` compensated, which removes
   the second-order coupling of a large misalignment into the turns (``½|E_⊥u|²`` per
   turn, 8e-6 for the paper's values) and of the scale factor into oblique turns.

The combined result ``"paper"`` takes ``b`` from the observer, ``δK`` from the scale-factor
method and ``δΨ`` from the geometric method. Its covariance keeps each method's own
blocks and the correlations through the common bias: ``cov(δK, b) = J_K P_b``,
``cov(δΨ, b) = J_Ψ P_b``, ``cov(δΨ, δK) = J_Ψ P_b J_Kᵀ`` (``J`` the methods' sensitivities to
the bias error).
"""

import numpy as np

from orbcal.calibration.paper._result import DIAGONAL, LARGE_E_VAR, OFF_DIAGONAL, build_result
from orbcal.calibration.paper.accumulated import zero_drift_accumulated
from orbcal.calibration.paper.geometric import misalignment_geometric
from orbcal.calibration.paper.prepare import DEFAULT_DAMPING, DEFAULT_SETTLING_S, prepare
from orbcal.calibration.paper.scale_factor import scale_factor_manoeuvres
from orbcal.calibration.paper.zero_drift import zero_drift_observer
from orbcal.units import DEG

__all__ = ["calibrate_paper"]


def _method_warnings(*results):
    out = []
    for r in results:
        for w in r.warnings:
            if "reported with a large σ" in w or "reported nominal" in w or w in out:
                continue
            out.append(w)
    return out


def calibrate_paper(ds, *, settling_time_s=DEFAULT_SETTLING_S, damping=DEFAULT_DAMPING, passes=2,
                    geometric_window_s=10.0, min_turn_angle=30.0 * DEG, prep=None):
    """Run the paper's methods on a dataset (module docstring).

    Parameters
    ----------
    ds : Dataset
    settling_time_s, damping : float
        Observer design (eq. 6).
    passes : int
        Passes of scale factor + geometric (1 = the paper's single pass).
    geometric_window_s : float
        Rate window of the geometric method (s).
    min_turn_angle : float
        Smallest turn used by the scale-factor method (rad).
    prep : Prepared, optional
        Shared preprocessing (:func:`~orbcal.calibration.paper.prepare.prepare`).

    Returns
    -------
    dict of str to CalibrationResult
        ``"paper"`` (combined), ``"observer"``, ``"accumulated"``, ``"scale_factor"``,
        ``"geometric"``. The combined diagnostics hold ``bias_history`` (``t`` (K,),
        ``b_hat`` (K, 3), G, rad/s), ``steady_window`` ``(t_start, t_end)``,
        ``steady_windows`` (K, 2), ``turns`` (per turn: ``gyro_axis``, ``axis_G``,
        ``t_start``, ``t_end``, ``angle``, ``estimate``, ``sigma``), ``rejected_star_samples``,
        ``noise`` and ``condition_number``.
    """
    if prep is None:
        prep = prepare(ds, settling_time_s=settling_time_s, damping=damping)
    obs = zero_drift_observer(ds, settling_time_s=settling_time_s, damping=damping, prep=prep)
    acc = zero_drift_accumulated(ds, prep=prep)
    b, P_b = obs.bias_G, obs.covariance[:3, :3]
    dK, dPsi = None, None
    for _ in range(max(1, int(passes))):
        sf = scale_factor_manoeuvres(ds, b, cov_bias=P_b, misalignment=dPsi, dK_prior=dK,
                                     min_angle=min_turn_angle, prep=prep)
        dK = sf.scale_factor_error
        geo = misalignment_geometric(ds, b, dK, cov_bias=P_b, window_s=geometric_window_s, prep=prep)
        dPsi = geo.misalignment

    E = geo.E.copy()
    E[np.diag_indices(3)] = -dK
    cov_geo = geo.diagnostics["cov_E"] if "cov_E" in geo.diagnostics else np.eye(9) * LARGE_E_VAR
    cov_E = np.zeros((9, 9))
    cov_E[np.ix_(OFF_DIAGONAL, OFF_DIAGONAL)] = cov_geo[np.ix_(OFF_DIAGONAL, OFF_DIAGONAL)]
    cov_E[np.ix_(DIAGONAL, DIAGONAL)] = sf.diagnostics["cov_dK"]
    J_K = -sf.diagnostics.get("jac_dK_b", np.zeros((3, 3)))  # E_jj = −δK_j
    J_P = geo.diagnostics.get("jac_E_b", np.zeros((9, 3)))[OFF_DIAGONAL]
    cross = J_P @ P_b @ J_K.T
    cov_E[np.ix_(OFF_DIAGONAL, DIAGONAL)] = cross
    cov_E[np.ix_(DIAGONAL, OFF_DIAGONAL)] = cross.T
    cov_bE = np.zeros((3, 9))
    cov_bE[:, DIAGONAL] = (J_K @ P_b).T
    cov_bE[:, OFF_DIAGONAL] = (J_P @ P_b).T

    d_obs, d_sf, d_geo = obs.diagnostics, sf.diagnostics, geo.diagnostics
    diag = prep.base_diagnostics()
    diag.update({
        "bias_history": d_obs["bias_history"], "steady_window": d_obs["steady_window"],
        "steady_windows": d_obs["steady_windows"], "turns": d_sf["turns"],
        "condition_number": d_sf.get("condition_number"), "rls_history": d_geo.get("rls_history"),
        "passes": int(passes), "accumulated_bias": acc.bias_G, "accumulated_bias_sigma": acc.bias_sigma,
    })
    warnings = _method_warnings(obs, sf, geo)
    dev = np.abs(acc.bias_G - b) / np.sqrt(acc.bias_sigma**2 + obs.bias_sigma**2)
    if np.all(np.isfinite(dev)) and np.any(dev > 4):
        warnings.append("the observer and accumulated-error drift estimates differ by more than 4σ "
                        f"(axis {'xyz'[int(np.argmax(dev))]}): unmodelled drift or motion in the holds?")
    paper = build_result("paper", prep.C_GS, b_G=b, cov_b=P_b, E=E, cov_E=cov_E, cov_bE=cov_bE,
                         warnings=warnings, diagnostics=diag)
    return {"paper": paper, "observer": obs, "accumulated": acc, "scale_factor": sf, "geometric": geo}
