"""Kinematic datasets of a general gyro unit and several tracker heads, with exact truth.

The true motion is the analytic reference of a manoeuvre list (as
:func:`orbcal.sim.kinematic.kinematic_dataset`); channel i reads ``m_i · ω_S + b_i + noise``,
head k ``q_IB ⊗ q_BS_k,actual ⊗ exp(ξ)`` at ``tag − τ``. Also the harnesses the unit and triad
estimators' tests share: the NEES over 20 seeds (:func:`nees_over_20_seeds`) and a driver's
numbers with numba's JIT on and off (:func:`runs_with_jit_on_and_off`).
"""

import json
import os
import subprocess
import sys

import numpy as np
from scipy.stats import chi2

from orbcal.attitude.quaternion import dcm_from_quat, qconj, qmul, quat_exp, sign_continuous
from orbcal.guidance.segments import Manoeuvre, build_segments, reference_series
from orbcal.telemetry.dataset import Dataset

__all__ = ["cone", "six", "perturb", "sequence", "unit_dataset", "six_with_a_jump", "nees_over_20_seeds",
           "runs_with_jit_on_and_off"]


def cone(n, half_angle=0.955317):  # 54.7356°: the pyramid whose axes sum to an orthogonal frame
    az = 2 * np.pi * np.arange(n) / n
    return np.column_stack([np.sin(half_angle) * np.cos(az), np.sin(half_angle) * np.sin(az),
                            np.full(n, np.cos(half_angle))])


def six():
    """Six axes: the normals of a dodecahedron's faces, one of each opposite pair."""
    g = (1 + np.sqrt(5)) / 2
    a = np.array([[0, 1, g], [0, -1, g], [1, g, 0], [-1, g, 0], [g, 0, 1], [g, 0, -1]], float)
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def perturb(H, rng, scale=3e-3, tilt=2e-3):
    """``M``: each nominal row tilted by small random angles and scaled by ``1 − δk``."""
    M = np.empty_like(H)
    for i, h in enumerate(H):
        d = rng.normal(0, tilt, 3)
        m = h + d - (d @ h) * h
        M[i] = (1 - rng.normal(0, scale)) * m / np.linalg.norm(m)
    return M


def sequence(angle=6.2, rate=0.02, accel=0.002, hold=60.0, axes=((1, 0, 0), (0, 1, 0), (0, 0, 1))):
    ms = [Manoeuvre("hold", duration=hold)]
    for axis in axes:
        ms += [Manoeuvre("rotate", axis_B=axis, angle=angle, rate_max=rate, accel=accel, duration=hold),
               Manoeuvre("rotate", axis_B=axis, angle=-angle, rate_max=rate, accel=accel, duration=hold)]
    return ms


