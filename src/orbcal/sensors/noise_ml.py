"""Maximum-likelihood identification of a Gauss-Markov bias with white rate and white phase
noise: the debiased Whittle likelihood of the gyro's rate periodogram.

The rate record of one gyro axis, sampled at Δ (s), is modelled as::

    y_k = μ + x_k + w_k + (u_k − u_{k−1})/Δ

with μ a constant (the bias; not estimated: the periodogram at f = 0 is left out), x a
first-order Gauss-Markov process sampled exactly (AR(1), φ = e^{−Δ/τ_c}, stationary σ), w
white rate noise of variance N²/Δ (N the ARW, rad/√s) and u white phase noise of variance
Q² (the quantisation's form, rad; the star tracker's noise in gyro minus star). Its
spectrum (two-sided, per Hz, ω = 2πfΔ) is::

    S(f) = σ² Δ (1 − φ²)/(1 − 2φ cos ω + φ²) + N² + (2Q²/Δ)(1 − cos ω)

the exact spectrum of the sampled process, aliasing included. The periodogram
``I_j = (Δ/L)|Σ_k y_k e^{−2πijk/L}|²`` of a segment of L samples has, at the Fourier
frequencies j = 1 … ⌊(L−1)/2⌋, the expectation ``E I_j`` of the same linear combination of
the terms' *expected periodograms* (the spectrum convolved with Fejér's kernel, the finite
record's leakage: Sykulski et al. 2019, "The debiased Whittle likelihood", Biometrika 106,
251–266), computed exactly from the terms' autocovariances
(:func:`orbcal.sensors.noise_whittle.expected_periodogram`).
The negative log-likelihood is Whittle's ``Σ_j log E I_j + I_j/E I_j`` over the frequencies
of every segment and axis. For a given τ_c it is minimised over the variances
``(σ², N²_a, Q²_a)`` (all ≥ 0) by Fisher scoring; τ_c by a log grid and Brent's method.
The covariance is the inverse of Whittle's Fisher information
``F_kl = Σ_j ∂_k E I_j ∂_l E I_j / E I_j²``.

Several axes are fitted jointly with σ and τ_c shared and N, Q per axis. No I/O here.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from orbcal.errors import DatasetError
from orbcal.sensors import noise_whittle as nw
from orbcal.sensors.noise_id import TermFit

__all__ = ["MIN_ML_SEGMENT", "LR_MIN", "TAU_C_MIN_SAMPLES", "GaussMarkovML", "fit_gauss_markov_ml",
           "fit_gauss_markov_ml_axes", "rate_segments", "progress_steps"]

MIN_ML_SEGMENT = 64  # samples: a shorter gap-free segment is left out of the likelihood
_DLOG_TAU = 1e-3  # relative step of the numerical ∂/∂ln τ_c
_EDGE = 0.05  # ln τ_c within this of a search bound: at the edge
# 2Δln L of the Gauss-Markov term over white noise alone that resolves it: on white noise
# (60 seeded 6 h records × 3 axes) its 98th percentile is 7.3, its maximum 8.5; τ_c is
# searched, so the χ²₁ quantiles do not apply
LR_MIN = 9.0
# τ_c is searched from this many sample intervals: a shorter correlation is high-frequency
# colour (a coarse quantiser's remainder, a filter), not a bias, and it trades with the ARW
TAU_C_MIN_SAMPLES = 10
_BRENT_STEPS = 16  # a guess at Brent's evaluations, for the progress (on a week: 12–15)


@dataclass(frozen=True)
class GaussMarkovML:
    """The maximum-likelihood fit of :func:`fit_gauss_markov_ml`.

    Attributes
    ----------
    sigma : TermFit
        The Gauss-Markov σ (rad/s): value ± 1σ, or a 2σ upper bound with the reason.
    tau_c, tau_c_sigma : float, float or None
        The correlation time (s) and its 1σ (None when unresolved).
    tau_c_bounds : (float, float)
        The τ_c range searched (s): from ``TAU_C_MIN_SAMPLES`` Δ to a fifth of the longest segment.
    arw, white_phase : list of TermFit
        N (rad/√s) and Q (rad) of each axis.
    neg_loglik : float
        Whittle's negative log-likelihood at the fit; ``n_freq`` the frequencies used.
    cov : ndarray, shape (p, p)
        Covariance of ``(σ², ln τ_c, N²_0, Q²_0, N²_1, …)`` (the variances' free ones; a
        variance at its zero bound has zero rows).
    resolved : bool
        σ resolved: σ_σ ≤ σ/2, τ_c not at a search bound, and ``lr_white ≥ LR_MIN``.
    lr_white : float
        ``2 Δln L`` of the fit over white noise alone (σ = 0).
    """

    sigma: TermFit
    tau_c: float
    tau_c_sigma: float | None
    tau_c_bounds: tuple
    arw: list
    white_phase: list
    neg_loglik: float
    n_freq: int
    cov: np.ndarray
    resolved: bool
    lr_white: float = math.nan
    method: str = "debiased Whittle likelihood of the rate periodogram (exact AR(1) + white + white phase)"

    def avar(self, tau, axis=0):
        """The fitted model's Allan variance at ``tau`` (s) for ``axis`` ((rad/s)²), for plots."""
        from orbcal.sensors.noise_id import gauss_markov_avar

        tau = np.asarray(tau, float)
        n = self.arw[axis].value or 0.0
        q = self.white_phase[axis].value or 0.0
        s = self.sigma.value or 0.0
        return n * n / tau + 3.0 * q * q / tau**2 + s * s * gauss_markov_avar(tau, self.tau_c)


