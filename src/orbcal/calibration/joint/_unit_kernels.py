"""Numba kernels of the batch calibration of a general gyro unit and several tracker heads.

The same linearised error-state filter as ``_batch_kernels`` (one forward pass along the
gyro-integrated attitude, the attitude error folded in at every star sample, constant
parameters), for N gyro channels, K tracker heads and an optional latency. Error state
(resolved in the reference head's frame S)::

    x = [δθ (3), δb (N), vec δM (3N, row-major), δα_1 … δα_{K−1} (3 each), δτ (0/1), δs (N or 0),
         δg (N or 0)]

``s = ∫ (b + g) dt`` per gyro when the bias walks (RRW) or has a Gauss-Markov term ``g`` (one
first-order Markov state per gyro, as the simulator makes it: ``steps.gm_coefficients`` gives
its exact step; ``θ`` sees ``b + g`` through ``−G``, ``s' = s + dT b + ℓ g``, ``g' = e g``).

Gyro (``ω* = M ω_S + b + n``, channel noise σ_i): over a gyro interval with usable
channels ``c``, the least-squares rate is ``ω̂ = G (ω*_c − b_c)``, ``G = (M_cᵀ W M_c)⁻¹ M_cᵀ W``
(``W = diag σ_i⁻²``, a missing channel has a zero column in ``G``), and

    δθ̇ = −[ω̂×] δθ − G (δb + δM ω̃ + n),   Q_θ = h G diag(σ_v,i²) Gᵀ

(Markley & Crassidis 2014 eq. 6.60 with ``M⁻¹`` replaced by ``G``). A step's transition is
accumulated over the gyro steps between star samples exactly as for the triad.

Star sample of head k (``q_IS_k = q_IS ⊗ q_SS_k``, ``q_SS_k = q_SS_k,nom ⊗ exp(α_k)``), taken
``τ`` before its time tag: the caller converts it to the reference frame with the current
alignment, ``q_meas = q_IS_k,meas ⊗ conj(q̂_SS_k)``, and the innovation
``ν = log(q̂_IS⁻¹ ⊗ q_meas)`` is

    ν = δθ + C_SS_k δα_k − ω̂_S δτ + C_SS_k ξ_k,   R = C_SS_k diag(σ_k²) C_SS_kᵀ

so ``H = [I, 0, 0, C_SS_k (at α_k), −ω̂_S (at τ), 0]``.
"""

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import coning_increment_into, qerror_into, qpropagate_inplace
from orbcal.calibration.joint import _unit_steps as _u
from orbcal.calibration.joint import steps as _s
from orbcal.calibration.joint._unit_steps import corrected_rates
from orbcal.calibration.joint.status import ACCEPTED, INIT, REJECTED

__all__ = ["unit_pass", "corrected_rates"]


