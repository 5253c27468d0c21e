"""Batch calibration: the maximum-likelihood ``b`` and ``M`` from all the data.

The model (``../shared/interface.md``): ``ω*_G = M ω_S + b + n_v`` (ARW σ_v, and, when
``gyro_rrw > 0``, a random-walk bias of σ_u), ``q_IS,meas = q_IS ⊗ exp(δξ)`` with
``δξ ~ N(0, diag(star_sigma²))`` in S. The attitude history is a nuisance.

Gauss-Newton by iterated linearisation: each pass integrates the gyro corrected with the
current ``(b̄, M̄)`` and runs the 15-state linearised filter (``_batch_kernels``) along it,
folding the attitude error into the trajectory at every star sample; the parameter errors
stay relative to ``(b̄, M̄)`` for the whole pass, so the filter's final estimate of them
(which, for constant states, equals the smoothed one) is the Gauss-Newton step and its
final covariance the formal covariance. With a random-walk bias the state carries
``s = ∫ b dt`` and the reported bias is the mean over the span, ``s(T)/T``, with its σ.
With a Gauss-Markov bias stated in ``meta.json`` (``gyro_bias_instability``, ``…_tau_s``) the
bias is ``b + g``, ``g`` first-order Markov, 21 states with ``s = ∫ (b + g) dt``.

The ``δM`` Jacobian uses the *estimated true* rate, not the noisy measured one
(``joint.rates``): the filtered rate of the previous pass, averaged over a second, with
every component shrunk to zero where it is not significant. Linearising on the raw gyro
rate would make the gyro's own angle random walk look like information about ``M`` (an
errors-in-variables effect): holds would then "determine" columns of ``M`` they cannot.

Prior (documented, weak): ``b ~ N(0, PRIOR_SIGMA_B²)``, ``M ~ N(C_GS, PRIOR_SIGMA_M²)`` per
element. Unobservable parameters come out near the prior with its σ, and a warning.
Star samples whose innovation fails a chi-square gate (``GATE_NIS``, 3 dof) are rejected
and counted. See ``docs/batch.md``.
"""

from dataclasses import dataclass, replace

import numpy as np

from orbcal.attitude.quaternion import qconj, qmul, quat_log
from orbcal.calibration.joint import _batch_kernels as _k
from orbcal.calibration.joint import messages as _w
from orbcal.calibration.joint import noise as _n
from orbcal.calibration.joint import rates as _r
from orbcal.calibration.joint.inputs import JointInput, joint_input
from orbcal.calibration.joint.noise import SensorNoise, sensor_noise
from orbcal.calibration.joint.parameters import (
    PARAMETER_NAMES,
    PRIOR_LIMITED,
    PRIOR_SIGMA_B,
    PRIOR_SIGMA_M,
    prior_sigma,
    undetermined,
)
from orbcal.calibration.joint.status import ACCEPTED, GATE_NIS, INIT, REJECTED
from orbcal.calibration.result import CalibrationResult
from orbcal.errors import DatasetError
from orbcal.estimation.robust import robust_sigma

__all__ = ["BatchCalibrator", "calibrate_batch", "SensorNoise", "sensor_noise", "PRIOR_SIGMA_B", "PRIOR_SIGMA_M",
           "GATE_NIS", "PARAMETER_NAMES", "PRIOR_LIMITED"]


@dataclass(frozen=True)
class Linearisation:
    """What a pass leaves for the next one's Jacobian rate: the corrected mid-interval rate
    ``w_mid`` (Ng−1, 3, rad/s in S), the folded attitude corrections ``resets`` (Ns, 3, rad)
    and the sample ``status`` (Ns,). The triad batch keeps no ``w_mid`` (None) but the
    correction it came from, ``b_G`` (3,) and ``Minv`` (3, 3): the rate is recomputed from
    the gyro inside the kernel (``_batch_kernels.filtered_cumulative``), bit for bit."""

    w_mid: np.ndarray | None
    resets: np.ndarray
    status: np.ndarray
    b_G: np.ndarray | None = None
    Minv: np.ndarray | None = None


@dataclass(frozen=True)
class Screen:
    """The pre-screen: ``use`` (Ns,) int8 (0: skip in the first pass), the starting sample
    ``j0`` and the number of samples before it that disagree with it (``lost``)."""

    use: np.ndarray
    j0: int
    lost: int


