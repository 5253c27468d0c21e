"""Numba step kernels of the unit calibration EKF (:mod:`orbcal.calibration.joint.unit_ekf`; the
time loop is :mod:`~orbcal.calibration.joint._unit_ekf_kernels`).

Error state (resolved in the reference head's frame S)::

    x = [δθ (3), δb (N), vec δM (3N, row-major), δα (3 per further head), δτ (0/1), δs (N or 0), δg (N or 0)]

``s = ∫ (b + g) dt`` (present with a random-walk or Gauss-Markov bias: the mean bias over the
span is ``s/T``), ``g`` the Gauss-Markov term (present when ``meta.json`` states it). The gains
of a channel pattern ``c``: ``G = (M_cᵀ W M_c)⁻¹ M_cᵀ W`` (3, N; zero columns outside ``c``),
``W = diag σ_i⁻²``; its parity basis ``U`` (N, D): ``Uᵀ M_c = 0``, ``Uᵀ diag(σ²) U = I``.
"""

import math

import numpy as np

from orbcal._jit import jit
from orbcal.calibration.joint._unit_steps import add_bias_noise
from orbcal.estimation._linalg import sym3_inverse, sym3_quadratic

__all__ = ["gain_into", "parity_basis_into", "predict", "update_star", "update_scalar",
           "rate_forms_into", "restart_attitude", "record"]


@jit
def gain_into(M, mask, w, arw2, G, GQ, A):
    """``G`` (3, N) and ``GQ = G diag(arw2) Gᵀ`` (3, 3) of the channels ``mask`` (N, int8) at ``M``
    (N, 3), weights ``w`` (N); ``A`` (3, 3) work. Returns False (G = 0) when they give no rate."""
    N = M.shape[0]
    cnt = 0
    for i in range(N):
        cnt += mask[i]
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for i in range(N):
                if mask[i]:
                    acc += w[i] * M[i, r] * M[i, c]
            A[r, c] = acc
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(A[0, 0], A[1, 1], A[2, 2], A[0, 1], A[0, 2], A[1, 2])
    for r in range(3):
        for i in range(N):
            G[r, i] = 0.0
        for c in range(3):
            GQ[r, c] = 0.0
    if cnt < 3 or not ok:
        return False
    for i in range(N):
        if mask[i]:
            m0, m1, m2 = w[i] * M[i, 0], w[i] * M[i, 1], w[i] * M[i, 2]
            G[0, i] = i00 * m0 + i01 * m1 + i02 * m2
            G[1, i] = i01 * m0 + i11 * m1 + i12 * m2
            G[2, i] = i02 * m0 + i12 * m1 + i22 * m2
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for i in range(N):
                acc += G[r, i] * G[c, i] * arw2[i]
            GQ[r, c] = acc
    return True


@jit
def parity_basis_into(M, mask, sig, V0, D, U, Mw, A):
    """The parity basis at ``M``: the nominal basis ``V0`` (N, D; orthonormal in the whitened
    channels, zero outside ``mask``) projected off the whitened ``M_c/σ_c`` and re-orthonormalised
    (Gram-Schmidt), returned unwhitened, ``U = u/σ`` (N, D): ``z = Uᵀ(ω* − b)`` has unit covariance
    and no rotation in it. ``Mw`` (N, 3), ``A`` (3, 3) work."""
    N = M.shape[0]
    for i in range(N):
        for k in range(3):
            Mw[i, k] = M[i, k] / sig[i] if mask[i] else 0.0
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for i in range(N):
                acc += Mw[i, r] * Mw[i, c]
            A[r, c] = acc
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(A[0, 0], A[1, 1], A[2, 2], A[0, 1], A[0, 2], A[1, 2])
    for ll in range(D):
        p0, p1, p2 = 0.0, 0.0, 0.0
        for i in range(N):
            p0 += Mw[i, 0] * V0[i, ll]
            p1 += Mw[i, 1] * V0[i, ll]
            p2 += Mw[i, 2] * V0[i, ll]
        c0 = i00 * p0 + i01 * p1 + i02 * p2
        c1 = i01 * p0 + i11 * p1 + i12 * p2
        c2 = i02 * p0 + i12 * p1 + i22 * p2
        for i in range(N):  # u = (I − Mw (MwᵀMw)⁻¹ Mwᵀ) v
            U[i, ll] = V0[i, ll] - (Mw[i, 0] * c0 + Mw[i, 1] * c1 + Mw[i, 2] * c2) if mask[i] else 0.0
        for m in range(ll):
            d = 0.0
            for i in range(N):
                d += U[i, m] * U[i, ll]
            for i in range(N):
                U[i, ll] -= d * U[i, m]
        nrm = 0.0
        for i in range(N):
            nrm += U[i, ll] * U[i, ll]
        nrm = np.sqrt(nrm)
        for i in range(N):
            U[i, ll] /= nrm
    for ll in range(D):  # orthonormal in the whitened channels: unwhiten
        for i in range(N):
            U[i, ll] = U[i, ll] / sig[i] if mask[i] else 0.0
    return ok


