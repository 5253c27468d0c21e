"""The calibration Kalman filter of a general gyro unit, several tracker heads and the latency.

The triad EKF (:mod:`orbcal.calibration.joint.ekf`, ``docs/ekf.md``) generalised as the batch's
unit filter generalises the triad batch (:mod:`~orbcal.calibration.joint.unit`): N single-axis
gyros ``ω* = M ω_S + b + n`` (``M`` N×3, ``b`` N), further heads with their alignments ``α_k``
to the reference head, and optionally the latency ``τ``, in one pass over the data. States:
``[δθ, δb (N), vec δM (3N), δα (3 per further head), δτ, δs (N), δg (N)]`` (the last two with a
random-walk or Gauss-Markov bias: ``s = ∫(b + g) dt``, so the result's bias is the mean over the
span, as ``truth.json`` and the batch give it). Kernels: ``_unit_ekf_kernels`` (the time loop)
and ``_unit_ekf_steps``.

- Propagation on ``ω̂ = G(ω* − b̂)``, ``G = (M̂_cᵀ W M̂_c)⁻¹ M̂_cᵀ W`` of the live channels ``c``:
  a missing channel has a zero column, it simply stops contributing.
- The ``δM`` Jacobian: the triad EKF's significance test (``_ekf_rates.jacobian_rate``: each
  component against its noise and against the σ the parameters' whole covariance gives it) on
  the channels' window means corrected by ``G``.
- N > 3: the parity of every gyro sample measures ``b`` and ``M`` (rank N − 3 per sample, a
  parity basis of the sample's channels at ``M̂``); with the final ``M̂``, ``b̂`` the parity
  residual and its fault detection go into the result, and a fault isolated to one channel
  (N ≥ 5) has that channel left out from its detection on and the filter run again, as the
  batch does (``unit_faults``).
- Star samples of every head with ``α̂_k``, the latency term ``−ω τ`` (``ω`` the gyro's 1-s mean).

Noise levels from ``meta.json`` or, per channel and head, from the data (``unit.unit_model``); those
``meta.json`` does not state (each head's star σ, the RRW) re-estimated from the residuals and the
filter run again, as the unit batch (``unit_noise.noise_stages``: at most 3 passes, the star σ
while it changes by more than 2 %, the RRW after the first; ``diagnostics["passes"]``).
"""

import numpy as np

from orbcal.attitude.quaternion import dcm_from_quat, qconj, qmul
from orbcal.calibration.joint import _unit_ekf_kernels as _k
from orbcal.calibration.joint.batch import accepted_span
from orbcal.calibration.joint.ekf import JACOBIAN_REL_FLOOR, RATE_FLOOR, STAR_SIGMA_FLOOR, screen_star, store_settings
from orbcal.calibration.joint.noise import check_gauss_markov_meta
from orbcal.calibration.joint.parameters import PRIOR_LIMITED, PRIOR_SIGMA_B, PRIOR_SIGMA_M, undetermined
from orbcal.calibration.joint.status import GATE_NIS, StarStatus
from orbcal.calibration.joint.unit import gives_rate, unique_rows, unit_model, unit_parameter_names, unit_prior
from orbcal.calibration.joint.unit_faults import (
    fit_leaving_out,
    note_left_out,
    parity_outputs,
    rateless,
    rateless_warning,
)
from orbcal.calibration.joint.unit_noise import Residuals, noise_stages
from orbcal.calibration.result import CalibrationResult
from orbcal.errors import DatasetError
from orbcal.estimation.robust import robust_sigma

__all__ = ["UnitKalmanFilter", "calibrate_unit_ekf", "check_gauss_markov_meta", "JACOBIAN_WINDOW_S"]

# s: the window of the Jacobian rate's magnitude and of the latency column's rate (the triad EKF: 1 s).
# One pass meets each turn with M still unknown: the smoothed rate's error at a turn's corners times
# that δM is a model error the latency takes up (FOG six-gyro unit, 12 seeds: τ's z −1.06 ± 1.4 with
# 1 s, −0.25 ± 0.9 with 0.3 s; MEMS redundant unchanged). The batch meets it with δM ≈ 0 (iterated).
JACOBIAN_WINDOW_S = 0.3


