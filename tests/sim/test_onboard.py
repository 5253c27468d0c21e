"""The onboard software inside the closed loop sees what a flight computer sees (issue 9):
a failed gyro channel reads NaN and is dropped (least squares of the live channels), every
tracker head with a valid fix is fused through its mounting, and each fix is taken when the
tracker delivers it, brought from the instant the software believes to the present.

Scenarios are variants of the ``redundant`` built-in (four gyros in a pyramid, two heads 90°
apart, 50 ms latency) with their own manoeuvres, so that edits of its sequence do not move
these tests."""

import dataclasses
import tomllib
from importlib import resources

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from orbcal.attitude.quaternion import attitude_error, qconj, qmul, quat_exp, rotate
from orbcal.scenario import build_params, scenario_from_dict
from orbcal.sim.onboard import fuse_heads_into, live_rate_into
from orbcal.sim.simulator import OnboardCorrection, simulate
from orbcal.units import ARCSEC, DEG

SLEW = {"type": "slew", "axis_B": [0.6, 0.8, 0.0], "angle_deg": 30.0, "rate_deg_s": 1.0, "accel_deg_s2": 0.1,
        "hold_after_s": 200.0}


def _redundant(manoeuvres, *, quiet=False, **gyro):
    d = tomllib.loads((resources.files("orbcal.scenario") / "builtin" / "redundant.toml").read_bytes().decode())
    d["manoeuvres"] = manoeuvres
    d["gyro"].update(gyro)
    if quiet:  # the noise off: no white noise, bias wander, star noise
        for k in ("arw_deg_per_sqrt_h", "rrw_deg_per_h_per_sqrt_h", "bias_instability_deg_per_h"):
            d["gyro"].pop(k, None)
        for k in ("noise_cross_arcsec", "noise_boresight_arcsec"):
            d["star_tracker"].pop(k, None)
    return d


def _errors_arcsec(r):
    """Pointing (truth vs command) and knowledge (estimate vs truth) errors, arcsec, of the body
    frame as the reference head realises it (the frame every calibration refers to)."""
    p = r.params
    q_st = qmul(r.q_IB, qmul(p.q_BS_actual, qconj(p.q_BS)))
    return (np.linalg.norm(attitude_error(r.q_IR, q_st), axis=1) / ARCSEC,
            np.linalg.norm(attitude_error(q_st, r.q_IB_est), axis=1) / ARCSEC)


def _rms(x):
    return float(np.sqrt(np.mean(x**2)))


# ---- the kernels against independent oracles ----

def test_live_rate_is_the_least_squares_of_the_live_channels():
    rng = np.random.default_rng(9)
    n = 6
    M_B = rng.standard_normal((n, 3))
    M_B /= np.linalg.norm(M_B, axis=1, keepdims=True)  # six single-axis gyros on random axes
    G2B = np.linalg.pinv(M_B)
    b_c = rng.standard_normal(n) * 1e-4
    live, G2B_live, ok = np.ones(n, np.int64), G2B.copy(), np.ones(1, np.int64)
    G_old, g_corr, m_B = np.zeros((3, n)), np.zeros(n), np.zeros(3)
    for trial in range(40):
        g = rng.standard_normal(n) * 0.02
        dead = rng.random(n) < 0.3
        g[dead] = np.nan
        changed = live_rate_into(g, False, 0.1, b_c, M_B, G2B, live, G2B_live, ok, G_old, g_corr, m_B)
        use = ~dead
        assert np.array_equal(live, use.astype(np.int64)), trial
        if use.sum() >= 3:
            x = np.linalg.lstsq(M_B[use], g[use] - b_c[use], rcond=None)[0]  # rad/s, B
            tol = 1e-15 * np.linalg.cond(M_B[use]) ** 2 * np.abs(x).max()  # the normal equations' error
            assert ok[0] == 1 and np.allclose(m_B, x, rtol=0, atol=tol), trial
        else:
            assert ok[0] == 0 and np.array_equal(m_B, np.zeros(3)), trial
        if changed and use.all():
            assert np.array_equal(G2B_live, G2B)  # every channel: the precomputed M⁺ as it is
    # three coplanar live axes give no three-axis rate
    M_B[:3, 2] = 0.0
    g = np.r_[0.01, 0.02, 0.03, np.nan, np.nan, np.nan]
    live_rate_into(g, False, 0.1, b_c, M_B, np.linalg.pinv(M_B), live, G2B_live, ok, G_old, g_corr, m_B)
    assert ok[0] == 0 and np.array_equal(m_B, np.zeros(3))


