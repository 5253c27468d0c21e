"""The model and the filter pass of the batch calibration of a general gyro unit, several
tracker heads and the latency (the estimator is :mod:`~orbcal.calibration.joint.unit_batch`,
the bound :mod:`~orbcal.calibration.joint.unit_bound`).

For a unit of N single-axis gyros (``ω* = M ω_S + b + n``, ``M`` N×3, ``b`` N), any number of
tracker heads (each further head's alignment to the reference head, 3 small angles
``α_k`` with ``q_SS_k = q_SS_k,nom ⊗ exp(α_k)``) and optionally the tracker latency ``τ``
(the attitude at ``tag − τ``: ``q(tag) ⊗ exp(−ω_S δτ)``, ``star_latency_s`` of ``meta.json``
its prior). The same Gauss-Newton by iterated linearisation as the triad's
(:mod:`orbcal.calibration.joint.batch`, ``docs/batch.md``), on the filter of
:mod:`~orbcal.calibration.joint._unit_kernels`: a missing channel has a zero column in the
interval's least-squares ``G``, so it simply does not contribute. Parameters per gyro are
natural: ``b_i`` and row ``m_i`` of ``M`` are states of their own.

An orthogonal triad with every channel present, one head and no latency goes through the
triad's own code (:class:`~orbcal.calibration.joint.batch.BatchCalibrator`): its numbers
are exactly those of before. This module is its generalisation, not a replacement.

A Gauss-Markov bias stated in ``meta.json`` (``gyro_bias_instability``, one value or N, and
``gyro_bias_instability_tau_s``) is one first-order Markov state per gyro (``UnitModel.gm_sigma``,
``gm_tau``); the stated RRW then holds its short-term equivalent and only the rest walks. The
pre-screen and the noise levels re-estimated from the residuals are
:mod:`~orbcal.calibration.joint.unit_batch`'s.
"""

from dataclasses import dataclass

import numpy as np

from orbcal.attitude.quaternion import dcm_from_quat, qconj, qmul, quat_exp, quat_log
from orbcal.calibration.joint import _unit_kernels as _k
from orbcal.calibration.joint import noise as _n
from orbcal.calibration.joint import rates as _r
from orbcal.calibration.joint._unit_prep import head_measurements, unique_rows
from orbcal.calibration.joint.batch import Linearisation, PassOutputs, _jacobian_rates, accepted_span, pass_arrays
from orbcal.calibration.joint.noise import remaining_rrw
from orbcal.calibration.joint.parameters import PRIOR_SIGMA_B, PRIOR_SIGMA_M
from orbcal.calibration.joint.parity import parity_information
from orbcal.calibration.result import is_triad
from orbcal.errors import DatasetError
from orbcal.estimation.robust import robust_sigma

__all__ = ["UnitModel", "UnitPass", "unit_model", "is_plain_triad", "unit_parameter_names", "parity_information",
           "run_pass", "unit_prior", "head_measurements", "unique_rows", "gives_rate", "PRIOR_SIGMA_ALPHA",
           "PRIOR_SIGMA_TAU"]

PRIOR_SIGMA_ALPHA = 1e-2  # rad: each further head's alignment to the reference head, centred on the nominal
PRIOR_SIGMA_TAU = 0.1  # s: the latency, centred on meta.json's star_latency_s


def is_plain_triad(ds, estimate_latency=False) -> bool:
    """True when ``ds`` is what the triad code calibrates: three channels on an orthogonal
    nominal, none missing, one tracker head, one ARW (and RRW) value, and the latency not
    estimated."""
    g = ds.gyro
    ok = getattr(g, "channel_ok", None)
    heads = getattr(ds.star, "heads", (0,))
    per_gyro_noise = np.ndim(ds.spec.gyro_arw) > 0 or np.ndim(ds.spec.gyro_rrw) > 0  # the triad code takes one value
    return (g.values.shape[1] == 3 if hasattr(g, "values") else True) and is_triad(_nominal(ds)) \
        and (ok is None or bool(np.all(ok))) and len(heads) == 1 and not estimate_latency and not per_gyro_noise


def _nominal(ds):
    H = getattr(ds, "nominal_M", None)
    return np.asarray(ds.C_GS if H is None else H, float)


