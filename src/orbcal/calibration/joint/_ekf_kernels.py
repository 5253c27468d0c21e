"""Numba kernels of the calibration Kalman filter (:mod:`orbcal.calibration.joint.ekf`).

Nominal state: the attitude ``q_IS`` and the parameters ``b̂`` (rad/s, G) and ``M̂`` (3x3).
Error state (15, resolved in the star-tracker frame S; 21 with a Gauss-Markov bias, below)::

    x = [δθ (3), δb (3), vec δM (9, row-major)],   q_IS = q̂_IS ⊗ exp(δθ), b = b̂ + δb, M = M̂ + δM

Error kinematics (Markley & Crassidis 2014, eq. 6.60, with ``ω̂_S = M̂⁻¹(ω* − b̂)``)::

    δθ̇ = −[ω̂×] δθ − M̂⁻¹ (δb + (I ⊗ ω̃ᵀ) vec δM + n_v),   δḃ = n_u,   vec δṀ = n_M

(``ω̃`` the rate of the ``δM`` Jacobian, see ``ekf.py``). Over a gyro step of length ``h``:
``Φ_θθ = exp(−[φ×])`` with ``φ`` the step's rotation vector, ``Φ_θp ≈ −h (I − [φ×]/2) M̂⁻¹
[I, I ⊗ ω̃ᵀ]``, ``Q_θθ = σ_v² h M̂⁻¹M̂⁻ᵀ``. The parameters have ``Φ = I``, so the 15x15
covariance is propagated only at star-tracker times (and at least every ``dt_cov`` seconds
in gaps) with the transition accumulated over the gyro steps in between; only the rows and
columns of ``δθ`` change. Updates: ``H = [I 0 0]``, ``R = diag(σ²)`` in S, Joseph form;
the whole error state is folded into the nominal after each update (``x = 0`` between).

With a Gauss-Markov bias term (``meta.json`` ``gyro_bias_instability``): the gyro's bias is
``b + g``, ``ġ = −g/τ_c + w``, and the state gains ``δs`` (``s = ∫ (b + g) dt``, so that the
mean bias over the span is ``s/T``) and ``δg``: ``[δθ, δb, vec δM, δs, δg]`` (21), nominal
``ĝ`` decaying and ``ŝ`` integrating between updates, the prediction ``steps.predict_gm``.

The time loop is :func:`run_filter`; its step kernels (prediction, Joseph update, restart, history
row) are in :mod:`~orbcal.calibration.joint._ekf_steps`.
"""

import math

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import qerror_into, qpropagate_inplace
from orbcal.calibration.joint._ekf_rates import jacobian_rate, rate_variance_forms
from orbcal.calibration.joint._ekf_steps import (
    flush,
    raw_at,
    record,
    restart_attitude,
    set_params,
    update_joseph,
)
from orbcal.calibration.joint.status import ACCEPTED, INIT, SCREENED, UNUSED, gate_outcome
from orbcal.calibration.joint.steps import after_record, before_record, step_end, substep
from orbcal.sensors.correction import correct_into

__all__ = ["run_filter", "HIST_WIDTH"]

HIST_WIDTH = 24  # b (3), vec M (9), σ_b (3), σ_M (9)


