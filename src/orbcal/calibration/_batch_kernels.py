"""Numba kernels of the batch calibration: one pass of the linearised error-state filter.

State (error, resolved in the star-tracker frame S): ``x = [δθ (3), δb (3), vec δM (9)]``
and, when the bias is a random walk, ``δs (3)`` with ``ṡ = b`` (so the mean bias over the
span is ``s(T)/T``). The parameters are constant (``Φ = [[Φ_θθ, Φ_θp], [0, I]]``), so the
covariance is propagated only at star-tracker times with a transition accumulated over the
gyro steps in between, and only the rows/columns of ``δθ`` (and ``δs``) are touched.

Error kinematics (Markley & Crassidis 2014, eq. 6.60 with the body-frame error
``q = q̂ ⊗ exp(δθ)``)::

    δθ̇ = −[ω̂×] δθ + δω,     δω = −M⁻¹ (δb + (I ⊗ ω̂ᵀ) vec δM + n_v)

so over a step of length h at constant rate: ``Φ_θθ = exp(−[φ×])``, ``φ = ω̂ h``, and
``Φ_θp ≈ −h (I − [φ×]/2) M⁻¹ [I, I ⊗ ω̃ᵀ]``; ``Q_θθ = σ_v² h M⁻¹M⁻ᵀ``. ``ω̃`` (the rate
in the Jacobian) may differ from the integrated ``ω̂`` (see ``batch.py``).
"""

import math

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import qconj_into, qerror_into, qmul_into, qpropagate_inplace

__all__ = ["filter_pass", "STATUS_UNUSED", "STATUS_ACCEPTED", "STATUS_REJECTED", "STATUS_INIT"]

STATUS_UNUSED = 0  # outside the gyro coverage
STATUS_ACCEPTED = 1
STATUS_REJECTED = 2  # gated out as an outlier
STATUS_INIT = 3  # the sample the attitude was (re)started from


@jit
def _rot_neg(phi, C):
    """``C = exp(−[φ×])`` (Rodrigues)."""
    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    a = math.sqrt(a2)
    if a < 1e-4:
        s = 1.0 - a2 / 6.0
        c = 0.5 - a2 / 24.0
    else:
        s = math.sin(a) / a
        c = (1.0 - math.cos(a)) / a2
    x, y, z = phi[0], phi[1], phi[2]
    # exp(−K) = I − s K + c K², K = [φ×], K² = φφᵀ − a² I
    C[0, 0] = 1.0 + c * (x * x - a2)
    C[1, 1] = 1.0 + c * (y * y - a2)
    C[2, 2] = 1.0 + c * (z * z - a2)
    C[0, 1] = s * z + c * x * y
    C[1, 0] = -s * z + c * x * y
    C[0, 2] = -s * y + c * x * z
    C[2, 0] = s * y + c * x * z
    C[1, 2] = s * x + c * y * z
    C[2, 1] = -s * x + c * y * z


@jit
def _step_rotation(w0, w1, h, phi):
    """Rotation vector of a step with the rate linear from ``w0`` to ``w1`` (with coning)."""
    phi[0] = 0.5 * (w0[0] + w1[0]) * h + h * h / 12.0 * (w0[1] * w1[2] - w0[2] * w1[1])
    phi[1] = 0.5 * (w0[1] + w1[1]) * h + h * h / 12.0 * (w0[2] * w1[0] - w0[0] * w1[2])
    phi[2] = 0.5 * (w0[2] + w1[2]) * h + h * h / 12.0 * (w0[0] * w1[1] - w0[1] * w1[0])


