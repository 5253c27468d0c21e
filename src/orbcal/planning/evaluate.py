"""The Cramér-Rao bound of a manoeuvre plan, in the contract's parameters, and what it cannot
determine.

A plan is flown as commanded: the rate history is the guidance reference
(:func:`orbcal.guidance.segments.reference_series`) at the gyro's sample times, resolved in
the star-tracker frame with the nominal mounting (``ω_S = C_SB ω_B``); the star tracker
samples at its rate over the same span. The bound
(:func:`orbcal.calibration.joint.crlb.crlb_from_trajectory`) is on ``[b, vec M]`` with the gyro's
ARW, the rate random walk equivalent to its bias instability (``SimParams.equivalent_rrw``)
and the star tracker's noise, linearised at the nominal ``M = C_GS``. It is mapped to the
contract's ``δK`` and ``δΨ`` through ``E = M C_GSᵀ − I`` (``δK = −diag E``, ``δΨ`` = its
off-diagonal).

Star-tracker outages. By default the bound assumes every star sample is a fix. The Sun and
Earth exclusions and the tracker's rate limit are predicted along the reference attitude
(the simulator's own rules, ``sim.kernel``) and counted; with ``outages=True`` the predicted
losses are left out of the bound.

What cannot be determined: the one rule of the estimators
(:func:`orbcal.calibration.joint.parameters.undetermined`, ``docs/batch.md``): with their prior
(``PRIOR_SIGMA_B`` for ``b``, ``PRIOR_SIGMA_M`` per element of ``M``, and so of ``E``), a
parameter whose posterior σ, the plan's information and the prior together, stays above
``PRIOR_LIMITED`` (0.1) of its prior σ is flagged as not determined by the plan — the same
parameters the batch calibration of the flown plan would warn about. Only the gyro's
misalignment relative to the star tracker is observable at all (Pittelkau 2002): that note
is always given.
"""

import numpy as np

from orbcal.attitude.quaternion import dcm_from_quat
from orbcal.calibration.joint.crlb import bound_from_trajectory
from orbcal.calibration.joint.parameters import PRIOR_LIMITED, PRIOR_SIGMA_B, PRIOR_SIGMA_M, undetermined
from orbcal.errors import OrbcalInputError
from orbcal.guidance.segments import Manoeuvre, build_segments, reference_series
from orbcal.planning.sequence import plan_segments
from orbcal.units import ARCSEC, DEG_PER_H, PPM

__all__ = ["evaluate_plan", "predicted_star_fixes", "PRIOR_SIGMA_B", "PRIOR_SIGMA_M", "PRIOR_LIMITED",
           "PITTELKAU_NOTE", "orbit_position_series", "parameter_names"]

PITTELKAU_NOTE = ("only the gyro's misalignment relative to the star tracker is observable: a rotation of the "
                  "gyro frame and the same rotation of the star-tracker frame give identical data, so the two "
                  "mounting errors cannot be separated (Pittelkau 2002); δΨ is the relative one")
_AX = "xyz"


def parameter_names():
    """The 12 contract parameters in the order of the evaluated covariance:
    ``b_x, b_y, b_z``, then the row-major ``E = M C_GSᵀ − I`` (``δK_x = −E_xx``, ``δΨ_xy = E_xy``)."""
    names = [f"b_{a}" for a in _AX]
    for i in range(3):
        for j in range(3):
            names.append(f"δK_{_AX[i]}" if i == j else f"δΨ_{_AX[i]}{_AX[j]}")
    return names


def orbit_position_series(t, params):
    """Unit position ``r̂_I`` (N, 3) on the circular orbit at times ``t`` (s): the formula of
    :func:`orbcal.dynamics.orbit.orbit_position_unit`, vectorised."""
    u = params.u0 + params.n_orb * np.asarray(t, float)
    cu, su = np.cos(u), np.sin(u)
    cO, sO = np.cos(params.raan), np.sin(params.raan)
    ci, si = np.cos(params.inc), np.sin(params.inc)
    return np.column_stack([cu * cO - su * ci * sO, cu * sO + su * ci * cO, su * si])