def test_fused_heads_have_the_covariance_of_the_information_sum():
    """Two heads whose boresights (40″) lie along different body axes: the fused attitude's
    error covariance is (R₁⁻¹ + R₂⁻¹)⁻¹ (Monte Carlo, 4000 draws, 10 % on the variances)."""
    rng = np.random.default_rng(3)
    sig = np.array([5.0, 5.0, 40.0]) * ARCSEC
    C1, C2 = np.eye(3), Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix()  # head 2: boresight body −y
    R = [C @ np.diag(sig**2) @ C.T for C in (C1, C2)]
    W = np.array([np.linalg.inv(Rk) for Rk in R])
    expect = np.linalg.inv(W.sum(axis=0))
    q_true = Rotation.from_rotvec([0.3, -0.2, 0.9])
    n = 4000
    q_heads = np.stack([(q_true * Rotation.from_rotvec(rng.standard_normal((n, 3)) * sig @ C.T)).as_quat(
        scalar_first=True) for C in (C1, C2)], axis=1)  # (n, 2, 4): q_IB ⊗ exp(C δξ), δξ in S_k
    fused = np.zeros((n, 4))
    tmp = np.zeros(3)
    for i in range(n):
        assert fuse_heads_into(q_heads[i], np.array([1, 1], np.int8), W, fused[i], tmp) == 2
    errs = (q_true.inv() * Rotation.from_quat(fused, scalar_first=True)).as_rotvec()
    q, out = q_heads[0], np.zeros(4)
    cov = np.cov(errs.T)
    assert np.all(np.abs(errs.mean(axis=0)) < 4 * np.sqrt(np.diag(expect) / len(errs)))
    np.testing.assert_allclose(np.diag(cov), np.diag(expect), rtol=0.1)
    assert np.sqrt(cov[2, 2]) < 8 * ARCSEC < np.sqrt(R[0][2, 2])  # head 2 sees head 1's boresight
    # one valid head: its attitude as it is
    assert fuse_heads_into(q, np.array([0, 1], np.int8), W, out, tmp) == 1 and np.array_equal(out, q[1])


# ---- the closed loop ----

def test_onboard_rate_after_a_failure_is_the_least_squares_of_the_live_gyros():
    """Noise off and a perfect calibration: at every gyro sample, before and after gyro 2
    fails, the onboard rate is the true body rate (as the reference head realises B) to 1e-15
    rad/s: the NaN channel is never used. With gyros 2 and 4 failed (two axes left) the
    onboard rate comes from the torque model and the star tracker holds the attitude (noise
    on; measured after the second failure: knowledge rms 5″, max 13″; pointing rms 24″)."""
    d = _redundant([{"type": "hold", "duration_s": 20.0}, {**SLEW, "hold_after_s": 20.0}], quiet=True,
                   failure_time_s={2: 35.0})
    p = build_params(scenario_from_dict(d))
    r = simulate(p, seed=2, knowledge="sensors", correction=OnboardCorrection.perfect(p))
    after = r.t_gyro > 35.0
    assert np.isnan(r.gyro[after, 1]).all() and np.isfinite(r.gyro[~after]).all()
    C = Rotation.from_quat(p.q_BS, scalar_first=True).as_matrix() \
        @ Rotation.from_quat(p.q_BS_actual, scalar_first=True).inv().as_matrix()
    np.testing.assert_allclose(r.omega_B_est, r.omega_B @ C.T, rtol=0, atol=1e-15)
    d = _redundant([{"type": "hold", "duration_s": 20.0}, {**SLEW, "hold_after_s": 60.0}],
                   failure_time_s={2: 35.0, 4: 40.0})
    p = build_params(scenario_from_dict(d))
    r = simulate(p, seed=2, knowledge="kalman", correction=OnboardCorrection.perfect(p))
    pe, ke = _errors_arcsec(r)
    after = r.t_gyro > 40.0
    assert np.isfinite(r.omega_B_est).all() and np.isnan(r.gyro[after][:, [1, 3]]).all()
    assert _rms(ke[after]) < 15.0 and ke[after].max() < 40.0 and _rms(pe[after]) < 60.0


