"""The seed paper's zero-drift observer (eq. 6): a Luenberger observer with extended state.

    Â̇  = 0.5 Â ∘ (ω* + K_A · vect(ΔA) − Δω̂)           (6a)
    Δω̂̇ = −K_Δ · vect(ΔA),   ΔA = conj(Â) ∘ A*          (6b)

Frames. The observer works in the star-tracker frame S: ``Â`` estimates ``q_IS``, the
star-tracker quaternion ``A* = q_IS`` is compared with it directly, and the gyro enters as
``ω*_S = C_SG ω*_G`` (the nominal mounting). ``Δω̂`` is then the drift resolved in S; a
caller maps it back to G with ``b_G = C_GS Δω̂_S``. At rest this is exactly the gyro's
``b`` of the contract; while the spacecraft turns, the estimate also absorbs the scale and
misalignment term ``E ω``, so a calibration averages it only over rest (see
:mod:`orbcal.calibration.paper.zero_drift`).

Discretisation. The gyro enters as increments ``φ_k`` over ``(t_{k-1}, t_k]`` (constant
rate within an interval; a star time inside an interval splits it). The correction terms
of (6) are integrated over each star-tracker interval as an impulse at the star sample's
own time: ``Â ← Â ∘ exp(K_A vect(ΔA) w)``, ``Δω̂ ← Δω̂ − K_Δ vect(ΔA) w``, with ``w`` the
time since the previous star sample (capped after gaps). For ``ω_n w << 1`` this is the
continuous observer.

Error dynamics per axis (``vect(ΔA) ≈ δθ/2``, ``references.md``): ``s² + (K_A/2) s +
K_Δ/2 = 0``, hence ``K_A = 4ζω_n``, ``K_Δ = 2ω_n²`` and a 2 % settling time ``≈ 4/(ζω_n)``.
"""

import math
from dataclasses import dataclass

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import qpropagate_inplace

__all__ = [
    "design_observer_gains", "observer_steady_state_sigma", "observer_steady_state_attitude_sigma",
    "observer_kernel", "run_observer", "ObserverHistory",
]


def design_observer_gains(settling_time_s, damping=0.7):
    """Gains of eq. (6) for a wanted 2 % settling time and damping of the error dynamics.

    Parameters
    ----------
    settling_time_s : float
        2 % settling time ``T_s ≈ 4/(ζ ω_n)`` (s).
    damping : float
        Damping ratio ``ζ`` of ``s² + (K_A/2) s + K_Δ/2``.

    Returns
    -------
    K_A : float
        Attitude gain ``4 ζ ω_n`` (1/s).
    K_Delta : float
        Drift gain ``2 ω_n²`` (1/s²).
    """
    if not settling_time_s > 0 or not damping > 0:
        raise ValueError(f"Expected settling_time_s > 0 and damping > 0, got {settling_time_s}, {damping}")
    omega_n = 4.0 / (damping * settling_time_s)
    return 4.0 * damping * omega_n, 2.0 * omega_n * omega_n


def _omega_n_zeta(K_A, K_Delta):
    K_A = np.asarray(K_A, float)
    K_Delta = np.asarray(K_Delta, float)
    omega_n = np.sqrt(K_Delta / 2.0)
    return omega_n, K_A / (4.0 * omega_n)


def observer_steady_state_sigma(K_A, K_Delta, sigma_n, dt, sigma_v):
    """Steady-state 1σ of the drift estimate of eq. (6) driven by white sensor noise.

    ``σ_b² = σ_n² Δt ω_n³/(4ζ) + σ_v² ω_n/(4ζ)`` (``references.md``; the continuous-time
    limit, valid for ``ω_n Δt << 1``). The estimate is correlated over ``≈ 1/(ζ ω_n)``;
    its average over a window ``T`` much longer tends to ``σ_v/√T``.

    Parameters
    ----------
    K_A, K_Delta : float or ndarray (3,)
        Gains (1/s, 1/s²).
    sigma_n : float or ndarray (3,)
        Star-tracker noise per sample and axis (rad).
    dt : float
        Star-tracker sample interval (s).
    sigma_v : float
        Gyro angle random walk (rad/√s).

    Returns
    -------
    float or ndarray (3,)
        ``σ_b`` (rad/s).
    """
    omega_n, zeta = _omega_n_zeta(K_A, K_Delta)
    sn = np.asarray(sigma_n, float)
    var = sn**2 * dt * omega_n**3 / (4 * zeta) + sigma_v**2 * omega_n / (4 * zeta)
    return np.sqrt(var)


