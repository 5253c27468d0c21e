"""Online calibration: a Kalman filter for the attitude, the gyro bias and the matrix ``M``.

The model is the contract's (``../shared/interface.md``): ``ω*_G = M ω_S + b + n_v`` with
the angle random walk σ_v, a bias that may walk (σ_u, the spec's ``gyro_rrw``), and
``q_IS,meas = q_IS ⊗ exp(δξ)``, ``δξ ~ N(0, diag(star_sigma²))`` in S. The filter is the
multiplicative EKF of Lefferts, Markley & Shuster (1982) augmented with the calibration
parameters, as in Pittelkau's alignment-calibration filter ("Kalman filtering for
spacecraft system alignment calibration", J. Guidance, Control, and Dynamics 24(6), 2001),
with his scale-factor/misalignment states replaced by the 9 free elements of ``M`` (all
relative to the star tracker: "Everything is relative in spacecraft system alignment
calibration", J. Spacecraft and Rockets 39(3), 2002). Error state in S:
``[δθ (3), δb (3), vec δM (9)]``; the kernels are in ``_ekf_kernels``.

- Propagation with ``ω̂_S = M̂⁻¹(ω* − b̂)`` at every gyro sample; the 15x15 covariance only
  at the star-tracker samples, with the transition accumulated in between.
- The ``δM`` Jacobian uses a smoothed rate, not the raw gyro: ``M̂⁻¹(ω̄* − b̂)`` averaged
  over ``jacobian_window_s`` (centred); a component is zero where its ``detect_window_s``
  average is below ``shrink_k`` times its noise or the σ the parameters' covariance gives it
  (correlations included), and kept unshrunk otherwise (``docs/ekf.md``, "Consistency"). With the
  noisy rate the gyro's own angle random walk would look like rotation and "inform" ``M``
  in holds (an errors-in-variables effect; see ``batch.py``). The centred windows make the
  Jacobian look ahead by half the detection window (5 s): an onboard filter buffers that.
- Updates with the anisotropic ``R`` in S; a chi-square gate (``gate_nis``, 3 dof) and a
  pre-screen of gross outliers (star-to-star against gyro increments); both are counted.
- Prior (weak, documented): ``b ~ N(0, prior_sigma_b²)`` (1e-2 rad/s), ``M ~ N(C_GS,
  prior_sigma_M²)`` (0.05 per element), as the batch estimator's. Parameters the data do
  not determine stay there with that σ and a warning.
- Process noise: ARW on the attitude, RRW on the bias, and ``misalignment_process_noise``
  (per √s, on every element of ``M``, or a 3x3 array per element) so that a slowly varying
  ``M`` (thermal, orbit-periodic) is tracked.

Without noise specs in the dataset the levels are estimated as the batch estimator does
(its helpers): a first pass with provisional levels, then the star σ (and a significant
rate random walk) from the residuals, and a second pass. See ``docs/ekf.md``.
"""

from dataclasses import dataclass, replace

import numpy as np

from orbcal.attitude.quaternion import qconj, qmul, quat_log
from orbcal.calibration.joint import _ekf_kernels as _k
from orbcal.calibration.joint import messages as _w
from orbcal.calibration.joint import noise as _n
from orbcal.calibration.joint.inputs import JointInput, joint_input
from orbcal.calibration.joint.noise import sensor_noise
from orbcal.calibration.joint.parameters import (
    PARAMETER_NAMES,
    PRIOR_SIGMA_B,
    PRIOR_SIGMA_M,
    prior_sigma,
    undetermined,
)
from orbcal.calibration.joint.status import GATE_NIS, StarStatus
from orbcal.calibration.result import CalibrationResult
from orbcal.errors import DatasetError
from orbcal.estimation.robust import robust_sigma as _robust_sigma
from orbcal.estimation.robust import running_median_into
from orbcal.telemetry._streams import GYRO_EDGE_TOL_S

__all__ = ["CalibrationKalmanFilter", "calibrate_ekf", "FilterRun", "STAR_SIGMA_FLOOR", "store_settings"]