def rate_segments(series):
    """The per-axis rate segments of a :class:`orbcal.sensors.noise_series.NoiseSeries`
    (phase records differenced), at least :data:`MIN_ML_SEGMENT` samples long.

    Returns
    -------
    segments : list of ndarray, each shape (L_i, 3)
        rad/s.
    dt : float
        s.
    """
    out = []
    for s in series.segments:
        r = np.diff(s, axis=0) / series.tau0 if series.data_type == "phase" else s
        if r.shape[0] >= MIN_ML_SEGMENT:
            out.append(np.asarray(r, float))
    return out, float(series.tau0)


class _Problem:
    """The periodograms ``I`` (n_axes, n) of every segment, and the bases that do not depend on
    τ_c (``bases``: those of another problem of the same segments)."""

    def __init__(self, I, lengths, dt, fit_phase, bases=None):
        self.I, self.lengths, self.dt, self.fit_phase = I, lengths, dt, fit_phase
        self.axes = list(range(I.shape[0]))
        self.L, self.u, self.g_phase = bases or (
            np.array(lengths, np.int64), np.concatenate([nw.fourier_u(L) for L in lengths]),  # 1 − cos ω_j
            np.concatenate([nw.expected_periodogram(L, dt, 1.0)[2] for L in lengths]))
        self.n = self.g_phase.size

    @classmethod
    def of(cls, segments, dt, axes, fit_phase, tick=lambda n: None):
        I = []
        for a in axes:  # ``tick(n)`` after the n-th axis's periodograms
            I.append(np.concatenate([nw.periodogram(s[:, a], dt) for s in segments]))
            tick(len(I))
        return cls(np.array(I), [s.shape[0] for s in segments], dt, fit_phase)

    def axis(self, k):
        """Axis ``k`` alone (its periodograms not recomputed)."""
        return _Problem(self.I[k:k + 1], self.lengths, self.dt, self.fit_phase, (self.L, self.u, self.g_phase))

    def g_gm(self, tau_c):
        out = np.empty(self.n)
        nw.gm_expected_periodogram(self.u, self.L, self.dt, float(tau_c), out)
        return out

    def n_lin(self):
        return 1 + len(self.axes) * (2 if self.fit_phase else 1)