def _channel_means(t_g, y, ok, incr, t_eval, window):
    """Each channel's mean rate over ``[t − w/2, t + w/2]`` (clipped) from its usable samples,
    (len(t_eval), N), ``t_eval`` one instant per interval; ``cum`` and ``cover`` (Ng, N) the
    channel's integral and covered time. Where a channel live in the interval stops or starts
    inside its window, every channel's mean is over the span they all cover (:func:`_common_span`)."""
    h = np.diff(t_g)[:, None]
    if incr:
        val, okk = y, ok
    else:
        okk = ok[:-1] & ok[1:]
        val = 0.5 * (y[1:] + y[:-1])
    cum = np.zeros((t_g.size, y.shape[1]))
    cover = np.zeros_like(cum)
    cum[1:] = np.cumsum(np.where(okk, val * h, 0.0), axis=0)
    cover[1:] = np.cumsum(np.where(okk, h, 0.0), axis=0)
    lo = np.maximum(t_eval - 0.5 * window, t_g[0])
    hi = np.minimum(t_eval + 0.5 * window, t_g[-1])
    if t_eval.size == okk.shape[0]:
        lo, hi = _common_span(t_g, okk, lo, hi)
    out = np.zeros((t_eval.size, y.shape[1]))
    for c in range(y.shape[1]):
        width = np.interp(hi, t_g, cover[:, c]) - np.interp(lo, t_g, cover[:, c])
        d = np.interp(hi, t_g, cum[:, c]) - np.interp(lo, t_g, cum[:, c])
        out[:, c] = np.where(width > 1e-12, d / np.maximum(width, 1e-12), 0.0)
    return np.ascontiguousarray(out), cum, cover


def _common_span(t_g, okk, lo, hi):
    """``(lo, hi)`` of each interval's window cut to where every channel live in that interval
    (``okk`` (Ng−1, N)) is covered: the end of a channel's last covered interval before ``hi``,
    the start of its first after ``lo``. Without it, the window means of a channel that fails
    inside a window would be over a shorter span than the others': in a changing rate the
    least-squares rate of the means then has a component no axis turns about (measured: the
    six-gyro unit failing at the end of a turn about y gave the z column of ``M`` from that turn,
    wrong by 10σ)."""
    lo, hi = lo.copy(), hi.copy()
    for c in range(okk.shape[1]):
        live = okk[:, c]
        idx = np.flatnonzero(live)
        if idx.size in (0, live.size):
            continue
        starts, ends = t_g[idx], t_g[idx + 1]
        last = np.minimum(ends[np.maximum(np.searchsorted(starts, hi, side="left") - 1, 0)], hi)
        first = np.maximum(starts[np.minimum(np.searchsorted(ends, lo, side="right"), idx.size - 1)], lo)
        hi = np.where(live, np.minimum(hi, last), hi)
        lo = np.where(live, np.maximum(lo, first), lo)
    return lo, hi


def _detect_noise(t_g, cum, cover, arw, window):
    """σ (N,) of each channel's ``window``-second mean (``ekf._detect_noise`` per channel)."""
    sig = arw / np.sqrt(window)
    edges = np.arange(t_g[0], t_g[-1], window)
    if edges.size < 8:
        return sig
    out = sig.copy()
    for c in range(cum.shape[1]):
        w = np.diff(np.interp(edges, t_g, cover[:, c]))
        m = np.diff(np.interp(edges, t_g, cum[:, c])) / np.where(w > 0, w, np.nan)
        good = np.abs(w - window) < 1e-9 * window
        d = np.diff(np.where(good, m, np.nan))
        d = d[np.isfinite(d)]
        if d.size >= 6:
            out[c] = max(sig[c], robust_sigma(d) / np.sqrt(2.0))
    return out


def _one_or_n(v):
    """One number when every gyro's is the same (as the triad's diagnostics and ``crlb`` read it), else N."""
    return float(v[0]) if np.all(v == v[0]) else v.tolist()


def _nominal_gain(H, mask, w):
    Hc = H[mask] * w[mask, None]
    G = np.zeros((3, H.shape[0]))
    if gives_rate(H[mask]):
        G[:, mask] = np.linalg.solve(H[mask].T @ Hc, Hc.T)
    return G


