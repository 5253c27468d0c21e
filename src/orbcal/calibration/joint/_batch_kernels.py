"""Numba kernels of the batch calibration: one pass of the linearised error-state filter.

State (error, resolved in the star-tracker frame S): ``x = [δθ (3), δb (3), vec δM (9)]``
and, when the bias is a random walk, ``δs (3)`` with ``ṡ = b`` (so the mean bias over the
span is ``s(T)/T``); with a Gauss-Markov bias ``g`` as well, 21 states ``[δθ, δb, vec δM,
δs, δg]``, the gyro's bias ``b + g`` and ``ṡ = b + g`` (``steps.predict_gm``). The
parameters are constant (``Φ = [[Φ_θθ, Φ_θp], [0, I]]``), so the covariance is propagated
only at star-tracker times with a transition accumulated over the gyro steps in between,
and only the rows/columns of ``δθ`` (and ``δs``, ``δg``) are touched.

Error kinematics (Markley & Crassidis 2014, eq. 6.60 with the body-frame error
``q = q̂ ⊗ exp(δθ)``)::

    δθ̇ = −[ω̂×] δθ + δω,     δω = −M⁻¹ (δb + (I ⊗ ω̂ᵀ) vec δM + n_v)

so over a step of length h at constant rate: ``Φ_θθ = exp(−[φ×])``, ``φ = ω̂ h``, and
``Φ_θp ≈ −h (I − [φ×]/2) M⁻¹ [I, I ⊗ ω̃ᵀ]``; ``Q_θθ = σ_v² h M⁻¹M⁻ᵀ``. ``ω̃`` (the rate
in the Jacobian) may differ from the integrated ``ω̂`` (see ``batch.py``).

The batch calls :func:`filter_pass_gyro`, which applies the gyro correction
``ω̂_S = M⁻¹(ω* − b)`` inside the time loop, so that no corrected copy of the gyro (two
(Ng−1, 3) arrays, 145 MB each for a week at 10 Hz) is made; :func:`filter_pass` takes the
corrected rates as arrays (the Cramér-Rao bound's true rates). Both run one loop, with the
same arithmetic as ``sensors.correction.correct_rates`` (bit for bit).
"""

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import coning_increment_into, qerror_into, qpropagate_inplace
from orbcal.calibration.joint import steps as _s
from orbcal.calibration.joint.status import ACCEPTED, INIT, REJECTED
from orbcal.sensors.correction import correct_into

__all__ = ["filter_pass", "filter_pass_gyro", "filtered_cumulative"]


@jit
def interval_rates(g_a, g_b, off_b, i, b_G, Minv, correct, wa, wb):
    """The rates at the start and end of gyro interval ``i``: ``wa = M⁻¹(g_a[i] − b)``,
    ``wb = M⁻¹(g_b[i + off_b] − b)`` (``correct``), else ``g_a[i]``, ``g_b[i + off_b]``
    as they are (``sensors.correction.correct_into``, ``correct_rates``' arithmetic)."""
    ib = i + off_b
    if correct:
        correct_into(Minv, g_a[i], b_G, wa)
        correct_into(Minv, g_b[ib], b_G, wb)
    else:
        for r in range(3):
            wa[r] = g_a[i, r]
            wb[r] = g_b[ib, r]


@jit
def filter_pass_gyro(t_g, data, off_b, b_G, w_j, t_s, q_meas, use, j0, Minv, arw, rrw, gm_tau, gm_sigma, R, gate,
                     do_gate, estimate, cov, x0, P0, n, q_pred, q_post, resets, nu_out, S_out, nis_out, status, x, P):
    """:func:`filter_pass` on the measured gyro: the rates of interval ``i`` are
    ``M⁻¹(data[i] − b)`` and ``M⁻¹(data[i + off_b] − b)`` (``data`` (Ng, 3) rate samples with
    ``off_b = 1``, or (Ng−1, 3) interval mean rates with ``off_b = 0``; ``b_G`` (3,) rad/s in
    G, ``Minv`` the filter's ``M⁻¹``). The other parameters and the outputs as
    :func:`filter_pass`."""
    return _pass(t_g, data, data, off_b, b_G, True, w_j, t_s, q_meas, use, j0, Minv, arw, rrw, gm_tau, gm_sigma, R,
                 gate, do_gate, estimate, cov, x0, P0, n, q_pred, q_post, resets, nu_out, S_out, nis_out, status, x, P)


