"""Numba step kernels of the batch filter (``_batch_kernels.filter_pass`` calls them).

One gyro step accumulated into the transition over a star interval, the structured
covariance prediction (only the rows and columns of δθ, and δs, change), the Kalman update
with ``H = [I 0]``, the attitude restart, and the self-consistency test of two star samples.
Equations in ``_batch_kernels``' docstring.

The gyro record's ends, for every pass kernel (the batch's, the unit's, both EKFs): a star
sample at most ``GYRO_EDGE_TOL_S`` (1 µs, the reader's constant) before the first or after the
last gyro sample is inside the record (:func:`before_record`, :func:`after_record`); the
propagation to it extrapolates the end interval's rate (:func:`step_end`), over at most 1 µs.
"""

import math

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import coning_increment_into, dcm_exp_neg_into, qconj_into, qerror_into, qmul_into
from orbcal.calibration.joint.status import UNUSED
from orbcal.estimation._linalg import sym3_inverse, sym3_quadratic
from orbcal.telemetry._streams import GYRO_EDGE_TOL_S

__all__ = ["substep", "reset_transition", "predict", "predict_gm", "gm_coefficients", "update", "reinit",
           "pair_consistent", "start_pass", "before_record", "after_record", "step_end", "GYRO_EDGE_TOL_S"]


@jit
def before_record(t_g, t):  # more than GYRO_EDGE_TOL_S before the first gyro sample?
    return t < t_g[0] - GYRO_EDGE_TOL_S


@jit
def after_record(t_g, t):  # more than GYRO_EDGE_TOL_S after the last gyro sample?
    return t > t_g[t_g.shape[0] - 1] + GYRO_EDGE_TOL_S


@jit
def step_end(t_g, i, t):
    """The end of a propagation step in gyro interval ``i`` towards ``t`` (s): ``t_g[i + 1]``
    when it comes first, else ``t``; in the last interval always ``t`` (a star sample up to
    ``GYRO_EDGE_TOL_S`` after the record: that interval's rate extrapolated; before the
    record the first interval's rate is extrapolated by the interpolation itself)."""
    if i < t_g.shape[0] - 2 and t_g[i + 1] < t:
        return t_g[i + 1]
    return t


@jit
def substep(w0, w1, wj, h, G, N, s, Q, Att, Atp, Aq, phi, C, A, T3, Tp):
    """One gyro step of length ``h`` (rate ``w0`` → ``w1`` linearly, Jacobian rate ``wj``)
    accumulated into ``Att`` (3x3), ``Atp`` (3x4N: ``[δb (N), vec δM (3N, row-major)]``) and
    ``Aq`` (3x3) of a unit whose rate is ``ω̂ = G (ω* − b)`` (``G`` 3xN: ``M⁻¹`` of a triad, the
    least-squares gain of N channels) and whose step noise is ``s Q`` (3x3: the triad's
    ``σ_v² h M⁻¹M⁻ᵀ``, the unit's ``h G diag(σ²) Gᵀ``); the step's rotation vector (with the
    coning term ``h²/12 w0 × w1``) is left in ``phi``. ``C`` (3x3), ``A``
    (3xN), ``T3`` (3x3), ``Tp`` (3x4N) work. A zero column of ``G`` (a missing channel) adds
    nothing to ``Atp``."""
    coning_increment_into(w0, w1, h, phi)
    dcm_exp_neg_into(phi, C)
    for c in range(N):  # A = −h (I − [φ×]/2) G
        m0, m1, m2 = G[0, c], G[1, c], G[2, c]
        A[0, c] = -h * (m0 - 0.5 * (-phi[2] * m1 + phi[1] * m2))
        A[1, c] = -h * (m1 - 0.5 * (phi[2] * m0 - phi[0] * m2))
        A[2, c] = -h * (m2 - 0.5 * (-phi[1] * m0 + phi[0] * m1))
    # Att ← C Att ; Atp ← C Atp + [A, A ⊗ wjᵀ] ; Aq ← C Aq Cᵀ + s Q
    for r in range(3):
        for c in range(3):
            T3[r, c] = C[r, 0] * Att[0, c] + C[r, 1] * Att[1, c] + C[r, 2] * Att[2, c]
    for r in range(3):
        for c in range(3):
            Att[r, c] = T3[r, c]
    npg = 4 * N
    for r in range(3):
        for c in range(npg):
            Tp[r, c] = C[r, 0] * Atp[0, c] + C[r, 1] * Atp[1, c] + C[r, 2] * Atp[2, c]
    for r in range(3):
        for i in range(N):
            a = A[r, i]
            if a != 0.0:
                Tp[r, i] += a
                Tp[r, N + 3 * i] += a * wj[0]
                Tp[r, N + 3 * i + 1] += a * wj[1]
                Tp[r, N + 3 * i + 2] += a * wj[2]
        for c in range(npg):
            Atp[r, c] = Tp[r, c]
    for r in range(3):
        for c in range(3):
            T3[r, c] = C[r, 0] * Aq[0, c] + C[r, 1] * Aq[1, c] + C[r, 2] * Aq[2, c]
    for r in range(3):
        for c in range(3):
            Aq[r, c] = T3[r, 0] * C[c, 0] + T3[r, 1] * C[c, 1] + T3[r, 2] * C[c, 2] + s * Q[r, c]