def predicted_star_fixes(table, t_star, params):
    """Which star samples give a fix along the reference attitude (the simulator's rules).

    Parameters
    ----------
    table : SegmentTable
        The plan laid out from the initial attitude.
    t_star : ndarray, shape (K,)
        Star-tracker sample times (s).
    params : SimParams
        Orbit, Sun direction, exclusion angles (``cos_sun_excl``, ``cos_earth_excl``) and
        ``max_rate``; the nominal ``q_BS``.

    Returns
    -------
    ok : ndarray of bool, shape (K,)
    why : dict
        ``{"sun": n, "earth": n, "rate": n}`` samples lost to each cause (a sample may count twice).
    """
    q_IR, w_R, _ = reference_series(table, t_star)
    b_I = dcm_from_quat(q_IR) @ (dcm_from_quat(params.q_BS)[:, 2])
    r_I = orbit_position_series(t_star, params)
    sun = b_I @ params.sun_I > params.cos_sun_excl
    earth = -np.einsum("ij,ij->i", b_I, r_I) > params.cos_earth_excl
    rate = np.linalg.norm(w_R, axis=1) > params.max_rate
    return ~(sun | earth | rate), {"sun": int(sun.sum()), "earth": int(earth.sum()), "rate": int(rate.sum())}


def _to_segments(manoeuvres):
    man = list(manoeuvres)
    if man and isinstance(man[0], dict):
        return plan_segments(man)
    if not all(isinstance(m, Manoeuvre) for m in man):
        raise TypeError("manoeuvres: expected guidance Manoeuvre segments or scenario manoeuvre dicts")
    return man


def _plan_samples(manoeuvres, params, q_IB0, until, gyro_hz):
    """The plan laid out and sampled: ``(table, gyro_hz, t_g, t_s, omega_S)``, the segment
    table from ``q_IB0`` (default ``params.q_IB0``), the gyro rate (Hz), the gyro and star
    sample times (s) and the reference rate in the nominal tracker frame ``ω_S = C_SB ω_B``
    (``len(t_g)`` x 3, rad/s, row-wise)."""
    q0 = params.q_IB0 if q_IB0 is None else np.asarray(q_IB0, float)
    table = build_segments(_to_segments(manoeuvres), q0, until=until)
    T = table.t_end
    hz = params.gyro_hz if gyro_hz is None else float(gyro_hz)
    t_g = np.arange(int(np.floor(T * hz + 1e-9)) + 1) / hz
    t_s = np.arange(int(np.floor(T * params.star_hz + 1e-9)) + 1) / params.star_hz
    _, w_R, _ = reference_series(table, t_g)
    return table, hz, t_g, t_s, w_R @ dcm_from_quat(params.q_BS)


def _contract_transform(C_GS):
    """``T`` (12, 12) with ``[b, vec E] = T [b, vec M]`` (row-major): ``E = M C_GSᵀ − I``."""
    T = np.zeros((12, 12))
    T[:3, :3] = np.eye(3)
    T[3:, 3:] = np.kron(np.eye(3), C_GS)
    return T


