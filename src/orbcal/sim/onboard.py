"""The onboard software's view of its sensors inside the closed loop (numba kernels).

What a flight computer does with the gyro rows and tracker fixes it receives, as the
simulation kernel (:mod:`orbcal.sim.kernel`) calls it at every gyro sample:

- :func:`live_rate_into`: the body rate from the gyro channels that read a number. A failed
  channel reads NaN (the simulator writes it so) and is dropped the moment it does; the
  rate is the least squares of the live channels, ``ω_B = (M_Bᵀ M_B)⁻¹ M_Bᵀ (ω* − b)``
  over the live rows ``M_B = M C_SB`` of the correction (the nominal rows when the gyro is
  raw). While every channel is live the precomputed ``C_BS M⁺`` is used as it is (the
  numbers of a unit without a failure do not change).
- :func:`fuse_heads_into`: the body attitude of several heads' fixes, each head's
  ``q_IS_k ⊗ conj(q_BS_k)`` through its nominal mounting, combined by weighted least
  squares on the small-angle differences from the first valid head (weights ``R_B,k⁻¹``).
- :func:`take_fix`: one delivered star-tracker instant, every head with a valid fix:
  ``sensors`` replaces the propagated attitude by the fused one, ``kalman`` updates the MEKF
  with each head in turn (its own ``R_B,k``, gated by its own NIS). After ``reset_after``
  instants in a row whose every fix was gated out the filter is taken to be lost (as
  ``orbcal filter`` does, :data:`orbcal.estimation.onboard.RESET_AFTER`): the attitude is
  re-acquired from the fused fix, its covariance reset to the first head's ``R_B``, the bias
  estimate and its covariance kept.

Every kernel works in place on caller-owned arrays and allocates nothing.
"""

import math

from orbcal._jit import jit
from orbcal.attitude.kernels import qconj_into, qerror_into, qmul_into, qpropagate_inplace
from orbcal.control.pd import cross_into, momentum_into
from orbcal.estimation._linalg import sym3_inverse
from orbcal.estimation.mekf import mekf_reset_attitude, mekf_update

__all__ = ["live_rate_into", "reopen_bias_into", "torque_model_rate_into", "fuse_heads_into", "take_fix",
           "RANK_TOL"]

RANK_TOL = 1e-6  # det(M_Bᵀ M_B) / (its trace / 3)³ below this: the live channels give no 3-axis rate

KNOWLEDGE_KALMAN = 2  # orbcal.sim.records.KNOWLEDGE_KALMAN (a literal: numba folds it)


@jit
def _live_least_squares(live, M_B, G2B, G2B_live):
    """``G2B_live`` for the channels with ``live[i] = 1``; returns whether they give the rate.

    All live: ``G2B`` itself. Otherwise ``(M_wᵀ M_w)⁻¹ M_wᵀ`` with zero columns for the dead
    channels, or all zeros when ``M_wᵀ M_w`` is singular (fewer than 3 independent axes).
    """
    n = M_B.shape[0]
    n_live = 0
    for i in range(n):
        n_live += live[i]
    if n_live == n:
        for r in range(3):
            for i in range(n):
                G2B_live[r, i] = G2B[r, i]
        return True
    s00 = s11 = s22 = s01 = s02 = s12 = 0.0
    for i in range(n):
        if live[i] == 1:
            a, b, c = M_B[i, 0], M_B[i, 1], M_B[i, 2]
            s00 += a * a
            s11 += b * b
            s22 += c * c
            s01 += a * b
            s02 += a * c
            s12 += b * c
    det = s00 * (s11 * s22 - s12 * s12) - s01 * (s01 * s22 - s02 * s12) + s02 * (s01 * s12 - s02 * s11)
    scale = (s00 + s11 + s22) / 3.0
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(s00, s11, s22, s01, s02, s12)
    ok = ok and n_live >= 3 and det > RANK_TOL * scale * scale * scale
    for i in range(n):
        if ok and live[i] == 1:
            a, b, c = M_B[i, 0], M_B[i, 1], M_B[i, 2]
            G2B_live[0, i] = i00 * a + i01 * b + i02 * c
            G2B_live[1, i] = i01 * a + i11 * b + i12 * c
            G2B_live[2, i] = i02 * a + i12 * b + i22 * c
        else:
            G2B_live[0, i] = 0.0
            G2B_live[1, i] = 0.0
            G2B_live[2, i] = 0.0
    return ok


