"""The batch calibration of a general gyro unit, several tracker heads and the latency.

Gauss-Newton by iterated linearisation, as the triad's (``docs/batch.md``): each pass runs the
unit filter (:func:`~orbcal.calibration.joint.unit.run_pass`) along the gyro-integrated
attitude at the current ``(b, M, α, τ)``, adds the gyros' parity information
(:func:`~orbcal.calibration.joint.unit.parity_information`, N > 3), and steps by the result;
converged when every step of a determined parameter is below ``tol_sigma`` of its σ. For N > 3 the calibrated ``M``
and ``b`` then give the parity residual and its fault detection
(:mod:`~orbcal.calibration.joint.parity`): a fault is a warning with its time and channel.

As the triad's: gross star outliers are pre-screened per head before the first pass
(:func:`_screen`), and where ``meta.json`` is silent each head's star σ and the RRW are
re-estimated from the residuals and the passes run again (:func:`_noise_stages`).
"""

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from orbcal.attitude.quaternion import quat_log
from orbcal.calibration.joint import _unit_prep as _p
from orbcal.calibration.joint.batch import screen_suspects
from orbcal.calibration.joint.parameters import (
    PRIOR_LIMITED,
    PRIOR_SIGMA_B,
    PRIOR_SIGMA_M,
    hold_undetermined,
    undetermined,
)
from orbcal.calibration.joint.status import ACCEPTED, INIT, REJECTED
from orbcal.calibration.joint.unit import (
    UnitPass,
    _combine,
    _head_frames,
    head_measurements,
    parity_information,
    run_pass,
    unit_model,
    unit_parameter_names,
    unit_prior,
)
from orbcal.calibration.joint.unit_faults import (
    fit_leaving_out,
    note_left_out,
    parity_outputs,
    rateless,
    rateless_warning,
)
from orbcal.calibration.joint.unit_noise import Residuals, _chain, noise_stages
from orbcal.calibration.result import CalibrationResult

__all__ = ["fit_unit"]


def fit_unit(ds, *, estimate_latency=False, prior_sigma_b=PRIOR_SIGMA_B, prior_sigma_M=PRIOR_SIGMA_M,
             gate_nis=30.0, max_iterations=12, tol_sigma=1e-2, method="batch") -> CalibrationResult:
    """Calibrate a general unit (the module docstring); the :class:`CalibrationResult` with
    ``b`` (N), ``M`` (N×3), their (4N)×(4N) covariance, ``star_heads`` and the latency."""
    um = unit_model(ds)
    N, K = um.N, um.K
    prior = unit_prior(um, estimate_latency, prior_sigma_b, prior_sigma_M)
    b, M = np.zeros(N), um.H.copy()
    alpha, tau = np.zeros((K - 1, 3)), um.tau0
    log = StepLog()
    gate = np.inf if gate_nis is None else float(gate_nis)
    screen = _screen(um, b, M, alpha, tau, estimate_latency, prior)
    no_rate, spans = rateless(um)
    if no_rate.any():  # no three-axis rate there: not used in any pass (unit_faults.rateless)
        every = (~no_rate).astype(np.int8)
        use = screen.use * every
        ok = np.flatnonzero(use == 1)
        screen = Screen(use, int(ok[0]) if no_rate[screen.j0] and ok.size else screen.j0, screen.lost, every)
    b, M, alpha, tau, res, converged, um = _noise_stages(um, b, M, alpha, tau, estimate_latency, prior, gate, log,
                                                         max_iterations, tol_sigma, screen)

    def refit(um_masked):  # from the estimate so far, the masked channel missing
        state = _gauss_newton(um_masked, *last[:4], estimate_latency, prior, gate, log, max_iterations, tol_sigma,
                              screen)
        last[:] = state
        return state[1], state[0], state

    last = [b, M, alpha, tau, res, converged]
    um, _, jumps, left_out = fit_leaving_out(um, refit, M, b)
    b, M, alpha, tau, res, converged = last
    out = _result(um, b, M, alpha, tau, res, prior, log, converged, estimate_latency, method, gate_nis,
                  max_iterations, screen.lost, (no_rate, spans))
    return note_left_out(out, jumps, left_out, method)