def _score(prob, g, theta, n_iter=40, white_only=False):
    """Fisher scoring for the variances at one τ_c (θ ≥ 0; σ² = 0 held for ``white_only``);
    returns θ, −ln L, Fisher (of θ)."""
    theta = theta.copy()
    p = theta.size
    free = np.ones(p, bool)
    if white_only:
        theta[0], free[0] = 0.0, False
    G, F = np.zeros(p), np.zeros((p, p))
    nll = math.inf
    for it in range(n_iter):
        # −ln L (the logarithms, half the cost) only where it is returned: at the last
        # iteration, where no variance moves, and after the converged step
        if it == n_iter - 1:
            nll = nw.whittle_kernel(prob.I, g, prob.g_phase, theta, prob.fit_phase, G, F)
        else:
            nw.whittle_scores(prob.I, g, prob.g_phase, theta, prob.fit_phase, G, F)
        act = free & ~((theta <= 0) & (G > 0))  # a variance at 0 whose gradient pushes below stays
        if not act.any():
            if it < n_iter - 1:
                nll = nw.whittle_nll(prob.I, g, prob.g_phase, theta, prob.fit_phase)
            break
        step = np.zeros(p)
        step[act] = np.linalg.solve(F[np.ix_(act, act)], G[act])
        new = np.maximum(theta - step, 0.0)
        new[~act] = theta[~act]
        # converged when the step changes −ln L by under 1e-6 (its quadratic form)
        d = new - theta
        theta = new
        if float(d[act] @ F[np.ix_(act, act)] @ d[act]) < 2e-6:
            nll = nw.whittle_kernel(prob.I, g, prob.g_phase, theta, prob.fit_phase, G, F)
            break
    return theta, nll, F.copy()