STAR_SIGMA_FLOOR = 3e-6  # rad (0.6″): the smallest star noise assumed (it also covers linearisation errors)
JACOBIAN_REL_FLOOR = 1e-3  # σ floor of a Jacobian rate component, per unit of |ω| (see _ekf_kernels)
RATE_FLOOR = 1e-7  # rad/s: floor of the detection-window noise (noise-free data: holds stay holds)
SCREEN_K = 10.0  # pre-screen threshold in robust σ of the detrended star-minus-gyro increments


@dataclass(frozen=True)
class FilterRun:
    """One run of the filter kernel (``_ekf_kernels.run_filter``).

    Per star sample (Ns): ``q_pred``, ``q_post`` (4: the attitude before and after the
    update), ``nu`` (3, rad, S), ``nis``, ``status`` (:class:`StarStatus`). The final
    estimate ``b`` (3, rad/s, G), ``M`` (3, 3) and covariance ``P`` (15, 15); the history
    ``hist_t`` (K,) s and ``hist`` (K, 24: ``b, vec M, σ_b, σ_M``); ``n_reinit`` attitude
    restarts; ``R`` (3,) the star variances used (rad²). With a Gauss-Markov bias ``P`` is
    21x21 (``[δθ, δb, vec δM, δs, δg]``) and ``gs`` (8,) holds ``ĝ``, ``ŝ = ∫ (b + g) dt``,
    the start and end times of ``s`` (``_ekf_kernels.run_filter``).
    """

    q_pred: np.ndarray
    q_post: np.ndarray
    nu: np.ndarray
    nis: np.ndarray
    status: np.ndarray
    b: np.ndarray
    M: np.ndarray
    P: np.ndarray
    hist_t: np.ndarray
    hist: np.ndarray
    n_reinit: int
    R: np.ndarray
    gs: np.ndarray | None = None


def _window_mean(t_g, cum, t_eval, window):
    """Mean rate over ``[t − w/2, t + w/2]`` (clipped to the data), from the angle ``cum``."""
    lo = np.maximum(t_eval - 0.5 * window, t_g[0])
    hi = np.minimum(t_eval + 0.5 * window, t_g[-1])
    width = np.maximum(hi - lo, 1e-12)
    out = np.empty((t_eval.size, 3))
    for k in range(3):
        out[:, k] = (np.interp(hi, t_g, cum[:, k]) - np.interp(lo, t_g, cum[:, k])) / width
    return np.ascontiguousarray(out)


def _detect_noise(t_g, cum, arw, window):
    """σ (3, G) of a ``window``-second mean rate: the larger of ``σ_v/√window`` and the
    robust spread of consecutive window means (which also holds quantisation, flicker)."""
    sig = np.full(3, arw / np.sqrt(window))
    edges = np.arange(t_g[0], t_g[-1], window)
    if edges.size >= 8:
        means = np.column_stack([np.diff(np.interp(edges, t_g, cum[:, k])) for k in range(3)]) / window
        sig = np.maximum(sig, _robust_sigma(np.diff(means, axis=0)) / np.sqrt(2.0))
    return sig


def screen_star(t_g, cum, t_s, q_meas, C_SG, star_sigma, arw, k=SCREEN_K):
    """Pre-screen gross star outliers: ``use`` (Ns,) int8, 0 for a sample to skip.

    The star-to-star rotation against the gyro's (nominal ``C_SG``, no bias: both cancel in
    the detrending by a running median over 21 intervals); a sample is removed when the
    intervals on both sides of it (or its only interval, next to a gap or an end) exceed
    ``k`` robust σ. A causal filter would need one sample of look-ahead for this.
    """
    use = np.ones(t_s.size, np.int8)
    idx = np.flatnonzero((t_s >= t_g[0] - GYRO_EDGE_TOL_S) & (t_s <= t_g[-1] + GYRO_EDGE_TOL_S))  # as the kernels
    if idx.size < 30:
        return use
    G = np.column_stack([np.interp(t_s[idx], t_g, cum[:, a]) for a in range(3)])
    r = quat_log(qmul(qconj(q_meas[idx[:-1]]), q_meas[idx[1:]])) - np.diff(G, axis=0) @ C_SG.T
    dt = np.diff(t_s[idx])
    known = dt <= 5.0 * np.median(dt)
    med = np.empty((3, r.shape[0]))  # running median over 21 intervals (mirrored at the ends)
    for a in range(3):
        running_median_into(np.ascontiguousarray(r[:, a]), 10, med[a])
    e = r - med.T
    expected = np.sqrt(2.0 * star_sigma**2 + arw**2 * np.median(dt))
    s = np.maximum(np.maximum(_robust_sigma(e[known]), 0.5 * expected), 1e-6)
    bad = np.any(np.abs(e) > k * s, axis=1) & known
    lb, lk = np.zeros(idx.size, bool), np.zeros(idx.size, bool)
    rb, rk = np.zeros(idx.size, bool), np.zeros(idx.size, bool)
    lb[1:], lk[1:], rb[:-1], rk[:-1] = bad, known, bad, known
    flag = (lb & rb) | (lb & ~rk) | (rb & ~lk)
    use[idx[flag]] = 0
    return use


