"""The time loop of the unit calibration EKF (:mod:`orbcal.calibration.joint.unit_ekf`).

Nominal state: ``q̂_IS`` (the reference head's frame), ``b̂`` (N), ``M̂`` (N, 3), the further
heads' alignments ``α̂_k`` (3 each), the latency ``τ̂``, and with a random-walk or Gauss-Markov
bias ``ŝ = ∫ (b̂ + ĝ) dt`` (N) and ``ĝ`` (N). Error state and step kernels:
:mod:`~orbcal.calibration.joint._unit_ekf_steps`.

- Propagation at every gyro step on ``ω̂ = G (ω* − b̂ − ĝ)``, ``G`` the least-squares gain of the
  interval's live channels at the current ``M̂``; the covariance only at star samples (and every
  ``dt_cov`` in gaps), the transition accumulated in between (as the triad EKF).
- The ``δM`` Jacobian's rate: the triad EKF's (``_ekf_rates.jacobian_rate``) on the channels'
  window means corrected by ``G``, with the rate-variance forms of ``G`` (``rate_forms_into``).
- N > 3: the parity ``z = Uᵀ(ω* − b̂ − ĝ)`` of each gyro sample (``U`` the basis of the sample's
  channels at ``M̂``) is a measurement ``z = Uᵀ(δb + δg + δM ω̃) + n``, ``cov n = I``, of the
  parameters only: queued between covariance propagations and applied as scalar updates after
  the propagation (the parameters do not move in between).
- A star sample of head k at its data instant ``t`` is taken at ``t − (τ̂ − τ₀)`` and converted to
  S with ``α̂_k``: ``ν = δθ + C_SS_k δα_k − ω_τ δτ + C_SS_k ξ``, ``R = C_SS_k diag(σ_k²) C_SS_kᵀ``.
"""

import math

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import dcm_into, qconj_into, qerror_into, qexp_into, qmul_into, qpropagate_inplace
from orbcal.calibration.joint._ekf_rates import jacobian_rate
from orbcal.calibration.joint._unit_ekf_steps import (
    gain_into,
    parity_basis_into,
    predict,
    rate_forms_into,
    record,
    restart_attitude,
    update_scalar,
    update_star,
)
from orbcal.calibration.joint.status import ACCEPTED, INIT, SCREENED, UNUSED, gate_outcome
from orbcal.calibration.joint.steps import (
    after_record,
    before_record,
    gm_coefficients,
    reset_transition,
    step_end,
    substep,
)

__all__ = ["run_unit_filter", "QUEUE"]

QUEUE = 512  # gyro samples whose parity waits for the next covariance propagation


@jit
def _head_frame(hk, q_m, q_SS_nom, alpha, var_h, qS, Ck, Rk, t4a, t4b):
    """``q_meas`` of head ``hk`` converted to S with ``α̂`` (``qS``), ``C_SS_k``, ``R`` in S."""
    if hk > 0:
        qexp_into(alpha[hk - 1], t4a)
        qmul_into(q_SS_nom[hk], t4a, t4b)
    else:
        for k in range(4):
            t4b[k] = q_SS_nom[0, k]
    dcm_into(t4b, Ck)
    qconj_into(t4b, t4a)
    qmul_into(q_m, t4a, qS)
    for r in range(3):
        for c in range(3):
            Rk[r, c] = Ck[r, 0] * var_h[hk, 0] * Ck[c, 0] + Ck[r, 1] * var_h[hk, 1] * Ck[c, 1] \
                + Ck[r, 2] * var_h[hk, 2] * Ck[c, 2]


@jit
def _fold(dx, n, lay, q, b, M, alpha, lat, gs, phi):
    """Fold the error state ``dx`` into the nominal and clear it."""
    N, K, i_al, i_tau, i_s, i_g = lay[0], lay[1], lay[2], lay[3], lay[4], lay[5]
    for k in range(3):
        phi[k] = dx[k]
    qpropagate_inplace(q, phi)
    for c in range(N):
        b[c] += dx[3 + c]
        for k in range(3):
            M[c, k] += dx[3 + N + 3 * c + k]
        if i_s > 0:
            gs[N + c] += dx[i_s + c]
        if i_g > 0:
            gs[c] += dx[i_g + c]
    for h in range(K - 1):
        for k in range(3):
            alpha[h, k] += dx[i_al + 3 * h + k]
    if i_tau >= 0:
        lat[0] += dx[i_tau]
    for m in range(n):
        dx[m] = 0.0