class Screen(NamedTuple):
    """The pre-screen (as the triad's ``batch.Screen``): ``use`` (Ns,) int8 (0: skipped in the
    first pass), the starting sample ``j0`` and ``lost``, the samples before it that disagree;
    ``every`` (Ns,) int8 or None: 0 where a sample is skipped in every pass (no gyro rate there)."""

    use: np.ndarray
    j0: int
    lost: int
    every: np.ndarray | None = None


def _screen(um, b, M, alpha, tau, latency, prior, k=10.0) -> Screen:
    """Pre-screen gross star outliers before the first pass, per head (the triad's test): the
    star-to-star rotation of a head's consecutive samples against the gyro's, differenced (the
    slow drift of wrong parameters cancels, an outlier shows); the samples of a difference
    beyond ``k`` robust σ are skipped, and samples before the start that disagree with it are lost."""
    res = run_pass(um, b, M, alpha, tau, latency, None, prior, np.inf, cov=False)
    idx, Pi = _chain(res)
    qm = head_measurements(um, _head_frames(um, alpha)[0])
    use = np.ones(um.t_s.size, np.int8)
    s_head, first = np.zeros((um.K, 3)), []
    for h in range(um.K):
        m = np.flatnonzero(um.head[idx] == h)
        if m.size < 4:
            continue
        r = quat_log(_p.star_against_gyro(Pi, qm, m[:-1], m[1:], idx[m[:-1]], idx[m[1:]]))
        sus, s_head[h] = screen_suspects(r[1:] - r[:-1], um.star_sigma[h], m.size, k)
        use[idx[m[sus]]] = 0
        if (~sus).any():
            first.append(int(idx[m[~sus][0]]))
    j0 = min(first) if first else 0
    m0 = int(np.searchsorted(idx, j0))
    lost = 0
    if m0 > 0:  # the samples before the start, against it through the gyro
        rr = quat_log(_p.star_against_gyro(Pi, qm, np.arange(m0), np.full(m0, m0), idx[:m0], np.full(m0, j0)))
        lost = int(np.sum(np.any(np.abs(rr) > k * s_head[um.head[idx[:m0]]], axis=1)))
    return Screen(use, j0, lost)


def _noise_stages(um, b, M, alpha, tau, latency, prior, gate, log, max_iterations, tol_sigma, screen):
    """The Gauss-Newton passes, and, where ``meta.json`` is silent, the star σ of each head and the
    RRW re-estimated from the residuals and the passes run again
    (:func:`~orbcal.calibration.joint.unit_noise.noise_stages`, the unit EKF's too: at most three
    stages, as the triad's: the star σ while it changes by more than 2 %, the RRW after the first)."""

    def stage(um, last):
        start, prev = ((b, M, alpha, tau), None) if last is None else (last[:4], last[4])
        out = _gauss_newton(um, *start, latency, prior, gate, log, max_iterations, tol_sigma, screen, prev)
        r = out[4]
        return out, Residuals(r.q_pred, r.q_post, r.status, r.t_s, r.span, out[2], out[1])

    um, out, _ = noise_stages(um, stage)
    return (*out, um)


COARSE_EVERY = 5  # the coarse first pass uses every this many star instants
COARSE_MIN_SAMPLES = 20_000  # below this many star samples the first pass is a full one


def _coarse(um, every=COARSE_EVERY):
    """``(um with every ``every``-th star instant (all heads' samples at it), their indices)``,
    or ``(None, None)`` when there are too few samples for a coarse pass to pay."""
    if um.t_s.size < COARSE_MIN_SAMPLES:
        return None, None
    t = um.t_s
    if np.all(t[1:] >= t[:-1]):  # sorted: np.unique's inverse is the count of changes so far
        inst = np.concatenate([[0], np.cumsum(t[1:] != t[:-1])])
    else:
        _, inst = np.unique(t, return_inverse=True)
    keep = np.flatnonzero(inst.ravel() % every == 0)
    return replace(um, t_s=um.t_s[keep], q_meas=um.q_meas[keep], head=um.head[keep]), keep


