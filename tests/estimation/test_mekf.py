"""The MEKF kernels: each step against a dense oracle, the runner's consistency (NEES/NIS over
a seeded Monte Carlo), gating, JIT on/off equality, and the dataset façade."""

import math
import os
import subprocess
import sys

import numpy as np
import pyarrow.csv as pacsv
import pytest
import scipy.linalg
from scipy.stats import chi2

from orbcal._jit import jit
from orbcal.attitude import attitude_error, dcm_from_quat, qmul, quat_exp
from orbcal.attitude.kernels import qpropagate_inplace
from orbcal.calibration.result import CalibrationResult
from orbcal.estimation.mekf import make_mekf_work, mekf_propagate, mekf_update, run_mekf
from orbcal.estimation.onboard import FILTER_COLUMNS, filter_dataset, write_filter_output
from orbcal.telemetry.dataset import Dataset, GyroStream, SensorSpec, StarStream
from orbcal.units import ARCSEC, DEG_PER_SQRT_H


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _spd(rng, n, scale):
    L = rng.normal(size=(n, n))
    return scale * (L @ L.T + n * np.eye(n))


# --- single steps against dense oracles ---------------------------------------------------
@pytest.mark.parametrize("angle", [0.0, 1e-5, 0.03, 0.08, 0.7])
def test_propagate_matches_matrix_exponential(angle):
    """Φ = expm(F Δt) of the error dynamics F = [[−[ω̂×], −I], [0, 0]]; q ← q ⊗ exp(ω̂Δt)."""
    rng = np.random.default_rng(11)
    q = quat_exp(rng.normal(size=3))
    b = rng.normal(size=3) * 1e-3
    P = _spd(rng, 6, 1e-7)
    dt, sv, su = 0.1, 1e-4, 1e-6
    u = rng.normal(size=3)
    omega = b + angle / dt * u / np.linalg.norm(u)
    q1, P1 = q.copy(), P.copy()
    work = make_mekf_work()
    mekf_propagate(q1, b, P1, omega, dt, sv, su, work)
    w_hat = omega - b
    F = np.zeros((6, 6))
    F[:3, :3] = -_skew(w_hat)
    F[:3, 3:] = -np.eye(3)
    Phi = scipy.linalg.expm(F * dt)
    Q = np.zeros((6, 6))
    Q[:3, :3] = (sv**2 * dt + su**2 * dt**3 / 3) * np.eye(3)
    Q[:3, 3:] = Q[3:, :3] = -0.5 * su**2 * dt**2 * np.eye(3)
    Q[3:, 3:] = su**2 * dt * np.eye(3)
    np.testing.assert_allclose(work[0][:3], Phi[:3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(P1, Phi @ P @ Phi.T + Q, rtol=1e-13, atol=1e-22)
    np.testing.assert_allclose(q1, qmul(q, quat_exp(w_hat * dt)), rtol=0, atol=1e-15)


def test_propagate_semigroup_without_noise():
    """Two half steps at a constant rate equal one step (exact Φ), for P as well as q."""
    rng = np.random.default_rng(12)
    q, b, P = quat_exp(rng.normal(size=3)), rng.normal(size=3) * 1e-3, _spd(rng, 6, 1e-7)
    omega = np.array([0.3, -0.2, 0.5])
    work = make_mekf_work()
    qa, Pa, qb, Pb = q.copy(), P.copy(), q.copy(), P.copy()
    mekf_propagate(qa, b, Pa, omega, 0.8, 0.0, 0.0, work)
    mekf_propagate(qb, b, Pb, omega, 0.3, 0.0, 0.0, work)
    mekf_propagate(qb, b, Pb, omega, 0.5, 0.0, 0.0, work)
    np.testing.assert_allclose(qb, qa, atol=1e-15)
    np.testing.assert_allclose(Pb, Pa, rtol=1e-12, atol=1e-22)


def test_update_matches_dense_joseph_form():
    rng = np.random.default_rng(13)
    q, b, P = quat_exp(rng.normal(size=3)), rng.normal(size=3) * 1e-3, _spd(rng, 6, 1e-9)
    q_meas = -qmul(q, quat_exp(rng.normal(size=3) * 1e-4))  # either sign is the same attitude
    R = _spd(rng, 3, 1e-10)
    q1, b1, P1 = q.copy(), b.copy(), P.copy()
    ok, nis = mekf_update(q1, b1, P1, q_meas, R, 0.0, make_mekf_work())
    y = attitude_error(q, q_meas)
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    A = np.eye(6) - K @ H
    dx = K @ y
    assert ok
    assert nis == pytest.approx(y @ np.linalg.solve(S, y), rel=1e-12)
    np.testing.assert_allclose(P1, A @ P @ A.T + K @ R @ K.T, rtol=1e-12, atol=1e-24)
    np.testing.assert_allclose(b1, b + dx[3:], rtol=0, atol=1e-18)
    np.testing.assert_allclose(q1, qmul(q, quat_exp(dx[:3])), atol=1e-15)


def test_update_gate_leaves_state_untouched():
    rng = np.random.default_rng(14)
    q, b, P = quat_exp(rng.normal(size=3)), np.zeros(3), np.eye(6) * 1e-10
    q_meas = qmul(q, quat_exp(np.array([0.1, 0.0, 0.0])))
    q1, b1, P1 = q.copy(), b.copy(), P.copy()
    ok, nis = mekf_update(q1, b1, P1, q_meas, np.eye(3) * 1e-10, 30.0, make_mekf_work())
    assert not ok
    assert nis == pytest.approx(0.1**2 / 2e-10, rel=1e-6)
    assert np.array_equal(q1, q) and np.array_equal(b1, b) and np.array_equal(P1, P)


# --- a simulated truth for the runner ------------------------------------------------------
def _rate_B(t):
    """A slowly varying rate about a moving axis (rad/s), shape (..., 3)."""
    t = np.asarray(t, float)
    return np.stack([0.01 * np.sin(2 * np.pi * t / 200.0), 0.008 * np.cos(2 * np.pi * t / 300.0),
                     0.005 + 0.003 * np.sin(2 * np.pi * t / 150.0 + 1.0)], axis=-1)


def _truth(t_fine, q0, hold_every=0):
    """``q_IB`` on a fine grid by exact steps at the midpoint rate (or, with ``hold_every``,
    the rate at every ``hold_every``-th grid time held until the next: the filter's hold
    model exactly)."""
    if hold_every:
        w = _rate_B(t_fine[:-1:hold_every]).repeat(hold_every, axis=0)
    else:
        w = _rate_B(0.5 * (t_fine[1:] + t_fine[:-1]))
    phi = w * np.diff(t_fine)[:, None]
    q = np.empty((len(t_fine), 4))
    q[0] = q0
    cur = np.array(q0, float)
    for i in range(len(phi)):
        qpropagate_inplace(cur, phi[i])
        q[i + 1] = cur
    return q


SUB = 4  # fine steps per gyro step
DT_G = 0.1
T_END = 600.0
T_FINE = np.arange(int(round(T_END / DT_G)) * SUB + 1) * (DT_G / SUB)
Q0_TRUE = quat_exp(np.array([0.4, -1.0, 0.3]))
Q_TRUE = _truth(T_FINE, Q0_TRUE)  # a smooth rate
Q_TRUE_HOLD = _truth(T_FINE, Q0_TRUE, hold_every=SUB)  # the gyro samples held
I_GYRO = np.arange(0, len(T_FINE), SUB)
Q_BS = quat_exp(np.array([0.9, 0.3, -0.4]))
SIG_S = np.array([5.0, 5.0, 35.0]) * ARCSEC
C_BS = dcm_from_quat(Q_BS)
R_B = C_BS @ np.diag(SIG_S**2) @ C_BS.T


def _star_indices(rng, on_gyro=False):
    """Fine-grid indices of star samples: about 1 Hz with jitter, a 60 s gap at 200-260 s;
    between gyro samples unless ``on_gyro``."""
    t_nom = np.arange(1.0, T_END, 1.0) + rng.uniform(-0.3, 0.3, size=int(T_END) - 1)
    t_nom = t_nom[(t_nom < 200.0) | (t_nom > 260.0)]
    step = DT_G if on_gyro else DT_G / SUB
    return np.unique(np.round(t_nom / step).astype(int)) * int(round(step / (DT_G / SUB)))


def _mc_run(rng, sigma_v, sigma_u, P0, i_star, q_true=Q_TRUE):
    """One seeded run: noisy gyro and star samples of ``q_true``, the filter's start."""
    t_g = T_FINE[I_GYRO]
    n = len(t_g)
    b_true = np.array([1e-4, -2e-4, 5e-5]) + np.vstack(
        [np.zeros(3), np.cumsum(rng.normal(size=(n - 1, 3)) * sigma_u * math.sqrt(DT_G), axis=0)])
    omega_meas = _rate_B(t_g) + b_true + rng.normal(size=(n, 3)) * sigma_v / math.sqrt(DT_G)
    n_B = rng.normal(size=(len(i_star), 3)) * SIG_S @ C_BS.T
    q_meas = qmul(q_true[i_star], quat_exp(n_B))
    x0 = rng.multivariate_normal(np.zeros(6), P0)
    q0 = qmul(q_true[0], quat_exp(-x0[:3]))  # q_true = q_est ⊗ exp(δθ)
    b0 = b_true[0] - x0[3:]
    return t_g, omega_meas, q_meas, q0, b0, b_true


def _monte_carlo(linear_rate, n_runs=50):
    """Run-averaged NEES at four epochs (one at the end of the gap) and all NIS values."""
    sigma_v, sigma_u = 0.15 * DEG_PER_SQRT_H, 1e-7
    P0 = np.diag([1e-6] * 3 + [1e-8] * 3)
    k_epochs = np.round(np.array([100.0, 259.9, 400.0, 599.9]) / DT_G).astype(int)
    q_true = Q_TRUE if linear_rate else Q_TRUE_HOLD
    nees = np.zeros((n_runs, len(k_epochs)))
    nis_all = []
    for r, ss in enumerate(np.random.SeedSequence(20240611).spawn(n_runs)):
        rng = np.random.default_rng(ss)
        i_star = _star_indices(rng, on_gyro=not linear_rate)
        t_s = T_FINE[i_star]
        t_g, omega_meas, q_meas, q, b, b_true = _mc_run(rng, sigma_v, sigma_u, P0, i_star, q_true)
        P = P0
        k_prev = 0
        for e, k in enumerate(k_epochs):  # run to each epoch and continue from its end state
            sel = (t_s > t_g[k_prev] if k_prev > 0 else t_s >= t_g[0]) & (t_s <= t_g[k])
            q_o, b_o, _, nis, acc, P, _ = run_mekf(
                t_g[k_prev:k + 1], omega_meas[k_prev:k + 1], t_s[sel], q_meas[sel],
                np.tile(R_B, (int(sel.sum()), 1, 1)), sigma_v, sigma_u, q, b, P, 0.0, linear_rate)
            assert acc.all()
            nis_all.append(nis)
            q, b = q_o[-1], b_o[-1]
            x = np.concatenate([attitude_error(q, q_true[I_GYRO[k]]), b_true[k] - b])
            nees[r, e] = x @ np.linalg.solve(P, x)
            k_prev = k
    return nees.mean(axis=0), np.concatenate(nis_all)


@pytest.mark.parametrize("linear_rate", [False, True])
def test_nees_and_nis_are_consistent(linear_rate):
    """50 seeded runs (600 s, gyro 10 Hz, star ~1 Hz jittered with a 60 s gap, anisotropic
    star noise): the run-averaged NEES (6 dof) at four epochs and the NIS over all star
    samples lie in their 95% χ² intervals.

    Hold mode: the truth holds each gyro sample's rate and the star samples fall on gyro
    times (the filter's model exactly). Linear mode: a smooth truth rate and star samples
    between gyro samples; linear interpolation averages neighbouring samples' white noise
    (and a star sample inside a gyro step sees only part of that step's noise), so the angle
    noise over n = 10 gyro steps is about (n − 1/2) σ_v² Δt instead of the modelled
    n σ_v² Δt: the filter is conservative by up to 1/(2n), and the NIS interval is widened
    by that.
    """
    n_runs = 50
    mean_nees, nis = _monte_carlo(linear_rate, n_runs)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * n_runs) / n_runs
    assert np.all((lo < mean_nees) & (mean_nees < hi)), (mean_nees, lo, hi)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * len(nis)) / len(nis)
    if linear_rate:
        lo *= 1.0 - 1.0 / (2 * 10)
    assert lo < nis.mean() < hi, (nis.mean(), lo, hi)


