"""Noise identification of a telemetry dataset: the Allan fits of the raw gyro and of gyro
minus star-derived rate, as the ``noise.json`` document, and the sensor specs they imply.

Numerics only (:mod:`orbcal.sensors.noise_allan`, :mod:`orbcal.sensors.noise_id`,
:mod:`orbcal.sensors.noise_series`); the command ``orbcal noise`` writes the document and
the figure.
"""

import math
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import nnls

from orbcal.errors import DatasetError
from orbcal.sensors.noise_allan import allan_curve
from orbcal.sensors.noise_id import FLICKER_FLOOR, GM_PEAK_RATIO, fit_allan, fit_gauss_markov
from orbcal.sensors.noise_ml import fit_gauss_markov_ml_axes, rate_segments
from orbcal.sensors.noise_series import gyro_minus_star_series, gyro_series
from orbcal.telemetry.dataset import SensorSpec
from orbcal.units import ARCSEC, DEG_PER_H, DEG_PER_H_PER_SQRT_H, DEG_PER_SQRT_H, HOUR

__all__ = ["NoiseIdentification", "SourceFits", "identify_noise", "noise_report", "noise_spec_from_dataset",
           "leading_span", "TERM_KEYS", "RAW_CHI2_RED_MAX", "DIFF_TAU_MIN_INTERVALS"]

AXES = ("x", "y", "z")
# noise.json key, SI unit, datasheet unit name, datasheet unit in SI
TERM_KEYS = {
    "Q": ("quantization", "rad", "arcsec", ARCSEC),
    "N": ("gyro_arw", "rad/s/sqrt(Hz)", "deg/sqrt(h)", DEG_PER_SQRT_H),
    "B": ("bias_instability", "rad/s", "deg/h", DEG_PER_H),
    "K": ("gyro_rrw", "rad/s^2/sqrt(Hz)", "deg/h/sqrt(h)", DEG_PER_H_PER_SQRT_H),
    "R": ("rate_ramp", "rad/s^2", "deg/h^2", DEG_PER_H / HOUR),
    "GM": ("sigma", "rad/s", "deg/h", DEG_PER_H),
}
RAW_CHI2_RED_MAX = 4.0  # above: the raw gyro's AVAR is not noise (motion); use gyro minus star
DIFF_TAU_MIN_INTERVALS = 5  # gyro minus star: fit τ from this many star intervals


@dataclass(frozen=True)
class SourceFits:
    """The Allan curves of one series (per axis) and their fits (per axis and joint)."""

    name: str
    curves: list
    per_axis: list
    joint: object
    gm_per_axis: list
    gm_joint: object
    tau_min: float | None
    info: dict
    ml_joint: object = None  # GaussMarkovML of the three axes jointly (None: not possible, see info)
    ml_per_axis: list = field(default_factory=list)


@dataclass(frozen=True)
class NoiseIdentification:
    """What :func:`identify_noise` found: the fits of each source, the one selected and why."""

    sources: dict
    selected: str
    reason: str
    spec: SensorSpec
    skipped: dict = field(default_factory=dict)  # source -> why it was not analysed


def _term_json(tf, key):
    _, si, ds_unit, ds = TERM_KEYS[key]

    def conv(v):
        return None if v is None else v / ds

    return {"value": tf.value, "sigma": tf.sigma, "upper_bound": tf.upper, "reason": tf.reason, "unit": si,
            "datasheet": {"value": conv(tf.value), "sigma": conv(tf.sigma), "upper_bound": conv(tf.upper),
                          "unit": ds_unit}}


def _ml_json(ml):
    """The maximum-likelihood block of a :class:`orbcal.sensors.noise_ml.GaussMarkovML`."""
    out = {"method": ml.method, "resolved": ml.resolved, "sigma": _term_json(ml.sigma, "GM"),
           "tau_c_s": ml.tau_c, "tau_c_sigma_s": ml.tau_c_sigma, "tau_c_search_range_s": list(ml.tau_c_bounds),
           "neg_loglik": ml.neg_loglik, "lr_over_white": ml.lr_white, "n_frequencies": ml.n_freq}
    if len(ml.arw) == 1:
        out["gyro_arw"] = _term_json(ml.arw[0], "N")
        out["white_phase"] = _term_json(ml.white_phase[0], "Q")
    else:
        out["gyro_arw_per_axis"] = {AXES[i]: _term_json(t, "N") for i, t in enumerate(ml.arw)}
        out["white_phase_per_axis"] = {AXES[i]: _term_json(t, "Q") for i, t in enumerate(ml.white_phase)}
    return out


