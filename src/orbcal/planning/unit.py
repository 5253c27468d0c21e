"""The Cramér-Rao bound of a plan for a unit of N gyros and several tracker heads.

As :func:`orbcal.planning.evaluate.evaluate_plan` for the triad: the plan flown as
commanded (the guidance reference at the gyro's sample times, ``ω_S = C_SB ω_B`` with the
reference head's nominal mounting), every head sampling at the tracker's rate, a gyro whose
``failure_time`` (``SimParams.failure_time``) falls inside the plan missing from then on.
The bound is the general unit filter's (:func:`orbcal.calibration.joint.unit_bound.unit_bound`:
``[b (N), vec M (3N), α per further head, τ]``, the parity information of the redundant
gyros included); the per-gyro ``scale_factor_error`` and ``axis_error`` bounds follow by
linear propagation (:func:`orbcal.calibration.result.per_gyro_errors`). What the plan does
not determine is the estimators' one rule (:func:`orbcal.calibration.joint.parameters.undetermined`);
a gyro whose axis error depends on an undetermined element of ``M`` is named in a note,
and with ``estimate_latency`` a τ the plan leaves to its prior says that rate changes are
needed (a constant-rate turn cannot tell τ from a rotation about the rate axis,
``docs/batch.md``).
"""

import numpy as np

from orbcal.attitude.quaternion import dcm_from_quat, qconj, qmul
from orbcal.calibration.gyro_unit import axis_basis
from orbcal.calibration.joint.noise import remaining_rrw
from orbcal.calibration.joint.unit import UnitModel, unique_rows
from orbcal.calibration.joint.unit_bound import unit_bound
from orbcal.calibration.result import per_gyro_errors
from orbcal.guidance.segments import reference_series
from orbcal.units import ARCSEC, DEG_PER_H, PPM

__all__ = ["evaluate_unit_plan", "is_unit", "declares_latency", "uses_unit_bound", "gyro_rows",
           "predicted_head_fixes", "LATENCY_NOTE"]

LATENCY_NOTE = ("the latency τ is not determined: it shows only at changes of rate (a constant-rate turn "
                "cannot tell it from a rotation about the rate axis); add turns with ramps or reversals")


def is_unit(params) -> bool:
    """True when ``params`` describe N single-axis gyros or several tracker heads (the
    general unit), not the plain triad :func:`~orbcal.planning.evaluate.evaluate_plan` takes."""
    return getattr(params, "axes_B", None) is not None or len(getattr(params, "head_ids", (0,))) > 1


def declares_latency(params) -> bool:
    """True when the scenario gives the star tracker a latency (``star_tracker.latency_s`` or
    ``latency_stated_s`` > 0): a calibration of it estimates τ, and its plan needs rate changes."""
    return float(getattr(params, "latency_s", 0.0)) > 0.0 or float(getattr(params, "latency_stated_s", 0.0)) > 0.0


def uses_unit_bound(params) -> bool:
    """True when a plan for ``params`` is evaluated by :func:`evaluate_unit_plan`: a unit of N
    gyros, several heads, or a declared latency (τ is estimated with the gyro's parameters,
    which only the general unit's bound does; a triad then reads as three gyros)."""
    return is_unit(params) or declares_latency(params)


def predicted_head_fixes(table, t_star, params):
    """Which star samples of each head give a fix along the reference attitude: the Sun and
    Earth exclusions of each head (its own boresight ``C_BS_k e_z`` and exclusion angles) and
    the tracker's rate limit, the simulator's rules as
    :func:`orbcal.planning.evaluate.predicted_star_fixes` applies them to one head.

    Returns
    -------
    ok : ndarray of bool, shape (K, len(t_star))
    lost : list of int
        Samples lost per head.
    """
    from orbcal.planning.evaluate import orbit_position_series

    q_IR, w_R, _ = reference_series(table, t_star)
    C_IB = dcm_from_quat(q_IR)
    r_I = orbit_position_series(t_star, params)
    rate = np.linalg.norm(w_R, axis=1) > params.max_rate
    q_heads = np.atleast_2d(getattr(params, "q_BS_heads", np.asarray(params.q_BS, float)[None]))
    n = q_heads.shape[0]
    cos_sun = np.broadcast_to(np.asarray(getattr(params, "cos_sun_heads", [params.cos_sun_excl]), float), (n,))
    cos_earth = np.broadcast_to(np.asarray(getattr(params, "cos_earth_heads", [params.cos_earth_excl]), float), (n,))
    ok = np.ones((n, t_star.size), bool)
    for k in range(n):
        b_I = C_IB @ dcm_from_quat(q_heads[k])[:, 2]
        sun = b_I @ params.sun_I > cos_sun[k]
        earth = -np.einsum("ij,ij->i", b_I, r_I) > cos_earth[k]
        ok[k] = ~(sun | earth | rate)
    return ok, [int((~o).sum()) for o in ok]