@jit
def _phi_row(a, X, j, N, Att, Atp, dT, i_s, i_g, e, ell, cg):
    """Row ``a`` of the transition's changed rows (0-2 δθ, then δs (N), then δg (N)) applied to the
    vector ``X[j]`` (read in place: no array views in the inner loop)."""
    if a < 3:
        acc = Att[a, 0] * X[j, 0] + Att[a, 1] * X[j, 1] + Att[a, 2] * X[j, 2]
        for m in range(4 * N):
            acc += Atp[a, m] * X[j, 3 + m]
        if i_g > 0:
            for m in range(N):
                acc += cg * Atp[a, m] * X[j, i_g + m]
        return acc
    k = a - 3
    if k < N and i_s > 0:
        acc = X[j, i_s + k] + dT * X[j, 3 + k]
        if i_g > 0:
            acc += ell * X[j, i_g + k]
        return acc
    return e * X[j, i_g + k - N]


@jit
def predict(P, n, N, Att, Atp, Aq, dT, G, rrw2, i_s, i_g, co, W, V, rows):
    """``P ← Φ P Φᵀ + Q`` over an accumulated interval (the error state is 0 here: folded).

    Only the rows/columns of δθ, δs and δg change: ``T = Φ_R P`` (``W``), ``Φ_R P Φ_Rᵀ`` (``V``).
    ``co`` (N, 6) each channel's Gauss-Markov step (``steps.gm_coefficients`` with its σ²; the
    transition's ``e, ℓ, c`` are the same in every row) when ``i_g > 0``; ``rrw2`` (N) the
    channels' random walk; ``rows`` (3 + 2N) int work."""
    nr = 3
    for a in range(3):
        rows[a] = a
    if i_s > 0:
        for k in range(N):
            rows[nr] = i_s + k
            nr += 1
    if i_g > 0:
        for k in range(N):
            rows[nr] = i_g + k
            nr += 1
    e, ell, cg = (co[0, 0], co[0, 1], co[0, 2]) if i_g > 0 else (1.0, 0.0, 0.0)
    for c in range(n):  # P symmetric: its row c is its column c
        for a in range(nr):
            W[a, c] = _phi_row(a, P, c, N, Att, Atp, dT, i_s, i_g, e, ell, cg)
    for a in range(nr):
        for b in range(nr):
            V[a, b] = _phi_row(b, W, a, N, Att, Atp, dT, i_s, i_g, e, ell, cg)
    first_changed = i_s if i_s > 0 else n
    for a in range(nr):
        ra = rows[a]
        for c in range(3, first_changed):
            P[ra, c] = W[a, c]
            P[c, ra] = W[a, c]
    for a in range(nr):
        for b in range(nr):
            P[rows[a], rows[b]] = 0.5 * (V[a, b] + V[b, a])
    for r in range(3):
        for c in range(3):
            P[r, c] += Aq[r, c]
    for ch in range(N):
        if rrw2[ch] > 0.0:
            q = rrw2[ch]
            add_bias_noise(P, N, 3, i_s, G, q * dT, q * dT * dT / 2.0, q * dT * dT * dT / 3.0, ch)
        if i_g > 0 and co[ch, 3] > 0.0:
            add_bias_noise(P, N, i_g, i_s, G, co[ch, 3], co[ch, 4], co[ch, 5], ch)


@jit
def rate_forms_into(P, G, N, pq):
    """``pq[k]`` (3, 4, 4): the quadratic form in ``(1, ω)`` of the variance of component ``k`` of
    the rate error ``−G(δb + δM ω)`` with the whole covariance of ``[δb, vec δM]``
    (``_ekf_rates.rate_variance_forms`` with ``M̂⁻¹`` replaced by ``G``)."""
    for k in range(3):
        for u in range(4):
            for w in range(u, 4):
                acc = 0.0
                for c in range(N):
                    gc = G[k, c]
                    if gc == 0.0:
                        continue
                    ic = 3 + c if u == 0 else 3 + N + 3 * c + u - 1
                    for d in range(N):
                        jd = 3 + d if w == 0 else 3 + N + 3 * d + w - 1
                        acc += gc * G[k, d] * P[ic, jd]
                pq[k, u, w] = acc
                pq[k, w, u] = acc


