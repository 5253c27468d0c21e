"""Numba step kernels of the calibration Kalman filter (``_ekf_kernels.run_filter`` calls them).

The parameters' inverse and the ARW shape (:func:`set_params`), the covariance prediction over an
accumulated interval with the random walks of ``b`` and ``vec M`` (:func:`predict15`, 15 states;
:func:`predict21`, 21 with a Gauss-Markov bias; both through :func:`flush`), the Joseph-form update
with ``H = [I 0 0]`` (:func:`update_joseph`), the attitude restart, the measured rate inside a gyro
interval (:func:`raw_at`) and a history row (:func:`record`). Equations in ``_ekf_kernels``'
docstring.
"""

import math

import numpy as np

from orbcal._jit import jit
from orbcal.calibration.joint._ekf_rates import rate_variance_forms
from orbcal.calibration.joint.steps import predict_gm, reset_transition
from orbcal.estimation._linalg import sym3_inverse, sym3_quadratic

__all__ = ["inv3_into", "set_params", "add_m_walk", "predict15", "predict21", "update_joseph", "restart_attitude",
           "flush", "raw_at", "record"]


@jit
def inv3_into(A, out):
    """``out = A⁻¹`` (3x3, cofactors); returns ``det A``."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c10 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c20 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c10 + A[0, 2] * c20
    out[0, 0] = c00 / det
    out[1, 0] = c10 / det
    out[2, 0] = c20 / det
    out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) / det
    out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) / det
    out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) / det
    out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) / det
    out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) / det
    out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) / det
    return det


@jit
def set_params(M, Minv, GG):
    """``Minv = M⁻¹``, ``GG = M⁻¹M⁻ᵀ`` (the ARW covariance shape in S)."""
    inv3_into(M, Minv)
    for r in range(3):
        for c in range(3):
            GG[r, c] = Minv[r, 0] * Minv[c, 0] + Minv[r, 1] * Minv[c, 1] + Minv[r, 2] * Minv[c, 2]


@jit
def add_m_walk(P, dT, wbar, qM2, Minv):
    """The random walk of ``vec M`` (intensity ``qM2``, 9) over ``dT`` and its coupling into
    ``δθ ≈ −M̂⁻¹ ∫ δM ω̄`` (``wbar`` the interval's mean Jacobian rate), first order in the
    interval's rotation: ``B[r, m] = −M̂⁻¹[r, c] ω̄_k`` for ``m = 3c + k``."""
    for m in range(9):
        q = qM2[m]
        if q > 0.0:
            c, k = m // 3, m % 3
            P[6 + m, 6 + m] += q * dT
            q2, q3 = q * dT * dT / 2.0, q * dT * dT * dT / 3.0 * wbar[k] * wbar[k]
            for r in range(3):
                v = -Minv[r, c] * wbar[k] * q2
                P[r, 6 + m] += v
                P[6 + m, r] += v
                for s2 in range(3):
                    P[r, s2] += Minv[r, c] * Minv[s2, c] * q3


@jit
def predict15(P, Att, Atp, Aq, dT, wbar, rrw2, qM2, Minv, GG, W, U):
    """``P ← Φ P Φᵀ + Q``, ``Φ = [[Att, Atp], [0, I]]``; the random walks of ``b`` (σ_u²) and
    of ``vec M`` (:func:`add_m_walk`) with their coupling into ``δθ`` to first order in the
    interval's rotation (``wbar`` its mean Jacobian rate). Only the θ rows/columns change."""
    for r in range(3):  # T = Φ_θ P (3x15, in W's first rows): P'_θp = T_p, P'_pp = P_pp
        for c in range(15):
            acc = Att[r, 0] * P[0, c] + Att[r, 1] * P[1, c] + Att[r, 2] * P[2, c]
            for m in range(12):
                acc += Atp[r, m] * P[3 + m, c]
            W[r, c] = acc
    for r in range(3):  # P'_θθ = T Φ_θᵀ (in U's first rows)
        for c in range(3):
            acc = W[r, 0] * Att[c, 0] + W[r, 1] * Att[c, 1] + W[r, 2] * Att[c, 2]
            for m in range(12):
                acc += W[r, 3 + m] * Atp[c, m]
            U[r, c] = acc
    for r in range(3):
        for c in range(3, 15):
            P[r, c] = W[r, c]
            P[c, r] = W[r, c]
        for c in range(3):
            P[r, c] = 0.5 * (U[r, c] + U[c, r]) + Aq[r, c]
    if rrw2 > 0.0:  # δθ ≈ −M̂⁻¹ ∫ δb: Q_bb = σ_u² T, Q_θb = −M̂⁻¹ σ_u² T²/2, Q_θθ += M̂⁻¹M̂⁻ᵀ σ_u² T³/3
        q2, q3 = rrw2 * dT * dT / 2.0, rrw2 * dT * dT * dT / 3.0
        for r in range(3):
            P[3 + r, 3 + r] += rrw2 * dT
            for c in range(3):
                P[r, 3 + c] -= Minv[r, c] * q2
                P[3 + c, r] -= Minv[r, c] * q2
                P[r, c] += GG[r, c] * q3
    add_m_walk(P, dT, wbar, qM2, Minv)


@jit
def predict21(P, Att, Atp, Aq, dT, wbar, rrw2, qM2, Minv, gm_tau, gm_sigma2, xz, W21, co):
    """The 21-state prediction (a Gauss-Markov bias, ``steps.predict_gm`` on ``x = 0``) and
    the random walk of ``vec M`` as in :func:`predict15`."""
    predict_gm(P, xz, Att, Atp, Aq, dT, rrw2, gm_tau, gm_sigma2, Minv, W21, co)
    add_m_walk(P, dT, wbar, qM2, Minv)


@jit
def update_joseph(P, nu, R, gate, K, L, Z, dx):
    """Kalman update with ``H = [I 0 0]``, ``R = diag(R)`` (Joseph form). Returns the NIS,
    or −NIS when ``nu`` fails the gate (nothing is changed then); ``dx`` gets ``K ν``."""
    n = P.shape[0]
    s00 = P[0, 0] + R[0]
    s11 = P[1, 1] + R[1]
    s22 = P[2, 2] + R[2]
    s01 = P[0, 1]
    s02 = P[0, 2]
    s12 = P[1, 2]
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(s00, s11, s22, s01, s02, s12)
    if not ok:
        return -np.inf
    nis = sym3_quadratic(i00, i01, i02, i11, i12, i22, nu)
    if nis > gate:
        return -nis
    # L = P Hᵀ, K = L S⁻¹, dx = K ν
    for r in range(n):
        l0, l1, l2 = P[r, 0], P[r, 1], P[r, 2]
        L[r, 0], L[r, 1], L[r, 2] = l0, l1, l2
        K[r, 0] = l0 * i00 + l1 * i01 + l2 * i02
        K[r, 1] = l0 * i01 + l1 * i11 + l2 * i12
        K[r, 2] = l0 * i02 + l1 * i12 + l2 * i22
        dx[r] = K[r, 0] * nu[0] + K[r, 1] * nu[1] + K[r, 2] * nu[2]
    # Joseph: P⁺ = (I−KH) P (I−KH)ᵀ + K R Kᵀ = P − K Lᵀ − Z Kᵀ + K R Kᵀ, Z = L − K P_θθ
    for r in range(n):
        for k in range(3):
            Z[r, k] = L[r, k] - (K[r, 0] * L[k, 0] + K[r, 1] * L[k, 1] + K[r, 2] * L[k, 2])
    for r in range(n):  # L ← K R − L: then P⁺ = P + K Lᵀ − Z Kᵀ
        for k in range(3):
            L[r, k] = R[k] * K[r, k] - L[r, k]
    for r in range(n):
        k0, k1, k2, z0, z1, z2 = K[r, 0], K[r, 1], K[r, 2], Z[r, 0], Z[r, 1], Z[r, 2]
        for c in range(r, n):
            v = (P[r, c] + k0 * L[c, 0] + k1 * L[c, 1] + k2 * L[c, 2]
                 - z0 * K[c, 0] - z1 * K[c, 1] - z2 * K[c, 2])
            P[r, c] = v
            P[c, r] = v
    return nis


@jit
def restart_attitude(P, R):
    """The attitude forgets everything: ``P_θθ = R``, no correlation with the parameters."""
    for r in range(P.shape[0]):
        for c in range(3):
            P[r, c] = 0.0
            P[c, r] = 0.0
    for r in range(3):
        P[r, r] = R[r]


@jit
def flush(P, Att, Atp, Aq, dT, wsum, rrw2, qM2, Minv, GG, pq, W, U, wbar, gm_tau, gm_sigma2, xz, co):
    """Propagate the covariance over the accumulated interval and restart the accumulation."""
    for k in range(3):
        wbar[k] = wsum[k] / dT
        wsum[k] = 0.0
    if P.shape[0] == 21:
        predict21(P, Att, Atp, Aq, dT, wbar, rrw2, qM2, Minv, gm_tau, gm_sigma2, xz, W, co)
    else:
        predict15(P, Att, Atp, Aq, dT, wbar, rrw2, qM2, Minv, GG, W, U)
    rate_variance_forms(P, Minv, pq)
    reset_transition(Att, Atp, Aq)


@jit
def raw_at(raw, increments, t_g, i, t, out):
    """The measured rate at ``t`` in gyro interval ``i`` (linear, or the interval's mean)."""
    if increments:
        for k in range(3):
            out[k] = raw[i, k]
    else:
        f = (t - t_g[i]) / (t_g[i + 1] - t_g[i])
        for k in range(3):
            out[k] = raw[i, k] + (raw[i + 1, k] - raw[i, k]) * f


@jit
def record(hist, row, b, M, P):
    """Row ``row`` of the history ``hist`` (H, 24): ``b``, ``vec M`` and their σ from ``P``."""
    for k in range(3):
        hist[row, k] = b[k]
        hist[row, 12 + k] = math.sqrt(max(P[3 + k, 3 + k], 0.0))
    for r in range(3):
        for c in range(3):
            m = 3 * r + c
            hist[row, 3 + m] = M[r, c]
            hist[row, 15 + m] = math.sqrt(max(P[6 + m, 6 + m], 0.0))