def _gauss_newton(um, b, M, alpha, tau, estimate_latency, prior, gate, log, max_iterations, tol_sigma, screen=None,
                  prev=None):
    """Gauss-Newton passes from ``(b, M, α, τ)`` until every step of a determined parameter is
    below ``tol_sigma`` of its σ (the triad's rule; never on the first pass). On long records the
    first pass, which only brings the far start (thousands of σ) near, runs on a fifth of the
    star instants (a fifth of the covariance work); every later pass uses all the samples.
    ``screen``: the pre-screen (its samples skipped in the first pass, its start in every pass);
    ``prev`` a previous pass to go on from (a later noise stage: no loose first pass)."""
    N, K = um.N, um.K
    coarse, keep = _coarse(um)
    use, j0 = (np.ones(um.t_s.size, np.int8), 0) if screen is None else screen[:2]
    every = np.ones(um.t_s.size, np.int8) if screen is None or screen.every is None else screen.every
    p_prior = _flat(np.zeros(N), um.H, np.zeros((K - 1, 3)), um.tau0, estimate_latency)
    tau_in = tau
    converged = False
    good = None  # (point, pass, its step p) of the last full pass that held the attitude
    n_pass = n_back = 0
    while n_pass < max_iterations and n_back < max_iterations:
        if prev is None:  # the first pass: screened, and a loose gate (far from the solution)
            model, scr = um, (use, j0)
            if coarse is not None:
                model, scr = coarse, (np.ascontiguousarray(use[keep]), int(np.searchsorted(keep, j0)))
            res = run_pass(model, b, M, alpha, tau, estimate_latency, None, prior, 100.0 * gate, screen=scr)
        else:
            res = run_pass(um, b, M, alpha, tau, estimate_latency, prev, prior, gate, screen=(every, j0))
            x = _flat(b, M, alpha, tau, estimate_latency)
            if good is not None and _lost(res, good[1]):  # the attitude lost where the last pass held it:
                x = 0.5 * (good[0] + x)  # not a step to take; back half way, the last good pass's rate kept
                b, M, alpha, tau = _unflat(x, N, K, estimate_latency, tau_in)
                log.lost += 1
                n_back += 1
                continue
        n_pass += 1
        if N > 3:
            Jp, hp = parity_information(um, M, b, res.w_j)
            dp, cov = _combine(res.dp, res.cov, Jp, hp, prior)
            res = replace(res, dp=dp, cov=cov)
        dp = res.dp
        sig = np.sqrt(np.diag(res.cov))
        p = _flat(b, M, alpha, tau, estimate_latency) + dp
        # converged on what the data determine: a parameter left to its prior (the one rule) is
        # held at its prior mean between passes (below) and reported with its last step added
        det = ~undetermined(sig, prior)
        step = float(np.max((np.abs(dp) / sig)[det] if det.any() else np.abs(dp) / sig))
        log.append(step)
        done = step < tol_sigma and prev is not None
        if prev is not None:
            good = (_flat(b, M, alpha, tau, estimate_latency), res, p)
        prev = res
        if done:
            converged = True
            break
        # the next linearisation point: an undetermined parameter held at its prior mean, where it
        # cannot move the least-squares gain the others are seen through (parameters.hold_undetermined)
        b, M, alpha, tau = _unflat(hold_undetermined(p, p_prior, sig, prior), N, K, estimate_latency, tau_in)
    if good is not None and res is not good[1]:  # ended on a pass that lost the attitude: the last good one
        p, res = good[2], good[1]
    return (*_unflat(p, N, K, estimate_latency, tau_in), res, converged)


class StepLog(list):
    """Each Gauss-Newton pass's largest step of a determined parameter (σ); ``lost``: the passes
    not taken, that lost the attitude where the pass before held it (:func:`_gauss_newton`)."""

    def __init__(self):
        super().__init__()
        self.lost = 0


def _lost(res, ref, drop=0.2):
    """Whether pass ``res`` accepted fewer than ``1 − drop`` of the star samples ``ref`` did."""
    return np.sum(res.status == ACCEPTED) < (1.0 - drop) * np.sum(ref.status == ACCEPTED)


def _flat(b, M, alpha, tau, latency):
    """``[b, vec M, vec α, (τ)]``: the parameters in the order of the filter's step."""
    return np.concatenate([b, np.ravel(M), np.ravel(alpha), [tau] if latency else []])