@jit
def update_star(P, n, nu, Rk, Ck, ia, wt, it, gate, U, K, dx, S):
    """Kalman update with ``H = [I, C_k at ia (< 0: none), −ω at it (< 0: none)]`` and
    the full 3x3 ``Rk``; ``dx = K ν``. Returns the NIS, or −NIS when ``nu`` fails the gate (nothing
    changed then). ``S`` (3x3) works (the innovation covariance)."""
    for r in range(n):  # U = P Hᵀ
        for a in range(3):
            v = P[r, a]
            if ia >= 0:
                v += P[r, ia] * Ck[a, 0] + P[r, ia + 1] * Ck[a, 1] + P[r, ia + 2] * Ck[a, 2]
            if it >= 0:
                v -= P[r, it] * wt[a]
            U[r, a] = v
    for a in range(3):
        for c in range(3):
            v = U[a, c]
            if ia >= 0:
                v += Ck[a, 0] * U[ia, c] + Ck[a, 1] * U[ia + 1, c] + Ck[a, 2] * U[ia + 2, c]
            if it >= 0:
                v -= wt[a] * U[it, c]
            S[a, c] = v
    for a in range(3):
        for c in range(3):
            S[a, c] = 0.5 * (S[a, c] + S[c, a]) + Rk[a, c] if c >= a else S[c, a]
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(S[0, 0], S[1, 1], S[2, 2], S[0, 1], S[0, 2], S[1, 2])
    if not ok:
        return -np.inf
    nis = sym3_quadratic(i00, i01, i02, i11, i12, i22, nu)
    if nis > gate:
        return -nis
    for r in range(n):
        K[r, 0] = U[r, 0] * i00 + U[r, 1] * i01 + U[r, 2] * i02
        K[r, 1] = U[r, 0] * i01 + U[r, 1] * i11 + U[r, 2] * i12
        K[r, 2] = U[r, 0] * i02 + U[r, 1] * i12 + U[r, 2] * i22
        dx[r] = K[r, 0] * nu[0] + K[r, 1] * nu[1] + K[r, 2] * nu[2]
    # P⁺ = P − K Uᵀ (= P − P Hᵀ S⁻¹ H P, the optimal gain's Joseph form), kept symmetric
    for r in range(n):
        k0, k1, k2 = K[r, 0], K[r, 1], K[r, 2]
        for c in range(r, n):
            v = P[r, c] - (k0 * U[c, 0] + k1 * U[c, 1] + k2 * U[c, 2])
            P[r, c] = v
            P[c, r] = v
    return nis


@jit
def update_scalar(P, x, n, idx, hv, nh, z, r, L):
    """Scalar update with the sparse row ``H[idx[:nh]] = hv[:nh]``, measurement ``z`` and variance
    ``r``, on ``x`` (the error state, not yet folded) and ``P``; returns the normalised innovation²."""
    for m in range(n):
        acc = 0.0
        for a in range(nh):
            acc += P[m, idx[a]] * hv[a]
        L[m] = acc
    s = r
    hx = 0.0
    for a in range(nh):
        s += hv[a] * L[idx[a]]
        hx += hv[a] * x[idx[a]]
    nu = z - hx
    for m in range(n):
        x[m] += L[m] * nu / s
    for m in range(n):
        lm = L[m] / s
        for c in range(m, n):
            v = P[m, c] - lm * L[c]
            P[m, c] = v
            P[c, m] = v
    return nu * nu / s


@jit
def restart_attitude(P, n, Rk):
    """The attitude forgets everything: ``P_θθ = Rk`` (3x3), no correlation with the rest."""
    for r in range(n):
        for c in range(3):
            P[r, c] = 0.0
            P[c, r] = 0.0
    for r in range(3):
        for c in range(3):
            P[r, c] = Rk[r, c]


@jit
def record(hist, row, b, M, P, N):
    """History row ``row``: ``b`` (N), vec ``M`` (3N), their σ from ``P``."""
    for c in range(N):
        hist[row, c] = b[c]
        hist[row, 4 * N + c] = math.sqrt(max(P[3 + c, 3 + c], 0.0))
        for k in range(3):
            m = N + 3 * c + k
            hist[row, m] = M[c, k]
            hist[row, 4 * N + m] = math.sqrt(max(P[3 + m, 3 + m], 0.0))
