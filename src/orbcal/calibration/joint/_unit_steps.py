"""Numba step kernels of the unit batch filter (``_unit_kernels.unit_pass`` calls them; the
equations are in its docstring): the corrected rates, the structured covariance prediction
(only the rows and columns of δθ, δs and δg change), the Kalman update with ``H = [I, C_k, −ω]``
and a full 3x3 ``R``, the attitude restart. The generalisation of ``steps.py`` to N channels,
several heads, the latency and a Gauss-Markov bias per gyro; one gyro step accumulated into the
transition over a star interval is ``steps.substep`` (the triad's and the unit EKF's too).
"""

import numpy as np

from orbcal._jit import jit
from orbcal.calibration.joint import steps as _s
from orbcal.estimation._linalg import sym3_inverse, sym3_quadratic

__all__ = ["corrected_rates", "add_bias_noise", "predict", "update", "reinit"]


@jit
def corrected_rates(data, b, Gs, pat, rate, w_a, w_b, w_mid):
    """``ω̂_S = G_p (ω* − b)`` at the start and end of every gyro interval (``w_a``, ``w_b``,
    (Ng−1, 3)) and their mean ``w_mid``: a rate gyro's samples i and i+1, an integrating
    gyro's interval mean rate for both. ``data`` (Ng or Ng−1, N) is 0 where a channel is
    missing; ``Gs[pat[i]]`` has a zero column there."""
    N = data.shape[1]
    for i in range(pat.shape[0]):
        p = pat[i]
        for k in range(3):
            a = 0.0
            e = 0.0
            for c in range(N):
                g = Gs[p, k, c]
                a += g * (data[i, c] - b[c])
                if rate:
                    e += g * (data[i + 1, c] - b[c])
            if not rate:
                e = a
            w_a[i, k] = a
            w_b[i, k] = e
            w_mid[i, k] = 0.5 * (a + e)


@jit
def _phi_rows(v, out, Att, Atp, N, ns, ng, i_s, i_g, dT, co):
    """The changed rows of ``Φ`` (δθ, then δs, then δg) applied to the vector ``v`` (n,) into ``out``:
    ``θ' = Att θ + Atp [δb, vec δM] + c Atp_b δg``, ``s' = s + dT δb + ℓ δg``, ``g' = e δg``
    (the three θ rows accumulated side by side: independent sums, not one long chain)."""
    v0, v1, v2 = v[0], v[1], v[2]
    t0 = Att[0, 0] * v0 + Att[0, 1] * v1 + Att[0, 2] * v2
    t1 = Att[1, 0] * v0 + Att[1, 1] * v1 + Att[1, 2] * v2
    t2 = Att[2, 0] * v0 + Att[2, 1] * v1 + Att[2, 2] * v2
    for m in range(4 * N):
        w = v[3 + m]
        t0 += Atp[0, m] * w
        t1 += Atp[1, m] * w
        t2 += Atp[2, m] * w
    for i in range(ng):
        w = co[2] * v[i_g + i]
        t0 += Atp[0, i] * w
        t1 += Atp[1, i] * w
        t2 += Atp[2, i] * w
    out[0], out[1], out[2] = t0, t1, t2
    _phi_rows_sg(v, out, ns, ng, i_s, i_g, dT, co)


@jit
def _phi_rows_sg(v, out, ns, ng, i_s, i_g, dT, co):
    """The δs and δg rows of ``Φ`` applied to ``v`` into ``out[3:]``."""
    for i in range(ns):
        acc = v[i_s + i] + dT * v[3 + i]
        if ng > 0:
            acc += co[1] * v[i_g + i]
        out[3 + i] = acc
    for i in range(ng):
        out[3 + ns + i] = co[0] * v[i_g + i]


@jit
def _theta_block(W, N, ns, ng, i_s, i_g, dT, Att, Atp, co, V):
    """``V[0:3, 0:3] = Φ_θ W[0:3]ᵀ`` (nine independent sums, each in ``_phi_rows``' order) and
    ``V[0:3, 3:]``, the δs and δg rows of ``Φ`` applied to ``W[0:3]``."""
    for a in range(3):
        v0, v1, v2 = W[a, 0], W[a, 1], W[a, 2]
        t0 = Att[0, 0] * v0 + Att[0, 1] * v1 + Att[0, 2] * v2
        t1 = Att[1, 0] * v0 + Att[1, 1] * v1 + Att[1, 2] * v2
        t2 = Att[2, 0] * v0 + Att[2, 1] * v1 + Att[2, 2] * v2
        for m in range(4 * N):
            w = W[a, 3 + m]
            t0 += Atp[0, m] * w
            t1 += Atp[1, m] * w
            t2 += Atp[2, m] * w
        for i in range(ng):
            w = co[2] * W[a, i_g + i]
            t0 += Atp[0, i] * w
            t1 += Atp[1, i] * w
            t2 += Atp[2, i] * w
        V[a, 0], V[a, 1], V[a, 2] = t0, t1, t2
        for i in range(ns):
            acc = W[a, i_s + i] + dT * W[a, 3 + i]
            if ng > 0:
                acc += co[1] * W[a, i_g + i]
            V[a, 3 + i] = acc
        for i in range(ng):
            V[a, 3 + ns + i] = co[0] * W[a, i_g + i]