@jit
def reset_transition(Att, Atp, Aq):
    """A star interval's transition afresh: ``Att = I``, ``Atp = 0``, ``Aq = 0`` (every pass kernel)."""
    for r in range(3):
        for c in range(3):
            Att[r, c] = 1.0 if r == c else 0.0
            Aq[r, c] = 0.0
        for c in range(Atp.shape[1]):
            Atp[r, c] = 0.0

@jit
def predict(P, x, n, Att, Atp, Aq, dT, rrw2, Minv, W):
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
    if n == 18 and rrw2 > 0.0:  # θ = −M⁻¹ ∫ b: Q_θb = −M⁻¹ q2, Q_θs = −M⁻¹ q3, Q_θθ += M⁻¹M⁻ᵀ q3
        _add_integrated_noise(P, 3, rrw2 * dT, rrw2 * dT * dT / 2.0, rrw2 * dT * dT * dT / 3.0, Minv)


@jit
def update(P, x, n, nu, R, gate, do_gate, U, K, out_S):
    """Kalman update with ``H = [I 0]``, ``R = diag(R)``; returns the NIS, or −NIS when
    the innovation ``nu`` fails the gate (then nothing is updated)."""
    s00 = P[0, 0] + R[0]
    s11 = P[1, 1] + R[1]
    s22 = P[2, 2] + R[2]
    s01 = P[0, 1]
    s02 = P[0, 2]
    s12 = P[1, 2]
    out_S[0], out_S[1], out_S[2] = s00, s11, s22
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(s00, s11, s22, s01, s02, s12)
    if not ok:
        return -np.inf  # S not positive definite: nothing is updated
    nis = sym3_quadratic(i00, i01, i02, i11, i12, i22, nu)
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
def pair_consistent(q_post_a, q_pred_b, q_meas_a, q_meas_b, dt, R, arw, gate, w4, w4b, w4c, r3):
    """Do two star samples agree through the gyro (χ², 3 dof, both samples' noise and the ARW between)?"""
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
def reinit(P, x, n, R):
    """Restart the attitude: δθ forgets everything, its variance is the star noise."""
    for r in range(n):
        for c in range(3):
            P[r, c] = 0.0
            P[c, r] = 0.0
    for r in range(3):
        P[r, r] = R[r]
        x[r] = 0.0