def unit_dataset(seed, H_B, M_S, b, *, manoeuvres=None, q_BS=(1.0, 0, 0, 0), mount_error=(0, 0, 0), arw=4e-5,
                 star_sigma=(3e-5, 3e-5, 2e-4), heads=None, tau=0.0, tau_prior=0.0, gyro_hz=10.0, star_hz=5.0,
                 fail=None, jump=None, as_triad_q_BG=None, with_rates=False, until=None, outliers=(),
                 state_noise=True):
    """A dataset of the unit with sensing axes ``H_B`` (N, 3, in B; the nominal) and true
    ``M_S`` (N, 3: rows in the actual reference head frame S), bias ``b`` (N,).

    heads : dict id -> (q_BS_k nominal (4,), α_k true (3,), star_sigma_k (3,)) of the further heads.
    tau, tau_prior : the true latency and the one meta.json states (s).
    fail : (channel, t): the channel reads NaN from t on. jump : (channel, t, size rad/s).
    as_triad_q_BG : give the unit as ``wx, wy, wz`` with this ``q_BG`` (N = 3) instead of axes.
    with_rates : also return the true ``ω_S`` (Ng, 3) at the gyro times.
    until : repeat the manoeuvres until this time (s).
    outliers : star rows (indices in time order) rotated by 0.05 rad about a random axis.
    state_noise : False: meta.json states no ARW and no star σ (of any head).
    """
    rng = np.random.default_rng(seed)
    table = build_segments(manoeuvres or sequence(), np.array([1.0, 0, 0, 0]), until=until)
    T = table.t_end
    t_g = np.arange(0.0, T + 1e-9, 1.0 / gyro_hz)
    q_BS = np.asarray(q_BS, float)
    q_BS_act = qmul(q_BS, quat_exp(np.asarray(mount_error, float)))
    C_SB = dcm_from_quat(q_BS_act).T
    _, w_B, _ = reference_series(table, t_g)
    w_S = w_B @ C_SB.T
    N = M_S.shape[0]
    y = w_S @ M_S.T + b + rng.standard_normal((t_g.size, N)) * arw * np.sqrt(gyro_hz)
    if jump is not None:
        y[t_g >= jump[1], jump[0]] += jump[2]
    if fail is not None:
        y[t_g >= fail[1], fail[0]] = np.nan
    sig0 = np.asarray(star_sigma, float)
    rows_t, rows_q, rows_h = [], [], []
    t_meas = np.arange(0.0, T + 1e-9, 1.0 / star_hz)
    q_IB, _, _ = reference_series(table, t_meas)
    rows_t.append(t_meas)
    rows_q.append(qmul(qmul(q_IB, q_BS_act), quat_exp(rng.standard_normal((t_meas.size, 3)) * sig0)))
    rows_h.append(np.zeros(t_meas.size, int))
    star_heads = None
    if heads:
        star_heads = {"0": {"q_BS": q_BS.tolist(), "star_sigma": sig0.tolist()}}
        for h, (q_BSk, alpha, sig_k) in heads.items():
            q_SSk_nom = qmul(qconj(q_BS), np.asarray(q_BSk, float))
            q_BSk_act = qmul(q_BS_act, qmul(q_SSk_nom, quat_exp(np.asarray(alpha, float))))
            tk = t_meas[:-1] + 0.5 / star_hz * (1 + 0.2 * (int(h) - 1))
            q_IBk, _, _ = reference_series(table, tk)
            rows_t.append(tk)
            rows_q.append(qmul(qmul(q_IBk, q_BSk_act), quat_exp(rng.standard_normal((tk.size, 3)) * np.asarray(sig_k))))
            rows_h.append(np.full(tk.size, int(h)))
            star_heads[str(h)] = {"q_BS": list(map(float, q_BSk)), "star_sigma": list(map(float, sig_k))}
    t_all = np.concatenate(rows_t)
    order = np.argsort(t_all, kind="stable")
    t_s = t_all[order] + tau
    q_all = np.concatenate(rows_q)[order]
    h_all = np.concatenate(rows_h)[order]
    for k in outliers:
        axis = rng.standard_normal(3)
        q_all[k] = qmul(q_all[k], quat_exp(0.05 * axis / np.linalg.norm(axis)))
    kw = {}
    if as_triad_q_BG is not None:
        kw["q_BG"] = np.asarray(as_triad_q_BG, float)
    else:
        kw["gyro_axes_B"] = H_B
    if heads:
        kw["head"] = h_all
        kw["star_heads"] = star_heads
    if not state_noise and star_heads:
        star_heads = {h: {"q_BS": e["q_BS"]} for h, e in star_heads.items()}
        kw["star_heads"] = star_heads
    ds = Dataset.from_arrays(t_g, t_s, sign_continuous(q_all), omega_G=y, q_BS=q_BS,
                             gyro_arw=arw if state_noise else None, star_sigma=sig0 if state_noise else None,
                             star_latency_s=tau_prior, **kw)
    return (ds, w_S) if with_rates else ds


def six_with_a_jump(q_head_1, alpha_1):
    """Six gyros (:func:`six`), a second head ``(q_head_1, alpha_1)`` (σ 3e-5, 3e-5, 2e-4 rad), 30 ms
    latency (stated), gyro 5 (channel 4) jumping by 2e-3 rad/s at 1500 s. Returns the dataset, the
    true ``M`` (6, 3) and ``b`` (6,) rad/s, and the true ``ω_S`` (Ng, 3) rad/s."""
    H = six()
    rng = np.random.default_rng(6)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 6)
    ds, w_S = unit_dataset(2, H, M, b, heads={1: (q_head_1, alpha_1, (3e-5, 3e-5, 2e-4))}, tau=0.03, tau_prior=0.03,
                           jump=(4, 1500.0, 2e-3), with_rates=True)
    return ds, M, b, w_S


def nees_over_20_seeds(calibrate, H):
    """``calibrate`` (dataset → result) on the short datasets of 20 seeds of the unit ``H`` (N, 3):
    every error of ``[b, vec M]`` inside 4.5σ (asserted); returns the NEES summed over the seeds
    and the 95 % interval of its χ² (20·4N dof)."""
    N = H.shape[0]
    short = sequence(angle=3.1, rate=0.03, accel=0.003, hold=30.0)
    nees = []
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        M, b = perturb(H, rng), rng.normal(0, 1e-4, N)
        r = calibrate(unit_dataset(seed, H, M, b, manoeuvres=short))
        e = np.concatenate([r.bias_G, r.M.ravel()]) - np.concatenate([b, M.ravel()])
        assert np.all(np.abs(e) / np.sqrt(np.diag(r.covariance)) < 4.5)
        nees.append(e @ np.linalg.solve(r.covariance, e))
    lo, hi = chi2.ppf([0.025, 0.975], 20 * 4 * N)
    return np.sum(nees), lo, hi


def runs_with_jit_on_and_off(code):
    """The JSON object a driver ``code`` prints last, run in a fresh interpreter with numba's JIT
    on and then off (``NUMBA_DISABLE_JIT``): the two objects."""
    env = dict(os.environ)
    runs = []
    for jit_off in ("0", "1"):
        env["NUMBA_DISABLE_JIT"] = jit_off
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return runs