def _short_case(seed=5, n_star_skip=0):
    rng = np.random.default_rng(seed)
    i_star = _star_indices(rng)[n_star_skip:]
    sigma_v, sigma_u = 0.15 * DEG_PER_SQRT_H, 1e-7
    P0 = np.diag([1e-6] * 3 + [1e-8] * 3)
    t_g, omega_meas, q_meas, q0, b0, _ = _mc_run(rng, sigma_v, sigma_u, P0, i_star)
    return (t_g, omega_meas, T_FINE[i_star], q_meas, np.tile(R_B, (len(i_star), 1, 1)),
            sigma_v, sigma_u, q0, b0, P0)


def test_run_continues_exactly_from_its_end_state():
    args = _short_case()
    t_g, w, t_s, q_m, R, sv, su, q0, b0, P0 = args
    full = run_mekf(*args, 0.0)
    k = 3001
    a = run_mekf(t_g[:k], w[:k], t_s[t_s <= t_g[k - 1]], q_m[t_s <= t_g[k - 1]],
                 R[t_s <= t_g[k - 1]], sv, su, q0, b0, P0, 0.0)
    late = t_s > t_g[k - 1]
    c = run_mekf(t_g[k - 1:], w[k - 1:], t_s[late], q_m[late], R[late], sv, su,
                 a[0][-1], a[1][-1], a[5], 0.0)
    np.testing.assert_allclose(c[0], full[0][k - 1:], rtol=0, atol=1e-14)
    np.testing.assert_allclose(c[2], full[2][k - 1:], rtol=1e-12)
    np.testing.assert_allclose(c[5], full[5], rtol=1e-12)