@dataclass(frozen=True)
class PassOutputs:
    """What every filter pass (the triad's and the unit's) gives per star sample (Ns):
    ``q_pred``, ``q_post`` (4, the attitude before and after the update), ``resets`` (3, rad),
    ``nu`` (3, rad), ``S`` (3, rad², diag of the innovation covariance), ``nis``, ``status``;
    ``n_reinit``: attitude restarts."""

    q_pred: np.ndarray
    q_post: np.ndarray
    resets: np.ndarray
    nu: np.ndarray
    S: np.ndarray
    nis: np.ndarray
    status: np.ndarray
    n_reinit: int


def pass_arrays(Ns, n):
    """The kernels' empty out-params of one pass: ``q_pred``, ``q_post`` (Ns, 4), ``resets``, ``nu``,
    ``S`` (Ns, 3), ``nis`` (Ns,), ``status`` (Ns,) int8, the state ``x`` (n,) and ``P`` (n, n)."""
    return (np.empty((Ns, 4)), np.empty((Ns, 4)), np.empty((Ns, 3)), np.empty((Ns, 3)), np.empty((Ns, 3)),
            np.empty(Ns), np.empty(Ns, np.int8), np.empty(n), np.empty((n, n)))


def accepted_span(t_s, status):
    """The span (s) of the accepted star samples; fewer than 10 accepted is a :class:`DatasetError`."""
    idx = np.flatnonzero(status >= ACCEPTED)
    if idx.size < 10:
        raise DatasetError("batch calibration: fewer than 10 star samples inside the gyro coverage")
    return float(t_s[idx[-1]] - t_s[idx[0]])


@dataclass(frozen=True)
class PassResult(PassOutputs):
    """One pass of the linearised filter (``_batch_kernels.filter_pass``'s outputs): the
    :class:`PassOutputs` and ``b_G`` (3,), ``Minv`` (3, 3): the gyro correction ``M⁻¹(ω* − b)``
    it integrated with. With the covariance: ``dp`` (12, the Gauss-Newton step of
    ``[b, vec M]``), ``cov`` (12, 12), the final state ``x`` and covariance ``P`` (n, n×n) and
    the ``span`` (s) of the processed samples; None otherwise."""

    b_G: np.ndarray
    Minv: np.ndarray
    dp: np.ndarray | None = None
    cov: np.ndarray | None = None
    x: np.ndarray | None = None
    P: np.ndarray | None = None
    span: float | None = None

    def linearisation(self) -> Linearisation:
        return Linearisation(None, self.resets, self.status, self.b_G, self.Minv)


@dataclass(frozen=True)
class GaussNewtonResult:
    """The Gauss-Newton iterations of one noise stage: the estimate ``b`` (3, rad/s), ``M``
    (3, 3), the last pass, its linearisation for the next and whether it converged."""

    b: np.ndarray
    M: np.ndarray
    last: PassResult
    prev: Linearisation
    converged: bool


_jacobian_rates = _r.jacobian_rates  # the unit filter's entry (``joint.unit``)


def _star_against_gyro(res: PassResult, q_meas, idx, chunk=1 << 16):
    """``r[u] = log(D_u⁻¹ ⊗ q_meas[idx[u]]⁻¹ ⊗ q_meas[idx[u+1]])`` (rad, (m−1, 3)), ``D_u`` the
    gyro's rotation between the samples ``idx[u]`` and ``idx[u+1]``: row by row, in chunks (a
    week's quaternion temporaries would be ten arrays of 100 MB)."""
    r = np.empty((max(idx.size - 1, 0), 3))
    for a in range(0, r.shape[0], chunk):
        e = min(a + chunk, r.shape[0])
        i0, i1 = idx[a:e], idx[a + 1:e + 1]
        D = qmul(qconj(res.q_post[i0]), res.q_pred[i1])
        r[a:e] = quat_log(qmul(qconj(D), qmul(qconj(q_meas[i0]), q_meas[i1])))
    return r


def screen_suspects(e, star_sigma, n, k):
    """The pre-screen's test on ``n`` consecutive star samples: ``e`` (n−2, 3, rad) the
    differenced star-against-gyro rotations; ``(sus (n,) bool, s (3,) rad)``, the samples of a
    difference beyond ``k`` robust σ ``s`` (at least a tenth of ``star_sigma``), ``e[u]``
    involving samples ``u, u+1, u+2``. The triad's and the unit's (``unit_batch._screen``)."""
    s = np.maximum(robust_sigma(e), 0.1 * star_sigma)
    bad = np.any(np.abs(e) > k * s, axis=1)
    sus = np.zeros(n, bool)
    sus[:-2] |= bad
    sus[1:-1] |= bad
    sus[2:] |= bad
    return sus, s