def _undetermined_errors(sk, ax):
    """``"scale factor and axis error u"``: the per-gyro errors flagged (bool, (bool, bool))."""
    parts = (["scale factor"] if sk else []) + [f"axis error {a}" for a, f in zip("uv", ax, strict=True) if f]
    if ax[0] and ax[1]:
        parts = parts[:1] + ["both axis errors"]
    return " and ".join(parts)


def gyro_rows(ev) -> list:
    """The per-gyro table of an evaluation (JSON-ready, 1σ in datasheet units, ``None`` where
    not determined): ``gyro`` (1-based), ``axis_B``, ``bias_deg_h``, ``bias_rad_s``,
    ``scale_factor_ppm``, ``axis_error_arcsec`` ``[u, v]``, ``determined`` (every element of the
    gyro's row and its bias), ``not_determined`` (which of its errors, or None), ``failure_time_s``."""
    def num(x, nd=4):
        x = float(x)
        return float(f"{x:.{nd}g}") if np.isfinite(x) else None

    rows = []
    for i in range(len(ev["sigma_bias_rad_s"])):
        rows.append({
            "gyro": i + 1, "axis_B": [round(float(x), 6) for x in ev["axes_B"][i]],
            "bias_deg_h": num(ev["sigma_bias_deg_h"][i]), "bias_rad_s": num(ev["sigma_bias_rad_s"][i]),
            "scale_factor_ppm": num(ev["sigma_scale_ppm"][i]),
            "axis_error_arcsec": [num(x) for x in ev["sigma_axis_error_arcsec"][i]],
            "determined": (i + 1) not in ev["channels_not_determined"],
            "not_determined": _undetermined_errors(ev["scale_not_determined"][i],
                                                   ev["axis_error_not_determined"][i]) or None,
            "failure_time_s": ev["failure_time_s"][i],
        })
    return rows


def _unit_model(params, t_g, t_s, rrw, head_ok=None, gm=True):
    """The unit filter's model of the plan's samples; with ``gm`` and a bias instability in
    ``params`` the bias is the estimators' Gauss-Markov state (``rrw`` the stated equivalent,
    only its rest walking), as ``unit_model`` reads it from a dataset's ``meta.json``."""
    H = np.asarray(params.nominal_M, float)
    N = H.shape[0]
    ok = np.ones((t_g.size, N), bool)
    fail = getattr(params, "failure_time", None)
    if fail is not None:
        ok &= t_g[:, None] < np.asarray(fail, float)[None, :]
    patterns, pat = unique_rows(ok[:-1] & ok[1:])
    ids = tuple(getattr(params, "head_ids", (0,)))
    q_heads = np.atleast_2d(getattr(params, "q_BS_heads", np.asarray(params.q_BS, float)[None]))
    sig_heads = np.atleast_2d(getattr(params, "star_sigma_heads", np.asarray(params.star_sigma, float)[None]))
    if len(ids) != q_heads.shape[0]:
        ids = tuple(range(q_heads.shape[0]))
    q_nom = np.array([qmul(qconj(q_heads[0]), q) for q in q_heads])
    K = len(ids)
    t_all = np.tile(t_s, K)
    head = np.repeat(np.arange(K), t_s.size)
    if head_ok is not None:
        keep = np.asarray(head_ok, bool).ravel()
        t_all, head = t_all[keep], head[keep]
    order = np.argsort(t_all, kind="stable")
    q_meas = np.zeros((t_all.size, 4))
    q_meas[:, 0] = 1.0
    arw = np.broadcast_to(np.asarray(params.arw, float), (N,)).copy()
    rrw = np.broadcast_to(np.asarray(rrw, float), (N,)).copy()
    gm_sigma, gm_tau, walk = None, 0.0, None
    bi = np.broadcast_to(np.asarray(getattr(params, "bi_sigma", 0.0), float), (N,))
    bi_tau = float(getattr(params, "bi_tau", 0.0) or 0.0)
    if gm and bi_tau > 0.0 and np.any(bi > 0.0):
        gm_sigma, gm_tau = bi.copy(), bi_tau
        walk = np.array([remaining_rrw(rrw[i], bi[i], bi_tau) if bi[i] > 0 else rrw[i] for i in range(N)])
    return UnitModel(t_g, np.zeros((t_g.size, N)), ok, "rate", H, arw, rrw, t_all[order],
                     q_meas, head[order].astype(np.int64), ids, q_nom, np.asarray(sig_heads, float),
                     float(getattr(params, "latency_stated_s", 0.0)), pat, patterns, {},
                     gm_sigma=gm_sigma, gm_tau=gm_tau, rrw_walk=walk)