def _gm_headline(gm, ml):
    """(σ TermFit, τ_c, K TermFit or None, which): the maximum-likelihood fit when there is one,
    else the Allan fit's."""
    if ml is not None:
        return ml.sigma, ml.tau_c, None, "maximum_likelihood"
    return gm.terms["GM"], gm.gm_tau, gm.terms.get("K"), "allan_fit"


def _fit_json(fit, gm, ml=None):
    out = {}
    for key in ("Q", "N", "B", "K", "R"):
        if key in fit.terms:
            out[TERM_KEYS[key][0]] = _term_json(fit.terms[key], key)
    if any(n.startswith("Q_") for n in fit.terms):
        out["white_phase_per_axis"] = {AXES[int(n[2:])]: _term_json(fit.terms[n], "Q")
                                       for n in fit.names if n.startswith("Q_")}
    out["fit"] = {"model": "IEEE 952: 3Q²/τ² + N²/τ + (2 ln2/π)B² + K²τ/3 + R²τ²/2", "chi2": fit.chi2,
                  "dof": fit.dof, "chi2_per_dof": fit.chi2_red, "tau_range_s": list(fit.tau_range),
                  "describes_data": bool(fit.chi2_red <= RAW_CHI2_RED_MAX)}
    g, tau_c, k, which = _gm_headline(gm, ml)
    rrw_eq = None
    if g.resolved:
        kk = k.value if (k is not None and k.resolved) else 0.0
        rrw_eq = math.sqrt(kk**2 + 2.0 * g.value**2 / tau_c)
    ga = gm.terms["GM"]
    block = {
        "headline": which,
        "sigma": _term_json(g, "GM"), "tau_c_s": tau_c,
        "tau_c_sigma_s": ml.tau_c_sigma if ml is not None else None,
        "floor_equivalent_bias_instability": (None if not g.resolved else GM_PEAK_RATIO / FLICKER_FLOOR * g.value),
        "equivalent_rrw": rrw_eq,
        "allan_fit": {"sigma": _term_json(ga, "GM"), "tau_c_s": gm.gm_tau, "tau_c_range_s": list(gm.gm_tau_range),
                      "fit": {"model": "Q, N, K, R and a first-order Gauss-Markov bias (σ, τ_c) for B",
                              "chi2": gm.chi2, "dof": gm.dof, "chi2_per_dof": gm.chi2_red}}}
    if ml is not None:
        block["maximum_likelihood"] = _ml_json(ml)
    out["bias_instability_gauss_markov"] = block
    return out


def _curve_json(c, fit=None, ml=None, axis=0):
    """A measured curve, and the fitted models evaluated for the figures: the per-axis IEEE
    fit at its τ, the joint maximum-likelihood model at every τ (rad/s)."""
    out = {"tau_s": c.tau.tolist(), "adev": c.adev.tolist(), "adev_lo68": c.lo.tolist(),
           "adev_hi68": c.hi.tolist(), "edf": c.edf.tolist()}
    if fit is not None:
        out["ieee_fit"] = {"tau_s": fit.tau[0].tolist(), "adev": np.sqrt(fit.avar_model[0]).tolist()}
    if ml is not None:
        out["gauss_markov_ml_adev"] = np.sqrt(ml.avar(c.tau, axis=axis)).tolist()
    return out


@contextmanager
def _stage(progress, description):
    """``progress(description)``'s context (yielding ``update(done, total)``), or a silent one."""
    if progress is None:
        yield lambda done, total: None
    else:
        with progress(description) as update:
            yield update


def _fits(name, series, tau_min, per_curve, info, progress=None):
    label = name.replace("_", " ")
    alpha = 2 if series.data_type == "phase" else 0
    with _stage(progress, f"{label}: Allan deviation") as update:
        curves = []
        for i in range(3):
            update(i, 7)
            curves.append(allan_curve(series.axis(i), series.tau0, data_type=series.data_type, alpha=alpha))
        update(3, 7)
        per_axis = [fit_allan(c, tau_min=tau_min) for c in curves]
        update(4, 7)
        joint = fit_allan(curves, per_curve=per_curve, tau_min=tau_min)
        update(5, 7)
        gm_axis = [fit_gauss_markov(c, tau_min=tau_min) for c in curves]
        update(6, 7)
        gm_joint = fit_gauss_markov(curves, per_curve=per_curve, tau_min=tau_min)
        update(7, 7)
    info = {**info, "tau0_s": series.tau0, "span_s": series.span_s, "segments": len(series.segments),
            "dropped_samples": series.dropped}
    ml_joint, ml_axis = None, []
    with _stage(progress, f"{label}: likelihood (τ_c grid, Brent)") as update:
        try:
            segs, dt = rate_segments(series)
            fits = fit_gauss_markov_ml_axes(segs, dt, progress=update)
            ml_joint = next(fits)
            ml_axis = list(fits)  # as before: a failed axis leaves the joint fit
        except (DatasetError, np.linalg.LinAlgError) as e:  # too short, or no noise to fit (a constant record)
            info["maximum_likelihood_not_done"] = str(e) or type(e).__name__
    return SourceFits(name, curves, per_axis, joint, gm_axis, gm_joint, tau_min, info, ml_joint, ml_axis)