def unit_parameter_names(N, head_ids=(), latency=False):
    """Names of ``[b (N), vec M (3N), α_k (3 per further head), τ]``: ``b_1 … b_N`` and
    ``M[i,j]`` (0-based as the arrays), ``alpha_<id>_x|y|z``, ``tau``."""
    names = [f"b_{i + 1}" for i in range(N)] + [f"M[{i},{j}]" for i in range(N) for j in range(3)]
    for h in head_ids:
        names += [f"alpha_{h}_{a}" for a in "xyz"]
    return names + (["tau"] if latency else [])


@dataclass(frozen=True)
class UnitModel:
    """What the unit filter reads from a dataset, derived once.

    ``t_g`` (Ng,) s; ``data`` (Ng or Ng−1, N) rates (rad/s; interval mean rates for
    increments); ``ok`` the same shape, usable entries; ``kind``; ``H`` (N, 3) the nominal;
    ``arw`` (N,) rad/√s; ``rrw`` (N,) rad/s^1.5; star ``t_s`` (Ns,) s, ``q_meas`` (Ns, 4) of each
    row's head, ``head`` (Ns,) head index (0 the reference), ``head_ids`` the ids in that
    order, ``q_SS_nom`` (K, 4), ``star_sigma`` (K, 3) rad; ``tau0`` (s) the stated latency;
    ``pat`` (Ng−1,) the channel pattern of each interval, ``patterns`` (P, N) bool.
    """

    t_g: np.ndarray
    data: np.ndarray
    ok: np.ndarray
    kind: str
    H: np.ndarray
    arw: np.ndarray
    rrw: np.ndarray
    t_s: np.ndarray
    q_meas: np.ndarray
    head: np.ndarray
    head_ids: tuple
    q_SS_nom: np.ndarray
    star_sigma: np.ndarray
    tau0: float
    pat: np.ndarray
    patterns: np.ndarray
    noise_source: dict
    gm_sigma: np.ndarray | None = None
    gm_tau: float = 0.0
    masks: tuple | None = None
    rrw_walk: np.ndarray | None = None

    @property
    def rrw_walking(self):
        """σ_u (N,) of the bias's random walk in the filter: ``rrw`` as stated, or with a Gauss-Markov
        term the rest beside it (``rrw_walk``, ``noise.remaining_rrw``)."""
        return self.rrw if self.rrw_walk is None else self.rrw_walk

    @property
    def gauss_markov(self):
        """Whether a Gauss-Markov bias is modelled (``gm_sigma`` (N,) rad/s, ``gm_tau`` s)."""
        return self.gm_sigma is not None and self.gm_tau > 0.0 and bool(np.any(self.gm_sigma > 0.0))

    def row_masks(self):
        """``unique_rows(ok)``: the channel patterns of the samples (cached: ``ok`` is fixed)."""
        return unique_rows(self.ok) if self.masks is None else self.masks

    @property
    def N(self):
        return self.H.shape[0]

    @property
    def K(self):
        return len(self.head_ids)