@jit
def filter_pass(t_g, w_a, w_b, w_j, t_s, q_meas, use, j0, Minv, arw, rrw, gm_tau, gm_sigma, R, gate, do_gate,
                estimate, cov, x0, P0, n, q_pred, q_post, resets, nu_out, S_out, nis_out, status, x, P):
    """One forward pass of the linearised filter along the gyro-integrated attitude.

    Parameters
    ----------
    t_g : ndarray (Ng,)
        Gyro times (s).
    w_a, w_b : ndarray (Ng−1, 3)
        Corrected rate ``ω̂_S`` (rad/s, in S) at the start and end of each gyro interval,
        linear in between (equal for an integrating gyro).
    w_j : ndarray (Ng−1, 3)
        Rate used in the Jacobian of ``δM`` over each interval.
    t_s, q_meas : ndarray (Ns,), (Ns, 4)
        Star times (s) and measured ``q_IS``.
    use : ndarray (Ns,), int8
        0 marks a sample to skip (counted as rejected), e.g. a pre-screened outlier.
    j0 : int
        The first sample to start from (the first inside the gyro coverage, to
        ``steps.GYRO_EDGE_TOL_S``, at or after it).
    Minv : ndarray (3, 3)
        ``M⁻¹`` at the linearisation point.
    arw, rrw : float
        σ_v (rad/√s), σ_u (rad/s^1.5).
    gm_tau, gm_sigma : float
        The Gauss-Markov bias's correlation time (s) and stationary σ (rad/s); used when
        ``n == 21`` (state ``[δθ, δb, vec δM, δs, δg]``, ``steps.predict_gm``).
    R : ndarray (3,)
        Star noise variances about S x, y, z (rad²).
    gate : float
        NIS threshold (chi-square, 3 dof); ``do_gate`` switches gating on.
    estimate : bool
        Propagate the attitude and process the measurements (False: covariance only).
    cov : bool
        Propagate and update the covariance (False: only the gyro-integrated attitude,
        ``q_pred``, with every sample accepted and no update).
    x0, P0 : ndarray (n,), (n, n)
        Prior of the error state (its δθ part is replaced by the first star sample).
    q_pred, q_post, resets, nu_out, S_out, nis_out, status, x, P : outputs
        Attitude before/after each update, the folded ``δθ⁺`` (rad), innovation (rad),
        diag of its covariance (rad²), NIS, sample status, final state and covariance.

    Returns
    -------
    int
        The number of attitude re-initialisations after the first.
    """
    return _pass(t_g, w_a, w_b, 0, np.zeros(3), False, w_j, t_s, q_meas, use, j0, Minv, arw, rrw, gm_tau, gm_sigma,
                 R, gate, do_gate, estimate, cov, x0, P0, n, q_pred, q_post, resets, nu_out, S_out, nis_out, status,
                 x, P)