def _star_sigma(fits, C_GS, N, dt_g, rate_gyro):
    """Star noise per S axis (rad) from the per-axis white phase of gyro minus star:
    ``Q_i² (+ N² dt_g/4 for a trapezoid-integrated rate gyro) = Σ_j C_GS,ij² σ_j²``.

    None when a term is unresolved, or when the mounting mixes the S axes so that the gyro
    axes cannot separate them (``C_GS²`` near singular: a tracker tilted 45° between two
    gyro axes), or when an axis comes out zero: unresolved, not made up."""
    A = np.asarray(C_GS) ** 2
    if np.linalg.cond(A) > 1e3:
        return None
    q2 = []
    for i in range(3):
        t = fits.joint.terms.get(f"Q_{i}")
        if t is None or not t.resolved:
            return None
        q2.append(t.value**2 + (0.25 * N**2 * dt_g if rate_gyro else 0.0))
    s2, _ = nnls(A, np.array(q2))
    return np.sqrt(s2) if np.all(s2 > 0) else None


def _preferred(src):
    """The joint fit with the Gauss-Markov bias when it fits better than the flicker floor by
    more than its extra parameter (Δχ² > 2, Akaike), else the IEEE fit."""
    return src.gm_joint if src.gm_joint.chi2 < src.joint.chi2 - 2.0 else src.joint


def identify_noise(ds, *, diff_tau_min=None, use_star=True, progress=None):
    """Identify the gyro noise of a dataset.

    Parameters
    ----------
    ds : orbcal.telemetry.dataset.Dataset
    diff_tau_min : float, optional
        Smallest τ (s) fitted for gyro minus star (default: ``DIFF_TAU_MIN_INTERVALS`` star
        intervals).
    use_star : bool
        Also analyse gyro minus star-derived rate.
    progress : callable ``(description) -> context manager``, optional
        Opened for each long phase of each source in turn (the gyro minus star series, the
        Allan deviation and its fits, the likelihood over the τ_c grid and Brent's method),
        its context an ``update(done, total)``: :func:`orbcal.cli._common.progress_bar`.
        None: silent. The results do not depend on it.

    Returns
    -------
    NoiseIdentification
        ``sources["gyro"]`` and ``sources["gyro_minus_star"]`` (:class:`SourceFits`); the
        selected source is the raw gyro when the noise model (the better of the IEEE and the
        Gauss-Markov fit) describes it (χ²/dof ≤ ``RAW_CHI2_RED_MAX``), else gyro minus
        star; ``spec`` the implied :class:`SensorSpec` (ARW from the better model, RRW in
        rad/s/√Hz, rad/s²/√Hz; star σ in rad).
    """
    g = gyro_series(ds.gyro)
    sources = {"gyro": _fits("gyro", g, None, (), {"kind": ds.gyro.kind}, progress)}
    raw = _preferred(sources["gyro"])
    selected, reason = "gyro", f"the noise model describes the raw gyro (χ²/dof = {raw.chi2_red:.2f})"
    skipped = {}
    if use_star:
        try:
            with _stage(progress, "gyro minus star: series") as update:
                s, info = gyro_minus_star_series(ds.gyro, ds.star, ds.C_GS)
                update(1, 1)
            tmin = diff_tau_min if diff_tau_min is not None else DIFF_TAU_MIN_INTERVALS * s.tau0
            info = {"regressed_E": info["E"].tolist(), "regressed_bias_rad_s": info["b"].tolist(),
                    "star_interval_s": info["star_interval_s"]}
            sources["gyro_minus_star"] = _fits("gyro_minus_star", s, tmin, ("Q",), info, progress)
        except DatasetError as e:
            skipped["gyro_minus_star"] = str(e)
        if "gyro_minus_star" in sources and (raw.chi2_red > RAW_CHI2_RED_MAX or not raw.terms["N"].resolved):
            selected = "gyro_minus_star"
            reason = (f"the raw gyro's Allan variance is not gyro noise alone (χ²/dof = {raw.chi2_red:.1f} "
                      f"> {RAW_CHI2_RED_MAX:g}: the spacecraft moves); gyro minus star-derived rate used")
    src = sources[selected]
    N = _preferred(src).terms["N"]
    gm, tau_c, K, _ = _gm_headline(src.gm_joint, src.ml_joint)
    rrw = None
    if gm.resolved or (K is not None and K.resolved):
        kk = K.value if (K is not None and K.resolved) else 0.0
        rrw = math.sqrt(kk**2 + (2.0 * gm.value**2 / tau_c if gm.resolved else 0.0))
    star = None
    if "gyro_minus_star" in sources and N.resolved:
        star = _star_sigma(sources["gyro_minus_star"], ds.C_GS, N.value, g.tau0, ds.gyro.kind == "rate")
    spec = SensorSpec(gyro_arw=N.value, gyro_rrw=rrw, star_sigma=star)
    return NoiseIdentification(sources=sources, selected=selected, reason=reason, spec=spec, skipped=skipped)