def unit_model(ds) -> UnitModel:
    """The :class:`UnitModel` of a dataset (noise stated, or estimated from the data)."""
    g = ds.gyro
    H = _nominal(ds)
    N = H.shape[0]
    if g.kind == "rate":
        t_g, data = g.t, g.omega_G
        ok = g.sample_ok() if hasattr(g, "sample_ok") else np.ones(data.shape, bool)
        ok_int = ok[:-1] & ok[1:]
    else:
        t_g, data = g.t, g.interval_rates()
        ok = g.interval_ok() if hasattr(g, "interval_ok") else np.ones(data.shape, bool)
        ok_int = ok
    t_g = np.ascontiguousarray(t_g, float)
    data = np.ascontiguousarray(np.where(ok, data, 0.0), float)
    source = {}
    arw = _n.per_channel(ds.spec.gyro_arw, N, "gyro_arw")
    dt = float(np.median(np.diff(t_g)))
    if arw is None:
        arw = np.empty(N)
        for i in range(N):
            d2 = np.diff(data[ok[:, i], i], 2)
            arw[i] = robust_sigma(d2) * np.sqrt(dt / 6.0) if d2.size > 10 else np.nan
        if not np.all(np.isfinite(arw)):
            raise DatasetError(f"{ds.source or 'dataset'}: too few gyro samples to estimate the ARW")
        source["gyro_arw"] = "estimated"
    else:
        source["gyro_arw"] = "spec"
    rrw = _n.per_channel(ds.spec.gyro_rrw, N, "gyro_rrw")
    source["gyro_rrw"] = "spec" if rrw is not None else "assumed 0"
    rrw = np.zeros(N) if rrw is None else rrw
    gm_sigma, gm_tau = _n.gauss_markov_per_gyro(getattr(ds, "meta", None), N)
    walk = None
    if gm_sigma is not None:  # the stated RRW holds the GM's short-term equivalent 2σ²/τ: only the rest walks
        walk = np.array([remaining_rrw(rrw[i], gm_sigma[i], gm_tau) if gm_sigma[i] > 0 else rrw[i] for i in range(N)])
        source["gyro_bias_instability"] = "spec"
    star = ds.star
    hid_rows = star.head_ids() if hasattr(star, "head_ids") else np.zeros(len(star.t), np.int64)
    ids = tuple(int(h) for h in np.unique(hid_rows))
    ref = min(ids)
    heads_meta = getattr(ds, "star_heads", {}) or {}
    q_BS_ref = _head(heads_meta, ref, ds)[0]
    q_nom, sig = [], []
    for h in ids:
        q_BS_h, s_h = _head(heads_meta, h, ds)
        q_nom.append(qmul(qconj(q_BS_ref), q_BS_h))
        if s_h is None:
            rows = np.flatnonzero(hid_rows == h)
            qq = np.asarray(star.q_IS, float)[rows]
            r = quat_log(qmul(qconj(qq[:-1]), qq[1:]))
            s_h = robust_sigma(r[1:] - r[:-1]) / np.sqrt(6.0)
            source[f"star_sigma_{h}"] = "estimated"
        sig.append(np.maximum(np.asarray(s_h, float), 3e-6 if ds.spec.star_sigma is None else 0.0))
    head = np.searchsorted(np.array(ids), hid_rows).astype(np.int64)
    patterns, pat = unique_rows(ok_int)
    return UnitModel(t_g, data, ok, g.kind, H, arw, rrw, np.ascontiguousarray(star.t, float),
                     np.ascontiguousarray(star.q_IS, float), head, ids, np.array(q_nom), np.array(sig),
                     float(getattr(ds, "star_latency_s", 0.0) or 0.0), pat, patterns,
                     source, gm_sigma, gm_tau, unique_rows(ok), walk)


def _head(heads_meta, h, ds):
    e = heads_meta.get(h, heads_meta.get(str(h)))
    if e is None:
        return np.asarray(ds.q_BS, float), ds.spec.star_sigma
    q = np.asarray(e.q_BS if hasattr(e, "q_BS") else e["q_BS"], float)
    s = e.star_sigma if hasattr(e, "star_sigma") else e.get("star_sigma")
    return q, (ds.spec.star_sigma if s is None else s)


def gives_rate(rows):
    """Whether the gyro rows ``(k, 3)`` of a channel pattern (their axes, or rows of ``M``)
    determine a three-axis rate: at least three of them, of rank 3."""
    return rows.shape[0] >= 3 and np.linalg.matrix_rank(rows) == 3


def _gains(um: UnitModel, M):
    """Per channel pattern: ``G`` (P, 3, N) and ``G diag(σ_v²) Gᵀ`` (P, 3, 3)."""
    P, N = um.patterns.shape
    Gs, GQ = np.zeros((P, 3, N)), np.zeros((P, 3, 3))
    w = 1.0 / np.maximum(um.arw, 1e-300) ** 2 if np.all(um.arw > 0) else np.ones(N)
    for p in range(P):
        c = um.patterns[p]
        if not gives_rate(M[c]):
            continue  # no rate from these channels: the interval is not propagated (G = 0)
        Mc = M[c] * w[c, None]
        Ginv = np.linalg.inv(M[c].T @ Mc)
        Gs[p][:, c] = Ginv @ Mc.T
        GQ[p] = Gs[p] @ np.diag(um.arw**2) @ Gs[p].T
    return Gs, GQ