def observer_steady_state_attitude_sigma(K_A, K_Delta, sigma_n, dt, sigma_v):
    """Steady-state 1σ (rad) of the attitude estimate of eq. (6), same model as
    :func:`observer_steady_state_sigma`: ``σ_θ² = σ_v²/(2k₁) + σ_n²Δt (k₁² + k₂)/(2k₁)``
    with ``k₁ = K_A/2``, ``k₂ = K_Δ/2``."""
    k1 = np.asarray(K_A, float) / 2.0
    k2 = np.asarray(K_Delta, float) / 2.0
    r = np.asarray(sigma_n, float) ** 2 * dt
    return np.sqrt(sigma_v**2 / (2 * k1) + r * (k1 * k1 + k2) / (2 * k1))


@jit
def _correct(q, b, a, K_A, K_D, w, gate, innov_j):
    """One star-tracker correction (6) at the sample's own time; returns 1 if used."""
    # ΔA = conj(Â) ∘ A*  (Markley & Crassidis 2014, eq. 2.82a with a conjugated)
    d0 = q[0] * a[0] + q[1] * a[1] + q[2] * a[2] + q[3] * a[3]
    d1 = q[0] * a[1] - q[1] * a[0] - q[2] * a[3] + q[3] * a[2]
    d2 = q[0] * a[2] + q[1] * a[3] - q[2] * a[0] - q[3] * a[1]
    d3 = q[0] * a[3] - q[1] * a[2] + q[2] * a[1] - q[3] * a[0]
    if d0 < 0.0:  # the same attitude: take the short way
        d1, d2, d3 = -d1, -d2, -d3
    innov_j[0] = 2.0 * d1
    innov_j[1] = 2.0 * d2
    innov_j[2] = 2.0 * d3
    if 4.0 * (d1 * d1 + d2 * d2 + d3 * d3) > gate * gate:
        return 0
    phi = np.empty(3)
    phi[0] = K_A[0] * d1 * w
    phi[1] = K_A[1] * d2 * w
    phi[2] = K_A[2] * d3 * w
    qpropagate_inplace(q, phi)  # Â ← Â ∘ exp(K_A vect(ΔA) w)         (6a)
    b[0] -= K_D[0] * d1 * w  # Δω̂ ← Δω̂ − K_Δ vect(ΔA) w             (6b)
    b[1] -= K_D[1] * d2 * w
    b[2] -= K_D[2] * d3 * w
    return 1


@jit
def observer_kernel(t_g, phi_S, t_s, q_IS, w_s, K_A, K_D, q, b, gate, b_hist, q_hist, innov, used):
    """Time loop of eq. (6) over the gyro samples, star corrections at their own times.

    Parameters
    ----------
    t_g : ndarray, shape (N,)
        Gyro times (s), increasing.
    phi_S : ndarray, shape (N, 3)
        Raw gyro increments over ``(t_g[k-1], t_g[k]]`` resolved in S (rad); row 0 unused.
    t_s : ndarray, shape (Ns,)
        Star-tracker times (s), increasing.
    q_IS : ndarray, shape (Ns, 4)
        Measured ``A* = q_IS``.
    w_s : ndarray, shape (Ns,)
        Integration time of each correction (s).
    K_A, K_D : ndarray, shape (3,)
        Gains per S axis (1/s, 1/s²).
    q : ndarray, shape (4,)
        Initial ``Â`` (at ``t_s[0]``); overwritten with the final estimate.
    b : ndarray, shape (3,)
        Initial ``Δω̂_S`` (rad/s); overwritten.
    gate : float
        Innovations ``|2 vect(ΔA)|`` above this (rad) are not applied.
    b_hist, q_hist : ndarray, shapes (N, 3), (N, 4)
        Filled with the estimates at each gyro time from ``t_s[0]`` on (NaN before).
    innov : ndarray, shape (Ns, 3)
        Filled with ``2 vect(ΔA)`` (rad, in S) before each correction.
    used : ndarray of int8, shape (Ns,)
        1 where a star sample was applied.
    """
    N = t_g.shape[0]
    Ns = t_s.shape[0]
    j = 0
    tc = t_s[0]
    phi = np.empty(3)
    for k in range(1, N):
        if t_g[k] < tc:
            continue
        dt = t_g[k] - t_g[k - 1]
        # constant rate over the interval: ω = φ_k / dt
        while j < Ns and t_s[j] <= t_g[k]:
            if t_s[j] > tc:
                h = t_s[j] - tc
                for i in range(3):
                    phi[i] = phi_S[k, i] * (h / dt) - b[i] * h
                qpropagate_inplace(q, phi)
                tc = t_s[j]
            used[j] = _correct(q, b, q_IS[j], K_A, K_D, w_s[j], gate, innov[j])
            j += 1
        h = t_g[k] - tc
        if h > 0.0:
            for i in range(3):
                phi[i] = phi_S[k, i] * (h / dt) - b[i] * h
            qpropagate_inplace(q, phi)
            tc = t_g[k]
        for i in range(3):
            b_hist[k, i] = b[i]
        for i in range(4):
            q_hist[k, i] = q[i]