def evaluate_unit_plan(manoeuvres, params, *, q_IB0=None, until=None, rrw=None, gyro_hz=None,
                       estimate_latency=None, outages=False) -> dict:
    """The bound of a plan for the unit of ``params`` (module docstring).

    Parameters
    ----------
    manoeuvres : list of guidance ``Manoeuvre`` or of scenario manoeuvre dicts
    params : SimParams
        ``nominal_M`` (N, 3), ``arw`` (one or N values, rad/√s), ``equivalent_rrw``,
        ``failure_time`` (N,) or None, ``head_ids``, ``q_BS_heads`` (K, 4), ``star_sigma_heads``
        (K, 3), ``gyro_hz``, ``star_hz``, ``q_BS``, ``latency_stated_s``.
    q_IB0, until, rrw, gyro_hz
        As :func:`~orbcal.planning.evaluate.evaluate_plan`.
    estimate_latency : bool, optional
        Include the latency τ; default: when the scenario declares one (:func:`declares_latency`).
    outages : bool
        Leave out the star samples of each head predicted lost to its Sun and Earth exclusions
        and to the tracker's rate limit (:func:`predicted_head_fixes`).

    Returns
    -------
    dict
        ``duration_s``, ``gyro_samples``, ``star_samples`` (used, all heads), ``star_fixes_lost``
        (predicted, per head id), ``outages_included``; ``names``, ``sigma`` (the bound of every
        parameter, ``inf`` where undetermined); ``axes_B`` (N, 3: the nominal sensing axes in B);
        ``failure_time_s`` (N: None, or the failure inside the plan); ``sigma_bias_rad_s``,
        ``sigma_bias_deg_h`` (N,); ``sigma_M`` (N, 3); ``sigma_scale``, ``sigma_scale_ppm`` (N,);
        ``sigma_axis_error_rad``, ``sigma_axis_error_arcsec`` (N, 2); ``sigma_alignment_rad``,
        ``sigma_alignment_arcsec`` ({id: (3,)}); ``latency_estimated``, ``latency_stated_s``,
        ``sigma_latency_s`` (or None); ``prior_ratio``; ``not_determined`` (names);
        ``channels_not_determined`` (1-based gyros with an undetermined element of their row or
        bias); ``scale_not_determined`` (N,), ``axis_error_not_determined`` (N, 2) (bool: the
        error's Jacobian reaches an undetermined element); ``heads_not_determined`` (ids);
        ``latency_determined``; ``noise``; ``notes``.
    """
    from orbcal.planning.evaluate import PITTELKAU_NOTE, _plan_samples

    if estimate_latency is None:
        estimate_latency = declares_latency(params)
    table, hz, t_g, t_s, omega_S = _plan_samples(manoeuvres, params, q_IB0, until, gyro_hz)
    T = table.t_end
    stated = rrw is None  # the scenario's own bias process (a Gauss-Markov term modelled as such)
    rrw = params.equivalent_rrw if stated else float(rrw)
    head_ok, lost = predicted_head_fixes(table, t_s, params)
    um = _unit_model(params, t_g, t_s, rrw, head_ok if outages else None, gm=stated)
    N = um.N
    b = unit_bound(None, um.H, omega_S, estimate_latency=estimate_latency, um=um)
    sig = b.sigma
    und = b.undetermined
    cov_M = np.where(np.isfinite(b.cov), b.cov, 0.0)[N:4 * N, N:4 * N]
    _, _, s_sk, s_ax = per_gyro_errors(um.H, um.H, cov_M)
    # a per-gyro error is undetermined where its Jacobian (at the nominal: ĥ_i for δk_i, u_i and v_i
    # for the two axis-error angles) reaches an undetermined element of the row m_i
    und_M = und[N:4 * N].reshape(N, 3)
    u_ax, v_ax, h_ax = axis_basis(um.H)
    und_sk = ((np.abs(h_ax) > 1e-9) & und_M).any(axis=1) | und[:N]
    und_ax = np.column_stack([((np.abs(u_ax) > 1e-9) & und_M).any(axis=1),
                              ((np.abs(v_ax) > 1e-9) & und_M).any(axis=1)]) | und[:N, None]
    s_sk[und_sk] = np.inf
    s_ax[und_ax] = np.inf
    bad = np.flatnonzero(und_sk | und_ax.any(axis=1) | und_M.any(axis=1))
    notes = [PITTELKAU_NOTE.replace("δΨ is the relative one", "the axis errors are the relative ones")]
    fail = getattr(params, "failure_time", None)
    fail_in = [float(fail[i]) if fail is not None and fail[i] < T else None for i in range(N)]
    for i in bad:
        cols = ", ".join("xyz"[j] for j in np.flatnonzero(und_M[i]))
        why = f" (it fails during the plan, at {fail_in[i]:g} s)" if fail_in[i] is not None else ""
        cause = (f"the component(s) {cols} of its row m_{i + 1} see no rotation while it reads" if cols
                 else "its bias is not determined")
        what = _undetermined_errors(und_sk[i], und_ax[i])
        notes.append(f"gyro {i + 1}'s {what or 'row'} {'is' if ' and ' not in what and ',' not in what else 'are'} "
                     f"not determined by this plan{why}: {cause}; the values stay at the prior")
    heads, heads_bad = {}, []
    for k, h in enumerate(um.head_ids[1:]):
        heads[h] = sig[4 * N + 3 * k:4 * N + 3 * k + 3]
        if not np.all(np.isfinite(heads[h])):
            heads_bad.append(h)
            axes = ", ".join("xyz"[j] for j in np.flatnonzero(~np.isfinite(heads[h])))
            notes.append(f"head {h}'s relative alignment ({axes}) is not determined by this plan")
    tau = float(sig[-1]) if estimate_latency else None
    if estimate_latency and und[-1]:
        notes.append(LATENCY_NOTE)
    if estimate_latency and not is_unit(params):
        notes.append("a triad with a latency is evaluated with the general unit's bound (τ estimated with the "
                     "gyro's parameters): gyro i is the gyro frame's axis i")
    n_s = t_s.size * len(um.head_ids)
    lost_total = int(sum(lost))
    if outages:
        notes.append(f"the bound leaves out the {lost_total} of {n_s} star samples (all heads) predicted lost to the "
                     "Sun/Earth exclusions and the rate limit on the commanded attitude")
    else:
        notes.append(f"star-tracker exclusion outages are ignored: {lost_total} of {n_s} samples (all heads, "
                     f"{100.0 * lost_total / max(n_s, 1):.0f} %) are predicted lost on the commanded attitude "
                     "(--outages includes them)")
    if len(um.head_ids) > 1:
        notes.append(f"{len(um.head_ids)} tracker heads, each sampling at {params.star_hz:g} Hz")
    axes_B = (np.asarray(params.axes_B, float) if getattr(params, "axes_B", None) is not None
              else dcm_from_quat(params.q_BG).T)  # a triad: the gyro frame's axes in B
    return {
        "duration_s": float(T), "gyro_samples": int(t_g.size), "star_samples": int(um.t_s.size),
        "star_fixes_lost": {str(h): n for h, n in zip(um.head_ids, lost, strict=True)},
        "outages_included": bool(outages),
        "names": b.names, "sigma": sig, "prior_ratio": b.prior_ratio,
        "axes_B": axes_B, "failure_time_s": fail_in,
        "sigma_bias_rad_s": sig[:N], "sigma_bias_deg_h": sig[:N] / DEG_PER_H,
        "sigma_M": sig[N:4 * N].reshape(N, 3), "sigma_scale": s_sk, "sigma_scale_ppm": s_sk / PPM,
        "sigma_axis_error_rad": s_ax, "sigma_axis_error_arcsec": s_ax / ARCSEC,
        "sigma_alignment_rad": heads, "sigma_alignment_arcsec": {h: v / ARCSEC for h, v in heads.items()},
        "latency_estimated": bool(estimate_latency), "latency_stated_s": float(um.tau0),
        "sigma_latency_s": tau, "latency_determined": bool(estimate_latency and not und[-1]),
        "not_determined": [n for n, u in zip(b.names, und, strict=True) if u],
        "channels_not_determined": [int(i) + 1 for i in bad], "heads_not_determined": heads_bad,
        "scale_not_determined": und_sk, "axis_error_not_determined": und_ax,
        "noise": {"gyro_arw": um.arw.tolist(), "gyro_rrw": um.rrw.tolist(), "star_sigma": um.star_sigma.tolist(),
                  "gyro_hz": hz, "star_hz": float(params.star_hz)},
        "notes": notes,
    }