@jit
def live_rate_into(g_row, increments, dt_g, b_c, M_B, G2B, live, G2B_live, gyro_ok, G2B_old, g_corr, m_B):
    """The corrected body rate ``m_B`` (3,) rad/s of the live channels of a gyro row.

    Parameters
    ----------
    g_row : ndarray, shape (n_ax,)
        The gyro row as written: rate (rad/s) or increment (rad); NaN on a failed channel.
    increments : bool
        ``g_row`` holds increments over ``dt_g`` (s): their mean rate is used.
    b_c : ndarray, shape (n_ax,)
        The bias removed (rad/s, G).
    M_B, G2B : ndarray, shapes (n_ax, 3), (3, n_ax)
        The correction's rows in B and its least squares of every channel.
    live, G2B_live, gyro_ok : ndarray, shapes (n_ax,) int64, (3, n_ax), (1,) int64
        *State*: the channels in use, their least squares, 1 when they give the 3-axis rate.
    G2B_old : ndarray, shape (3, n_ax)
        Out, when the live set changed: ``G2B_live`` before the change.
    g_corr : ndarray, shape (n_ax,)
        Scratch: the corrected channels (0 on a dead one).
    m_B : ndarray, shape (3,)
        Out: ``G2B_live (ω* − b)``; zeros when the live channels give no rate.

    Returns
    -------
    bool
        True when the set of live channels changed at this row.
    """
    n = g_row.shape[0]
    changed = False
    for i in range(n):
        ok = 1 if math.isfinite(g_row[i]) else 0
        if ok != live[i]:
            live[i] = ok
            changed = True
    if changed:
        for r in range(3):
            for i in range(n):
                G2B_old[r, i] = G2B_live[r, i]
        gyro_ok[0] = 1 if _live_least_squares(live, M_B, G2B, G2B_live) else 0
    for i in range(n):
        if live[i] == 1:
            g_corr[i] = (g_row[i] / dt_g if increments else g_row[i]) - b_c[i]
        else:
            g_corr[i] = 0.0
    # m_B = G2B_live g_corr, summed over the columns in their order (as the kernel's _matvec_cols)
    for r in range(3):
        s = G2B_live[r, 0] * g_corr[0]
        for j in range(1, n):
            s += G2B_live[r, j] * g_corr[j]
        m_B[r] = s
    return changed


@jit
def reopen_bias_into(P, G2B_new, G2B_old, var0):
    """``P_bb += σ² D Dᵀ``, ``D = G2B_new − G2B_old`` (in place on the filter's (6, 6) ``P``).

    The residual bias the filter tracks is ``G2B δb`` of the channels' residual biases ``δb``;
    a new combination of channels changes it by ``D δb``, which only the parity part of
    ``δb`` (the part no rate explains: ``G2B M_B = I`` for both) makes non-zero. With ``δb``
    of prior covariance ``σ² I`` (``var0`` = σ², rad²/s²) this is the covariance of the jump.
    """
    n = G2B_new.shape[1]
    for a in range(3):
        for b in range(3):
            s = 0.0
            for i in range(n):
                s += (G2B_new[a, i] - G2B_old[a, i]) * (G2B_new[b, i] - G2B_old[b, i])
            P[3 + a, 3 + b] += var0 * s


@jit
def torque_model_rate_into(I_B, I_inv, W, h_w, T_c, w_B, dt, out, tmp, tmp_b):
    """``out = ω̂ + Δt I⁻¹ (T_c − ω̂ × (I ω̂ + W h))``: the rate one step on, from the torque
    model alone (rad/s, B): the onboard rate when no three gyro axes are left, and the rate
    filter's prediction (``out`` may be ``w_B``)."""
    momentum_into(I_B, W, h_w, w_B, tmp_b)
    cross_into(w_B, tmp_b, tmp)
    for i in range(3):
        tmp_b[i] = T_c[i] - tmp[i]
    for i in range(3):
        tmp[i] = I_inv[i, 0] * tmp_b[0] + I_inv[i, 1] * tmp_b[1] + I_inv[i, 2] * tmp_b[2]
    for i in range(3):
        out[i] = w_B[i] + dt * tmp[i]


@jit
def fuse_heads_into(q_meas, valid, W_B, out, dtheta):
    """The body attitude ``q_IB`` (4,) of every valid head's measurement, into ``out``.

    Parameters
    ----------
    q_meas : ndarray, shape (n_h, 4)
        Each head's measured body attitude ``q_IS_k ⊗ conj(q_BS_k)``.
    valid : ndarray, shape (n_h,)
        1 for a head with a fix.
    W_B : ndarray, shape (n_h, 3, 3)
        Each head's weight in B, ``R_B,k⁻¹`` (1/rad²).
    dtheta : ndarray, shape (3,)
        Scratch.

    Returns
    -------
    int
        The number of heads used (0: ``out`` untouched).

    Notes
    -----
    With ``q_k = q_ref ⊗ exp(δθ_k)`` (``q_ref`` the first valid head, ``δθ_ref = 0``) the
    weighted least squares is ``x = (Σ W_k)⁻¹ Σ W_k δθ_k`` and ``out = q_ref ⊗ exp(x)``
    (to first order in the heads' disagreement, arc seconds). One head: its attitude as it is.
    """
    n_h = q_meas.shape[0]
    ref = -1
    n_used = 0
    for h in range(n_h):
        if valid[h] == 1:
            n_used += 1
            if ref < 0:
                ref = h
    if n_used == 0:
        return 0
    for i in range(4):
        out[i] = q_meas[ref, i]
    if n_used == 1:
        return 1
    s00 = s11 = s22 = s01 = s02 = s12 = 0.0
    v0 = v1 = v2 = 0.0
    for h in range(n_h):
        if valid[h] != 1:
            continue
        Wk = W_B[h]
        s00 += Wk[0, 0]
        s11 += Wk[1, 1]
        s22 += Wk[2, 2]
        s01 += Wk[0, 1]
        s02 += Wk[0, 2]
        s12 += Wk[1, 2]
        if h == ref:
            continue
        qerror_into(q_meas[ref], q_meas[h], dtheta)  # δθ_k = log(conj(q_ref) ⊗ q_k), rad, B
        v0 += Wk[0, 0] * dtheta[0] + Wk[0, 1] * dtheta[1] + Wk[0, 2] * dtheta[2]
        v1 += Wk[1, 0] * dtheta[0] + Wk[1, 1] * dtheta[1] + Wk[1, 2] * dtheta[2]
        v2 += Wk[2, 0] * dtheta[0] + Wk[2, 1] * dtheta[1] + Wk[2, 2] * dtheta[2]
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(s00, s11, s22, s01, s02, s12)
    if ok:
        dtheta[0] = i00 * v0 + i01 * v1 + i02 * v2
        dtheta[1] = i01 * v0 + i11 * v1 + i12 * v2
        dtheta[2] = i02 * v0 + i12 * v1 + i22 * v2
        qpropagate_inplace(out, dtheta)
    return n_used


