"""Multiplicative EKF for attitude and gyro bias (numba kernels).

Lefferts, Markley & Shuster, "Kalman filtering for spacecraft attitude estimation",
J. Guidance 5(5), 1982; Markley & Crassidis (2014), *Fundamentals of Spacecraft Attitude
Determination and Control*, sec. 6.2 ("M&C" below).

State: the attitude ``q_IB`` (Hamilton, scalar first) and the gyro bias ``b_B`` (rad/s,
in B). Error state (6): ``x = [δθ, δb]`` with ``q_IB,true = q_IB ⊗ exp(δθ)`` (δθ in B, rad)
and ``b_B,true = b_B + δb``. Gyro model: ``ω_meas_B = ω_B + b_B + v``, ``ḃ_B = u``, with
``v`` white of density ``σ_v²`` (angle random walk, rad/√s) and ``u`` of density ``σ_u²``
(rate random walk, rad/s^1.5). Error dynamics (M&C eq. 6.60)::

    δθ̇ = −[ω̂×] δθ − δb − v,   δḃ = u,   ω̂ = ω_meas_B − b_B

Every kernel works in place on caller-owned float64 arrays and allocates nothing; the
scratch ``work`` comes from :func:`make_mekf_work`. All are ``@jit`` and may be called from
other numba kernels.

``work`` layout, shape ``(5, 6, 6)`` float64 (scratch, contents undefined between calls;
one per filter instance, never shared by concurrently running filters):

- ``work[0][0:3, :]``: the top rows ``[Φ_θθ, Φ_θb]`` of the last transition matrix
  (the bottom rows of Φ are ``[0, I]``);
- ``work[1]``, ``work[2]``: 6x6 products (``[X | Y]`` blocks of ``ΦP``; ``I − KH`` and
  ``(I − KH) P`` in the update);
- ``work[3]``: the gain ``K`` in ``[:, 0:3]`` and ``S⁻¹`` in ``[0:3, 3:6]`` of the last update;
- ``work[4]``: vectors: row 0 ``φ = ω̂ Δt``, row 1 the innovation ``y``, row 2 the
  correction ``δx = K y`` of the last accepted update.
"""

import math

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import qerror_into, qpropagate_inplace
from orbcal.estimation._linalg import sym3_inverse, sym3_quadratic

__all__ = ["make_mekf_work", "mekf_propagate", "mekf_update", "mekf_reset_attitude", "run_mekf", "WORK_SHAPE"]

WORK_SHAPE = (5, 6, 6)


@jit
def make_mekf_work():
    """Scratch for :func:`mekf_propagate` and :func:`mekf_update`: zeros, shape (5, 6, 6)."""
    return np.zeros((5, 6, 6))


@jit
def _phi_coefficients(a2):
    """``sin a/a``, ``(1 − cos a)/a²`` and ``(a − sin a)/a³`` for ``a² = a2`` (series near 0)."""
    if a2 < 2.5e-3:  # a < 0.05 rad: series to a⁶, truncation below 1e-16
        s1 = 1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0))
        s2 = 0.5 - a2 / 24.0 * (1.0 - a2 / 30.0 * (1.0 - a2 / 56.0))
        s3 = 1.0 / 6.0 - a2 / 120.0 * (1.0 - a2 / 42.0 * (1.0 - a2 / 72.0))
    else:
        a = math.sqrt(a2)
        sa = math.sin(a)
        s1 = sa / a
        s2 = (1.0 - math.cos(a)) / a2
        s3 = (a - sa) / (a2 * a)
    return s1, s2, s3