@jit
def _flush(P, n, N, Att, Atp, Aq, dT, G, rrw2, lay, gm_tau, gm_s2, co, W, V, rows, nq, qp, qz, qw, Us, npat,
           idx, hv, x, L, q, b, M, alpha, lat, gs, phi):
    """The covariance over the accumulated interval (the accumulation restarts), then the queued
    parity measurements as scalar updates, folded; returns whether the nominal changed.
    ``gm_s2`` (N,) each channel's Gauss-Markov σ², ``co`` (N, 6) their steps (work)."""
    i_s, i_g = lay[4], lay[5]
    if dT > 0.0:
        if i_g > 0:
            for c in range(N):
                gm_coefficients(dT, gm_tau, gm_s2[c], co[c])
        predict(P, n, N, Att, Atp, Aq, dT, G, rrw2, i_s, i_g, co, W, V, rows)
        reset_transition(Att, Atp, Aq)
    if nq == 0:
        return False
    for m in range(nq):  # z = Uᵀ(δb + δg + δM ω̃) + n, cov n = I
        pr = qp[m]
        for ll in range(npat[pr] - 3):
            nh = 0
            for c in range(N):
                u = Us[pr, c, ll]
                if u == 0.0:
                    continue
                idx[nh], hv[nh] = 3 + c, u
                nh += 1
                for k in range(3):
                    if qw[m, k] != 0.0:
                        idx[nh], hv[nh] = 3 + N + 3 * c + k, u * qw[m, k]
                        nh += 1
                if i_g > 0:
                    idx[nh], hv[nh] = i_g + c, u
                    nh += 1
            update_scalar(P, x, n, idx, hv, nh, qz[m, ll], 1.0, L)
    _fold(x, n, lay, q, b, M, alpha, lat, gs, phi)
    return True