@jit
def add_bias_noise(P, N, i_v, i_s, G, q_vv, q_vs, q_ss, ch):
    """The noise of channel ``ch``'s bias state at ``i_v + ch`` whose integral drives ``s``
    (``i_s``, 0: none) and ``δθ = −G ∫``: ``Q_vv``, ``Q_vs``, ``Q_ss``, ``Q_θv = −G Q_vs``,
    ``Q_θs = −G Q_ss``, ``Q_θθ += G_i G_iᵀ Q_ss`` (``steps._add_integrated_noise`` per channel;
    first order in the interval's rotation, as the triad's). The unit batch's and the unit EKF's."""
    iv = i_v + ch
    P[iv, iv] += q_vv
    if i_s > 0:
        js = i_s + ch
        P[js, js] += q_ss
        P[js, iv] += q_vs
        P[iv, js] += q_vs
    for r in range(3):
        P[r, iv] -= G[r, ch] * q_vs
        P[iv, r] -= G[r, ch] * q_vs
        if i_s > 0:
            P[r, i_s + ch] -= G[r, ch] * q_ss
            P[i_s + ch, r] -= G[r, ch] * q_ss
        for c in range(3):
            P[r, c] += G[r, ch] * G[c, ch] * q_ss


@jit
def _axpy_rows(W, r, P, k0, a, f, m, n):
    """``W[r] += (f a[i]) P[k0 + i]`` for ``i < m``, one term after the other (the same sums
    as a loop over ``i`` of row updates), four rows of ``P`` per sweep along ``W[r]``."""
    i = 0
    while i + 4 <= m:
        a0, a1, a2, a3 = f * a[i], f * a[i + 1], f * a[i + 2], f * a[i + 3]
        q = k0 + i
        for c in range(n):
            w = W[r, c] + a0 * P[q, c]
            w = w + a1 * P[q + 1, c]
            w = w + a2 * P[q + 2, c]
            W[r, c] = w + a3 * P[q + 3, c]
        i += 4
    while i < m:
        a0 = f * a[i]
        q = k0 + i
        for c in range(n):
            W[r, c] += a0 * P[q, c]
        i += 1


@jit
def predict(P, x, n, N, i_s, i_g, Att, Atp, Aq, dT, rrw2, gm_tau, gm_s2, G, W, V, rows, co):
    """``x ← Φ x``, ``P ← Φ P Φᵀ + Q``: only the rows/columns of δθ (and δs, δg) change.

    ``W`` (nr+1, n): ``T = Φ_r P`` for the nr changed rows (the inner loops run along P's
    rows); ``V`` (nr, nr) the changed block; ``rows`` (nr,) int their indices; ``co`` (7,): the
    Gauss-Markov coefficients (``steps.gm_coefficients``) and the ``dT`` they are for."""
    npg = 4 * N
    ns = N if i_s > 0 else 0
    ng = N if i_g > 0 else 0
    nr = 3 + ns + ng
    if ng > 0 and dT != co[6]:  # the same interval as the last time: the same coefficients
        _s.gm_coefficients(dT, gm_tau, 1.0, co)
        co[6] = dT
    _phi_rows(x, W[nr], Att, Atp, N, ns, ng, i_s, i_g, dT, co)
    for a in range(nr):
        x[rows[a]] = W[nr, a]
    for r in range(3):
        a0, a1, a2 = Att[r, 0], Att[r, 1], Att[r, 2]
        for c in range(n):
            W[r, c] = a0 * P[0, c] + a1 * P[1, c] + a2 * P[2, c]
        _axpy_rows(W, r, P, 3, Atp[r], 1.0, npg, n)
        if ng > 0:
            _axpy_rows(W, r, P, i_g, Atp[r], co[2], ng, n)
    for i in range(ns):
        for c in range(n):
            W[3 + i, c] = P[i_s + i, c] + dT * P[3 + i, c]
        if ng > 0:
            for c in range(n):
                W[3 + i, c] += co[1] * P[i_g + i, c]
    for i in range(ng):
        for c in range(n):
            W[3 + ns + i, c] = co[0] * P[i_g + i, c]
    # the changed block V = Φ_r P Φ_rᵀ = Φ_r Wᵀ: the δθ rows in full, the others by symmetry
    _theta_block(W, N, ns, ng, i_s, i_g, dT, Att, Atp, co, V)
    for a in range(3, nr):
        for r in range(3):
            V[a, r] = V[r, a]
        _phi_rows_sg(W[a], V[a], ns, ng, i_s, i_g, dT, co)
    for a in range(nr):
        ra = rows[a]
        for c in range(n):
            P[ra, c] = W[a, c]
        for c in range(n):
            P[c, ra] = W[a, c]
    for a in range(nr):
        for bq in range(nr):
            P[rows[a], rows[bq]] = 0.5 * (V[a, bq] + V[bq, a])
    for r in range(3):
        for c in range(3):
            P[r, c] += Aq[r, c]
    for i in range(ns):
        if rrw2[i] > 0.0:
            q = rrw2[i]
            add_bias_noise(P, N, 3, i_s, G, q * dT, q * dT * dT / 2.0, q * dT * dT * dT / 3.0, i)
    for i in range(ng):
        q = gm_s2[i]
        if q > 0.0:
            add_bias_noise(P, N, i_g, i_s, G, q * co[3], q * co[4], q * co[5], i)


