"""The simulator against the contract and the sensor specs."""

import numpy as np
import pytest

from orbcal.attitude.quaternion import attitude_error, dcm_from_quat, qconj, qmul, quat_log
from orbcal.scenario import build_params, scenario_from_dict
from orbcal.sensors.allan import allan_deviation
from orbcal.sim.simulator import simulate
from orbcal.units import ARCSEC, DEG

NOISE_KEYS_GYRO = ("arw_deg_per_sqrt_h", "bias_instability_deg_per_h", "rrw_deg_per_h_per_sqrt_h")


def _noise_off(d):
    for k in NOISE_KEYS_GYRO:
        d["gyro"][k] = 0.0
    d["star_tracker"]["noise_cross_arcsec"] = 0.0
    d["star_tracker"]["noise_boresight_arcsec"] = 0.0
    return d


def _short(d, n_manoeuvres=3):
    d["manoeuvres"] = d["manoeuvres"][:n_manoeuvres]
    return d


def test_noise_off_rows_satisfy_the_contract_exactly(paper):
    d = _short(_noise_off(paper))
    d["gyro"]["mounting_error_rad"] = [1e-3, -2e-3, 5e-4]
    d["gyro"]["q_BG"] = [0.9, 0.1, -0.3, 0.2]
    d["star_tracker"]["q_BS"] = [0.9238795325112867, 0.3826834323650898, 0.0, 0.0]
    p = build_params(scenario_from_dict(d))
    r = simulate(p, seed=3)
    C_SB = dcm_from_quat(p.q_BS_actual).T
    M = r.M_mean
    w_S = r.omega_B @ C_SB.T
    resid = r.gyro - (w_S @ M.T + r.b_mean)
    assert np.max(np.abs(resid)) < 1e-12  # rad/s
    # star rows: q_IS = q_IB ⊗ q_BS_actual, at the star times (a subset of the gyro times)
    idx = np.searchsorted(r.t_gyro, r.t_star)
    assert np.allclose(r.t_gyro[idx], r.t_star)
    err = attitude_error(qmul(r.q_IB[idx], p.q_BS_actual), r.q_IS)
    assert np.max(np.abs(err)) < 1e-12  # rad
    # the contract's truth from M
    tv = r.truth_values()
    E = M @ p.C_GS.T - np.eye(3)
    assert np.allclose(tv["scale_factor_error"], -np.diag(E), atol=0)
    # first-order: the configured errors, plus the mounting errors in δΨ
    assert np.allclose(tv["scale_factor_error"], d["gyro"]["scale_factor_error"], atol=3e-5)


def _hold_run(paper, duration, **gyro):
    d = _noise_off(paper)
    d["manoeuvres"] = [{"type": "hold", "duration_s": duration}]
    d["gyro"].update(gyro)
    d["simulation"]["dt_s"] = 0.1
    d["spacecraft"]["modes"] = []
    p = build_params(scenario_from_dict(d))
    r = simulate(p, seed=11)
    resid = r.gyro - (r.omega_B @ dcm_from_quat(p.q_BS_actual) @ r.M_mean.T)  # bias + noise
    return p, resid


def test_gyro_white_noise_allan_deviation_matches_the_arw(paper):
    p, resid = _hold_run(paper, 3000.0, arw_deg_per_sqrt_h=0.15)
    taus, adev = allan_deviation(resid, 1.0 / p.gyro_hz, taus=[0.1, 0.3, 1.0, 3.0, 10.0])
    arw = adev * np.sqrt(taus[:, None])  # σ(τ) √τ = N on the −½ slope
    assert np.all(np.abs(arw / p.arw - 1) < 0.10)


def test_gyro_rate_random_walk_allan_slope_matches_the_rrw(paper):
    p, resid = _hold_run(paper, 40000.0, arw_deg_per_sqrt_h=0.15, rrw_deg_per_h_per_sqrt_h=20.0)
    taus, adev = allan_deviation(resid, 1.0 / p.gyro_hz, taus=[300.0, 500.0, 800.0, 1000.0])
    # σ² = N²/τ + K² τ/3 ; the white part is known, the RRW part dominates here
    K_est = np.sqrt((adev**2 - p.arw**2 / taus[:, None]) * 3 / taus[:, None])
    assert abs(K_est.mean() / p.rrw - 1) < 0.10
    slope = np.polyfit(np.log(taus), np.log(adev.mean(axis=1)), 1)[0]
    assert slope == pytest.approx(0.5, abs=0.1)


def test_star_tracker_noise_per_axis_matches_its_sigma(paper):
    d = _short(paper, 2)
    d["star_tracker"]["earth_exclusion_deg"] = None
    d["star_tracker"]["sun_exclusion_deg"] = 0.0
    p = build_params(scenario_from_dict(d))
    r = simulate(p, seed=5)
    idx = np.searchsorted(r.t_gyro, r.t_star)
    err = attitude_error(qmul(r.q_IB[idx], p.q_BS_actual), r.q_IS)  # in S
    sig = err.std(axis=0)
    assert np.all(np.abs(sig / p.star_sigma - 1) < 0.05)
    assert p.star_sigma[0] == pytest.approx(5 * ARCSEC)
    assert p.star_sigma[2] == pytest.approx(40 * ARCSEC)


def test_same_seed_same_numbers_other_seed_other_noise(paper):
    p = build_params(scenario_from_dict(_short(paper, 2)))
    a = simulate(p, seed=7)
    b = simulate(p, seed=7)
    c = simulate(p, seed=8)
    assert np.array_equal(a.gyro, b.gyro) and np.array_equal(a.q_IS, b.q_IS)
    assert not np.array_equal(a.gyro, c.gyro)


def test_controller_settles_a_slew_within_its_design_time(paper):
    d = _noise_off(paper)
    d["manoeuvres"] = [{"type": "hold", "duration_s": 10.0},
                       {"type": "slew", "axis_B": [0.0, 0.6, 0.8], "angle_deg": 30.0, "rate_deg_s": 1.0,
                        "accel_deg_s2": 0.1, "hold_after_s": 60.0}]
    p = build_params(scenario_from_dict(d))
    r = simulate(p, seed=1)
    err = np.linalg.norm(attitude_error(r.q_IR, r.q_IB), axis=1)
    t_end_slew = r.segments.t0[-1]  # the hold after the slew
    zeta, wn = d["control"]["damping_ratio"], d["control"]["natural_frequency_rad_s"]
    t_settle = 4.0 / (zeta * wn)  # 2 % settling of the closed loop
    after = r.t_gyro >= t_end_slew + t_settle
    assert np.max(err[after]) < 2e-5  # rad: flexible modes and gravity gradient only
    # and the slew really happened
    assert np.linalg.norm(quat_log(qmul(qconj(r.q_IB[0]), r.q_IB[-1]))) == pytest.approx(30 * DEG, abs=1e-3)


def test_star_tracker_outages_follow_the_exclusion_angles(paper):
    d = _short(paper, 2)  # hold + a 360° turn about x: the boresight sweeps past the Earth
    p = build_params(scenario_from_dict(d))
    r = simulate(p, seed=1)
    hold = r.t_star < 300
    assert r.star_valid[hold].all()  # boresight on the orbit normal: clear of the Earth
    assert 0.1 < 1 - r.star_valid[~hold].mean() < 0.9