@jit
def _substep(w0, w1, wj, h, Minv, GG, arw2, Att, Atp, Aq, phi, C, A, T3, T12):
    """Accumulate one gyro step of length ``h`` (rate ``w0`` → ``w1`` linearly, Jacobian
    rate ``wj``) into ``Att`` (3x3), ``Atp`` (3x12), ``Aq`` (3x3); the step's rotation
    vector (with the coning term ``h²/12 w0 × w1``) is left in ``phi``."""
    _step_rotation(w0, w1, h, phi)
    _rot_neg(phi, C)
    # A = −h (I − [φ×]/2) M⁻¹
    for r in range(3):
        for c in range(3):
            A[r, c] = Minv[r, c]
    for c in range(3):
        m0, m1, m2 = Minv[0, c], Minv[1, c], Minv[2, c]
        A[0, c] -= 0.5 * (-phi[2] * m1 + phi[1] * m2)
        A[1, c] -= 0.5 * (phi[2] * m0 - phi[0] * m2)
        A[2, c] -= 0.5 * (-phi[1] * m0 + phi[0] * m1)
    for r in range(3):
        for c in range(3):
            A[r, c] *= -h
    # Att ← C Att ; Atp ← C Atp + [A, A ⊗ wjᵀ] ; Aq ← C Aq Cᵀ + σ_v² h GG
    for r in range(3):
        for c in range(3):
            T3[r, c] = C[r, 0] * Att[0, c] + C[r, 1] * Att[1, c] + C[r, 2] * Att[2, c]
    for r in range(3):
        for c in range(3):
            Att[r, c] = T3[r, c]
    for r in range(3):
        for c in range(12):
            T12[r, c] = C[r, 0] * Atp[0, c] + C[r, 1] * Atp[1, c] + C[r, 2] * Atp[2, c]
    for r in range(3):
        for c in range(3):
            T12[r, c] += A[r, c]
            for k in range(3):
                T12[r, 3 + 3 * c + k] += A[r, c] * wj[k]
        for c in range(12):
            Atp[r, c] = T12[r, c]
    for r in range(3):
        for c in range(3):
            T3[r, c] = C[r, 0] * Aq[0, c] + C[r, 1] * Aq[1, c] + C[r, 2] * Aq[2, c]
    for r in range(3):
        for c in range(3):
            Aq[r, c] = (T3[r, 0] * C[c, 0] + T3[r, 1] * C[c, 1] + T3[r, 2] * C[c, 2]
                        + arw2 * h * GG[r, c])


@jit
def _predict(P, x, n, Att, Atp, Aq, dT, rrw2, Minv, W):
    """``x ← Φ x``, ``P ← Φ P Φᵀ + Q`` with the accumulated ``Att, Atp, Aq`` and the
    random-walk terms (first order in the rotation over the interval) when ``n == 18``.

    Only the rows and columns of δθ (and δs) change: with ``T = Φ_θ P`` (3 x n, in ``W``'s
    first rows), ``P'_θp = T_p``, ``P'_θθ = T Φ_θᵀ``, ``P'_pp = P_pp``.
    """
    # x
    for r in range(3):
        acc = 0.0
        for k in range(3):
            acc += Att[r, k] * x[k]
        for m in range(12):
            acc += Atp[r, m] * x[3 + m]
        W[6, r] = acc
    for r in range(3):
        x[r] = W[6, r]
    if n == 18:
        for r in range(3):
            x[15 + r] += dT * x[3 + r]
    # T = Φ_θ P (rows 0..2 of W); for n == 18, Ts = Φ_s P (rows 3..5 of W)
    for r in range(3):
        for c in range(n):
            acc = 0.0
            for k in range(3):
                acc += Att[r, k] * P[k, c]
            for m in range(12):
                acc += Atp[r, m] * P[3 + m, c]
            W[r, c] = acc
    if n == 18:
        for r in range(3):
            for c in range(n):
                W[3 + r, c] = P[15 + r, c] + dT * P[3 + r, c]
    # θθ block: T Φ_θᵀ
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for k in range(3):
                acc += W[r, k] * Att[c, k]
            for m in range(12):
                acc += W[r, 3 + m] * Atp[c, m]
            W[6 + r, c] = acc
    for r in range(3):
        for c in range(3):
            P[r, c] = 0.5 * (W[6 + r, c] + W[6 + c, r]) + Aq[r, c]
        for c in range(3, 15):
            P[r, c] = W[r, c]
            P[c, r] = W[r, c]
    if n == 18:
        for r in range(3):
            for c in range(3):
                # θs: T_s + dT T_b ; ss: Ts_s + dT Ts_b
                v = W[r, 15 + c] + dT * W[r, 3 + c]
                P[r, 15 + c] = v
                P[15 + c, r] = v
            for c in range(3):
                W[6 + r, c] = W[3 + r, 15 + c] + dT * W[3 + r, 3 + c]
            for c in range(3, 15):
                P[15 + r, c] = W[3 + r, c]
                P[c, 15 + r] = W[3 + r, c]
        for r in range(3):
            for c in range(3):
                P[15 + r, 15 + c] = 0.5 * (W[6 + r, c] + W[6 + c, r])
    if n == 18 and rrw2 > 0.0:
        q1 = rrw2 * dT
        q2 = rrw2 * dT * dT / 2.0
        q3 = rrw2 * dT * dT * dT / 3.0
        for r in range(3):
            P[3 + r, 3 + r] += q1
            P[15 + r, 15 + r] += q3
            P[15 + r, 3 + r] += q2
            P[3 + r, 15 + r] += q2
            for c in range(3):
                # θ = −M⁻¹ ∫ b: Q_θb = −M⁻¹ q2, Q_θs = −M⁻¹ q3, Q_θθ += M⁻¹M⁻ᵀ q3
                P[r, 3 + c] -= Minv[r, c] * q2
                P[3 + c, r] -= Minv[r, c] * q2
                P[r, 15 + c] -= Minv[r, c] * q3
                P[15 + c, r] -= Minv[r, c] * q3
                gg = 0.0
                for k in range(3):
                    gg += Minv[r, k] * Minv[c, k]
                P[r, c] += gg * q3


