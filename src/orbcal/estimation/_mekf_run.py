"""The MEKF's time loop over a whole record (:func:`run_mekf`), on the kernels of
:mod:`orbcal.estimation.mekf` (which re-exports it; the model and conventions are there)."""

import math

import numpy as np

from orbcal._jit import jit
from orbcal.estimation.mekf import make_mekf_work, mekf_propagate, mekf_reset_attitude, mekf_update

__all__ = ["run_mekf"]


@jit
def _segment_rate(omega_meas_B, k, t_a, dt_seg, t1, t2, linear_rate, out):
    """Mean measured rate over ``[t1, t2]`` inside the gyro interval ``[t_a, t_a + dt_seg]``.

    ``linear_rate``: the rate is linear between the samples ``k − 1`` and ``k`` (its mean
    is its value at the midpoint); otherwise sample ``k − 1`` is held.
    """
    if linear_rate and dt_seg > 0.0:
        tau = (0.5 * (t1 + t2) - t_a) / dt_seg
        for i in range(3):
            out[i] = omega_meas_B[k - 1, i] + tau * (omega_meas_B[k, i] - omega_meas_B[k - 1, i])
    else:
        for i in range(3):
            out[i] = omega_meas_B[k - 1, i]


@jit
def run_mekf(t_gyro, omega_meas_B, t_star, q_IB_meas, R_B, sigma_v, sigma_u, q0, b0, P0, gate,
             linear_rate=True, reset_after=0):
    """Run the MEKF over a whole record: the time loop in one kernel.

    Parameters
    ----------
    t_gyro : ndarray, shape (N,)
        Strictly increasing gyro times (s); the filter starts at ``t_gyro[0]``.
    omega_meas_B : ndarray, shape (N, 3)
        Measured rate at ``t_gyro`` (rad/s, B), bias included.
    t_star : ndarray, shape (K,)
        Strictly increasing star-tracker times (s), any spacing, gaps allowed.
    q_IB_meas : ndarray, shape (K, 4)
        Measured attitudes (any signs).
    R_B : ndarray, shape (K, 3, 3)
        Measurement covariance per sample (rad², B).
    sigma_v, sigma_u : float
        Gyro angle random walk (rad/√s) and rate random walk (rad/s^1.5).
    q0 : ndarray, shape (4,)
        Attitude ``q_IB`` at ``t_gyro[0]``.
    b0 : ndarray, shape (3,)
        Bias (rad/s, B) at ``t_gyro[0]``.
    P0 : ndarray, shape (6, 6)
        Covariance of ``[δθ, δb]`` at ``t_gyro[0]``.
    gate : float
        NIS threshold of :func:`mekf_update` (``0`` disables).
    linear_rate : bool, optional
        True (default): the rate varies linearly between gyro samples (a rate row is the rate
        at its instant); False: each sample is held until the next.
    reset_after : int, optional
        After this many consecutive gated-out star samples the filter is taken to be lost
        (e.g. an uncalibrated gyro across a long star-tracker outage): the attitude is reset
        to the measurement with ``P_θθ = R`` and the cross-covariance cleared; the bias and
        its covariance are kept. ``0`` (default) never resets.

    Returns
    -------
    q_IB : ndarray, shape (N, 4)
        Posterior attitude at each gyro time (after the star samples at or before it).
    b_B : ndarray, shape (N, 3)
        Posterior bias (rad/s, B).
    sigma : ndarray, shape (N, 6)
        ``sqrt(diag P)``: attitude (rad, B) then bias (rad/s, B).
    nis : ndarray, shape (K,)
        NIS of each star sample; NaN where it was not processed (outside the gyro span).
    accepted : ndarray of bool, shape (K,)
        True where the update was applied.
    P_end : ndarray, shape (6, 6)
        The covariance at ``t_gyro[-1]``: with ``q_IB[-1]`` and ``b_B[-1]`` the state to
        continue from (a run on the later samples, with the star samples after
        ``t_gyro[-1]``, continues this one exactly).
    resets : ndarray of bool, shape (K,)
        True at the star samples where the attitude was reset (see ``reset_after``).

    Notes
    -----
    A star sample inside a gyro interval is applied at its own time: the filter propagates
    to it (a partial step with the mean rate over that part), updates, and goes on to the
    next gyro time with the new bias.
    """
    n = t_gyro.shape[0]
    m = t_star.shape[0]
    q = q0.copy()
    b = b0.copy()
    P = P0.copy()
    work = make_mekf_work()
    w = np.empty(3)
    q_out = np.empty((n, 4))
    b_out = np.empty((n, 3))
    sig_out = np.empty((n, 6))
    nis = np.full(m, np.nan)
    accepted = np.zeros(m, dtype=np.bool_)
    resets = np.zeros(m, dtype=np.bool_)
    n_rejected = 0
    j = 0
    while j < m and t_star[j] < t_gyro[0]:
        j += 1
    t_cur = t_gyro[0]
    for k in range(n):
        t_k = t_gyro[k]
        t_a = t_gyro[k - 1] if k > 0 else t_k
        dt_seg = t_k - t_a
        while j < m and t_star[j] <= t_k:
            t_s = t_star[j]
            if t_s > t_cur:
                _segment_rate(omega_meas_B, k, t_a, dt_seg, t_cur, t_s, linear_rate, w)
                mekf_propagate(q, b, P, w, t_s - t_cur, sigma_v, sigma_u, work)
                t_cur = t_s
            ok, v = mekf_update(q, b, P, q_IB_meas[j], R_B[j], gate, work)
            accepted[j] = ok
            nis[j] = v
            n_rejected = 0 if ok else n_rejected + 1
            if reset_after > 0 and n_rejected >= reset_after:
                for i in range(4):
                    q[i] = q_IB_meas[j, i]
                mekf_reset_attitude(P, R_B[j])
                resets[j] = True
                n_rejected = 0
            j += 1
        if t_k > t_cur:
            _segment_rate(omega_meas_B, k, t_a, dt_seg, t_cur, t_k, linear_rate, w)
            mekf_propagate(q, b, P, w, t_k - t_cur, sigma_v, sigma_u, work)
            t_cur = t_k
        for i in range(4):
            q_out[k, i] = q[i]
        for i in range(3):
            b_out[k, i] = b[i]
        for i in range(6):
            sig_out[k, i] = math.sqrt(P[i, i])
    return q_out, b_out, sig_out, nis, accepted, P, resets