class UnitKalmanFilter:
    """The unit calibration Kalman filter (the module docstring). Settings only here; those of
    :class:`~orbcal.calibration.joint.ekf.CalibrationKalmanFilter` (``jacobian_window_s`` 0.3 s
    here: :data:`JACOBIAN_WINDOW_S`), ``estimate_latency`` and ``latency_window_s`` (the window of
    the latency column's rate)."""

    def __init__(self, *, estimate_latency=False, prior_sigma_b=PRIOR_SIGMA_B, prior_sigma_M=PRIOR_SIGMA_M,
                 gate_nis=GATE_NIS, screen=True, history_dt=1.0, cov_dt_max=1.0, jacobian_window_s=JACOBIAN_WINDOW_S,
                 detect_window_s=10.0, shrink_k=4.0, latency_window_s=JACOBIAN_WINDOW_S,
                 misalignment_process_noise=0.0):
        store_settings(self, locals())

    def fit(self, ds):
        """Run the filter on ``ds``; returns self with ``result_`` (a :class:`CalibrationResult`),
        ``bias_G_``, ``M_``, ``covariance_``. Levels ``meta.json`` does not state are re-estimated
        from each pass's residuals and the filter run again (``unit_noise.noise_stages``)."""
        if np.any(np.asarray(self.misalignment_process_noise, float) != 0.0):
            raise DatasetError("ekf: misalignment_process_noise is not modelled for a gyro unit (only the triad EKF "
                               "tracks a varying M)")
        um = unit_model(ds)  # checks the Gauss-Markov keys' shape (check_gauss_markov_meta)
        if um.t_g.size < 3:
            raise DatasetError(f"{ds.source or 'dataset'}: fewer than 3 gyro samples")
        gyro = self._inputs(ds, um)

        def one_pass(um, last):
            inp = self._star_inputs(um, gyro)
            out = self._run(um, inp)
            if np.sum(out["status"] == StarStatus.ACCEPTED) < 10:
                raise DatasetError(f"{ds.source or 'dataset'}: fewer than 10 star samples accepted by the filter")
            st = out["status"].copy()
            st[st == StarStatus.SCREENED] = StarStatus.REJECTED  # on the gyro chain, no residual
            t_s = um.t_s - (out["tau"] - um.tau0)
            return (inp, out), Residuals(out["q_pred"], out["q_post"], st, t_s, accepted_span(t_s, st), out["alpha"],
                                         out["M"])

        um, (inp, out), passes = noise_stages(um, one_pass)
        result = self._result(um, inp, out, passes)

        def refit(um_masked):  # the levels found, the masked channel missing from its fault on
            nonlocal gyro
            gyro = self._inputs(ds, um_masked)
            (inp_m, out_m), _ = one_pass(um_masked, None)
            res = self._result(um_masked, inp_m, out_m, passes + 1)
            return res.M, res.bias_G, res

        um, refitted, jumps, left_out = fit_leaving_out(um, refit, result.M, result.bias_G)
        self._um = um
        self.result_ = note_left_out(result if refitted is None else refitted, jumps, left_out, "ekf")
        self.bias_G_, self.M_, self.covariance_ = self.result_.bias_G, self.result_.M, self.result_.covariance
        return self

    # inputs ------------------------------------------------------------------------------
    def _inputs(self, ds, um):
        """The gyro's inputs of the kernel (what the star levels do not change: once per fit)."""
        N = um.N
        incr = um.kind != "rate"
        t_g, y, ok = um.t_g, um.data, um.ok
        ok_int = ok if incr else ok[:-1] & ok[1:]
        masks, inv = unique_rows(np.vstack([ok_int, ok]))
        pat_int = np.ascontiguousarray(inv[:t_g.size - 1], np.int64)
        pat_row = np.ascontiguousarray(inv[t_g.size - 1:], np.int64)
        w = 1.0 / um.arw**2 if np.all(um.arw > 0) else np.ones(N)
        dt = float(np.median(np.diff(t_g)))
        sig_ch = np.maximum(um.arw, 1e-300) / np.sqrt(dt)
        t_mid = 0.5 * (t_g[1:] + t_g[:-1])
        yW, _, _ = _channel_means(t_g, y, ok, incr, t_mid, self.jacobian_window_s)
        yD, cum, cover = _channel_means(t_g, y, ok, incr, t_mid, self.detect_window_s)
        yT = yW if self.latency_window_s == self.jacobian_window_s else \
            _channel_means(t_g, y, ok, incr, t_mid, self.latency_window_s)[0]
        sig_d = _detect_noise(t_g, cum, cover, um.arw, self.detect_window_s)
        P_ = masks.shape[0]
        D = max(N - 3, 1)
        thr2, V0 = np.zeros((P_, 3)), np.zeros((P_, N, D))
        Gn = np.zeros((P_, 3, N))
        for p, m in enumerate(masks):
            Gn[p] = _nominal_gain(um.H, m, w)
            thr2[p] = (self.shrink_k * np.maximum(np.sqrt(Gn[p] ** 2 @ sig_d**2), RATE_FLOOR)) ** 2
            d = int(m.sum()) - 3
            if d > 0:
                V0[p][m, :d] = np.linalg.svd(um.H[m] / sig_ch[m, None], full_matrices=True)[0][:, 3:]
        inp = dict(pat_int=pat_int, pat_row=pat_row, masks=np.ascontiguousarray(masks, np.int8), yW=yW, yD=yD, yT=yT,
                   thr2=thr2, w=w, sig_ch=sig_ch, V0=V0, D=D)
        if self.screen:  # the gyro's nominal angle in S for the pre-screen
            rate = y if incr else 0.5 * (y[1:] + y[:-1])
            w_S = np.einsum("kij,kj->ki", Gn[pat_int], rate)
            cum_S = np.zeros((t_g.size, 3))
            cum_S[1:] = np.cumsum(w_S * np.diff(t_g)[:, None], axis=0)
            inp["cum_S"] = cum_S
            inp["arw_S"] = float(np.sqrt(np.trace(Gn[pat_int[0]] @ np.diag(um.arw**2) @ Gn[pat_int[0]].T) / 3.0))
        return inp

    def _star_inputs(self, um, gyro):
        """``gyro`` (:meth:`_inputs`) with the star levels of ``um``: ``var_h`` (K, 3) rad² and the
        pre-screen's ``use`` (Ns,) int8."""
        sig = np.maximum(um.star_sigma, STAR_SIGMA_FLOOR)
        C_h = dcm_from_quat(um.q_SS_nom)
        var_S = np.einsum("kij,kj,kij->ki", C_h, sig**2, C_h)  # each head's variances about S's axes
        use = np.ones(um.t_s.size, np.int8)
        if self.screen:
            for k in range(um.K):
                rows = np.flatnonzero(um.head == k)
                q_S = qmul(um.q_meas[rows], qconj(um.q_SS_nom[k]))
                use[rows] = screen_star(um.t_g, gyro["cum_S"], um.t_s[rows], q_S, np.eye(3), np.sqrt(var_S[k]),
                                        gyro["arw_S"])
        use[rateless(um)[0]] = 0  # no three-axis rate there (unit_faults.rateless)
        return {**gyro, "var_h": np.ascontiguousarray(sig**2), "use": use}

    def _layout(self, um):
        N, K = um.N, um.K
        gm = um.gauss_markov
        n_par = 4 * N + 3 * (K - 1) + (1 if self.estimate_latency else 0)
        rrw = um.rrw_walking  # beside a Gauss-Markov term only the rest walks (unit_model)
        i_tau = 3 + 4 * N + 3 * (K - 1) if self.estimate_latency else -1
        has_s = gm or bool(np.any(rrw > 0))
        i_s = 3 + n_par if has_s else 0
        i_g = i_s + N if gm else 0
        n = 3 + n_par + (N if has_s else 0) + (N if gm else 0)
        return n_par, i_tau, i_s, i_g, n, rrw

    def _run(self, um, inp):
        N, K = um.N, um.K
        gm = um.gauss_markov  # a Gauss-Markov bias per channel: σ (N,), one τ (unit_model)
        gm_s2 = np.ascontiguousarray(um.gm_sigma, float) ** 2 if gm else np.zeros(N)
        n_par, i_tau, i_s, i_g, n, rrw = self._layout(um)
        prior = unit_prior(um, self.estimate_latency, self.prior_sigma_b, self.prior_sigma_M)
        P = np.zeros((n, n))
        P[3:3 + n_par, 3:3 + n_par] = np.diag(prior**2)
        if i_g:
            P[i_g:i_g + N, i_g:i_g + N] = np.diag(gm_s2)  # stationary; s starts known (0)
        b, M = np.zeros(N), um.H.copy()
        alpha, lat, gs = np.zeros((max(K - 1, 1), 3)), np.array([um.tau0]), np.zeros(2 * N + 2)
        Ns = um.t_s.size
        q_pred, q_post, nu = np.empty((Ns, 4)), np.empty((Ns, 4)), np.empty((Ns, 3))
        nis, status = np.empty(Ns), np.empty(Ns, np.int8)
        span = max(float(um.t_g[-1] - um.t_g[0]), 0.0)
        H = int(min(Ns, span / self.history_dt + 3)) + 2
        hist_t, hist = np.empty(H), np.empty((H, 8 * N))
        lay = np.array([N, K, 3 + 4 * N, i_tau, i_s, i_g, inp["D"], n], np.int64)
        gate = np.inf if self.gate_nis is None else float(self.gate_nis)
        fpar = np.concatenate([[self.shrink_k**2, JACOBIAN_REL_FLOOR**2, um.tau0, float(um.gm_tau) if gm else 1.0,
                                0.0, gate, float(self.cov_dt_max), float(self.history_dt)], gm_s2])  # σ² per channel
        n_hist, n_reinit = _k.run_unit_filter(
            um.t_g, um.data, inp["pat_int"], inp["pat_row"], inp["masks"], inp["yW"], inp["yD"], inp["yT"], inp["thr2"],
            inp["w"], um.arw**2, inp["sig_ch"], inp["V0"], um.t_s, um.q_meas, um.head, um.q_SS_nom, inp["var_h"],
            inp["use"], np.ascontiguousarray(rrw**2), lay, fpar, b, M, alpha, lat, gs, P, q_pred, q_post, nu, nis,
            status, hist_t, hist)
        return dict(b=b, M=M, alpha=alpha[:K - 1], tau=float(lat[0]), gs=gs, P=0.5 * (P + P.T), q_pred=q_pred,
                    q_post=q_post, nu=nu, nis=nis, status=status, hist_t=hist_t[:n_hist], hist=hist[:n_hist],
                    n_reinit=int(n_reinit), prior=prior, layout=(n_par, i_tau, i_s, i_g, n), rrw=rrw)

    # the result ---------------------------------------------------------------------------
    def _result(self, um, inp, out, passes):
        from orbcal.calibration.joint import messages as _w

        N = um.N
        n_par, i_tau, i_s, i_g, n = out["layout"]
        P = out["P"]
        J = np.zeros((n_par, n))
        J[:, 3:3 + n_par] = np.eye(n_par)
        b = out["b"].copy()
        span = max(float(out["gs"][2 * N + 1] - out["gs"][2 * N]), 1e-9)
        if i_s:  # the mean bias over the span, s/T (truth.json's)
            J[:N, 3:3 + N] = 0.0
            J[:N, i_s:i_s + N] = np.eye(N) / span
            b = out["gs"][N:2 * N] / span
        cov = J @ P @ J.T
        sig = np.sqrt(np.diag(cov))
        prior = out["prior"]
        names = unit_parameter_names(N, um.head_ids[1:], self.estimate_latency)
        weak = undetermined(sig, prior)
        weak_names = [nm for nm, wk in zip(names, weak, strict=True) if wk]
        status = out["status"]
        acc = status == StarStatus.ACCEPTED
        n_gate = int(np.sum(status == StarStatus.REJECTED))
        n_screen = int(np.sum(status == StarStatus.SCREENED))
        warnings = []
        if weak_names:
            warnings.append("ekf: the data hardly determine " + ", ".join(weak_names) + f" (σ above {PRIOR_LIMITED:g} "
                            "of the prior σ); their values and σ come from the prior")
        no_rate, spans = rateless(um)  # skipped as the pre-screen's are (counted), said apart
        skipped = int(np.sum(no_rate & (status == StarStatus.SCREENED)))
        warnings += [w for w in (
            _w.rejected_samples("ekf", n_gate + n_screen - skipped,
                                f"{n_screen - skipped} by the pre-screen, {n_gate} by the NIS gate {self.gate_nis}"),
            rateless_warning(spans, int(np.sum(no_rate))),
            _w.reinitialised("ekf", out["n_reinit"])) if w]
        est = [k for k, v in um.noise_source.items() if v == "estimated"]
        if est:
            warnings.append(f"ekf: noise levels estimated from the data ({', '.join(est)})")
        faults, parity = parity_outputs(um, out["M"], b)
        warnings += [f.describe() for f in faults]
        nis_mean = float(np.mean(out["nis"][acc])) if acc.any() else float("nan")
        if acc.sum() > 100 and not 0.5 < nis_mean / 3.0 < 2.0:
            warnings.append(f"ekf: mean NIS {nis_mean:.2f} (expected 3): the noise levels do not fit the data")
        heads = {}
        for k, h in enumerate(um.head_ids[1:], start=1):
            sl = slice(4 * N + 3 * (k - 1), 4 * N + 3 * k)
            heads[str(h)] = {"relative_alignment_error": out["alpha"][k - 1].tolist(),
                             "relative_alignment_error_sigma": sig[sl].tolist(),
                             "star_samples": int(np.sum((um.head == k) & acc))}
        hh = out["hist"]
        hist = {"t": out["hist_t"], "bias_G": hh[:, :N], "M": hh[:, N:4 * N].reshape(-1, N, 3),
                "bias_sigma": hh[:, 4 * N:5 * N], "M_sigma": hh[:, 5 * N:].reshape(-1, N, 3)}
        nu = out["nu"][acc]
        diag = {
            "history": hist, "star_status": status, "star_time": um.t_s, "star_head": um.head,
            "head_ids": list(um.head_ids), "rejected_star_samples": n_gate + n_screen,
            "screened_star_samples": n_screen, "gated_star_samples": n_gate, "used_star_samples": int(acc.sum()),
            "reinitialisations": out["n_reinit"], "nis_mean": nis_mean,
            "residual_rms_rad": np.sqrt(np.mean(nu**2, axis=0)).tolist() if acc.any() else [float("nan")] * 3,
            "noise": {"gyro_arw": um.arw.tolist(), "gyro_rrw": out["rrw"].tolist(),
                      "star_sigma": np.sqrt(inp["var_h"]).tolist(), "source": dict(um.noise_source),
                      **({"gyro_bias_instability": _one_or_n(um.gm_sigma), "gyro_bias_instability_tau_s": um.gm_tau}
                         if um.gauss_markov else {})},
            "passes": passes, "span_s": span, "undetermined": weak_names, "parameter_names": names,
            "parameter_covariance": cov.tolist(), "attitude_sigma_rad": np.sqrt(np.diag(P)[:3]).tolist(),
            "prior": {"sigma_b": float(prior[0]), "sigma_M": float(prior[N])},
            "faults": [f.__dict__ | {"candidates": list(f.candidates)} for f in faults],
        }
        if parity is not None:
            diag["parity"] = parity
        if i_s:
            diag["bias_end_G"] = (out["b"] + (out["gs"][:N] if i_g else 0.0)).tolist()
        res = CalibrationResult("ekf", b, out["M"].copy(), cov[:4 * N, :4 * N], None, warnings=warnings,
                                diagnostics=diag, nominal_M=um.H, star_heads=heads)
        if self.estimate_latency:
            res.star_latency_s = out["tau"]
            res.star_latency_s_sigma = float(sig[-1])
            diag["latency_prior_s"] = um.tau0
        return res


def calibrate_unit_ekf(ds, *, estimate_latency=False, **settings) -> CalibrationResult:
    """The unit calibration EKF's final estimate of ``ds`` (``UnitKalmanFilter(...).fit(ds).result_``),
    method ``"ekf"``: ``b`` (N), ``M`` (N, 3), the (4N)×(4N) covariance, ``star_heads``, the latency."""
    return UnitKalmanFilter(estimate_latency=estimate_latency, **settings).fit(ds).result_