def test_outlier_is_gated_and_equals_deleting_it():
    args = list(_short_case())
    q_m = args[3].copy()
    j_bad = 100
    q_m[j_bad] = qmul(q_m[j_bad], quat_exp(np.array([0.0, 0.1, 0.0])))  # a 0.1 rad outlier
    args[3] = q_m
    gate = chi2.isf(1e-6, 3)
    q_o, b_o, sig, nis, acc, _, _ = run_mekf(*args, gate)
    assert not acc[j_bad] and nis[j_bad] > 1e6
    assert np.count_nonzero(~acc) == 1
    assert np.all(nis[acc] < gate)
    keep = np.arange(len(q_m)) != j_bad
    ref = run_mekf(args[0], args[1], args[2][keep], q_m[keep], args[4][keep], *args[5:], 0.0)
    # the same but for splitting the gyro step at the rejected sample's time
    err = attitude_error(q_o, ref[0])
    assert np.max(np.abs(err)) < 1e-3 * ARCSEC
    np.testing.assert_allclose(sig, ref[2], rtol=1e-6)


def test_hold_and_linear_rate_differ_as_expected():
    """The rate is a rate at its instant: linear interpolation tracks the truth better than
    holding each sample (a lag of half a gyro step), noise-free."""
    t_g = T_FINE[I_GYRO]
    i_star = np.arange(SUB * 10, len(T_FINE), SUB * 10)
    args = (t_g, _rate_B(t_g), T_FINE[i_star], Q_TRUE[i_star],
            np.tile(np.eye(3) * (1 * ARCSEC) ** 2, (len(i_star), 1, 1)), 1e-6, 1e-9,
            Q_TRUE[0], np.zeros(3), np.diag([1e-12] * 3 + [1e-14] * 3), 0.0)
    err_lin = attitude_error(run_mekf(*args, True)[0], Q_TRUE[I_GYRO])
    err_hold = attitude_error(run_mekf(*args, False)[0], Q_TRUE[I_GYRO])
    assert np.max(np.abs(err_lin)) < 0.02 * ARCSEC
    assert np.max(np.abs(err_hold)) > 5 * np.max(np.abs(err_lin))