def noise_report(result):
    """The ``noise.json`` document (without provenance) of a :class:`NoiseIdentification`."""
    doc = {"selected": result.selected, "selection_reason": result.reason,
           "spec": {"gyro_arw": result.spec.gyro_arw, "gyro_rrw": result.spec.gyro_rrw,
                    "star_sigma": None if result.spec.star_sigma is None else result.spec.star_sigma.tolist(),
                    "units": {"gyro_arw": "rad/s/sqrt(Hz)", "gyro_rrw": "rad/s^2/sqrt(Hz)", "star_sigma": "rad"}},
           "sources": {}, "skipped": dict(result.skipped)}
    for name, src in result.sources.items():
        d = {"info": src.info, "tau_min_s": src.tau_min,
             "preferred_model": "gauss_markov" if _preferred(src) is src.gm_joint else "ieee",
             "combined": _fit_json(src.joint, src.gm_joint, src.ml_joint),
             "per_axis": {AXES[i]: _fit_json(src.per_axis[i], src.gm_per_axis[i],
                                             src.ml_per_axis[i] if src.ml_per_axis else None) for i in range(3)},
             "allan": {AXES[i]: _curve_json(src.curves[i], src.per_axis[i], src.ml_joint, i) for i in range(3)}}
        if name == "gyro_minus_star":
            d["note"] = ("the quantization term of gyro minus star is the white phase noise of the "
                         "difference: the star tracker's noise in G (and any gyro angle quantisation)")
        doc["sources"][name] = d
    return doc


def noise_spec_from_dataset(ds, *, max_span_s=None, **kwargs):
    """The sensor specs identified from the data, for a calibrator when ``meta.json`` is silent.

    Parameters
    ----------
    ds : orbcal.telemetry.dataset.Dataset
    max_span_s : float, optional
        Identify from the first ``max_span_s`` seconds of the gyro record only (the cost of
        the likelihood grows with the record: a week at 10 Hz is minutes); the document then
        says so (``span_used_s``). None: the whole record.
    **kwargs
        Passed to :func:`identify_noise`.

    Returns
    -------
    spec : SensorSpec
        ``gyro_arw`` (rad/s/√Hz), ``gyro_rrw`` (rad/s²/√Hz: the Gauss-Markov bias's
        short-term equivalent ``sqrt(K² + 2σ²/τ_c)``, as the simulator states it in
        ``meta.json``; None when unresolved), ``star_sigma`` (rad, S axes; None when unresolved).
    report : dict
        The ``noise.json`` document.
    """
    part = leading_span(ds, max_span_s) if max_span_s is not None else ds
    result = identify_noise(part, **kwargs)
    doc = noise_report(result)
    if part is not ds:
        doc["span_used_s"] = [float(part.gyro.t[0]), float(part.gyro.t[-1])]
    return result.spec, doc


def leading_span(ds, span_s: float):
    """The dataset cut to its first ``span_s`` seconds of gyro record (gyro rows, and the star
    rows inside them); the dataset itself when it is no longer."""
    t = ds.gyro.t
    if t.size == 0 or t[-1] - t[0] <= span_s:
        return ds
    n = int(np.searchsorted(t, t[0] + span_s, side="right"))
    g = ds.gyro
    cut = {k: (getattr(g, k)[:n] if getattr(g, k) is not None else None)
           for k in ("t", "omega_G", "dtheta_G", "restart", "channel_ok")}
    m = int(np.searchsorted(ds.star.t, t[n - 1], side="right"))
    st = ds.star
    star = replace(st, t=st.t[:m], q_IS=st.q_IS[:m], head=None if st.head is None else st.head[:m])
    return replace(ds, gyro=replace(g, **cut), star=star)