@jit
def run_filter(t_g, raw, increments, avg_w, avg_d, thr2, k2, rel2, t_s, q_meas, use, R, arw, rrw, qM2, gate,
               dt_cov, hist_dt, b, M, P, q_pred, q_post, nu_out, nis_out, status, hist_t, hist, gm_tau, gm_sigma,
               gs):
    """Run the calibration filter over a whole record (the time loop in one kernel).

    Parameters
    ----------
    t_g : ndarray (Ng,)
        Gyro times (s), strictly increasing.
    raw : ndarray (Ng, 3) or (Ng−1, 3)
        ``ω*_G`` (rad/s) at ``t_g`` (rate gyro, linear in between) or, with ``increments``,
        the mean rate of each interval ``(t_g[i], t_g[i+1]]``.
    avg_w, avg_d : ndarray (Ng−1, 3)
        ``ω*_G`` averaged over the short and the long window, per interval (rad/s).
    thr2, k2, rel2 : ndarray (3,), float, float
        The Jacobian rate's significance tests (:func:`~orbcal.calibration.joint._ekf_rates.jacobian_rate`).
    t_s, q_meas, use : ndarray (Ns,), (Ns, 4), (Ns,) int8
        Star times (s, latency removed), measured ``q_IS``; ``use = 0``: skip (pre-screened).
    R : ndarray (3,)
        Star noise variances about S x, y, z (rad²).
    arw, rrw, qM2 : float, float, ndarray (9,)
        σ_v (rad/√s), σ_u (rad/s^1.5), random-walk intensity of each element of ``M`` (1/s).
    gate, dt_cov, hist_dt : float
        NIS threshold (χ², 3 dof; ``inf``: none); longest step and longest interval without
        a covariance propagation (s); spacing of the history (s).
    b, M, P : ndarray (3,), (3, 3), (n, n)
        In: the prior (``P``'s attitude block is set at the first sample); out: the final
        estimate and covariance. After a run of rejected samples the attitude restarts from
        the measurement, and the parameters from the prior if fewer than 100 samples had
        been accepted since the last start (which was then suspect).
    q_pred, q_post, nu_out, nis_out, status : outputs (Ns, 4), (Ns, 4), (Ns, 3), (Ns,), (Ns,)
        Attitude before and after each update, innovation (rad, S), NIS, sample status.
    hist_t, hist : outputs (H,), (H, 24)
        ``b, vec M, σ_b, σ_M`` at the first sample (the prior), every ``hist_dt`` and at the end.
    gm_tau, gm_sigma, gs : float, float, ndarray (8,)
        With ``n = 21`` (``P`` 21x21): a Gauss-Markov bias term ``g`` (correlation time s,
        stationary σ rad/s) beside ``b``, error state ``[δθ, δb, vec δM, δs, δg]`` with
        ``s = ∫ (b + g) dt`` from the start; ``gs`` in: ``ĝ`` (3), ``ŝ`` (3); out: ``ĝ``,
        ``ŝ`` at the end, the start time of ``s`` and the end time (s). Unused for n = 15.

    Returns
    -------
    n_hist, n_reinit : int
        Rows of ``hist`` written; attitude re-initialisations after the first.
    """
    Ng, Ns, H = t_g.shape[0], t_s.shape[0], hist_t.shape[0]
    for j in range(Ns):
        status[j] = SCREENED if use[j] == 0 else UNUSED
        nis_out[j] = 0.0
        nu_out[j, :] = 0.0
        q_pred[j, :] = q_meas[j, :]
        q_post[j, :] = q_meas[j, :]
    j = 0
    while j < Ns and (before_record(t_g, t_s[j]) or use[j] == 0):
        j += 1
    if j >= Ns or Ng < 2 or after_record(t_g, t_s[j]):
        return 0, 0
    Minv, GG, Att, Aq = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))
    C, A, T3, T12 = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 12))
    n = P.shape[0]
    gm = n == 21
    Atp, W = np.zeros((3, 12)), (np.zeros((19, 21)) if gm else np.zeros((15, 15)))
    U, K, L, Z = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    v = np.zeros((10, 3))  # phi, nu, rc, re, wc, we, wj, tmp, wsum, wbar
    dx, pq = np.zeros(n), np.zeros((3, 4, 4))
    xz, co, bg = np.zeros(21), np.zeros(6), np.zeros(3)
    gm_sigma2 = gm_sigma * gm_sigma
    gs0 = gs.copy()
    for k in range(3):
        Att[k, k] = 1.0
    b0, M0, P0 = b.copy(), M.copy(), P.copy()
    set_params(M, Minv, GG)
    restart_attitude(P, R)
    rate_variance_forms(P, Minv, pq)
    status[j] = INIT
    j_init = j
    gs[6] = t_s[j]
    q = q_meas[j].copy()
    i = 0
    while i < Ng - 2 and t_g[i + 1] <= t_s[j]:
        i += 1
    tc = t_s[j]
    arw2, rrw2 = arw * arw, rrw * rrw
    dT = 0.0
    n_reinit, accepted_since_init, consec_rej = 0, 0, 0
    t_hist0 = t_s[j]
    t_next = t_hist0 + hist_dt
    hist_t[0] = t_hist0
    record(hist, 0, b, M, P)
    n_hist = 1
    j_last = j
    for j in range(j_init + 1, Ns):
        ts = t_s[j]
        if after_record(t_g, ts):
            break
        while tc < ts:  # propagate tc → ts over the gyro intervals
            te = min(step_end(t_g, i, ts), tc + dt_cov)
            h = te - tc
            if h > 0.0:
                raw_at(raw, increments, t_g, i, tc, v[2])
                raw_at(raw, increments, t_g, i, te, v[3])
                if gm:  # the gyro's bias is b + g; g decays over the step, s integrates it
                    e = math.exp(-h / gm_tau)
                    ce = -math.expm1(-h / gm_tau) * gm_tau
                    for k in range(3):
                        bg[k] = b[k] + gs[k]
                        gs[3 + k] += h * b[k] + ce * gs[k]
                        gs[k] *= e
                bb = bg if gm else b
                correct_into(Minv, v[2], bb, v[4])
                correct_into(Minv, v[3], bb, v[5])
                jacobian_rate(Minv, bb, avg_w[i], avg_d[i], thr2, k2, rel2, pq, v[6], v[7])
                substep(v[4], v[5], v[6], h, Minv, 3, arw2 * h, GG, Att, Atp, Aq, v[0], C, A, T3, T12)
                qpropagate_inplace(q, v[0])
                dT += h
                for k in range(3):
                    v[8, k] += h * v[6, k]
            tc = te
            if tc >= t_g[i + 1] and i < Ng - 2:
                i += 1
            if dT >= dt_cov and tc < ts:  # a long gap: propagate the covariance on the way
                flush(P, Att, Atp, Aq, dT, v[8], rrw2, qM2, Minv, GG, pq, W, U, v[9], gm_tau, gm_sigma2, xz, co)
                dT = 0.0
        if dT > 0.0:
            flush(P, Att, Atp, Aq, dT, v[8], rrw2, qM2, Minv, GG, pq, W, U, v[9], gm_tau, gm_sigma2, xz, co)
            dT = 0.0
        q_pred[j, :] = q
        q_post[j, :] = q
        j_last = j
        if use[j] == 0:
            continue
        nu = v[1]
        qerror_into(q, q_meas[j], nu)
        nu_out[j, :] = nu
        nis = update_joseph(P, nu, R, gate, K, L, Z, dx)
        accepted_since_init, consec_rej, n_reinit, to_prior = gate_outcome(
            status, nis_out, j, nis, j_init, accepted_since_init, consec_rej, n_reinit)
        if status[j] == INIT:  # the attitude was lost (or started on an outlier): restart from here
            if to_prior:  # the last start was bad: back to the prior
                b[:] = b0
                M[:, :] = M0
                P[:, :] = P0
                set_params(M, Minv, GG)
                if gm:
                    gs[:6] = gs0[:6]
                    gs[6] = ts
            restart_attitude(P, R)
            rate_variance_forms(P, Minv, pq)
            q[:] = q_meas[j]
            q_post[j, :] = q
            j_init = j
        elif status[j] == ACCEPTED:
            # reset: fold the error state into the nominal
            qpropagate_inplace(q, dx)
            for k in range(3):
                b[k] += dx[3 + k]
            for r in range(3):
                for c in range(3):
                    M[r, c] += dx[6 + 3 * r + c]
            if gm:  # gs = [ĝ, ŝ], the error state [.., δs, δg]
                for k in range(3):
                    gs[k] += dx[18 + k]
                    gs[3 + k] += dx[15 + k]
            set_params(M, Minv, GG)
            rate_variance_forms(P, Minv, pq)
            q_post[j, :] = q
        if ts >= t_next and n_hist < H - 1:
            hist_t[n_hist] = ts
            record(hist, n_hist, b, M, P)
            n_hist += 1
            t_next = t_hist0 + hist_dt * (math.floor((ts - t_hist0) / hist_dt + 1e-9) + 1.0)
    gs[7] = t_s[j_last]
    if hist_t[n_hist - 1] < t_s[j_last]:
        hist_t[n_hist] = t_s[j_last]
        record(hist, n_hist, b, M, P)
        n_hist += 1
    return n_hist, n_reinit