class BatchCalibrator:
    """Joint maximum-likelihood calibration of ``b`` and ``M`` (see the module docstring).

    Parameters
    ----------
    prior_sigma_b : float
        1σ of the bias prior (rad/s), centred on 0.
    prior_sigma_M : float
        1σ of each element of ``M`` around the nominal ``C_GS``.
    gate_nis : float
        Chi-square (3 dof) gate on the star innovations; ``None`` switches gating off.
    max_iterations : int
        Gauss-Newton passes per noise stage.
    tol_sigma : float
        Converged when every parameter's step is below this fraction of its σ.
    estimate_latency : bool
        Also estimate the tracker latency τ (``star_latency_s`` of ``meta.json`` its prior).
    progress : callable ``(passes_done, passes)``, optional
        Told after each pass over the data (a plain triad); ``passes`` is one more than
        done until the estimate has converged.

    A dataset that is no plain triad (N ≠ 3 gyros, a channel missing in some rows, several
    tracker heads) or ``estimate_latency=True`` is calibrated by the general unit filter
    (:func:`orbcal.calibration.joint.unit_batch.fit_unit`, same settings); a plain triad by the
    code below, whose numbers are those of before.
    """

    def __init__(self, *, prior_sigma_b=PRIOR_SIGMA_B, prior_sigma_M=PRIOR_SIGMA_M, gate_nis=GATE_NIS,
                 max_iterations=12, tol_sigma=1e-2, estimate_latency=False, progress=None):
        self.prior_sigma_b = prior_sigma_b
        self.prior_sigma_M = prior_sigma_M
        self.gate_nis = gate_nis
        self.max_iterations = max_iterations
        self.tol_sigma = tol_sigma
        self.estimate_latency = estimate_latency
        self.progress = progress

    def _tell(self, final=False):
        self._passes = getattr(self, "_passes", 0) + (0 if final else 1)
        if self.progress is not None:
            self.progress(self._passes, self._passes + (0 if final else 1))

    # -- one pass ----------------------------------------------------------------------
    def _pass(self, inp: JointInput, noise, b, M, prev, screen=None, gate=None, cov=True) -> PassResult:
        g, t_s = inp.gyro, inp.t_s
        n = noise.n_states
        Minv = np.linalg.inv(M)
        b = np.ascontiguousarray(b, dtype=float)
        # the Jacobian rate only enters the covariance (unused by a cov=False pass)
        w_j = _r.gyro_jacobian_rates(g, t_s, b, Minv, prev) if cov else np.zeros((0, 3))
        x0 = np.zeros(n)
        x0[3:6] = -b
        x0[6:15] = (inp.C_GS - M).ravel()
        P0 = np.zeros((n, n))
        P0[3:6, 3:6] = np.eye(3) * self.prior_sigma_b**2
        P0[6:15, 6:15] = np.eye(9) * self.prior_sigma_M**2
        if n == 21:  # the Gauss-Markov term starts stationary
            P0[18:21, 18:21] = np.eye(3) * noise.gm_sigma**2
        Ns = t_s.size
        q_pred, q_post, resets, nu, S, nis, status, x, P = pass_arrays(Ns, n)
        use, j0 = (np.ones(Ns, np.int8), 0) if screen is None else screen
        if gate is None:
            gate = np.inf if self.gate_nis is None else float(self.gate_nis)
        data, off = _r.gyro_layout(g)
        n_reinit = _k.filter_pass_gyro(g.t, data, off, b, w_j, t_s, inp.q_meas, use, j0, Minv, noise.arw, noise.rrw,
                                       noise.gm_tau, noise.gm_sigma, noise.star_sigma**2, gate, np.isfinite(gate),
                                       True, cov, x0, P0, n, q_pred, q_post, resets, nu, S, nis, status, x, P)
        del w_j
        self._tell()
        span = accepted_span(t_s, status)
        res = PassResult(q_pred, q_post, resets, nu, S, nis, status, int(n_reinit), b, Minv)
        if not cov:
            return res
        J = np.zeros((12, n))  # [b or mean b, vec M] from the state
        if n >= 18:
            J[0:3, 15:18] = np.eye(3) / span
        else:
            J[0:3, 3:6] = np.eye(3)
        J[3:12, 6:15] = np.eye(9)
        return replace(res, dp=J @ x, cov=J @ P @ J.T, x=x, P=P, span=span)

    def _screen(self, inp: JointInput, noise, b, M, k=10.0) -> Screen:
        """Pre-screen gross outliers (for the first pass and the starting sample): the
        star-to-star rotation against the gyro's, differenced; the samples of a difference
        beyond ``k`` robust σ are skipped."""
        t_s, q_meas = inp.t_s, inp.q_meas
        res = self._pass(inp, noise, b, M, None, gate=np.inf, cov=False)
        idx = np.flatnonzero(res.status >= ACCEPTED)
        r = _star_against_gyro(res, q_meas, idx)
        e = r[1:] - r[:-1]  # the slow drift of wrong parameters cancels; an outlier shows
        sus, s = screen_suspects(e, noise.star_sigma, idx.size, k)
        use = np.ones(t_s.size, np.int8)
        use[idx[sus]] = 0
        good = idx[~sus]
        j0 = int(good[0]) if good.size else 0
        # samples before the start: outliers if inconsistent with the start sample
        m0 = int(np.searchsorted(idx, j0))
        lost = 0
        if m0 > 0:
            Pi = np.empty((m0 + 1, 4))  # gyro-only attitude along idx[:m0+1], from idx[0]
            Pi[0] = (1.0, 0.0, 0.0, 0.0)
            for u in range(1, m0 + 1):
                Pi[u] = qmul(Pi[u - 1], qmul(qconj(res.q_post[idx[u - 1]]), res.q_pred[idx[u]]))
            G = qmul(qconj(Pi[:m0]), Pi[m0])
            rr = quat_log(qmul(qconj(G), qmul(qconj(q_meas[idx[:m0]]), q_meas[j0])))
            lost = int(np.sum(np.any(np.abs(rr) > k * s, axis=1)))
        return Screen(use, j0, lost)

    def _gauss_newton(self, inp, noise, b, M, prev, log, screen: Screen) -> GaussNewtonResult:
        res = None
        for _ in range(self.max_iterations):
            res = None  # the last pass's arrays go before the next pass makes its own (prev keeps what it needs)
            if prev is None:  # the first pass: screened, and a loose gate (far from the solution)
                gate = np.inf if self.gate_nis is None else 100.0 * self.gate_nis
                res = self._pass(inp, noise, b, M, prev, screen=(screen.use, screen.j0), gate=gate)
            else:
                res = self._pass(inp, noise, b, M, prev, screen=(np.ones(inp.t_s.size, np.int8), screen.j0))
            dp = res.dp
            sig = np.sqrt(np.diag(res.cov))
            b = b + dp[:3]
            M = M + dp[3:].reshape(3, 3)
            step = float(np.max(np.abs(dp) / sig))
            log.append(step)
            converged = step < self.tol_sigma and prev is not None
            prev = res.linearisation()
            if converged:
                return GaussNewtonResult(b, M, res, prev, True)
        return GaussNewtonResult(b, M, res, prev, False)

    # -- the estimator -------------------------------------------------------------------
    def fit(self, ds):
        """Calibrate from the :class:`~orbcal.telemetry.dataset.Dataset` ``ds``; returns self,
        with the :class:`CalibrationResult` in ``result_`` (and ``bias_G_``, ``M_``,
        ``covariance_``)."""
        from orbcal.calibration.joint.unit import is_plain_triad
        from orbcal.calibration.joint.unit_batch import fit_unit

        self._passes = 0
        if not is_plain_triad(ds, self.estimate_latency):
            self.result_ = fit_unit(ds, estimate_latency=self.estimate_latency, prior_sigma_b=self.prior_sigma_b,
                                    prior_sigma_M=self.prior_sigma_M, gate_nis=self.gate_nis,
                                    max_iterations=self.max_iterations, tol_sigma=self.tol_sigma)
            self.bias_G_, self.M_, self.covariance_ = self.result_.bias_G, self.result_.M, self.result_.covariance
            return self
        inp = joint_input(ds)
        g = inp.gyro
        if g.t.size < 3:
            raise DatasetError(f"{ds.source or 'dataset'}: fewer than 3 gyro samples")
        t_s, q_meas = inp.t_s, inp.q_meas
        noise = sensor_noise(ds, g, q_meas)
        dt_g = g.dt_median
        b, M = np.zeros(3), inp.C_GS.copy()
        prev, log, stages = None, [], 0
        estimate_star = noise.source["star_sigma"] == "estimated"
        estimate_rrw = noise.source["gyro_rrw"] == "estimated"
        while True:
            stages += 1
            if prev is None:
                screen = self._screen(inp, noise, b, M)
            gn = self._gauss_newton(inp, noise, b, M, prev, log, screen)
            b, M, res, prev, converged = gn.b, gn.M, gn.last, gn.prev, gn.converged
            if stages >= 3 or not (estimate_star or estimate_rrw):
                break
            changed = False
            if estimate_star:
                sig = _n.star_sigma_from_residuals(t_s, q_meas, res.q_pred, res.q_post, res.status,
                                                   noise.arw, dt_g, g.kind == "rate")
                if sig is not None and np.max(np.abs(sig / noise.star_sigma - 1)) > 0.02:
                    noise, changed = replace(noise, star_sigma=sig), True
            if estimate_rrw and stages == 1:
                rrw, q, sq = _n.rrw_from_residuals(t_s, q_meas, res.q_pred, res.q_post, res.status,
                                                   noise.star_sigma, noise.arw, res.span)
                noise = replace(noise, source={**noise.source, "gyro_rrw_fit": {"rrw_squared": q, "sigma": sq}})
                if rrw > 0:
                    noise, changed = replace(noise, rrw=rrw), True
            if not changed:
                break
        self.result_ = self._result(ds, b, M, res, noise, log, converged, screen.lost)
        self._tell(final=True)
        self.bias_G_, self.M_, self.covariance_ = self.result_.bias_G, self.result_.M, self.result_.covariance
        return self

    def _result(self, ds, b, M, res: PassResult, noise, log, converged, lost):
        cov = res.cov
        sig = np.sqrt(np.diag(cov))
        status = res.status
        acc = status == ACCEPTED
        n_rej = int(np.sum(status == REJECTED)) + lost
        weak = undetermined(sig, prior_sigma(self.prior_sigma_b, self.prior_sigma_M))
        warnings = [w for w in (
            _w.weak_parameters("batch", weak, self.prior_sigma_b, self.prior_sigma_M),
            _w.rejected_samples("batch", n_rej, f"NIS > {self.gate_nis:g}"),
            _w.reinitialised("batch", res.n_reinit),
            None if converged else f"batch: not converged in {self.max_iterations} iterations (last step "
                                   f"{log[-1]:.2g} σ)",
            _w.estimated_noise("batch", noise),
        ) if w]
        nu, S = res.nu[acc], res.S[acc]
        nan3 = [float("nan")] * 3
        nis_mean = float(np.mean(res.nis[acc])) if acc.any() else float("nan")
        if acc.sum() > 100 and not 0.5 < nis_mean / 3.0 < 2.0:
            warnings.append(f"batch: mean NIS {nis_mean:.2f} (expected 3): the noise levels do not fit "
                            "the data")
        diag = {
            "iterations": len(log), "steps_sigma": log, "converged": converged,
            "rejected_star_samples": n_rej, "used_star_samples": int(acc.sum() + np.sum(status == INIT)),
            "reinitialisations": res.n_reinit,
            "residual_rms_rad": np.sqrt(np.mean(nu**2, axis=0)).tolist() if acc.any() else nan3,
            "normalised_residual_rms": np.sqrt(np.mean(nu**2 / S, axis=0)).tolist() if acc.any() else nan3,
            "nis_mean": nis_mean, "noise": noise.as_dict(), "jacobian_window_s": _r.WINDOW_S,
            "prior": {"sigma_b": self.prior_sigma_b, "sigma_M": self.prior_sigma_M},
            "undetermined": [PARAMETER_NAMES[i] for i in np.flatnonzero(weak)],
            "span_s": res.span,
        }
        if res.x.size == 21:
            diag["bias_end_G"] = (b - res.dp[:3] + res.x[3:6] + res.x[18:21]).tolist()
        elif noise.rrw > 0:
            diag["bias_end_G"] = (b - res.dp[:3] + res.x[3:6]).tolist()
        return CalibrationResult("batch", b, M, cov, ds.C_GS, warnings=warnings, diagnostics=diag)


def calibrate_batch(ds, **settings) -> CalibrationResult:
    """``BatchCalibrator(**settings).fit(ds).result_``: the batch calibration of ``ds``."""
    return BatchCalibrator(**settings).fit(ds).result_