@jit
def _closed_loop_like(t_g, w_meas, i_star, q_meas, R_B, sigma_v, sigma_u, q, b, P, gate):
    """How a simulator drives the step kernels inside its own numba loop: propagate with
    each gyro sample held, and update when a star sample arrives at a gyro time."""
    work = make_mekf_work()
    q_out = np.empty((t_g.shape[0], 4))
    j = 0
    q_out[0] = q
    for k in range(1, t_g.shape[0]):
        mekf_propagate(q, b, P, w_meas[k - 1], t_g[k] - t_g[k - 1], sigma_v, sigma_u, work)
        if j < i_star.shape[0] and i_star[j] == k:
            mekf_update(q, b, P, q_meas[j], R_B, gate, work)
            j += 1
        q_out[k] = q
    return q_out


def test_step_kernels_inside_another_kernel_equal_the_runner():
    t_g, w, t_s, q_m, R, sv, su, q0, b0, P0 = _short_case()
    k_star = np.unique(np.searchsorted(t_g, t_s))[1:-1]  # star samples moved onto gyro times
    t_s, q_m = t_g[k_star], q_m[: len(k_star)]
    P = P0.copy()
    q_loop = _closed_loop_like(t_g, w, k_star, q_m, R[0], sv, su, q0.copy(), b0.copy(), P, 30.0)
    ref = run_mekf(t_g, w, t_s, q_m, R[: len(k_star)], sv, su, q0, b0, P0, 30.0, False)
    np.testing.assert_allclose(q_loop, ref[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(P, ref[5], rtol=1e-13)


def _jit_case():
    """The first 60 s of a seeded run, with the gate on."""
    a = _short_case(seed=7)
    sel = a[2] <= a[0][599]
    return (a[0][:600], a[1][:600], a[2][sel], a[3][sel], a[4][sel], *a[5:], chi2.isf(1e-6, 3))


JIT_SCRIPT = """
import sys
import numpy as np
sys.path.insert(0, {here!r})
import test_mekf as t
np.savez({path!r}, *t.run_mekf(*t._jit_case()))
"""


def test_same_numbers_without_jit(tmp_path):
    here = os.path.dirname(os.path.abspath(__file__))
    path = str(tmp_path / "nojit.npz")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", JIT_SCRIPT.format(here=here, path=path)], env=env,
                   check=True, timeout=120)
    plain = np.load(path)
    for i, x in enumerate(run_mekf(*_jit_case())):
        np.testing.assert_allclose(plain[f"arr_{i}"], x, rtol=1e-12, atol=1e-18)


# --- the dataset façade -----------------------------------------------------------------
Q_BG = quat_exp(np.array([0.2, -0.5, 1.0]))
C_GS = dcm_from_quat(Q_BG).T @ C_BS
M_TRUE = (np.eye(3) - np.diag([-0.005, -0.002, -0.004])
          + np.array([[0, 2.5e-3, -3e-3], [-2.5e-3, 0, -2e-3], [3e-3, 2e-3, 0]])) @ C_GS
B_TRUE_G = np.array([1e-4, 2e-4, -1.5e-4])
DB_G = np.array([3e-6, -2e-6, 4e-6])  # the calibration's bias error
SIGMA_V = 0.15 * DEG_PER_SQRT_H
I_STAR_DS = np.arange(8, len(T_FINE), 8)  # 5 Hz


def _dataset(kind="rate", seed=3, spec=True, outliers=(), latency=0.0):
    """A telemetry record of the smooth truth: gyro 10 Hz in G with M and b, star 5 Hz."""
    rng = np.random.default_rng(seed)
    t_g = T_FINE[I_GYRO]
    n = len(t_g)
    C_SB = C_BS.T
    if kind == "rate":
        w_S = _rate_B(t_g) @ C_SB.T
        w_G = w_S @ M_TRUE.T + B_TRUE_G + rng.normal(size=(n, 3)) * SIGMA_V / math.sqrt(DT_G)
        gyro = GyroStream(t_g, omega_G=w_G)
    else:  # increments over (t_{k-1}, t_k] from the fine-grid integral of the rate
        phi_B = _rate_B(0.5 * (T_FINE[1:] + T_FINE[:-1])) * np.diff(T_FINE)[:, None]
        theta_S = np.vstack([np.zeros(3), np.cumsum(phi_B, axis=0)])[I_GYRO] @ C_SB.T
        d = np.vstack([np.zeros(3), np.diff(theta_S, axis=0)])
        d_G = d @ M_TRUE.T + B_TRUE_G * DT_G + rng.normal(size=(n, 3)) * SIGMA_V * math.sqrt(DT_G)
        gyro = GyroStream(t_g, dtheta_G=d_G)
    q_IS = qmul(qmul(Q_TRUE[I_STAR_DS], Q_BS), quat_exp(rng.normal(size=(len(I_STAR_DS), 3)) * SIG_S))
    for j in outliers:
        q_IS[j] = qmul(q_IS[j], quat_exp(np.array([0.1, -0.02, 0.0])))
    star = StarStream(T_FINE[I_STAR_DS], q_IS)  # measurement instants: the reader removed the latency
    sp = SensorSpec(gyro_arw=SIGMA_V, star_sigma=SIG_S) if spec else SensorSpec()
    return Dataset(gyro, star, q_BG=Q_BG, q_BS=Q_BS, spec=sp, star_latency_s=latency)


def _calibration():
    cov = np.diag([(5e-6) ** 2] * 3 + [1e-10] * 9)
    return CalibrationResult("test", B_TRUE_G - DB_G, M_TRUE.copy(), cov, C_GS)


def _truth_at(t):
    return Q_TRUE[np.round(t / (DT_G / SUB)).astype(int)]


@pytest.mark.parametrize("kind", ["rate", "increment"])
def test_filter_dataset_recovers_attitude_and_residual_bias(kind):
    res = filter_dataset(_dataset(kind), _calibration())
    n = len(res["t"])
    late = slice(n // 2, None)
    err = attitude_error(res["q_IB"], _truth_at(res["t"]))[late]
    sig = res["sigma_theta_B"][late]
    # better than one star sample, and as good as the filter says
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < np.linalg.norm(SIG_S)
    z = np.sqrt(np.mean((err / sig) ** 2, axis=0))
    assert np.all((0.5 < z) & (z < 1.5)), z
    b_res_B = C_BS @ np.linalg.solve(M_TRUE, DB_G)  # the residual bias in B
    assert np.all(np.abs(res["b_B"][-1] - b_res_B) < 3 * res["sigma_b_B"][-1])
    assert np.all(res["sigma_b_B"][-1] < 0.5 * 5e-6)
    w_err = res["omega_B"][late] - _rate_B(res["t"][late])
    # the corrected rate is unbiased: its mean error within the noise of the mean and bias σ
    tol = 4.0 * np.sqrt((SIGMA_V / math.sqrt(DT_G)) ** 2 / len(w_err) + res["sigma_b_B"][-1] ** 2)
    assert np.all(np.abs(w_err.mean(axis=0)) < tol)
    assert res["rejected_star_samples"] == 0
    processed = np.isfinite(res["nis"])  # not processed: outside the gyro's rate span
    assert res["accepted"][processed].all() and processed.sum() >= len(processed) - 2


def test_filter_dataset_gates_outliers_and_skips_a_bad_first_sample():
    res = filter_dataset(_dataset(outliers=(0, 500)), _calibration())
    assert res["i_star_init"] == 1
    assert res["rejected_star_samples"] == 2
    assert not res["accepted"][0] and not res["accepted"][500]
    assert res["nis"][500] > 1e6
    err = attitude_error(res["q_IB"], _truth_at(res["t"]))
    assert np.max(np.abs(err[len(err) // 2:])) < 5 * np.max(SIG_S)


def test_filter_dataset_estimates_noise_without_specs():
    res = filter_dataset(_dataset(spec=False), _calibration())
    gain = np.linalg.norm(np.linalg.inv(M_TRUE), 2)
    assert res["sigma_v"] == pytest.approx(SIGMA_V * gain, rel=0.1)
    np.testing.assert_allclose(res["star_sigma_S"], SIG_S, rtol=0.15)
    ref = filter_dataset(_dataset(), _calibration())
    err = attitude_error(res["q_IB"], ref["q_IB"])
    assert np.max(np.abs(err[len(err) // 2:])) < 0.5 * SIG_S[0]


def test_filter_dataset_does_not_remove_star_latency_twice():
    ref = filter_dataset(_dataset(), _calibration())
    late = filter_dataset(_dataset(latency=0.05), _calibration())
    np.testing.assert_allclose(late["t_star"], ref["t_star"], atol=1e-12)
    assert np.max(np.abs(attitude_error(late["q_IB"], ref["q_IB"]))) < 1e-9


def test_write_filter_output_round_trips(tmp_path):
    res = filter_dataset(_dataset(), _calibration())
    path = write_filter_output(res, tmp_path / "out")
    table = pacsv.read_csv(path)
    assert tuple(table.column_names) == FILTER_COLUMNS
    got = np.column_stack([table[c].to_numpy() for c in FILTER_COLUMNS])
    want = np.column_stack([res["t"], res["q_IB"], res["omega_B"], res["b_B"],
                            res["sigma_theta_B"], res["sigma_b_B"]])
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)