@jit
def update(P, x, n, nu, Rk, Ck, ia, wt, it, gate, do_gate, U, K, out_S, S):
    """Kalman update with ``H = [I, C_k at ia (ia < 0: none), −ω at it (it < 0: none)]`` and the
    full 3x3 ``Rk``; returns the NIS, or −NIS when ``nu`` (= z − Hx) fails the gate.
    ``U`` (3, n) = (P Hᵀ)ᵀ and ``K`` (n, 3) are workspaces (the inner loops run along P's rows)."""
    for a in range(3):
        for r in range(n):
            U[a, r] = P[a, r]
        if ia >= 0:
            c0, c1, c2 = Ck[a, 0], Ck[a, 1], Ck[a, 2]
            for r in range(n):
                U[a, r] += c0 * P[ia, r] + c1 * P[ia + 1, r] + c2 * P[ia + 2, r]
        if it >= 0:
            w = wt[a]
            for r in range(n):
                U[a, r] -= w * P[it, r]
    for a in range(3):
        for c in range(3):
            v = U[a, c]
            if ia >= 0:
                v += Ck[c, 0] * U[a, ia] + Ck[c, 1] * U[a, ia + 1] + Ck[c, 2] * U[a, ia + 2]
            if it >= 0:
                v -= wt[c] * U[a, it]
            S[a, c] = v
    s00, s11, s22 = S[0, 0] + Rk[0, 0], S[1, 1] + Rk[1, 1], S[2, 2] + Rk[2, 2]
    s01 = 0.5 * (S[0, 1] + S[1, 0]) + Rk[0, 1]
    s02 = 0.5 * (S[0, 2] + S[2, 0]) + Rk[0, 2]
    s12 = 0.5 * (S[1, 2] + S[2, 1]) + Rk[1, 2]
    out_S[0], out_S[1], out_S[2] = s00, s11, s22
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(s00, s11, s22, s01, s02, s12)
    if not ok:
        return -np.inf
    nis = sym3_quadratic(i00, i01, i02, i11, i12, i22, nu)
    if do_gate and nis > gate:
        return -nis
    for r in range(n):
        u0, u1, u2 = U[0, r], U[1, r], U[2, r]
        K[r, 0] = u0 * i00 + u1 * i01 + u2 * i02
        K[r, 1] = u0 * i01 + u1 * i11 + u2 * i12
        K[r, 2] = u0 * i02 + u1 * i12 + u2 * i22
    for r in range(n):
        x[r] += K[r, 0] * nu[0] + K[r, 1] * nu[1] + K[r, 2] * nu[2]
    for r in range(n):
        k0, k1, k2 = K[r, 0], K[r, 1], K[r, 2]
        for c in range(n):
            P[r, c] -= k0 * U[0, c] + k1 * U[1, c] + k2 * U[2, c]
    return nis


@jit
def reinit(P, x, n, Rk, Rd):
    """``steps.reinit`` with head k's full 3x3 noise ``Rk`` in S (``Rd`` (3,) a workspace)."""
    for r in range(3):
        Rd[r] = Rk[r, r]
    _s.reinit(P, x, n, Rd)
    for r in range(3):
        for c in range(3):
            if r != c:
                P[r, c] = Rk[r, c]