def _corrected(um: UnitModel, Gs, b):
    """``ω̂_S`` at the start and end of every interval, (Ng−1, 3) each, and their mean."""
    m = um.pat.size
    w_a, w_b, w_mid = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
    _k.corrected_rates(um.data, np.ascontiguousarray(b, float), Gs, um.pat, um.kind == "rate", w_a, w_b, w_mid)
    return w_a, w_b, w_mid


def _head_frames(um: UnitModel, alpha):
    """``q̂_SS_k`` (K, 4), ``C_SS_k`` (K, 3, 3), ``R`` in S (K, 3, 3) with the alignment ``alpha``."""
    q = np.array(um.q_SS_nom)
    for k in range(1, um.K):
        q[k] = qmul(um.q_SS_nom[k], quat_exp(alpha[k - 1]))
    C = dcm_from_quat(q)
    R = np.einsum("kij,kj,klj->kil", C, um.star_sigma**2, C)
    return q, np.ascontiguousarray(C), np.ascontiguousarray(R)


@dataclass(frozen=True)
class UnitPass(PassOutputs):
    """One pass: the kernel's per-sample outputs (:class:`~orbcal.calibration.joint.batch.PassOutputs`)
    and, with the covariance, the step ``dp`` and the covariance ``cov`` of the parameters
    ``[b, vec M, α, τ]``, the span (s), the final state ``x`` and covariance ``P`` (the layout
    of :func:`_layout`)."""

    w_mid: np.ndarray
    w_j: np.ndarray
    t_s: np.ndarray
    dp: np.ndarray
    cov: np.ndarray
    span: float
    x: np.ndarray | None = None
    P: np.ndarray | None = None


def _layout(um: UnitModel, latency):
    """``(n_par, i_tau, i_s, i_g, n)``: the parameters, the latency's index (−1: none), the first
    ``δs`` (0: a constant bias, no integral) and ``δg`` (0: no Gauss-Markov term), the state size."""
    N, K = um.N, um.K
    n_par = 4 * N + 3 * (K - 1) + (1 if latency else 0)
    i_tau = 3 + 4 * N + 3 * (K - 1) if latency else -1
    gm = um.gauss_markov
    has_s = bool(np.any(um.rrw_walking > 0)) or gm
    i_s = 3 + n_par if has_s else 0
    i_g = i_s + N if gm else 0
    n = 3 + n_par + (N if has_s else 0) + (N if gm else 0)
    return n_par, i_tau, i_s, i_g, n


