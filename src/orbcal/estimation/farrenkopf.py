"""Farrenkopf's closed-form steady state of the one-axis attitude-and-bias Kalman filter.

Farrenkopf, "Analytic steady-state accuracy solutions for two common spacecraft attitude
estimators", J. Guidance and Control 1(4), 1978; Markley & Crassidis (2014), sec. 6.2.5;
Crassidis & Junkins, *Optimal Estimation of Dynamic Systems*, Example 3.3.

One axis, discrete model between star-tracker samples ``Δt`` apart (``../shared/references.md``)::

    x = [θ, β],  Φ = [[1, −Δt], [0, 1]],  H = [1, 0],  R = σ_n²
    Q = [[σ_v²Δt + σ_u²Δt³/3, −σ_u²Δt²/2], [−σ_u²Δt²/2, σ_u²Δt]]

Symbols: ``σ_v`` angle random walk (rad/√s), ``σ_u`` rate random walk (rad/s^1.5),
``σ_n`` star-tracker noise per sample (rad), ``Δt`` star-tracker interval (s).
"""

import math

import numpy as np
import scipy.linalg

__all__ = ["farrenkopf_steady_state", "farrenkopf_dare", "farrenkopf_model"]


def farrenkopf_model(sigma_v, sigma_u, sigma_n, dt):
    """The discrete one-axis model ``(Φ, Q, H, R)`` that Farrenkopf's solution belongs to.

    Returns
    -------
    Phi : ndarray, shape (2, 2)
    Q : ndarray, shape (2, 2)
        Rad², rad²/s, rad²/s².
    H : ndarray, shape (1, 2)
    R : ndarray, shape (1, 1)
        Rad².
    """
    Phi = np.array([[1.0, -dt], [0.0, 1.0]])
    Q = np.array([
        [sigma_v**2 * dt + sigma_u**2 * dt**3 / 3.0, -0.5 * sigma_u**2 * dt**2],
        [-0.5 * sigma_u**2 * dt**2, sigma_u**2 * dt],
    ])
    return Phi, Q, np.array([[1.0, 0.0]]), np.array([[sigma_n**2]])


def farrenkopf_steady_state(sigma_v, sigma_u, sigma_n, dt):
    """Closed-form steady-state variances of the one-axis attitude-and-bias filter.

    Parameters
    ----------
    sigma_v : float
        Angle random walk (rad/√s).
    sigma_u : float
        Rate random walk (rad/s^1.5), > 0.
    sigma_n : float
        Star-tracker noise per sample (rad), > 0.
    dt : float
        Star-tracker sample interval (s), > 0.

    Returns
    -------
    dict
        ``P_theta_minus``, ``P_theta_plus`` (rad²) and ``P_beta_minus``, ``P_beta_plus``
        (rad²/s²): the prior (just before) and posterior (just after) a measurement.

    Notes
    -----
    With ``S_u = σ_u Δt^{3/2}/σ_n``, ``S_v = σ_v Δt^{1/2}/σ_n`` and ``γ > 1`` the root of
    ``γ + 1/γ = S_u/2 + sqrt(4 + S_v² + S_u²/12)``::

        P⁻_θθ = σ_n² (γ² − 1)        P⁺_θθ = σ_n² (1 − γ⁻²)
        P⁻_ββ = (σ_n²/Δt²) [S_u (γ − 1/γ) + S_u²/2]
        P⁺_ββ = (σ_n²/Δt²) [S_u (γ − 1/γ) − S_u²/2]
    """
    for name, value in (("sigma_u", sigma_u), ("sigma_n", sigma_n), ("dt", dt)):
        if not value > 0.0:
            raise ValueError(f"Expected {name} > 0, got {value!r}")
    if not sigma_v >= 0.0:
        raise ValueError(f"Expected sigma_v >= 0, got {sigma_v!r}")
    S_u = sigma_u * dt**1.5 / sigma_n
    S_v = sigma_v * math.sqrt(dt) / sigma_n
    c = 0.5 * S_u + math.sqrt(4.0 + S_v**2 + S_u**2 / 12.0)  # γ + 1/γ = c, c > 2
    gamma = 0.5 * (c + math.sqrt(c * c - 4.0))  # the root > 1
    g_diff = gamma - 1.0 / gamma
    n2 = sigma_n**2
    return {
        "P_theta_minus": n2 * (gamma**2 - 1.0),
        "P_theta_plus": n2 * (1.0 - gamma**-2),
        "P_beta_minus": n2 / dt**2 * (S_u * g_diff + 0.5 * S_u**2),
        "P_beta_plus": n2 / dt**2 * (S_u * g_diff - 0.5 * S_u**2),
    }


def farrenkopf_dare(sigma_v, sigma_u, sigma_n, dt):
    """The same steady state from the discrete algebraic Riccati equation (independent check).

    ``P⁻`` solves ``P⁻ = Φ P⁻ Φᵀ − Φ P⁻ Hᵀ (H P⁻ Hᵀ + R)⁻¹ H P⁻ Φᵀ + Q`` (scipy's
    ``solve_discrete_are`` with ``a = Φᵀ``, ``b = Hᵀ``); ``P⁺ = P⁻ − P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹HP⁻``.

    Returns
    -------
    dict
        The keys of :func:`farrenkopf_steady_state`, plus the 2x2 ``P_minus`` and ``P_plus``.
    """
    Phi, Q, H, R = farrenkopf_model(sigma_v, sigma_u, sigma_n, dt)
    P_m = scipy.linalg.solve_discrete_are(Phi.T, H.T, Q, R)
    K = P_m @ H.T @ np.linalg.inv(H @ P_m @ H.T + R)
    P_p = P_m - K @ H @ P_m
    return {
        "P_theta_minus": float(P_m[0, 0]),
        "P_theta_plus": float(P_p[0, 0]),
        "P_beta_minus": float(P_m[1, 1]),
        "P_beta_plus": float(P_p[1, 1]),
        "P_minus": P_m,
        "P_plus": P_p,
    }