def _start(prob, g):
    """A start for the scoring: N² from the upper half of the periodogram (median/ln 2 of
    exponential ordinates), σ² from the excess in the lowest 2 % of the frequencies."""
    theta = np.zeros(prob.n_lin())
    k, lo = max(prob.n // 2, 1), max(prob.n // 50, 1)
    n_idx = [1 + a * (2 if prob.fit_phase else 1) for a in range(len(prob.axes))]
    for a, j in enumerate(n_idx):
        theta[j] = float(np.median(prob.I[a][k:]) / math.log(2.0))
    excess = np.mean([np.mean(prob.I[a][:lo]) - theta[j] for a, j in enumerate(n_idx)])
    gl = max(float(np.mean(g[:lo])), 1e-300)
    theta[0] = max(excess / gl, 1e-3 * float(np.mean(theta[n_idx])) / gl)
    return theta


def progress_steps(n_grid=16):
    """The progress steps of one fit (``progress(done, total)`` of :func:`fit_gauss_markov_ml`):
    a τ_c on the grid or of Brent's method each (Brent's are a guess), then one."""
    return n_grid + _BRENT_STEPS + 1


def _segments(segments, dt, axes):
    """The segments of :data:`MIN_ML_SEGMENT` or more samples as (L, n_axes) arrays, checked."""
    segs = [np.asarray(s, float) for s in segments if np.asarray(s).shape[0] >= MIN_ML_SEGMENT]
    segs = [s[:, None] if s.ndim == 1 else s for s in segs]
    if segs and any(not np.any(np.diff(s[:, a]) != 0) for s in segs for a in axes):
        raise DatasetError("Gauss-Markov likelihood: a constant record (no noise to fit)")
    if not segs:
        raise DatasetError(f"Gauss-Markov likelihood: no gap-free segment of {MIN_ML_SEGMENT} or more samples")
    L_max = max(s.shape[0] for s in segs)
    if L_max * dt / 5.0 <= TAU_C_MIN_SAMPLES * dt * 1.5:  # the τ_c search range of _fit: too narrow
        raise DatasetError(f"Gauss-Markov likelihood: the longest segment ({L_max} samples) is too short")
    return segs


def fit_gauss_markov_ml(segments, dt, *, axes=(0, 1, 2), fit_phase=True, n_grid=16, lr_min=LR_MIN, progress=None):
    """Maximum-likelihood Gauss-Markov σ, τ_c with per-axis ARW and white phase.

    Parameters
    ----------
    segments : sequence of ndarray, each shape (L_i, n_axes)
        Gap-free rate records (rad/s), sampled at ``dt``; segments shorter than
        :data:`MIN_ML_SEGMENT` are left out (:func:`rate_segments`).
    dt : float
        Sample interval Δ (s).
    axes : sequence of int
        The columns fitted jointly (σ and τ_c shared; N and Q per axis).
    fit_phase : bool
        Also fit a white phase term Q per axis.
    n_grid : int
        Points of the log grid of τ_c before Brent's method refines the best.
    lr_min : float
        The least ``2Δln L`` over white noise alone that resolves σ (default :data:`LR_MIN`).
    progress : callable ``(done, total)``, optional
        Called after each τ_c the likelihood is profiled at, in :func:`progress_steps` steps.

    Returns
    -------
    GaussMarkovML
        A σ with ``sigma_σ > σ/2``, a τ_c at a bound of its search range, or a likelihood
        gain over white noise alone under :data:`LR_MIN` is unresolved: a
        2σ upper bound (the largest ``σ² + 2 sd(σ²)`` over the τ_c whose profile likelihood
        is within Δ(−ln L) = 2 of the best) and the reason, never a made-up value.
    """
    axes = tuple(axes)
    segs = _segments(segments, dt, axes)
    return _fit(_Problem.of(segs, dt, axes, fit_phase), n_grid, lr_min, progress)


def fit_gauss_markov_ml_axes(segments, dt, *, fit_phase=True, n_grid=16, lr_min=LR_MIN, progress=None):
    """:func:`fit_gauss_markov_ml` of the three axes jointly, then of each alone (``axes=(0,)``),
    from one set of periodograms; arguments as there, ``segments`` shape (L_i, 3) and
    ``progress(done, total)`` over the periodograms and the four fits.

    Yields
    ------
    GaussMarkovML
        The joint fit, then those of x, y and z, each when it is done (an error in one leaves
        those before it).
    """
    segs = _segments(segments, dt, (0, 1, 2))
    per, total = progress_steps(n_grid), 3 + 4 * progress_steps(n_grid)  # the periodograms: 3 steps
    prob = _Problem.of(segs, dt, (0, 1, 2), fit_phase, tick=lambda n: progress and progress(n, total))
    for k in range(4):
        part = None if progress is None else (lambda done, _, k=k: progress(3 + k * per + done, total))
        yield _fit(prob if k == 0 else prob.axis(k - 1), n_grid, lr_min, part)


def _fit(prob, n_grid, lr_min, progress):
    """:func:`fit_gauss_markov_ml` of a :class:`_Problem`."""
    dt, axes, fit_phase = prob.dt, prob.axes, prob.fit_phase
    bounds = (TAU_C_MIN_SAMPLES * dt, max(prob.lengths) * dt / 5.0)
    steps = progress_steps(n_grid)
    cache = {}

    def profile(log_tau):
        g = prob.g_gm(math.exp(log_tau))
        near = min(cache, key=lambda x: abs(x - log_tau)) if cache else None
        th, nll, _ = _score(prob, g, _start(prob, g) if near is None else cache[near][0])
        cache[log_tau] = (th, nll)
        if progress is not None:
            progress(min(len(cache), steps - 1), steps)
        return nll

    lt = np.linspace(math.log(bounds[0]), math.log(bounds[1]), n_grid)
    prof = np.array([profile(x) for x in lt])
    i = int(np.argmin(prof))
    lo_b, hi_b = lt[max(i - 1, 0)], lt[min(i + 1, n_grid - 1)]
    if hi_b > lo_b:
        r = minimize_scalar(profile, bounds=(lo_b, hi_b), method="bounded", options={"xatol": 1e-4})
        best = float(r.x) if r.fun <= prof[i] else float(lt[i])
    else:
        best = float(lt[i])
    theta, nll = cache[best] if best in cache else (None, None)
    if theta is None:
        profile(best)
        theta, nll = cache[best]
    tau_c = math.exp(best)
    g = prob.g_gm(tau_c)
    cov = _covariance(prob, theta, tau_c, g)
    nll_white = _score(prob, g, theta, white_only=True)[1]
    lr = 2.0 * (nll_white - nll)  # the likelihood-ratio statistic against no Gauss-Markov term
    at_edge = best - math.log(bounds[0]) < _EDGE or math.log(bounds[1]) - best < _EDGE
    s2, sd_s2 = theta[0], math.sqrt(max(cov[0, 0], 0.0))
    sigma = math.sqrt(s2)
    sd_sigma = sd_s2 / (2.0 * sigma) if sigma > 0 else math.inf
    resolved = bool(sigma > 0 and np.isfinite(sd_sigma) and sd_sigma <= 0.5 * sigma and not at_edge
                    and lr >= lr_min)
    if resolved:
        sig = TermFit("GM", sigma, sd_sigma, None, None)
        tau_sd = tau_c * math.sqrt(max(cov[1, 1], 0.0))
    else:
        upper = _upper_bound(prob, lt, prof, nll, cache)
        if at_edge:
            why = (f"τ_c at the edge of what the record resolves ({tau_c:.3g} s, searched "
                   f"{bounds[0]:.3g}–{bounds[1]:.3g} s: too short a record, or high-frequency colour)")
        elif sigma <= 0:
            why = "σ at the zero bound"
        elif lr < lr_min:
            why = f"the Gauss-Markov term raises 2 ln L by {lr:.2g} < {lr_min:g} over white noise alone"
        else:
            why = f"σ = {sigma:.3g} ± {sd_sigma:.3g} rad/s: its 1σ is more than half the value"
        sig = TermFit("GM", None, None, upper, f"not resolved by the data ({why}); 2σ upper bound over the "
                                                 "τ_c the likelihood allows")
        tau_sd = None
    arw, phase = [], []
    for a in range(len(axes)):
        k = 1 + a * (2 if fit_phase else 1)
        arw.append(_term("N", theta[k], cov[k + 1, k + 1]))
        phase.append(_term("Q", theta[k + 1], cov[k + 2, k + 2]) if fit_phase
                     else TermFit("Q", None, None, 0.0, "not fitted"))
    if progress is not None:
        progress(steps, steps)
    return GaussMarkovML(sigma=sig, tau_c=tau_c, tau_c_sigma=tau_sd, tau_c_bounds=bounds, arw=arw,
                         white_phase=phase, neg_loglik=float(nll), n_freq=prob.n * len(axes), cov=cov,
                         resolved=resolved, lr_white=float(lr))


def _term(name, v2, var2):
    sd = math.sqrt(max(var2, 0.0))
    if v2 > 0 and v2 > 2.0 * sd:
        v = math.sqrt(v2)
        return TermFit(name, v, sd / (2.0 * v), None, None)
    why = "at the zero bound" if v2 <= 0 else f"its square {v2:.3g} ± {sd:.3g} is under 2σ"
    return TermFit(name, None, None, math.sqrt(max(v2, 0.0) + 2.0 * sd), f"not resolved ({why}); 2σ upper bound")


def _covariance(prob, theta, tau_c, g):
    """Inverse Whittle Fisher information of (σ², ln τ_c, N²_0, Q²_0, …): the kernel's
    Fisher in θ, bordered by the ∂E I/∂ln τ_c = σ² ∂g/∂ln τ_c row; variances at 0 are fixed.
    ``g`` is ``prob.g_gm(tau_c)`` (the caller's, not computed again)."""
    dg = theta[0] * (prob.g_gm(tau_c * (1 + _DLOG_TAU)) - prob.g_gm(tau_c * (1 - _DLOG_TAU))) / (2.0 * _DLOG_TAU)
    p = theta.size + 1
    F = nw.whittle_fisher_log_tau(prob.I, g, dg, prob.g_phase, theta, prob.fit_phase)
    free = np.ones(p, bool)
    free[2:] = theta[1:] > 0
    if theta[0] <= 0:
        free[:2] = False
    cov = np.zeros((p, p))
    if free.any():
        try:
            cov[np.ix_(free, free)] = np.linalg.inv(F[np.ix_(free, free)])
        except np.linalg.LinAlgError:
            cov[np.ix_(free, free)] = np.inf
    return cov


def _upper_bound(prob, lt, prof, nll_min, cache):
    """max over the τ_c grid with profile −ln L within 2 of the minimum of √(σ² + 2 sd(σ²)),
    sd from the Fisher information of the variances at that τ_c."""
    best = 0.0
    ok = [x for x, v in zip(lt, prof, strict=True) if v <= min(nll_min, prof.min()) + 2.0]
    for x in ok:
        th, _ = cache[x]
        g = prob.g_gm(math.exp(x))
        F = np.zeros((th.size, th.size))
        nw.whittle_scores(prob.I, g, prob.g_phase, th, prob.fit_phase, np.zeros(th.size), F)
        free = np.ones(th.size, bool)
        free[1:] = th[1:] > 0
        try:
            var = np.linalg.inv(F[np.ix_(free, free)])[0, 0]
        except np.linalg.LinAlgError:
            continue
        best = max(best, th[0] + 2.0 * math.sqrt(max(var, 0.0)))
    return math.sqrt(best)