def evaluate_plan(manoeuvres, params, *, q_IB0=None, until=None, outages=False, rrw=None, gyro_hz=None,
                  prior_sigma_b=PRIOR_SIGMA_B, prior_sigma_M=PRIOR_SIGMA_M) -> dict:
    """The Cramér-Rao bound of a plan flown with the sensors of ``params`` (module docstring).

    Parameters
    ----------
    manoeuvres : list of guidance ``Manoeuvre`` or of scenario manoeuvre dicts
    params : SimParams
        Sensors (``arw``, ``equivalent_rrw``, ``star_sigma``, ``gyro_hz``, ``star_hz``,
        nominal ``q_BG``, ``q_BS``), orbit and exclusions.
    q_IB0 : array_like, shape (4,), optional
        Initial attitude (default ``params.q_IB0``); only the outage prediction depends on it.
    until : float, optional
        Repeat the sequence until this time (s), as ``orbcal simulate --duration``.
    outages : bool
        Leave the star samples predicted lost to exclusions out of the bound.
    rrw : float, optional
        Rate random walk (rad/s^1.5); default ``params.equivalent_rrw``.
    gyro_hz : float, optional
        Evaluate on this gyro rate instead of the sensor's (the ARW density is kept).
    prior_sigma_b, prior_sigma_M : float
        The prior the rule of "not determined" refers to (rad/s, dimensionless; the
        estimators' by default).

    Returns
    -------
    dict
        ``duration_s``; ``gyro_samples``, ``star_samples`` (used), ``star_fixes_lost`` (predicted,
        with ``star_loss_causes``), ``outages_included``; ``sigma_bias_rad_s``,
        ``sigma_bias_deg_h`` (3,); ``sigma_scale``, ``sigma_scale_ppm`` (3,);
        ``sigma_misalignment_rad``, ``sigma_misalignment_arcsec`` (3, 3, NaN diagonal);
        ``sigma_M`` (3, 3); ``cov`` (12, 12, ``[b, vec M]``); ``sigma_contract`` (12,) in the
        order of :func:`parameter_names`; ``prior_ratio`` (12,: posterior σ over prior σ, the
        rule's number); ``not_determined`` (names, ``prior_ratio > PRIOR_LIMITED``);
        ``undetermined_columns`` (S axes of ``M`` with no information); ``noise``; ``notes``.
    """
    from orbcal.planning.unit import is_unit

    if is_unit(params):
        raise OrbcalInputError("plan --evaluate: the sensors are a unit of single-axis gyros or several tracker "
                               "heads: their bound is orbcal.planning.unit.evaluate_unit_plan (per gyro), not the "
                               "triad's table")
    table, hz, t_g, t_s, omega_S = _plan_samples(manoeuvres, params, q_IB0, until, gyro_hz)
    T = table.t_end
    ok, why = predicted_star_fixes(table, t_s, params)
    t_used = t_s[ok] if outages else t_s
    rrw = params.equivalent_rrw if rrw is None else float(rrw)
    C_GS = params.C_GS
    bound = bound_from_trajectory(t_g, omega_S, t_used, params.star_sigma, params.arw, rrw, C_GS)
    sigma_M, cov = bound.sigma_M, bound.cov
    # data-only σ in the contract's parameters; inf spreads to every E that depends on an undetermined M
    Tc = _contract_transform(C_GS)
    inf = ~np.isfinite(np.diag(cov))
    cov0 = np.where(np.isfinite(cov), cov, 0.0)
    sig = np.sqrt(np.maximum(np.diag(Tc @ cov0 @ Tc.T), 0.0))
    sig[(np.abs(Tc[:, inf]) > 1e-12).any(axis=1)] = np.inf
    # the estimators' rule, in the contract's parameters: posterior with the prior (E = M C_GSᵀ − I
    # has the prior σ of M per element, C_GS orthonormal)
    p0 = np.array([prior_sigma_b] * 3 + [prior_sigma_M] * 9)
    Jw = bound.information * np.outer(p0, p0)
    P_post = np.linalg.inv(np.eye(12) + 0.5 * (Jw + Jw.T)) * np.outer(p0, p0)
    sig_post = np.sqrt(np.maximum(np.diag(Tc @ P_post @ Tc.T), 0.0))
    ratio = sig_post / p0
    names = parameter_names()
    weak = undetermined(sig_post, p0)
    not_det = [n for n, w in zip(names, weak, strict=True) if w]
    und_M = undetermined(np.sqrt(np.maximum(np.diag(P_post), 0.0)), p0)[3:].reshape(3, 3)
    cols = [_AX[j] for j in range(3) if np.all(und_M[:, j])]
    notes = [PITTELKAU_NOTE]
    for c in cols:
        what = " (the boresight)" if c == "z" else ""
        notes.append(f"column {c} of M is not determined: the plan has no rotation about S axis {c}{what}, and a "
                     f"rotation about axis j makes only column j of M observable; the scale factor and "
                     f"misalignments that depend on it stay at their prior")
    lost = int((~ok).sum())
    if outages:
        notes.append(f"the bound leaves out the {lost} of {len(t_s)} star samples predicted lost to the Sun/Earth "
                     f"exclusions and the rate limit on the commanded attitude")
    else:
        notes.append(f"star-tracker exclusion outages are ignored: {lost} of {len(t_s)} samples "
                     f"({100.0 * lost / max(len(t_s), 1):.0f} %) are predicted lost on the commanded attitude "
                     f"(--outages includes them)")
    sig_b = sig[:3]
    E_sig = sig[3:].reshape(3, 3)
    mis = E_sig.copy()
    np.fill_diagonal(mis, np.nan)
    return {
        "duration_s": float(T),
        "gyro_samples": int(len(t_g)),
        "star_samples": int(len(t_used)),
        "star_fixes_lost": lost,
        "star_loss_causes": why,
        "outages_included": bool(outages),
        "sigma_bias_rad_s": sig_b,
        "sigma_bias_deg_h": sig_b / DEG_PER_H,
        "sigma_scale": np.diag(E_sig).copy(),
        "sigma_scale_ppm": np.diag(E_sig) / PPM,
        "sigma_misalignment_rad": mis,
        "sigma_misalignment_arcsec": mis / ARCSEC,
        "sigma_M": sigma_M,
        "cov": cov,
        "sigma_contract": sig,
        "prior_ratio": ratio,
        "not_determined": not_det,
        "undetermined_columns": cols,
        "noise": {"gyro_arw": float(params.arw), "gyro_rrw": rrw, "star_sigma": params.star_sigma.tolist(),
                  "gyro_hz": hz, "star_hz": float(params.star_hz)},
        "notes": notes,
    }