@jit
def run_unit_filter(t_g, y, pat_int, pat_row, masks, yW, yD, yT, thr2, w_ch, arw2, sig_ch, V0, t_s, q_meas, head,
                    q_SS_nom, var_h, use, rrw2, lay, fpar, b, M, alpha, lat, gs, P,
                    q_pred, q_post, nu_out, nis_out, status, hist_t, hist):
    """One pass of the unit calibration EKF over the whole record (the module docstring).

    Parameters
    ----------
    t_g : (Ng,) gyro times (s); y : (Ng, N) rates (rate gyro, linear in between) or (Ng−1, N)
        interval mean rates (increments), rad/s, 0 where missing.
    pat_int : (Ng−1,) channel pattern of each interval; pat_row : (rows of y,) of each row;
        masks : (P, N) int8 the patterns' channels.
    yW, yD : (Ng−1, N) the channels' means over the short and long window (rad/s); yT the same
        over the latency column's window.
    thr2 : (P, 3) the Jacobian rate's noise threshold² in S per pattern.
    w_ch, arw2, sig_ch : (N,) least-squares weights, σ_v² (rad²/s), a sample's rate σ (rad/s).
    V0 : (P, N, D) the nominal parity bases (whitened, orthonormal; D ≥ 1, unused for N = 3).
    t_s, q_meas, head, use : (Ns,) star instants (s, stated latency removed), measured ``q_IS_k``
        (Ns, 4), head index, 0 = pre-screened out. q_SS_nom (K, 4), var_h (K, 3) rad².
    rrw2 : (N,) random-walk σ_u² of each channel's bias (rad²/s³).
    lay : int64 ``[N, K, i_α, i_τ (−1), i_s (0), i_g (0), D, n]``; fpar : float
        ``[k2, rel2, τ₀, τ_GM, σ²_GM, gate, dt_cov, hist_dt, σ²_GM,1 … σ²_GM,N]``: the stationary
        variance of each channel's Gauss-Markov bias (rad²/s², with ``i_g > 0``; 0: none on that
        channel) in its last N entries (``unit_ekf`` passes them: ``UnitModel.gm_sigma``²), or
        without them ``σ²_GM`` for every channel.
    b, M, alpha, lat, gs, P : in the prior, out the final nominal (``gs``: ĝ, ŝ, t₀, t₁ of s)
        and covariance (n, n).
    q_pred, q_post, nu_out, nis_out, status : per star sample (outputs); hist_t, hist : (H,),
        (H, 8N) ``b, vec M, σ_b, σ_M``.

    Returns
    -------
    n_hist, n_reinit : int
    """
    N, i_al, i_tau, i_s, i_g, D, n = lay[0], lay[2], lay[3], lay[4], lay[5], lay[6], lay[7]
    k2, rel2, tau0, gm_tau, gate, dt_cov, hist_dt = fpar[0], fpar[1], fpar[2], fpar[3], fpar[5], fpar[6], fpar[7]
    gm_s2 = np.full(N, fpar[4])
    if fpar.shape[0] >= 8 + N:
        for c in range(N):
            gm_s2[c] = fpar[8 + c]
    incr = y.shape[0] == t_g.shape[0] - 1
    Ng, Ns, H, NP = t_g.shape[0], t_s.shape[0], hist_t.shape[0], masks.shape[0]
    for j in range(Ns):
        status[j] = SCREENED if use[j] == 0 else UNUSED
        nis_out[j] = 0.0
        for k in range(3):
            nu_out[j, k] = 0.0
        for k in range(4):
            q_pred[j, k] = q_meas[j, k]
            q_post[j, k] = q_meas[j, k]
    j = 0
    while j < Ns and (before_record(t_g, t_s[j]) or use[j] == 0):
        j += 1
    if j >= Ns or Ng < 2 or after_record(t_g, t_s[j]):
        return 0, 0
    Gs, GQs, gver = np.zeros((NP, 3, N)), np.zeros((NP, 3, 3)), np.full(NP, -1, np.int64)
    Us, uver = np.zeros((NP, N, D)), np.full(NP, -1, np.int64)
    npat = np.zeros(NP, np.int64)
    for p in range(NP):
        for c in range(N):
            npat[p] += masks[p, c]
    ver = 0
    Att, Aq, Atp = np.eye(3), np.zeros((3, 3)), np.zeros((3, 4 * N))
    Cm, Aw, T3, Tp, A3 = np.zeros((3, 3)), np.zeros((3, N)), np.zeros((3, 3)), np.zeros((3, 4 * N)), np.zeros((3, 3))
    W, V, rows = np.zeros((3 + 2 * N, n)), np.zeros((3 + 2 * N, 3 + 2 * N)), np.zeros(3 + 2 * N, np.int64)
    U3, Kg, dx, x, L = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n)
    idx, hv = np.zeros(5 * N, np.int64), np.zeros(5 * N)
    Mw, pq, co = np.zeros((N, 3)), np.zeros((3, 4, 4)), np.zeros((N, 6))
    qz, qw, qp = np.zeros((QUEUE, D)), np.zeros((QUEUE, 3)), np.zeros(QUEUE, np.int64)
    I3, z3 = np.eye(3), np.zeros(3)
    phi, nu, wc, we, wj, tmp, oW, oD, wt, w_last = (np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                                                    np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    bg, rc, re = np.zeros(N), np.zeros(N), np.zeros(N)
    qS, q_ev, t4a, t4b = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4)
    Ck, Rk, S3 = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))
    b0, M0, al0, lat0, gs0, P0 = b.copy(), M.copy(), alpha.copy(), lat.copy(), gs.copy(), P.copy()
    d_lat = lat[0] - tau0 if i_tau >= 0 else 0.0
    _head_frame(head[j], q_meas[j], q_SS_nom, alpha, var_h, qS, Ck, Rk, t4a, t4b)
    restart_attitude(P, n, Rk)
    q = qS.copy()
    status[j] = INIT
    j_init = j
    tc = t_s[j] - d_lat
    gs[2 * N] = tc
    t_last = tc
    i = 0
    while i < Ng - 2 and t_g[i + 1] <= tc:
        i += 1
    dT, nq, p_last, p_pq = 0.0, 0, pat_int[i], -1
    n_reinit, accepted_since_init, consec_rej = 0, 0, 0
    t_hist0 = tc
    t_next = t_hist0 + hist_dt
    hist_t[0] = t_hist0
    record(hist, 0, b, M, P, N)
    n_hist = 1
    i_done = i - 1  # the last interval whose parity was queued
    for j in range(j_init + 1, Ns):
        d_lat = lat[0] - tau0 if i_tau >= 0 else 0.0
        ts = t_s[j] - d_lat
        if after_record(t_g, ts):
            break
        target = ts if ts > tc else tc
        while tc < target:
            te = min(step_end(t_g, i, target), tc + dt_cov)
            h = te - tc
            if h > 0.0:
                p = pat_int[i]
                if gver[p] != ver:
                    gain_into(M, masks[p], w_ch, arw2, Gs[p], GQs[p], A3)
                    gver[p] = ver
                G = Gs[p]
                if p != p_pq:
                    rate_forms_into(P, G, N, pq)
                    p_pq = p
                e = math.exp(-h / gm_tau) if i_g > 0 else 1.0
                ce = -math.expm1(-h / gm_tau) * gm_tau if i_g > 0 else 0.0
                for c in range(N):  # the gyro's bias b + g; g decays, s integrates it
                    bg[c] = b[c] + (gs[c] if i_g > 0 else 0.0)
                    if i_s > 0:
                        gs[N + c] += h * b[c] + (ce * gs[c] if i_g > 0 else 0.0)
                    if i_g > 0:
                        gs[c] *= e
                if incr:
                    for c in range(N):
                        rc[c] = y[i, c]
                        re[c] = y[i, c]
                else:
                    fa = (tc - t_g[i]) / (t_g[i + 1] - t_g[i])
                    fe = (te - t_g[i]) / (t_g[i + 1] - t_g[i])
                    for c in range(N):
                        rc[c] = y[i, c] + (y[i + 1, c] - y[i, c]) * fa
                        re[c] = y[i, c] + (y[i + 1, c] - y[i, c]) * fe
                for r in range(3):
                    a0, a1, a2, a3 = 0.0, 0.0, 0.0, 0.0
                    for c in range(N):
                        a0 += G[r, c] * (rc[c] - bg[c])
                        a1 += G[r, c] * (re[c] - bg[c])
                        a2 += G[r, c] * (yW[i, c] - bg[c])
                        a3 += G[r, c] * (yD[i, c] - bg[c])
                    wc[r], we[r], oW[r], oD[r] = a0, a1, a2, a3
                jacobian_rate(I3, z3, oW, oD, thr2[p], k2, rel2, pq, wj, tmp)
                substep(wc, we, wj, h, G, N, h, GQs[p], Att, Atp, Aq, phi, Cm, Aw, T3, Tp)
                qpropagate_inplace(q, phi)
                for k in range(3):
                    w_last[k] = we[k]
                dT += h
                p_last = p
            tc = te
            if tc >= t_g[i + 1] and i > i_done:
                i_done = i
                r = i if incr else i + 1
                pr = pat_row[r]
                d = npat[pr] - 3
                if d > 0 and D > 0:  # queue this sample's parity
                    if uver[pr] != ver:
                        parity_basis_into(M, masks[pr], sig_ch, V0[pr], d, Us[pr], Mw, A3)
                        uver[pr] = ver
                    for ll in range(d):
                        acc = 0.0
                        for c in range(N):
                            if masks[pr, c]:
                                acc += Us[pr, c, ll] * (y[r, c] - b[c] - (gs[c] if i_g > 0 else 0.0))
                        qz[nq, ll] = acc
                    for k in range(3):
                        qw[nq, k] = wj[k]
                    qp[nq] = pr
                    nq += 1
            if tc >= t_g[i + 1] and i < Ng - 2:
                i += 1
            if (dT >= dt_cov or nq >= QUEUE) and tc < target:  # a long gap: propagate on the way
                if _flush(P, n, N, Att, Atp, Aq, dT, Gs[p_last], rrw2, lay, gm_tau, gm_s2, co, W, V, rows, nq,
                          qp, qz, qw, Us, npat, idx, hv, x, L, q, b, M, alpha, lat, gs, phi):
                    ver += 1
                dT, nq, p_pq = 0.0, 0, -1
        if dT > 0.0 or nq > 0:
            if _flush(P, n, N, Att, Atp, Aq, dT, Gs[p_last], rrw2, lay, gm_tau, gm_s2, co, W, V, rows, nq,
                      qp, qz, qw, Us, npat, idx, hv, x, L, q, b, M, alpha, lat, gs, phi):
                ver += 1
            dT, nq, p_pq = 0.0, 0, -1
        for k in range(4):
            q_pred[j, k] = q[k]
            q_post[j, k] = q[k]
        t_last = ts
        if use[j] == 0:
            continue
        hk = head[j]
        _head_frame(hk, q_meas[j], q_SS_nom, alpha, var_h, qS, Ck, Rk, t4a, t4b)
        for k in range(4):
            q_ev[k] = q[k]
        if tc > ts:  # the sample is a little before the filter's time (τ̂ grew): step back on the rate
            for k in range(3):
                phi[k] = -w_last[k] * (tc - ts)
            qpropagate_inplace(q_ev, phi)
        qerror_into(q_ev, qS, nu)
        for k in range(3):
            nu_out[j, k] = nu[k]
        ia = i_al + 3 * (hk - 1) if hk > 0 else -1
        if i_tau >= 0:  # the latency column's rate: the gyro's own, averaged (no parameter test), at ts
            i0 = i if 0.5 * (t_g[i] + t_g[i + 1]) <= ts or i == 0 else i - 1
            i1 = i0 + 1 if i0 < Ng - 2 else i0
            m0, m1 = 0.5 * (t_g[i0] + t_g[i0 + 1]), 0.5 * (t_g[i1] + t_g[i1 + 1])
            f = min(max((ts - m0) / (m1 - m0), 0.0), 1.0) if m1 > m0 else 0.0
            p = pat_int[i0]
            if gver[p] != ver:
                gain_into(M, masks[p], w_ch, arw2, Gs[p], GQs[p], A3)
                gver[p] = ver
            for r in range(3):
                a2, a3 = 0.0, 0.0
                for c in range(N):
                    bgc = b[c] + (gs[c] if i_g > 0 else 0.0)
                    a2 += Gs[p, r, c] * (yT[i0, c] + f * (yT[i1, c] - yT[i0, c]) - bgc)
                    a3 += Gs[p, r, c] * (yD[i0, c] + f * (yD[i1, c] - yD[i0, c]) - bgc)
                oW[r], oD[r] = a2, a3
            jacobian_rate(I3, z3, oW, oD, thr2[p], 0.0, rel2, pq, wt, tmp)
        nis = update_star(P, n, nu, Rk, Ck, ia, wt, i_tau, gate, U3, Kg, dx, S3)
        accepted_since_init, consec_rej, n_reinit, to_prior = gate_outcome(
            status, nis_out, j, nis, j_init, accepted_since_init, consec_rej, n_reinit)
        if status[j] == INIT:  # the attitude was lost (or started on an outlier): restart from here
            if to_prior:  # the last start was bad: back to the prior
                b[:] = b0
                M[:, :] = M0
                alpha[:, :] = al0
                lat[:] = lat0
                gs[:2 * N] = gs0[:2 * N]
                gs[2 * N] = ts
                P[:, :] = P0
                ver += 1
                _head_frame(hk, q_meas[j], q_SS_nom, alpha, var_h, qS, Ck, Rk, t4a, t4b)
            restart_attitude(P, n, Rk)
            q[:] = qS
            for k in range(4):
                q_post[j, k] = q[k]
            j_init = j
            p_pq = -1
        elif status[j] == ACCEPTED:
            _fold(dx, n, lay, q, b, M, alpha, lat, gs, phi)
            ver += 1
            p_pq = -1
            for k in range(4):
                q_post[j, k] = q[k]
        if ts >= t_next and n_hist < H - 1:
            hist_t[n_hist] = ts
            record(hist, n_hist, b, M, P, N)
            n_hist += 1
            t_next = t_hist0 + hist_dt * (math.floor((ts - t_hist0) / hist_dt + 1e-9) + 1.0)
    gs[2 * N + 1] = t_last
    if hist_t[n_hist - 1] < t_last:
        hist_t[n_hist] = t_last
        record(hist, n_hist, b, M, P, N)
        n_hist += 1
    return n_hist, n_reinit