@jit
def mekf_propagate(q_IB, b_B, P, omega_meas_B, dt, sigma_v, sigma_u, work):
    """Propagate the MEKF over ``dt`` with the gyro rate held constant (in place).

    Parameters
    ----------
    q_IB : ndarray, shape (4,)
        Attitude estimate, updated in place: ``q_IB ← q_IB ⊗ exp(ω̂ Δt)``.
    b_B : ndarray, shape (3,)
        Bias estimate (rad/s, B); unchanged (its expected drift is zero).
    P : ndarray, shape (6, 6)
        Error covariance of ``[δθ (rad), δb (rad/s)]``, updated in place: ``P ← Φ P Φᵀ + Q``.
    omega_meas_B : ndarray, shape (3,)
        Measured rate (rad/s, B), held over the step; ``ω̂ = ω_meas_B − b_B``.
    dt : float
        Step (s), >= 0.
    sigma_v, sigma_u : float
        Angle random walk (rad/√s) and rate random walk (rad/s^1.5) of the gyro.
    work : ndarray, shape (5, 6, 6)
        Scratch from :func:`make_mekf_work`.

    Notes
    -----
    The exact transition of the error dynamics at constant ω̂ (M&C eqs. 6.84-6.86), with
    ``φ = ω̂ Δt``, ``a = |φ|``::

        Φ_θθ = exp(−[φ×]) = I − (sin a/a)[φ×] + ((1 − cos a)/a²)[φ×]²
        Φ_θb = −Δt (I − ((1 − cos a)/a²)[φ×] + ((a − sin a)/a³)[φ×]²),  Φ_bθ = 0, Φ_bb = I

    and the process noise of ``../shared/references.md`` (M&C eq. 6.93, the small-``a``
    form, per axis)::

        Q_θθ = (σ_v²Δt + σ_u²Δt³/3) I,  Q_θb = −(σ_u²Δt²/2) I,  Q_bb = σ_u²Δt I
    """
    phi = work[4, 0]
    phi[0] = (omega_meas_B[0] - b_B[0]) * dt
    phi[1] = (omega_meas_B[1] - b_B[1]) * dt
    phi[2] = (omega_meas_B[2] - b_B[2]) * dt
    qpropagate_inplace(q_IB, phi)

    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    s1, s2, s3 = _phi_coefficients(a2)
    F = work[0]
    # [φ×] = [[0, −φ3, φ2], [φ3, 0, −φ1], [−φ2, φ1, 0]];  [φ×]² = φφᵀ − a² I
    for i in range(3):
        for j in range(3):
            sq = phi[i] * phi[j] - (a2 if i == j else 0.0)
            F[i, j] = (1.0 if i == j else 0.0) + s2 * sq  # Φ_θθ without the [φ×] term
            F[i, j + 3] = -dt * ((1.0 if i == j else 0.0) + s3 * sq)
    # the skew terms: Φ_θθ −= s1 [φ×];  Φ_θb += Δt s2 [φ×]
    F[0, 1] += s1 * phi[2]
    F[0, 2] -= s1 * phi[1]
    F[1, 0] -= s1 * phi[2]
    F[1, 2] += s1 * phi[0]
    F[2, 0] += s1 * phi[1]
    F[2, 1] -= s1 * phi[0]
    k = dt * s2
    F[0, 4] -= k * phi[2]
    F[0, 5] += k * phi[1]
    F[1, 3] += k * phi[2]
    F[1, 5] -= k * phi[0]
    F[2, 3] -= k * phi[1]
    F[2, 4] += k * phi[0]

    # Φ P Φᵀ by blocks, P = [[A, B], [Bᵀ, D]], Φ = [[F1, F2], [0, I]]:
    # X = F1 A + F2 Bᵀ, Y = F1 B + F2 D;  P_θθ = X F1ᵀ + Y F2ᵀ, P_θb = Y, P_bb = D
    W = work[1]
    for i in range(3):
        for j in range(3):
            x = 0.0
            y = 0.0
            for m in range(3):
                x += F[i, m] * P[m, j] + F[i, m + 3] * P[m + 3, j]
                y += F[i, m] * P[m, j + 3] + F[i, m + 3] * P[m + 3, j + 3]
            W[i, j] = x
            W[i, j + 3] = y
    for i in range(3):
        for j in range(i, 3):
            s = 0.0
            for m in range(3):
                s += W[i, m] * F[j, m] + W[i, m + 3] * F[j, m + 3]
            P[i, j] = s
            P[j, i] = s
    for i in range(3):
        for j in range(3):
            P[i, j + 3] = W[i, j + 3]
            P[j + 3, i] = W[i, j + 3]

    q_tt = sigma_v * sigma_v * dt + sigma_u * sigma_u * dt * dt * dt / 3.0
    q_tb = -0.5 * sigma_u * sigma_u * dt * dt
    q_bb = sigma_u * sigma_u * dt
    for i in range(3):
        P[i, i] += q_tt
        P[i, i + 3] += q_tb
        P[i + 3, i] += q_tb
        P[i + 3, i + 3] += q_bb