@jit
def gm_coefficients(dT, tau, sigma2, out):
    """The exact discrete first-order Gauss-Markov step over ``dT`` (s) with correlation time
    ``tau`` (s) and stationary variance ``sigma2``: ``out = [e, ℓ, c, q_gg, q_gs, q_ss]`` with
    ``g' = e g + w``, ``∫g = ℓ g + ∫w-part`` over the step, ``c = ℓ/dT`` (the mean of
    ``e^{−t/τ}`` over the step), ``Q_gg = σ²(1 − e²)``, and the covariances of the noise's
    integral ``s = ∫ g dt`` with ``g`` and with itself (``q_c = 2σ²/τ``)::

        q_gs = q_c τ² [(1 − e) − (1 − e²)/2],   q_ss = q_c τ³ [x − 2(1 − e) + (1 − e²)/2],  x = dT/τ

    (by their power series for small ``x``, where the brackets cancel)."""
    x = dT / tau
    e = math.exp(-x)
    one_e = -math.expm1(-x)
    qc = 2.0 * sigma2 / tau
    out[0] = e
    out[1] = tau * one_e
    out[2] = one_e / x if x > 0.0 else 1.0
    out[3] = -sigma2 * math.expm1(-2.0 * x)
    if x < 0.1:
        # h(x) = Σ (−1)^{k+1} (1 − 2^{k−1}) x^k/k!,  f(x) = Σ (−1)^{k+1} (2^{k−1} − 2) x^k/k!  (k ≥ 2, 3)
        hs, fs, term, p2 = 0.0, 0.0, x, 1.0
        for k in range(2, 16):
            term *= x / k
            p2 *= 2.0
            sgn = 1.0 if k % 2 == 1 else -1.0
            hs += sgn * (1.0 - p2) * term
            fs += sgn * (p2 - 2.0) * term
    else:
        hs = one_e + 0.5 * math.expm1(-2.0 * x)
        fs = x - 2.0 * one_e - 0.5 * math.expm1(-2.0 * x)
    out[4] = qc * tau * tau * hs
    out[5] = qc * tau * tau * tau * fs


@jit
def _phi21(i, v, Att, Atp, dT, co):
    """Row ``i`` (0-2 θ, 3-5 s, 6-8 g) of the 21-state transition applied to ``v`` (21,)."""
    if i < 3:
        acc = Att[i, 0] * v[0] + Att[i, 1] * v[1] + Att[i, 2] * v[2]
        for m in range(12):
            acc += Atp[i, m] * v[3 + m]
        for m in range(3):
            acc += co[2] * Atp[i, m] * v[18 + m]
        return acc
    if i < 6:
        k = i - 3
        return v[15 + k] + dT * v[3 + k] + co[1] * v[18 + k]
    return co[0] * v[18 + i - 6]