@pytest.mark.parametrize("calibrated", [False, True], ids=["raw gyro", "calibrated"])
def test_redundant_flies_through_the_gyro_failure(calibrated):
    """control.knowledge = "kalman"; gyro 2 fails 15 s into the slew (at 1°/s). Measured (seed
    1; arcsec, pointing of the body frame against the command): raw gyro before the failure rms
    17 max 45, after rms 52 max 157 (without the failure: 31, 85); calibrated before 14.5 / 45,
    after 22 / 57 (without: 15 / 27)."""
    runs = {}
    for fail in (True, False):
        d = _redundant([{"type": "hold", "duration_s": 120.0}, SLEW], failure_time_s={2: 135.0} if fail else {})
        d["control"]["knowledge"] = "kalman"
        p = build_params(scenario_from_dict(d))
        runs[fail] = simulate(p, seed=1, correction=OnboardCorrection.perfect(p) if calibrated else None)
    r = runs[True]
    t = r.t_gyro
    before, after = (t > 60.0) & (t <= 135.0), t > 135.0
    assert np.isnan(r.gyro[after, 1]).all() and np.isfinite(r.q_IB_est).all()
    pe, ke = _errors_arcsec(r)
    pe0, _ = _errors_arcsec(runs[False])
    bound = (60.0, 200.0) if not calibrated else (35.0, 90.0)  # rms, max after the failure, arcsec
    assert _rms(pe[before]) < 30.0 and pe[before].max() < 60.0
    assert _rms(pe[after]) < bound[0] and pe[after].max() < bound[1]
    assert _rms(pe[after]) < 2.5 * _rms(pe0[after])
    assert _rms(ke[after]) < 30.0


def test_head_outage_is_bridged_by_the_other_head():
    """A slew about body y brings head 1's boresight within its Sun exclusion; head 2 (boresight
    body −y, still during the turn) goes on, and the estimate stays at star-tracker accuracy.
    With head 1 alone the same outage is coasted on the gyro. Measured over the outage (from 20 s
    after its start; seeds 1, 2, 3): bridged knowledge rms 18.6, 18.0, 17.3″ (max 54-61″), coasted
    412, 498, 422″ (before the outage 8.9″)."""
    hold = {"type": "hold", "duration_s": 60.0}
    turn = {"type": "slew", "axis_B": [0.0, 1.0, 0.0], "angle_deg": 40.0, "rate_deg_s": 1.0, "accel_deg_s2": 0.1,
            "hold_after_s": 80.0}  # head 2 meets the Earth at 207 s
    d = _redundant([hold, turn])
    q_IB_end = qmul(np.asarray(d["spacecraft"]["q_IB0"]), quat_exp(np.array([0.0, 40.0 * DEG, 0.0])))
    d["orbit"]["sun_direction_I"] = rotate(qmul(q_IB_end, np.asarray(d["star_tracker"]["heads"][0]["q_BS"])),
                                           np.array([0.0, 0.0, 1.0])).tolist()
    d["star_tracker"]["heads"][0]["sun_exclusion_deg"] = 25.0
    d["star_tracker"]["heads"][1]["sun_exclusion_deg"] = 0.0
    d["control"]["knowledge"] = "kalman"
    p = build_params(scenario_from_dict(d))
    r = simulate(p, seed=1, correction=OnboardCorrection.perfect(p))
    v = r.star_valid_heads
    out = np.flatnonzero(v[:, 0] == 0)
    assert out.size and v[out[0]:, 0].sum() == 0 and v[:, 1].all()  # head 1 out to the end; head 2 always in
    t_out = r.t_star[out[0]]
    d1 = {**d, "star_tracker": {**d["star_tracker"], "heads": d["star_tracker"]["heads"][:1]}}
    p1 = build_params(scenario_from_dict(d1))
    r1 = simulate(p1, seed=1, correction=OnboardCorrection.perfect(p1))
    w = r.t_gyro > t_out + 20.0
    ke, ke1 = _errors_arcsec(r)[1], _errors_arcsec(r1)[1]
    assert _rms(ke[r.t_gyro < t_out]) < 25.0
    assert _rms(ke[w]) < 30.0 and ke[w].max() < 90.0
    assert _rms(ke1[w]) > 3.0 * _rms(ke[w])


def test_the_onboard_software_compensates_the_latency_it_knows():
    """Noise off, a constant 1°/s turn: with the tracker's 50 ms known, the onboard attitude is
    the truth (< 1″); assumed zero, it lags by ω τ = 180″ (each fix is taken 50 ms short)."""
    d = _redundant([{"type": "rotate", "axis_B": [1.0, 0.0, 0.0], "angle_deg": 60.0, "rate_deg_s": 1.0,
                     "accel_deg_s2": 0.5, "hold_after_s": 5.0}], quiet=True)
    p = build_params(scenario_from_dict(d))
    coast = (np.arange(0, 1000) * 0.1 > 10.0) & (np.arange(0, 1000) * 0.1 < 55.0)
    known = OnboardCorrection.perfect(p)
    errs = {}
    for name, corr in (("known", known), ("unknown", dataclasses.replace(known, latency_s=0.0))):
        r = simulate(p, seed=1, knowledge="sensors", correction=corr)
        errs[name] = _errors_arcsec(r)[1][coast[:len(r.t_gyro)]]
    assert errs["known"].max() < 1.0  # the panels' ringing between two gyro samples
    np.testing.assert_allclose(np.median(errs["unknown"]), 1.0 * DEG * 0.05 / ARCSEC, rtol=0.05)