def _unflat(p, N, K, latency, tau):
    """``(b, M, α, τ)`` of :func:`_flat`'s vector; without the latency τ is ``tau`` (not estimated)."""
    return (p[:N], p[N:4 * N].reshape(N, 3), p[4 * N:4 * N + 3 * (K - 1)].reshape(K - 1, 3),
            p[-1] if latency else tau)


def _result(um, b, M, alpha, tau, res: UnitPass, prior, log, converged, latency, method, gate_nis, max_it,
            lost=0, no_rate=(None, ())):
    from orbcal.calibration.joint import messages as _w

    N = um.N
    cov = res.cov
    sig = np.sqrt(np.diag(cov))
    names = unit_parameter_names(N, um.head_ids[1:], latency)
    weak = undetermined(sig, prior)
    status = res.status
    acc = status == ACCEPTED
    n_rej = int(np.sum(status == REJECTED)) + lost
    warnings = []
    weak_names = [n for n, w in zip(names, weak, strict=True) if w]
    if weak_names:
        warnings.append(f"{method}: the data hardly determine " + ", ".join(weak_names)
                        + f" (σ above {PRIOR_LIMITED:g} of the prior σ); their values and σ come from the prior")
    n_rateless = int(np.sum(no_rate[0])) if no_rate[0] is not None else 0
    skipped = int(np.sum(no_rate[0] & (status == REJECTED))) if n_rateless else 0  # counted, said apart
    warnings += [w for w in (_w.rejected_samples(method, n_rej - skipped, f"NIS > {gate_nis:g}"),
                             rateless_warning(no_rate[1], n_rateless), _w.reinitialised(method, res.n_reinit)) if w]
    if not converged:
        warnings.append(f"{method}: not converged in {max_it} iterations (last step {log[-1]:.2g} σ)")
    est = [k for k, v in um.noise_source.items() if v == "estimated"]
    if est:
        warnings.append(f"{method}: noise levels estimated from the data ({', '.join(est)})")
    heads = {}
    for k, h in enumerate(um.head_ids):
        n_h = int(np.sum((um.head == k) & (status >= ACCEPTED)))
        if k == 0:
            continue
        sl = slice(4 * N + 3 * (k - 1), 4 * N + 3 * k)
        heads[str(h)] = {"relative_alignment_error": alpha[k - 1].tolist(),
                         "relative_alignment_error_sigma": sig[sl].tolist(), "star_samples": n_h}
    faults, parity = parity_outputs(um, M, b)
    warnings += [f.describe() for f in faults]
    nu = res.nu[acc]
    nis_mean = float(np.mean(res.nis[acc])) if acc.any() else float("nan")
    diag = {
        "iterations": len(log), "steps_sigma": list(log), "lost_passes": log.lost, "converged": converged,
        "rejected_star_samples": n_rej,
        "used_star_samples": int(acc.sum() + np.sum(status == INIT)), "reinitialisations": res.n_reinit,
        "residual_rms_rad": np.sqrt(np.mean(nu**2, axis=0)).tolist() if acc.any() else [float("nan")] * 3,
        "nis_mean": nis_mean, "span_s": res.span, "undetermined": weak_names,
        "noise": {"gyro_arw": um.arw.tolist(), "gyro_rrw": um.rrw_walking.tolist(),
                  "star_sigma": um.star_sigma.tolist(), "source": dict(um.noise_source)},
        "parameter_names": names, "parameter_covariance": cov.tolist(),
        "faults": [f.__dict__ | {"candidates": list(f.candidates)} for f in faults],
        "star_time": res.t_s, "star_head": um.head, "star_status": res.status, "head_ids": list(um.head_ids),
        "prior": {"sigma_b": float(prior[0]), "sigma_M": float(prior[N])},
    }
    if um.gauss_markov:
        diag["noise"]["gyro_bias_instability"] = um.gm_sigma.tolist()
        diag["noise"]["gyro_bias_instability_tau_s"] = um.gm_tau
    if parity is not None:
        diag["parity"] = parity
    out = CalibrationResult(method, b, M, cov[:4 * N, :4 * N], None, warnings=warnings, diagnostics=diag,
                            nominal_M=um.H, star_heads=heads)
    if latency:
        out.star_latency_s = float(tau)
        out.star_latency_s_sigma = float(sig[-1])
        diag["latency_prior_s"] = um.tau0
    return out