@jit
def _pass(t_g, g_a, g_b, off_b, b_G, correct, w_j, t_s, q_meas, use, j0, Minv, arw, rrw, gm_tau, gm_sigma, R, gate,
          do_gate, estimate, cov, x0, P0, n, q_pred, q_post, resets, nu_out, S_out, nis_out, status, x, P):
    """The loop of both passes (rates from :func:`interval_rates`)."""
    Ng = t_g.shape[0]
    Ns = t_s.shape[0]
    j = _s.start_pass(t_g, t_s, q_meas, use, j0, x0, P0, n, x, P, q_pred, q_post, resets, nu_out, S_out,
                      nis_out, status)
    if j < 0:
        return 0
    _s.reinit(P, x, n, R)
    status[j] = INIT
    j_init = j
    q = q_meas[j].copy()
    # current gyro interval i: t_g[i] <= tc < t_g[i+1]
    i = 0
    while i < Ng - 2 and t_g[i + 1] <= t_s[j]:
        i += 1
    tc = t_s[j]
    GG = np.zeros((3, 3))
    for r in range(3):
        for c in range(3):
            GG[r, c] = Minv[r, 0] * Minv[c, 0] + Minv[r, 1] * Minv[c, 1] + Minv[r, 2] * Minv[c, 2]
    arw2 = arw * arw
    rrw2 = rrw * rrw
    Att = np.eye(3)
    Atp = np.zeros((3, 12))
    Aq = np.zeros((3, 3))
    phi = np.zeros(3)
    C = np.zeros((3, 3))
    A = np.zeros((3, 3))
    T3 = np.zeros((3, 3))
    T12 = np.zeros((3, 12))
    W = np.zeros((19, 21)) if n == 21 else np.zeros((9, n))
    co = np.zeros(6)
    gm_sigma2 = gm_sigma * gm_sigma
    U = np.zeros((n, 3))
    K = np.zeros((n, 3))
    z = np.zeros(3)
    nu = np.zeros(3)
    Sd = np.zeros(3)
    wc = np.zeros(3)
    we = np.zeros(3)
    ra = np.zeros(3)
    rb = np.zeros(3)
    i_rates = -1
    n_reinit = 0
    accepted_since_init = 0
    consec_rej = 0
    consistent_run = 0  # consecutive rejected samples that agree with each other
    j_last = j
    w4 = np.zeros(4)
    w4b = np.zeros(4)
    w4c = np.zeros(4)
    r3 = np.zeros(3)
    dT = 0.0
    j_first = j
    for j in range(j_first + 1, Ns):
        ts = t_s[j]
        if _s.after_record(t_g, ts):
            break
        # propagate tc -> ts over the gyro intervals
        while tc < ts:
            te = _s.step_end(t_g, i, ts)
            h = te - tc
            if h > 0.0:
                g = t_g[i + 1] - t_g[i]
                fa = (tc - t_g[i]) / g
                fe = (te - t_g[i]) / g
                if i != i_rates:
                    interval_rates(g_a, g_b, off_b, i, b_G, Minv, correct, ra, rb)
                    i_rates = i
                for k in range(3):
                    wc[k] = ra[k] + (rb[k] - ra[k]) * fa
                    we[k] = ra[k] + (rb[k] - ra[k]) * fe
                if cov:
                    _s.substep(wc, we, w_j[i], h, Minv, 3, arw2 * h, GG, Att, Atp, Aq, phi, C, A, T3, T12)
                else:
                    coning_increment_into(wc, we, h, phi)
                if estimate:
                    qpropagate_inplace(q, phi)
                dT += h
            tc = te
            if tc >= t_g[i + 1] and i < Ng - 2:
                i += 1
        for k in range(4):
            q_pred[j, k] = q[k]
            q_post[j, k] = q[k]
        if not cov:
            status[j] = ACCEPTED
            continue
        if n == 21:
            _s.predict_gm(P, x, Att, Atp, Aq, dT, rrw2, gm_tau, gm_sigma2, Minv, W, co)
        else:
            _s.predict(P, x, n, Att, Atp, Aq, dT, rrw2, Minv, W)
        _s.reset_transition(Att, Atp, Aq)
        dT = 0.0
        if estimate:
            qerror_into(q, q_meas[j], z)
            for k in range(3):
                nu[k] = z[k] - x[k]
                nu_out[j, k] = nu[k]
        if use[j] == 0:
            nis = -1.0
        else:
            nis = _s.update(P, x, n, nu, R, gate, do_gate and estimate, U, K, Sd)
        for k in range(3):
            S_out[j, k] = Sd[k]
        if nis < 0.0:
            status[j] = REJECTED
            nis_out[j] = -nis
            consec_rej += 1
            if (estimate and consec_rej >= 2 and status[j_last] == REJECTED and use[j] != 0
                    and _s.pair_consistent(q_post[j_last], q_pred[j], q_meas[j_last], q_meas[j],
                                         t_s[j] - t_s[j_last], R, arw, gate, w4, w4b, w4c, r3)):
                consistent_run += 1
            else:
                consistent_run = 0
            limit = 5 if accepted_since_init == 0 else 50
            if consec_rej >= limit and consistent_run >= 4:
                # the attitude was lost (or started on an outlier), and the star tracker
                # agrees with itself (not a burst of garbage): restart here
                if accepted_since_init == 0:
                    status[j_init] = REJECTED
                else:
                    n_reinit += 1
                _s.reinit(P, x, n, R)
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
        # fold δθ into the attitude (reset)
        if estimate and status[j] != INIT:
            for k in range(3):
                resets[j, k] = x[k]
                phi[k] = x[k]
                x[k] = 0.0
            qpropagate_inplace(q, phi)
        for k in range(4):
            q_post[j, k] = q[k]
        j_last = j
    return n_reinit


@jit
def filtered_cumulative(t_g, data, off_b, b_G, Minv, t_s, idx, resets, init, cum):
    """``cum[i] = ∫_{t_0}^{t_i} f dt`` of the filtered rate ``f`` (constant per gyro interval):
    ``f = ½(ŵ_a + ŵ_b) + δθ⁺_j / Δt_j`` with ``ŵ = M⁻¹(ω* − b)`` of the interval (as
    :func:`filter_pass_gyro` reads ``data``), ``δθ⁺_j`` the folded correction ``resets[idx[j]]``
    of the star interval ``(t_s[idx[j−1]], t_s[idx[j]]]`` that holds the interval's midpoint
    (none where the attitude restarted, ``init``, or with ``idx`` empty). The arithmetic of
    ``rates.filtered_rate`` followed by ``rates.moving_average``'s cumulative, bit for bit,
    without the (Ng−1, 3) rate array."""
    wa = np.zeros(3)
    wb = np.zeros(3)
    f = np.zeros(3)
    j = 1
    m = idx.shape[0]
    for k in range(3):
        cum[0, k] = 0.0
    for i in range(t_g.shape[0] - 1):
        interval_rates(data, data, off_b, i, b_G, Minv, True, wa, wb)
        for k in range(3):
            f[k] = 0.5 * (wa[k] + wb[k])
        if m > 0:
            tm = 0.5 * (t_g[i] + t_g[i + 1])
            while j < m and t_s[idx[j]] < tm:
                j += 1
            if 0 < j < m and tm > t_s[idx[0]] and not init[idx[j]]:
                dt = t_s[idx[j]] - t_s[idx[j - 1]]
                for k in range(3):
                    f[k] += resets[idx[j], k] / dt
        h = t_g[i + 1] - t_g[i]
        for k in range(3):
            cum[i + 1, k] = cum[i, k] + f[k] * h