@jit
def take_fix(knowledge, have_est, q_star, valid, q_BS, lag, w_fix, w_est, R_B, W_B, gate, q_est, b_f, P_f, work,
             reset_after, n_rejected, nis_row, q_meas, q_tmp, tmp3, tmp3b):
    """The onboard software takes one star-tracker instant (every head's fix); returns
    whether an attitude estimate exists afterwards.

    Parameters
    ----------
    knowledge : int
        ``KNOWLEDGE_SENSORS`` or ``KNOWLEDGE_KALMAN``.
    have_est : bool
        An estimate exists (the filter started).
    q_star : ndarray, shape (n_h, 4)
        The heads' measured ``q_IS_k``.
    valid : ndarray, shape (n_h,)
        1 for a head with a fix (its own exclusions, the rate limit).
    q_BS : ndarray, shape (n_h, 4)
        Nominal mountings.
    lag : float, s
        From the believed measurement instant to now: each measured body attitude is
        propagated over it with ``w_fix`` (rad/s, B), ``q ⊗ exp(ω̂ lag)`` (0: as measured).
    w_fix : ndarray, shape (3,)
        The rate the estimate is propagated with (the corrected gyro minus the filter's bias).
    w_est : ndarray, shape (3,)
        The onboard rate knowledge; in ``kalman`` it follows the new bias estimate.
    R_B, W_B : ndarray, shape (n_h, 3, 3)
        Each head's attitude covariance in B (rad²) and fusion weight (1/rad²).
    gate : float
        χ²(3) innovation gate (0: none).
    q_est, b_f, P_f, work : ndarray
        *State*: the estimate (4,), the filter's residual bias (3,) rad/s, covariance (6, 6)
        and scratch (``WORK_SHAPE``).
    reset_after : int
        Re-acquire after this many instants in a row whose every fix was gated out (0: never).
    n_rejected : ndarray, shape (1,) int64
        *State*: instants in a row whose every fix was gated out.
    nis_row : ndarray, shape (n_h,)
        Out: each head's NIS (negative: gated out; untouched: not used).
    q_meas, q_tmp, tmp3, tmp3b : ndarray, shapes (n_h, 4), (4,), (3,), (3,)
        Scratch.
    """
    n_h = q_star.shape[0]
    for h in range(n_h):
        if valid[h] != 1:
            continue
        qconj_into(q_BS[h], q_tmp)
        qmul_into(q_star[h], q_tmp, q_meas[h])  # the measured q_IB = q_IS ⊗ conj(q_BS nominal)
        if lag != 0.0:
            for i in range(3):
                tmp3[i] = w_fix[i] * lag
            qpropagate_inplace(q_meas[h], tmp3)
    if knowledge == KNOWLEDGE_KALMAN and have_est:
        first = -1
        any_accepted = False
        for h in range(n_h):
            if valid[h] != 1:
                continue
            if first < 0:
                first = h
            for i in range(3):
                tmp3[i] = b_f[i]
            accepted, nis = mekf_update(q_est, b_f, P_f, q_meas[h], R_B[h], gate, work)
            nis_row[h] = nis if accepted else -nis
            any_accepted = any_accepted or accepted
            for i in range(3):
                w_est[i] -= b_f[i] - tmp3[i]  # the rate follows the new bias estimate
        if first < 0:
            return True
        n_rejected[0] = 0 if any_accepted else n_rejected[0] + 1
        if reset_after > 0 and n_rejected[0] >= reset_after:  # lost: re-acquire the attitude from the star tracker
            fuse_heads_into(q_meas, valid, W_B, q_est, tmp3b)
            mekf_reset_attitude(P_f, R_B[first])
            n_rejected[0] = 0
        return True
    # the star tracker's attitude replaces the propagated one (or starts the filter)
    if fuse_heads_into(q_meas, valid, W_B, q_tmp, tmp3b) > 0:
        for i in range(4):
            q_est[i] = q_tmp[i]
        return True
    return have_est