@jit
def predict_gm(P, x, Att, Atp, Aq, dT, rrw2, gm_tau, gm_sigma2, Minv, W, co):
    """``x ← Φ x``, ``P ← Φ P Φᵀ + Q`` for the 21-state filter with a Gauss-Markov bias.

    State ``[δθ (3), δb (3), vec δM (9), δs (3), δg (3)]``: the gyro's bias is ``b + g``,
    ``b`` constant or a random walk (``rrw2``), ``g`` first-order Markov (``gm_tau`` s,
    stationary variance ``gm_sigma2``), ``s = ∫ (b + g) dt``. Over the interval: ``θ'`` as in
    :func:`predict` plus ``c Φ_θb g`` (``c`` the mean decay of ``g``, :func:`gm_coefficients`),
    ``s' = s + dT b + ℓ g``, ``g' = e g``; ``Q`` of the walk and of ``g`` exact for ``s`` and
    ``g`` and coupled into ``δθ`` through ``−M⁻¹`` (first order in the interval's rotation, as
    the random walk of :func:`predict`). ``W`` (19, 21) and ``co`` (6,) are workspaces.
    Only the rows and columns of δθ, δs and δg change.
    """
    gm_coefficients(dT, gm_tau, gm_sigma2, co)
    e, ell, cg = co[0], co[1], co[2]
    # x' = Φ x: the rows of δθ, δs, δg (the products in _phi21's order: the same numbers)
    for i in range(9):
        W[18, i] = _phi21(i, x, Att, Atp, dT, co)
    for i in range(3):
        x[i] = W[18, i]
        x[15 + i] = W[18, 3 + i]
        x[18 + i] = W[18, 6 + i]
    # T = Φ_r P for the changed rows r (rows 0..8 of W), written out (no column copies)
    for c in range(21):
        for r in range(3):
            acc = Att[r, 0] * P[0, c] + Att[r, 1] * P[1, c] + Att[r, 2] * P[2, c]
            for m in range(12):
                acc += Atp[r, m] * P[3 + m, c]
            for m in range(3):
                acc += cg * Atp[r, m] * P[18 + m, c]
            W[r, c] = acc
        for k in range(3):
            W[3 + k, c] = P[15 + k, c] + dT * P[3 + k, c] + ell * P[18 + k, c]
            W[6 + k, c] = e * P[18 + k, c]
    # Φ_r P Φ_r'ᵀ (rows 9..17): row a of T through the changed rows of Φ
    for a in range(9):
        for r in range(3):
            acc = Att[r, 0] * W[a, 0] + Att[r, 1] * W[a, 1] + Att[r, 2] * W[a, 2]
            for m in range(12):
                acc += Atp[r, m] * W[a, 3 + m]
            for m in range(3):
                acc += cg * Atp[r, m] * W[a, 18 + m]
            W[9 + a, r] = acc
        for k in range(3):
            W[9 + a, 3 + k] = W[a, 15 + k] + dT * W[a, 3 + k] + ell * W[a, 18 + k]
            W[9 + a, 6 + k] = e * W[a, 18 + k]
    rows = (0, 1, 2, 15, 16, 17, 18, 19, 20)
    for a in range(9):
        ra = rows[a]
        for c in range(3, 15):
            P[ra, c] = W[a, c]
            P[c, ra] = W[a, c]
        for bq in range(9):
            P[ra, rows[bq]] = 0.5 * (W[9 + a, bq] + W[9 + bq, a])
    for r in range(3):
        for c in range(3):
            P[r, c] += Aq[r, c]
    if rrw2 > 0.0:
        q1 = rrw2 * dT
        q2 = rrw2 * dT * dT / 2.0
        q3 = rrw2 * dT * dT * dT / 3.0
        _add_integrated_noise(P, 3, q1, q2, q3, Minv)
    if gm_sigma2 > 0.0:
        _add_integrated_noise(P, 18, co[3], co[4], co[5], Minv)


@jit
def _add_integrated_noise(P, i0, q_vv, q_vs, q_ss, Minv):
    """Add the noise of a bias state at ``i0`` (3) whose integral is ``s`` (15..17) and drives
    ``δθ = −M⁻¹ ∫``: ``Q_vv``, ``Q_vs``, ``Q_ss`` per axis, ``Q_θv = −M⁻¹ Q_vs``,
    ``Q_θs = −M⁻¹ Q_ss``, ``Q_θθ += M⁻¹M⁻ᵀ Q_ss``."""
    for r in range(3):
        P[i0 + r, i0 + r] += q_vv
        P[15 + r, 15 + r] += q_ss
        P[15 + r, i0 + r] += q_vs
        P[i0 + r, 15 + r] += q_vs
        for c in range(3):
            P[r, i0 + c] -= Minv[r, c] * q_vs
            P[i0 + c, r] -= Minv[r, c] * q_vs
            P[r, 15 + c] -= Minv[r, c] * q_ss
            P[15 + c, r] -= Minv[r, c] * q_ss
            gg = 0.0
            for k in range(3):
                gg += Minv[r, k] * Minv[c, k]
            P[r, c] += gg * q_ss


@jit
def start_pass(t_g, t_s, q_meas, use, j0, x0, P0, n, x, P, q_pred, q_post, resets, nu_out, S_out, nis_out, status):
    """The start of a filter pass (the batch's and the unit's): every star sample's outputs
    cleared (status UNUSED, attitudes the measured ones), the state ``x, P`` set to the prior
    ``x0, P0`` (n); returns the first usable star sample at or after ``j0`` inside the gyro
    record (to ``GYRO_EDGE_TOL_S``), or −1 when there is none (or fewer than two gyro samples)."""
    Ng = t_g.shape[0]
    Ns = t_s.shape[0]
    for j in range(Ns):
        status[j] = UNUSED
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
    while j < Ns and (before_record(t_g, t_s[j]) or use[j] == 0):
        j += 1
    if j >= Ns or Ng < 2 or after_record(t_g, t_s[j]):
        return -1
    return j