def _padded(n, block=8):
    """The kernel's state size: ``n`` padded to a multiple of ``block`` with states that stay zero.
    Its loops along P's rows are vectorised in blocks of 8; a padding state's row and column of P
    and its x stay exactly zero (no transition, noise or measurement touches them), so every other
    number is the same, bit for bit, and a pass of the 31 states of ``redundant`` is ~10 % faster
    (n = 32 against 31, ``_unit_steps.predict`` and ``update``)."""
    return -(-n // block) * block


def run_pass(um: UnitModel, b, M, alpha, tau, latency, prev, prior, gate, cov=True, w_j=None, screen=None):
    """One pass of the unit filter at ``(b, M, α, τ)``; ``prev`` the previous pass (its
    filtered rate gives the Jacobian rate) or None; ``screen`` ``(use (Ns,) int8, j0)``: the
    samples to skip and the one to start from (default: all, the first)."""
    N = um.N
    n_par, i_tau, i_s, i_g, n = _layout(um, latency)
    Gs, GQ = _gains(um, M)
    w_a, w_b, w_mid = _corrected(um, Gs, b)
    t_s = um.t_s - (tau - um.tau0)  # the instants at the current latency estimate
    given_wj = w_j is not None or not cov  # without the covariance no Jacobian is used
    if w_j is None and not cov:
        w_j = w_mid
    w_t = None  # the latency column's rate, when not w_j: jacobian_rates(t_g, w_mid, t_s, None)
    if not given_wj:
        lin = None if prev is None else Linearisation(prev.w_mid, prev.resets, prev.status)
        t_j = t_s if prev is None or prev.t_s.size == t_s.size else prev.t_s
        if cov and latency and lin is not None:  # both rates in one sweep (the same numbers)
            w_j, w_t = _r.jacobian_rates_pair(um.t_g, w_mid, t_j, lin)
        else:
            w_j = _jacobian_rates(um.t_g, w_mid, t_j, lin)
    q_SS, C, R = _head_frames(um, alpha)
    q_meas = head_measurements(um, q_SS)
    # the latency column's rate: the gyro's own (averaged), not the filtered rate, whose star-noise
    # corrections at the very samples would correlate with their innovations (errors in variables);
    # the kernel reads it only for that column (i_tau >= 0); at the star instants as np.interp from
    # the interval midpoints
    w_tau = np.zeros((t_s.size, 3))
    if cov and latency:
        w_t = w_j if w_t is None else w_t  # given, or no previous pass: the same without prev
        t_mid = 0.5 * (um.t_g[1:] + um.t_g[:-1])
        _r.interp3(t_s, t_mid, np.ascontiguousarray(w_t, float), w_tau)
    n_k = _padded(n)
    x0 = np.zeros(n_k)
    x0[3:3 + N] = -b
    x0[3 + N:3 + 4 * N] = (um.H - M).ravel()
    if um.K > 1:
        x0[3 + 4 * N:3 + 4 * N + 3 * (um.K - 1)] = -np.asarray(alpha).ravel()
    if latency:
        x0[i_tau] = -(tau - um.tau0)
    P0 = np.zeros((n_k, n_k))
    P0[3:3 + n_par, 3:3 + n_par] = np.diag(prior**2)
    gm_s2 = np.zeros(N) if um.gm_sigma is None else np.asarray(um.gm_sigma, float) ** 2
    if i_g:  # the Gauss-Markov term starts stationary
        P0[i_g:i_g + N, i_g:i_g + N] = np.diag(gm_s2)
    Ns = t_s.size
    q_pred, q_post, resets, nu, S, nis, status, x, P = pass_arrays(Ns, n_k)
    use, j0 = (np.ones(Ns, np.int8), 0) if screen is None else screen
    n_re = _k.unit_pass(um.t_g, w_a, w_b, np.ascontiguousarray(w_j), um.pat, Gs, GQ, t_s, q_meas, um.head, R, C,
                        w_tau, use, int(j0), N, i_tau, i_s, i_g, um.rrw_walking**2, float(um.gm_tau), gm_s2,
                        float(gate), bool(np.isfinite(gate)), cov, x0, P0, n_k, q_pred, q_post, resets, nu, S, nis,
                        status, x, P)
    x, P = x[:n], P[:n, :n]
    span = accepted_span(t_s, status)
    J = np.zeros((n_par, n))
    J[:, 3:3 + n_par] = np.eye(n_par)
    if i_s:
        J[0:N, 3:3 + N] = 0.0
        J[0:N, i_s:i_s + N] = np.eye(N) / span
    P = 0.5 * (P + P.T)
    return UnitPass(q_pred, q_post, resets, nu, S, nis, status, int(n_re), w_mid, w_j, t_s, J @ x, J @ P @ J.T, span,
                    x, P)


def _combine(dp, cov, J, h, scale):
    """The filter's posterior ``(dp, cov)`` of the parameters with the independent information
    ``(J, h)`` on its first block (information form, whitened by ``scale``)."""
    n = dp.size
    Jf = np.zeros((n, n))
    hf = np.zeros(n)
    Jf[:J.shape[0], :J.shape[0]] = J
    hf[:h.size] = h
    Pw = cov / np.outer(scale, scale)
    Pinv = np.linalg.inv(0.5 * (Pw + Pw.T))
    Ctot = np.linalg.inv(Pinv + Jf * np.outer(scale, scale))
    x = Ctot @ (Pinv @ (dp / scale) + hf * scale)
    return x * scale, 0.5 * (Ctot + Ctot.T) * np.outer(scale, scale)


def unit_prior(um: UnitModel, latency, sigma_b=PRIOR_SIGMA_B, sigma_M=PRIOR_SIGMA_M):
    N, K = um.N, um.K
    return np.array([sigma_b] * N + [sigma_M] * (3 * N) + [PRIOR_SIGMA_ALPHA] * (3 * (K - 1))
                    + ([PRIOR_SIGMA_TAU] if latency else []), float)