@jit
def _update(P, x, n, nu, R, gate, do_gate, U, K, out_S):
    """Kalman update with ``H = [I 0]``, ``R = diag(R)``; returns the NIS, or −NIS when
    the innovation ``nu`` fails the gate (then nothing is updated)."""
    s00 = P[0, 0] + R[0]
    s11 = P[1, 1] + R[1]
    s22 = P[2, 2] + R[2]
    s01 = P[0, 1]
    s02 = P[0, 2]
    s12 = P[1, 2]
    out_S[0], out_S[1], out_S[2] = s00, s11, s22
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    det = s00 * c00 + s01 * c01 + s02 * c02
    i00, i01, i02 = c00 / det, c01 / det, c02 / det
    i11, i12, i22 = c11 / det, c12 / det, c22 / det
    nis = (nu[0] * (i00 * nu[0] + i01 * nu[1] + i02 * nu[2])
           + nu[1] * (i01 * nu[0] + i11 * nu[1] + i12 * nu[2])
           + nu[2] * (i02 * nu[0] + i12 * nu[1] + i22 * nu[2]))
    if do_gate and nis > gate:
        return -nis
    for r in range(n):
        U[r, 0], U[r, 1], U[r, 2] = P[r, 0], P[r, 1], P[r, 2]
    for r in range(n):
        K[r, 0] = U[r, 0] * i00 + U[r, 1] * i01 + U[r, 2] * i02
        K[r, 1] = U[r, 0] * i01 + U[r, 1] * i11 + U[r, 2] * i12
        K[r, 2] = U[r, 0] * i02 + U[r, 1] * i12 + U[r, 2] * i22
    for r in range(n):
        x[r] += K[r, 0] * nu[0] + K[r, 1] * nu[1] + K[r, 2] * nu[2]
    # P ← P − K Uᵀ  (= P − P_:θ S⁻¹ P_θ:), kept symmetric
    for r in range(n):
        for c in range(r, n):
            v = P[r, c] - (K[r, 0] * U[c, 0] + K[r, 1] * U[c, 1] + K[r, 2] * U[c, 2])
            P[r, c] = v
            P[c, r] = v
    return nis


@jit
def _pair_consistent(q_post_a, q_pred_b, q_meas_a, q_meas_b, dt, R, arw, gate, w4, w4b, w4c, r3):
    """Do two star samples agree with each other through the gyro (chi-square, 3 dof, with
    the noise of both samples and the ARW in between)?"""
    qconj_into(q_post_a, w4c)
    qmul_into(w4c, q_pred_b, w4)  # the gyro's rotation from a to b
    qconj_into(q_meas_a, w4c)
    qmul_into(w4c, q_meas_b, w4b)  # the star tracker's
    qerror_into(w4, w4b, r3)
    d2 = 0.0
    for k in range(3):
        d2 += r3[k] * r3[k] / (2.0 * R[k] + arw * arw * dt)
    return d2 < gate


@jit
def _reinit(P, x, n, R):
    """Restart the attitude: δθ forgets everything, its variance is the star noise."""
    for r in range(n):
        for c in range(3):
            P[r, c] = 0.0
            P[c, r] = 0.0
    for r in range(3):
        P[r, r] = R[r]
        x[r] = 0.0