@jit
def unit_pass(t_g, w_a, w_b, w_j, pat, Gs, GQs, t_s, q_meas, head, Rh, Ch, w_tau, use, j0, N, i_tau,
              i_s, i_g, rrw2, gm_tau, gm_s2, gate, do_gate, cov, x0, P0, n, q_pred, q_post, resets, nu_out, S_out,
              nis_out, status, x, P):
    """One forward pass of the linearised filter (the module docstring).

    Parameters
    ----------
    t_g : (Ng,) gyro times (s); w_a, w_b : (Ng−1, 3) the least-squares rate ``ω̂_S`` at the
        start and end of each interval (rad/s); w_j : (Ng−1, 3) the Jacobian rate.
    pat : (Ng−1,) int, the channel pattern of each interval; Gs : (P, 3, N) its ``G``;
        GQs : (P, 3, 3) its ``G diag(σ_v,i²) Gᵀ`` (rad²/s).
    t_s, q_meas : (Ns,), (Ns, 4) star instants (s, the latency estimate removed) and the
        measured attitude converted to S; head : (Ns,) int head index (0 the reference);
        Rh, Ch : (K, 3, 3) each head's noise in S and ``C_SS_k``; w_tau : (Ns, 3) ``ω̂_S`` at
        the star instants (for the latency column).
    use, j0 : as ``_batch_kernels.filter_pass``. N : channels; i_tau : the
        latency state's index or −1; i_s : the first ``δs`` index or 0 (a constant bias);
        i_g : the first ``δg`` index or 0 (no Gauss-Markov term); rrw2 : (N,) σ_u² per
        channel; gm_tau (s), gm_s2 (N,) the Gauss-Markov correlation time and stationary
        variance per channel ((rad/s)²). gate, do_gate, cov : as ``filter_pass``.
    x0, P0, n : the prior; outputs as ``filter_pass``.

    Returns
    -------
    int
        Attitude re-initialisations after the first.
    """
    Ng = t_g.shape[0]
    Ns = t_s.shape[0]
    j = _s.start_pass(t_g, t_s, q_meas, use, j0, x0, P0, n, x, P, q_pred, q_post, resets, nu_out, S_out,
                      nis_out, status)
    if j < 0:
        return 0
    Rd0 = np.zeros(3)
    _u.reinit(P, x, n, Rh[head[j]], Rd0)
    status[j] = INIT
    j_init = j
    q = q_meas[j].copy()
    i = 0
    while i < Ng - 2 and t_g[i + 1] <= t_s[j]:
        i += 1
    tc = t_s[j]
    npg = 4 * N
    Att = np.eye(3)
    Atp = np.zeros((3, npg))
    Aq = np.zeros((3, 3))
    phi = np.zeros(3)
    C = np.zeros((3, 3))
    A = np.zeros((3, N))
    T3 = np.zeros((3, 3))
    Tp = np.zeros((3, npg))
    ns = N if i_s > 0 else 0
    ng = N if i_g > 0 else 0
    nr = 3 + ns + ng
    W = np.zeros((nr + 1, n))
    V = np.zeros((nr, nr))
    rows = np.empty(nr, np.int64)
    for r in range(3):
        rows[r] = r
    for r in range(ns):
        rows[3 + r] = i_s + r
    for r in range(ng):
        rows[3 + ns + r] = i_g + r
    co = np.zeros(7)
    co[6] = -1.0
    U = np.zeros((3, n))
    K = np.zeros((n, 3))
    z = np.zeros(3)
    nu = np.zeros(3)
    Sd = np.zeros(3)
    S3 = np.zeros((3, 3))
    wc = np.zeros(3)
    we = np.zeros(3)
    Rd = np.zeros(3)
    n_reinit = 0
    accepted_since_init = 0
    consec_rej = 0
    consistent_run = 0
    j_last = j
    w4 = np.zeros(4)
    w4b = np.zeros(4)
    w4c = np.zeros(4)
    r3 = np.zeros(3)
    dT = 0.0
    arw_pair = 0.0
    i_last = i
    for r in range(3):
        arw_pair += GQs[pat[i], r, r] / 3.0
    arw_pair = np.sqrt(arw_pair)
    j_first = j
    for j in range(j_first + 1, Ns):
        ts = t_s[j]
        if _s.after_record(t_g, ts):
            break
        while tc < ts:
            te = _s.step_end(t_g, i, ts)
            h = te - tc
            if h > 0.0:
                g = t_g[i + 1] - t_g[i]
                fa = (tc - t_g[i]) / g
                fe = (te - t_g[i]) / g
                for k in range(3):
                    wc[k] = w_a[i, k] + (w_b[i, k] - w_a[i, k]) * fa
                    we[k] = w_a[i, k] + (w_b[i, k] - w_a[i, k]) * fe
                if cov:
                    _s.substep(wc, we, w_j[i], h, Gs[pat[i]], N, h, GQs[pat[i]], Att, Atp, Aq, phi, C, A, T3, Tp)
                else:
                    coning_increment_into(wc, we, h, phi)
                qpropagate_inplace(q, phi)
                dT += h
                i_last = i
            tc = te
            if tc >= t_g[i + 1] and i < Ng - 2:
                i += 1
        for k in range(4):
            q_pred[j, k] = q[k]
            q_post[j, k] = q[k]
        if not cov:
            status[j] = ACCEPTED
            continue
        if dT > 0.0:  # several heads at one instant: nothing to propagate between their samples
            _u.predict(P, x, n, N, i_s, i_g, Att, Atp, Aq, dT, rrw2, gm_tau, gm_s2, Gs[pat[i_last]], W, V, rows, co)
        _s.reset_transition(Att, Atp, Aq)
        dT = 0.0
        hk = head[j]
        ia = 3 + npg + 3 * (hk - 1) if hk > 0 else -1
        qerror_into(q, q_meas[j], z)
        for k in range(3):
            v = z[k] - x[k]
            if ia >= 0:
                v -= Ch[hk, k, 0] * x[ia] + Ch[hk, k, 1] * x[ia + 1] + Ch[hk, k, 2] * x[ia + 2]
            if i_tau >= 0:
                v += w_tau[j, k] * x[i_tau]
            nu[k] = v
            nu_out[j, k] = v
        if use[j] == 0:
            nis = -1.0
        else:
            nis = _u.update(P, x, n, nu, Rh[hk], Ch[hk], ia, w_tau[j], i_tau, gate, do_gate, U, K, Sd, S3)
        for k in range(3):
            S_out[j, k] = Sd[k]
        if nis < 0.0:
            status[j] = REJECTED
            nis_out[j] = -nis
            consec_rej += 1
            for k in range(3):
                Rd[k] = Rh[hk, k, k]
            if (consec_rej >= 2 and status[j_last] == REJECTED and use[j] != 0
                    and _s.pair_consistent(q_post[j_last], q_pred[j], q_meas[j_last], q_meas[j],
                                           t_s[j] - t_s[j_last], Rd, arw_pair, gate, w4, w4b, w4c, r3)):
                consistent_run += 1
            else:
                consistent_run = 0
            limit = 5 if accepted_since_init == 0 else 50
            if consec_rej >= limit and consistent_run >= 4:
                if accepted_since_init == 0:
                    status[j_init] = REJECTED
                else:
                    n_reinit += 1
                _u.reinit(P, x, n, Rh[hk], Rd0)
                for k in range(4):
                    q[k] = q_meas[j, k]
                status[j] = INIT
                j_init = j
                accepted_since_init = 0
                consec_rej = 0
                consistent_run = 0
        else:
            status[j] = ACCEPTED
            nis_out[j] = nis
            accepted_since_init += 1
            consec_rej = 0
            consistent_run = 0
        if status[j] != INIT:
            for k in range(3):
                resets[j, k] = x[k]
                phi[k] = x[k]
                x[k] = 0.0
            qpropagate_inplace(q, phi)
        for k in range(4):
            q_post[j, k] = q[k]
        j_last = j
    return n_reinit