@dataclass(frozen=True)
class ObserverHistory:
    """Output of :func:`run_observer`.

    t : (N,) gyro times (s); b_S : (N, 3) drift estimate in S (rad/s); q_IS : (N, 4) the
    attitude estimate ``Â``; innovation : (Ns, 3) ``2 vect(ΔA)`` at the star times (rad);
    used : (Ns,) bool, star samples applied; t_s : (Ns,) their times (the star samples within
    the gyro span). Rows before the first star sample are NaN.
    """

    t: np.ndarray
    b_S: np.ndarray
    q_IS: np.ndarray
    innovation: np.ndarray
    used: np.ndarray
    t_s: np.ndarray


def run_observer(t_g, phi_S, t_s, q_IS, K_A, K_Delta, *, b0_S=None, dt_cap=None, gate_rad=math.inf):
    """Run eq. (6) over a gyro stream (increments in S) and a star-tracker stream.

    Parameters
    ----------
    t_g : ndarray, shape (N,)
    phi_S : ndarray, shape (N, 3)
        Gyro increments resolved in S (rad), ``phi_S[k]`` over ``(t_g[k-1], t_g[k]]``.
    t_s : ndarray, shape (Ns,)
    q_IS : ndarray, shape (Ns, 4)
    K_A, K_Delta : float or ndarray (3,)
        Gains (see :func:`design_observer_gains`).
    b0_S : ndarray (3,), optional
        Initial drift estimate (rad/s), default zero.
    dt_cap : float, optional
        Largest correction weight (s); default twice the median star interval, so that the
        first sample after a gap is not over-weighted.
    gate_rad : float
        Star samples whose innovation exceeds this angle are not applied.

    Returns
    -------
    ObserverHistory
    """
    t_g = np.ascontiguousarray(t_g, float)
    t_s = np.ascontiguousarray(t_s, float)
    phi_S = np.ascontiguousarray(phi_S, float)
    q_IS = np.ascontiguousarray(q_IS, float)
    if phi_S.shape != t_g.shape + (3,) or q_IS.shape != t_s.shape + (4,) or len(t_s) < 2:
        raise ValueError(f"Expected phi_S (N, 3), q_IS (Ns, 4) with Ns >= 2, got {phi_S.shape}, {q_IS.shape}")
    inside = (t_s >= t_g[0]) & (t_s <= t_g[-1])
    t_s, q_IS = t_s[inside], q_IS[inside]
    if len(t_s) < 2:
        raise ValueError("Expected at least two star samples within the gyro stream's time span")
    K_A = np.broadcast_to(np.asarray(K_A, float), (3,)).copy()
    K_D = np.broadcast_to(np.asarray(K_Delta, float), (3,)).copy()
    dts = np.diff(t_s)
    cap = 2.0 * float(np.median(dts)) if dt_cap is None else float(dt_cap)
    w_s = np.concatenate([[0.0], np.minimum(dts, cap)])
    q = q_IS[0].copy()
    b = np.zeros(3) if b0_S is None else np.array(b0_S, float)
    N, Ns = len(t_g), len(t_s)
    b_hist = np.full((N, 3), np.nan)
    q_hist = np.full((N, 4), np.nan)
    innov = np.zeros((Ns, 3))
    used = np.zeros(Ns, np.int8)
    observer_kernel(t_g, phi_S, t_s, q_IS, w_s, K_A, K_D, q, b, float(gate_rad), b_hist, q_hist, innov, used)
    return ObserverHistory(t=t_g, b_S=b_hist, q_IS=q_hist, innovation=innov, used=used.astype(bool),
                          t_s=t_s)