def store_settings(obj, settings):
    """``obj.<name> = value`` for each item of ``settings`` but ``self``: a filter constructor's
    keyword arguments (its ``locals()`` before anything else), the settings of both EKFs."""
    for name, value in settings.items():
        if name != "self":
            setattr(obj, name, value)


def _qm2(q):
    """Per-element random-walk intensity (9,) of ``M`` from a scalar or a 3x3 density (per √s)."""
    a = np.asarray(q, float)
    if a.shape == ():
        a = np.full((3, 3), float(a))
    if a.shape != (3, 3) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"misalignment_process_noise: expected a number >= 0 or a 3x3 array of them (per √s), "
                         f"got shape {a.shape}")
    return np.ascontiguousarray((a * a).ravel())


class CalibrationKalmanFilter:
    """The calibration Kalman filter (see the module docstring). Settings only here.

    Parameters
    ----------
    misalignment_process_noise : float or array_like (3, 3)
        Random-walk density on each element of ``M`` (1/√s); 0: ``M`` constant.
    prior_sigma_b, prior_sigma_M : float
        1σ of the prior on ``b`` (rad/s, around 0) and on each element of ``M`` (around ``C_GS``).
    gate_nis : float or None
        Chi-square (3 dof) gate on the star innovations; None: no gate.
    screen : bool
        Pre-screen gross outliers (:func:`screen_star`).
    history_dt : float
        Spacing (s) of the recorded estimate history.
    cov_dt_max : float
        Longest time (s) without a covariance propagation (star gaps) and longest step.
    jacobian_window_s, detect_window_s, shrink_k : float
        The smoothed Jacobian rate (see the module docstring).
    """

    def __init__(self, *, misalignment_process_noise=0.0, prior_sigma_b=PRIOR_SIGMA_B,
                 prior_sigma_M=PRIOR_SIGMA_M, gate_nis=GATE_NIS, screen=True, history_dt=1.0,
                 cov_dt_max=1.0, jacobian_window_s=1.0, detect_window_s=10.0, shrink_k=4.0):
        store_settings(self, locals())

    def _run(self, inp: JointInput, cum, noise, use) -> FilterRun:
        g, t_s, q_meas, C_GS = inp.gyro, inp.t_s, inp.q_meas, inp.C_GS
        t_g = g.t
        Ns = t_s.size
        C_SG = C_GS.T
        t_mid = g.t_mid
        avg_w = _window_mean(t_g, cum, t_mid, self.jacobian_window_s)
        avg_d = _window_mean(t_g, cum, t_mid, self.detect_window_s)
        sig_d = np.sqrt((C_SG**2) @ _detect_noise(t_g, cum, noise.arw, self.detect_window_s) ** 2)
        thr2 = (self.shrink_k * np.maximum(sig_d, RATE_FLOOR)) ** 2
        R = np.maximum(noise.star_sigma, STAR_SIGMA_FLOOR) ** 2
        b = np.zeros(3)
        M = C_GS.copy()
        n = 21 if noise.gauss_markov else 15  # a random walk needs no state of its own here
        P = np.zeros((n, n))
        P[3:6, 3:6] = np.eye(3) * self.prior_sigma_b**2
        P[6:15, 6:15] = np.eye(9) * self.prior_sigma_M**2
        if n == 21:  # the Gauss-Markov term starts stationary; s = ∫ (b + g) dt starts known (0)
            P[18:21, 18:21] = np.eye(3) * noise.gm_sigma**2
        gs = np.zeros(8)
        q_pred, q_post, nu = np.empty((Ns, 4)), np.empty((Ns, 4)), np.empty((Ns, 3))
        nis, status = np.empty(Ns), np.empty(Ns, np.int8)
        span = max(float(t_g[-1] - t_g[0]), 0.0)
        H = int(min(Ns, span / self.history_dt + 3)) + 2
        hist_t, hist = np.empty(H), np.empty((H, _k.HIST_WIDTH))
        gate = np.inf if self.gate_nis is None else float(self.gate_nis)
        n_hist, n_reinit = _k.run_filter(
            t_g, g.data, g.increments, avg_w, avg_d, thr2, self.shrink_k**2, JACOBIAN_REL_FLOOR**2, t_s, q_meas,
            use, R, noise.arw, noise.rrw,
            _qm2(self.misalignment_process_noise), gate, float(self.cov_dt_max),
            float(self.history_dt), b, M, P, q_pred, q_post, nu, nis, status, hist_t, hist, float(noise.gm_tau),
            float(noise.gm_sigma), gs)
        return FilterRun(q_pred, q_post, nu, nis, status, b, M, 0.5 * (P + P.T), hist_t[:n_hist], hist[:n_hist],
                         int(n_reinit), R, gs if n == 21 else None)

    def fit(self, ds):
        """Run the filter on the :class:`~orbcal.telemetry.dataset.Dataset` ``ds``; returns
        self, with the :class:`CalibrationResult` in ``result_`` (and ``bias_G_``, ``M_``,
        ``covariance_``)."""
        inp = joint_input(ds)  # increments: the bridged interval rates (restart rows)
        g, t_s, q_meas, C_GS = inp.gyro, inp.t_s, inp.q_meas, inp.C_GS
        if g.t.size < 3:
            raise DatasetError(f"{ds.source or 'dataset'}: fewer than 3 gyro samples")
        cum = g.angle()
        spec = ds.spec
        if spec.star_sigma is not None and np.all(np.isfinite(spec.star_sigma)):  # noise-free data: floor 0
            spec = replace(spec, star_sigma=np.maximum(np.asarray(spec.star_sigma, float), STAR_SIGMA_FLOOR))
        noise = sensor_noise(ds, g, q_meas, spec=spec)
        passes = 0
        while True:
            passes += 1
            use = (screen_star(g.t, cum, t_s, q_meas, C_GS.T, noise.star_sigma, noise.arw) if self.screen
                   else np.ones(t_s.size, np.int8))
            res = self._run(inp, cum, noise, use)
            refined = None if passes >= 2 else self._refine_noise(res, noise, t_s, q_meas, g)
            if refined is None:
                break
            noise = refined
        if np.sum(res.status == StarStatus.ACCEPTED) < 10:
            raise DatasetError(f"{ds.source or 'dataset'}: fewer than 10 star samples accepted by the filter")
        self.result_ = self._result(ds, res, noise, passes)
        self.bias_G_, self.M_, self.covariance_ = self.result_.bias_G, self.result_.M, self.result_.covariance
        return self

    @staticmethod
    def _refine_noise(res: FilterRun, noise, t_s, q_meas, g):
        """Estimated noise levels from the first pass's residuals (the batch's helpers): the
        new :class:`~orbcal.calibration.joint.noise.SensorNoise` when they changed enough for
        a second pass, else None."""
        st = res.status.copy()
        st[st == StarStatus.SCREENED] = StarStatus.REJECTED
        changed = False
        if noise.source.get("star_sigma") == "estimated":
            sig = _n.star_sigma_from_residuals(t_s, q_meas, res.q_pred, res.q_post, st, noise.arw, g.dt_median,
                                               not g.increments)
            if sig is not None and np.max(np.abs(sig / noise.star_sigma - 1)) > 0.02:
                noise, changed = replace(noise, star_sigma=sig), True
        if noise.source.get("gyro_rrw") == "estimated":
            idx = np.flatnonzero(st >= StarStatus.ACCEPTED)
            span = float(t_s[idx[-1]] - t_s[idx[0]]) if idx.size > 1 else 0.0
            rrw, q, sq = _n.rrw_from_residuals(t_s, q_meas, res.q_pred, res.q_post, st, noise.star_sigma,
                                               noise.arw, span)
            noise = replace(noise, source={**noise.source, "gyro_rrw_fit": {"rrw_squared": q, "sigma": sq}})
            if rrw > 0:
                noise, changed = replace(noise, rrw=rrw), True
        return noise if changed else None

    def _result(self, ds, res: FilterRun, noise, passes):
        P = res.P
        b_out = res.b.copy()
        if res.gs is not None:  # the mean bias over the span, s/T, as truth.json holds it
            span = max(float(res.gs[7] - res.gs[6]), 1e-9)
            J = np.zeros((12, 21))
            J[0:3, 15:18] = np.eye(3) / span
            J[3:12, 6:15] = np.eye(9)
            cov = J @ P @ J.T
            b_out = res.gs[3:6] / span
        else:
            cov = P[3:, 3:].copy()
        sig = np.sqrt(np.diag(cov))
        status = res.status
        acc = status == StarStatus.ACCEPTED
        n_gate = int(np.sum(status == StarStatus.REJECTED))
        n_screen = int(np.sum(status == StarStatus.SCREENED))
        n_rej = n_gate + n_screen
        weak = undetermined(sig, prior_sigma(self.prior_sigma_b, self.prior_sigma_M))
        warnings = [w for w in (
            _w.weak_parameters("ekf", weak, self.prior_sigma_b, self.prior_sigma_M),
            _w.rejected_samples("ekf", n_rej,
                                f"{n_screen} by the pre-screen, {n_gate} by the NIS gate {self.gate_nis}"),
            _w.reinitialised("ekf", res.n_reinit),
            _w.estimated_noise("ekf", noise),
        ) if w]
        nu = res.nu[acc]
        nis_mean = float(np.mean(res.nis[acc])) if acc.any() else float("nan")
        if acc.sum() > 100 and not 0.5 < nis_mean / 3.0 < 2.0:
            warnings.append(f"ekf: mean NIS {nis_mean:.2f} (expected 3): the noise levels do not fit the data")
        h = res.hist
        hist = {"t": res.hist_t, "bias_G": h[:, 0:3], "M": h[:, 3:12].reshape(-1, 3, 3),
                "bias_sigma": h[:, 12:15], "M_sigma": h[:, 15:24].reshape(-1, 3, 3)}
        nan3 = [float("nan")] * 3
        diag = {
            "history": hist, "star_status": status, "rejected_star_samples": n_rej, "screened_star_samples": n_screen,
            "gated_star_samples": n_gate, "used_star_samples": int(acc.sum()),
            "reinitialisations": res.n_reinit, "nis_mean": nis_mean,
            "residual_rms_rad": np.sqrt(np.mean(nu**2, axis=0)).tolist() if acc.any() else nan3,
            "residual_rms_over_star_sigma": np.sqrt(np.mean(nu**2, axis=0) / res.R).tolist() if acc.any() else nan3,
            "noise": noise.as_dict(), "passes": passes,
            "prior": {"sigma_b": self.prior_sigma_b, "sigma_M": self.prior_sigma_M},
            "undetermined": [PARAMETER_NAMES[i] for i in np.flatnonzero(weak)],
            "misalignment_process_noise": np.asarray(self.misalignment_process_noise, float).tolist(),
            "attitude_sigma_rad": np.sqrt(np.diag(P)[:3]).tolist(),
        }
        if res.gs is not None:
            diag["bias_end_G"] = (res.b + res.gs[0:3]).tolist()
        return CalibrationResult("ekf", b_out, res.M.copy(), cov, ds.C_GS, warnings=warnings,
                                 diagnostics=diag)


def calibrate_ekf(ds, *, misalignment_process_noise=0.0, **settings) -> CalibrationResult:
    """The calibration Kalman filter's final estimate of ``ds``, method ``"ekf"``
    (``CalibrationKalmanFilter(**settings).fit(ds).result_``; see
    :class:`CalibrationKalmanFilter` for ``settings``)."""
    f = CalibrationKalmanFilter(misalignment_process_noise=misalignment_process_noise, **settings)
    return f.fit(ds).result_