@jit
def mekf_update(q_IB, b_B, P, q_IB_meas, R_B, gate, work):
    """Star-tracker attitude update of the MEKF, Joseph form, with reset (in place).

    Parameters
    ----------
    q_IB : ndarray, shape (4,)
        Attitude estimate (prior), replaced by the posterior ``q_IB ⊗ exp(δθ)``.
    b_B : ndarray, shape (3,)
        Bias estimate (rad/s, B), replaced by ``b_B + δb``.
    P : ndarray, shape (6, 6)
        Error covariance, replaced by the posterior.
    q_IB_meas : ndarray, shape (4,)
        Measured attitude (any sign), e.g. ``q_IS ⊗ conj(q_BS)``.
    R_B : ndarray, shape (3, 3)
        Measurement covariance of the small-angle error in B (rad²):
        ``R_B = C_BS diag(σ²) C_SB`` for a star tracker with noise ``σ`` in S.
    gate : float
        Reject when the NIS exceeds ``gate`` (e.g. a χ²(3) quantile); ``0`` disables.
    work : ndarray, shape (5, 6, 6)
        Scratch from :func:`make_mekf_work`.

    Returns
    -------
    accepted : bool
        False when gated out (or ``S`` not positive definite): the state is then untouched.
    nis : float
        Normalised innovation squared ``yᵀ S⁻¹ y`` (NaN if ``S`` is singular).

    Notes
    -----
    M&C sec. 6.2.3: innovation ``y = log(conj(q_IB) ⊗ q_IB_meas)`` (B), ``H = [I 0]``,
    ``S = P_θθ + R_B``, ``K = P Hᵀ S⁻¹``, ``δx = K y``,
    ``P⁺ = (I − KH) P (I − KH)ᵀ + K R_B Kᵀ`` (Joseph), reset ``q ← q ⊗ exp(δθ)``,
    ``b ← b + δb``; the covariance is not changed by the reset (first order).
    """
    y = work[4, 1]
    qerror_into(q_IB, q_IB_meas, y)
    # S = P_θθ + R (3x3, symmetric) and its inverse by cofactors
    s00 = P[0, 0] + R_B[0, 0]
    s11 = P[1, 1] + R_B[1, 1]
    s22 = P[2, 2] + R_B[2, 2]
    s01 = 0.5 * (P[0, 1] + P[1, 0] + R_B[0, 1] + R_B[1, 0])
    s02 = 0.5 * (P[0, 2] + P[2, 0] + R_B[0, 2] + R_B[2, 0])
    s12 = 0.5 * (P[1, 2] + P[2, 1] + R_B[1, 2] + R_B[2, 1])
    ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(s00, s11, s22, s01, s02, s12)
    if not ok:
        return False, np.nan
    Si = work[3]
    Si[0, 3], Si[0, 4], Si[0, 5] = i00, i01, i02
    Si[1, 3], Si[1, 4], Si[1, 5] = i01, i11, i12
    Si[2, 3], Si[2, 4], Si[2, 5] = i02, i12, i22
    nis = sym3_quadratic(i00, i01, i02, i11, i12, i22, y)
    if gate > 0.0 and not nis <= gate:
        return False, nis

    # K = P[:, 0:3] S⁻¹ (6x3, in work[3][:, 0:3], beside S⁻¹ in work[3][0:3, 3:6]), δx = K y
    K = work[3]
    dx = work[4, 2]
    for i in range(6):
        k0 = P[i, 0] * Si[0, 3] + P[i, 1] * Si[1, 3] + P[i, 2] * Si[2, 3]
        k1 = P[i, 0] * Si[0, 4] + P[i, 1] * Si[1, 4] + P[i, 2] * Si[2, 4]
        k2 = P[i, 0] * Si[0, 5] + P[i, 1] * Si[1, 5] + P[i, 2] * Si[2, 5]
        K[i, 0] = k0
        K[i, 1] = k1
        K[i, 2] = k2
        dx[i] = k0 * y[0] + k1 * y[1] + k2 * y[2]

    # Joseph form: A = I − K H;  P ← A P Aᵀ + K R Kᵀ
    A = work[1]
    for i in range(6):
        for j in range(6):
            A[i, j] = 1.0 if i == j else 0.0
        A[i, 0] -= K[i, 0]
        A[i, 1] -= K[i, 1]
        A[i, 2] -= K[i, 2]
    AP = work[2]
    for i in range(6):
        for j in range(6):
            s = 0.0
            for m in range(6):
                s += A[i, m] * P[m, j]
            AP[i, j] = s
    for i in range(6):
        # KR row i (3 values) for the K R Kᵀ term
        r0 = K[i, 0] * R_B[0, 0] + K[i, 1] * R_B[1, 0] + K[i, 2] * R_B[2, 0]
        r1 = K[i, 0] * R_B[0, 1] + K[i, 1] * R_B[1, 1] + K[i, 2] * R_B[2, 1]
        r2 = K[i, 0] * R_B[0, 2] + K[i, 1] * R_B[1, 2] + K[i, 2] * R_B[2, 2]
        for j in range(i, 6):
            s = r0 * K[j, 0] + r1 * K[j, 1] + r2 * K[j, 2]
            for m in range(6):
                s += AP[i, m] * A[j, m]
            P[i, j] = s
    for i in range(6):
        for j in range(i):
            P[i, j] = P[j, i]

    # reset: q ← q ⊗ exp(δθ), b ← b + δb (dx[0:3] is δθ; qpropagate reads three entries)
    qpropagate_inplace(q_IB, dx)
    b_B[0] += dx[3]
    b_B[1] += dx[4]
    b_B[2] += dx[5]
    return True, nis


@jit
def mekf_reset_attitude(P, R_B):
    """Re-acquisition (in place on ``P`` (6, 6)): the attitude block ``R_B`` (3, 3) rad², its
    cross terms with the bias 0, the bias block kept."""
    for r in range(3):
        for c in range(6):
            P[r, c] = 0.0
            P[c, r] = 0.0
    for r in range(3):
        for c in range(3):
            P[r, c] = R_B[r, c]


from orbcal.estimation._mekf_run import run_mekf  # noqa: E402 (the driver, on the kernels above)