@jit
def filter_pass(t_g, w_a, w_b, w_j, t_s, q_meas, use, j0, Minv, arw, rrw, R, gate, do_gate, estimate, cov,
                x0, P0, n, q_pred, q_post, resets, nu_out, S_out, nis_out, status, x, P):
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
        The first sample to start from (the first inside the gyro coverage at or after it).
    Minv : ndarray (3, 3)
        ``M⁻¹`` at the linearisation point.
    arw, rrw : float
        σ_v (rad/√s), σ_u (rad/s^1.5).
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
    Ng = t_g.shape[0]
    Ns = t_s.shape[0]
    for j in range(Ns):
        status[j] = STATUS_UNUSED
        nis_out[j] = 0.0
        for k in range(3):
            nu_out[j, k] = 0.0
            S_out[j, k] = 0.0
            resets[j, k] = 0.0
        for k in range(4):
            q_pred[j, k] = q_meas[j, k]
            q_post[j, k] = q_meas[j, k]
    for r in range(n):
        x[r] = x0[r]
        for c in range(n):
            P[r, c] = P0[r, c]
    j = j0
    while j < Ns and (t_s[j] < t_g[0] or use[j] == 0):
        j += 1
    if j >= Ns or Ng < 2:
        return 0
    _reinit(P, x, n, R)
    status[j] = STATUS_INIT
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
    W = np.zeros((9, n))
    U = np.zeros((n, 3))
    K = np.zeros((n, 3))
    z = np.zeros(3)
    nu = np.zeros(3)
    Sd = np.zeros(3)
    wc = np.zeros(3)
    we = np.zeros(3)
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
        if ts > t_g[Ng - 1]:
            break
        # propagate tc -> ts over the gyro intervals
        while tc < ts:
            te = t_g[i + 1] if t_g[i + 1] < ts else ts
            h = te - tc
            if h > 0.0:
                g = t_g[i + 1] - t_g[i]
                fa = (tc - t_g[i]) / g
                fe = (te - t_g[i]) / g
                for k in range(3):
                    wc[k] = w_a[i, k] + (w_b[i, k] - w_a[i, k]) * fa
                    we[k] = w_a[i, k] + (w_b[i, k] - w_a[i, k]) * fe
                if cov:
                    _substep(wc, we, w_j[i], h, Minv, GG, arw2, Att, Atp, Aq, phi, C, A, T3, T12)
                else:
                    _step_rotation(wc, we, h, phi)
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
            status[j] = STATUS_ACCEPTED
            continue
        _predict(P, x, n, Att, Atp, Aq, dT, rrw2, Minv, W)
        for r in range(3):
            for c in range(3):
                Att[r, c] = 1.0 if r == c else 0.0
                Aq[r, c] = 0.0
            for c in range(12):
                Atp[r, c] = 0.0
        dT = 0.0
        if estimate:
            qerror_into(q, q_meas[j], z)
            for k in range(3):
                nu[k] = z[k] - x[k]
                nu_out[j, k] = nu[k]
        if use[j] == 0:
            nis = -1.0
        else:
            nis = _update(P, x, n, nu, R, gate, do_gate and estimate, U, K, Sd)
        for k in range(3):
            S_out[j, k] = Sd[k]
        if nis < 0.0:
            status[j] = STATUS_REJECTED
            nis_out[j] = -nis
            consec_rej += 1
            if (estimate and consec_rej >= 2 and status[j_last] == STATUS_REJECTED and use[j] != 0
                    and _pair_consistent(q_post[j_last], q_pred[j], q_meas[j_last], q_meas[j],
                                         t_s[j] - t_s[j_last], R, arw, gate, w4, w4b, w4c, r3)):
                consistent_run += 1
            else:
                consistent_run = 0
            limit = 5 if accepted_since_init == 0 else 50
            if consec_rej >= limit and consistent_run >= 4:
                # the attitude was lost (or started on an outlier), and the star tracker
                # agrees with itself (not a burst of garbage): restart here
                if accepted_since_init == 0:
                    status[j_init] = STATUS_REJECTED
                else:
                    n_reinit += 1
                _reinit(P, x, n, R)
                for k in range(4):
                    q[k] = q_meas[j, k]
                status[j] = STATUS_INIT
                j_init = j
                accepted_since_init = 0
                consec_rej = 0
                consistent_run = 0
        else:
            status[j] = STATUS_ACCEPTED
            nis_out[j] = nis
            accepted_since_init += 1
            consec_rej = 0
            consistent_run = 0
        # fold δθ into the attitude (reset)
        if estimate and status[j] != STATUS_INIT:
            for k in range(3):
                resets[j, k] = x[k]
                phi[k] = x[k]
                x[k] = 0.0
            qpropagate_inplace(q, phi)
        for k in range(4):
            q_post[j, k] = q[k]
        j_last = j
    return n_reinit
