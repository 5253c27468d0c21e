"""The online calibration filter against exact truth, the batch estimate and the bound.

Truth comes from the open-loop :func:`orbcal.sim.kinematic.kinematic_dataset` (exact ``b``,
``M``) and from the closed-loop simulator (an orbit-periodic thermal misalignment, its true
``M`` history); the batch estimate (:func:`orbcal.calibration.joint.batch.calibrate_batch`) and
the Cramér-Rao bound along the true rates (:func:`orbcal.calibration.joint.crlb.crlb_for_dataset`)
are independent implementations of the same model. ``z = (estimate − truth)/σ`` uses the
filter's own σ.
"""

import dataclasses
from pathlib import Path

import numba
import numpy as np
import pytest
from _paper_scenarios import B_G, error_matrix, paper_dataset, paper_manoeuvres
from _unit_data import runs_with_jit_on_and_off

from orbcal.attitude.quaternion import qmul, quat_exp
from orbcal.calibration.joint import _ekf_kernels
from orbcal.calibration.joint.batch import calibrate_batch
from orbcal.calibration.joint.crlb import crlb_for_dataset
from orbcal.calibration.joint.ekf import CalibrationKalmanFilter, calibrate_ekf
from orbcal.calibration.joint.parameters import PRIOR_SIGMA_M
from orbcal.calibration.joint.status import StarStatus
from orbcal.guidance.segments import Manoeuvre
from orbcal.telemetry.dataset import StarStream
from orbcal.units import DEG

ROOT = Path(__file__).resolve().parents[2]
BSK = ROOT.parent / "shared" / "data" / "bsk_public"
Q_BS_45X = (np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0)  # S tilted 45° about x: body turns mix S axes


def z_scores(r, ds):
    return (np.concatenate([(r.bias_G - ds.truth.gyro_bias) / r.bias_sigma,
                            ((r.M - ds.truth.gyro_matrix) / r.M_sigma).ravel()]))


@pytest.mark.parametrize("q_BS", [(1.0, 0, 0, 0), Q_BS_45X], ids=["S=B", "S tilted"])
@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_noise_off_recovers_b_and_M(q_BS, scale):
    ds = paper_dataset(1, noise=False, E=scale * error_matrix(), b_G=scale * B_G, q_BS=q_BS, q_BS_actual=q_BS)
    r = calibrate_ekf(ds)
    # limited by the filter's single linearisation pass (second order in the initial errors)
    assert np.max(np.abs(r.bias_G - ds.truth.gyro_bias)) < 1e-8  # rad/s (0.002 °/h)
    assert np.max(np.abs(r.M - ds.truth.gyro_matrix)) < 2e-6 * scale**2
    assert r.diagnostics["rejected_star_samples"] == 0
    assert r.method == "ekf" and r.covariance.shape == (12, 12)


@pytest.mark.parametrize("q_BS,output", [((1.0, 0, 0, 0), "rate"), (Q_BS_45X, "rate"), ((1.0, 0, 0, 0), "increment")])
def test_noisy_within_3_sigma_and_at_the_bound(q_BS, output):
    ds = paper_dataset(4, q_BS=q_BS, q_BS_actual=q_BS, output=output)
    r = calibrate_ekf(ds)
    assert np.all(np.abs(z_scores(r, ds)) < 3.0)
    assert r.warnings == []
    sb, sM, _ = crlb_for_dataset(ds, ds.truth)
    ratio = np.concatenate([r.bias_sigma / sb, (r.M_sigma / sM).ravel()])
    assert np.all((ratio > 1 / 1.2) & (ratio < 1.2)), ratio
    assert 2.7 < r.diagnostics["nis_mean"] < 3.3


@pytest.mark.parametrize("seed,q_BS", [(2, Q_BS_45X), (5, (1.0, 0, 0, 0))])
def test_final_estimate_equals_batch_within_its_sigma(seed, q_BS):
    ds = paper_dataset(seed, q_BS=q_BS, q_BS_actual=q_BS,
                       manoeuvres=paper_manoeuvres(rate=0.0116, accel=0.1 * DEG, last_hold=600.0))
    r, rb = calibrate_ekf(ds), calibrate_batch(ds)
    assert np.all(np.abs(r.bias_G - rb.bias_G) < 0.5 * r.bias_sigma)
    assert np.all(np.abs(r.M - rb.M) < 0.5 * r.M_sigma)
    assert np.allclose(np.sqrt(np.diag(r.covariance)), np.sqrt(np.diag(rb.covariance)), rtol=0.05)


@pytest.mark.skipif(not (BSK / "gyro.csv").is_file(), reason="shared/data/bsk_public absent")
def test_bsk_public_converges_to_the_batch_result():
    from orbcal.telemetry.reader import read_dataset

    ds = read_dataset(BSK)
    r, rb = calibrate_ekf(ds), calibrate_batch(ds)
    assert np.all(np.abs(r.bias_G - rb.bias_G) < r.bias_sigma)
    assert np.all(np.abs(r.M - rb.M) < r.M_sigma)
    assert np.allclose(r.bias_sigma, rb.bias_sigma, rtol=0.05) and np.allclose(r.M_sigma, rb.M_sigma, rtol=0.05)
    assert np.all(np.abs(z_scores(r, ds)) < 3.0)
    assert r.diagnostics["rejected_star_samples"] == 0


def test_orbit_periodic_misalignment_is_tracked():
    """Closed loop, fibre-optic gyro, 1e-4 rad orbit-periodic misalignment on three
    elements, turns about x, y, z at 2.5 °/s in a loop for two orbits (star tracker with
    Sun/Earth exclusion): RMS error of those elements over the second half < 3e-5 rad."""
    from orbcal.scenario import build_params, load_scenario, scenario_from_dict
    from orbcal.sim.simulator import simulate

    d = load_scenario("fog").model_dump()
    A = [[0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4], [1e-4, 0.0, 0.0]]
    d["gyro"]["thermal"] = {"misalignment_amplitude_rad": A, "period_s": None, "phase_deg": 0.0}
    d["manoeuvres"] = [{"type": "hold", "duration_s": 60.0}] + [
        {"type": "rotate", "axis_B": ax, "angle_deg": 360.0, "rate_deg_s": 2.5, "accel_deg_s2": 0.2,
         "hold_after_s": 5.0} for ax in ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0])]
    p = build_params(scenario_from_dict(d))
    sim = simulate(p, seed=1, duration=2 * 2 * np.pi / p.n_orb)
    ds = sim.to_dataset()

    def rms_second_half(q):
        r = calibrate_ekf(ds, misalignment_process_noise=q)
        h = r.diagnostics["history"]
        M_true = np.array([np.interp(h["t"], sim.t_gyro, sim.M_hist[:, k]) for k in range(9)]).T.reshape(-1, 3, 3)
        err = (h["M"] - M_true) @ ds.C_GS.T  # in E = M C_SG − I
        half = h["t"] > 0.5 * h["t"][-1]
        e = err[half][:, [0, 1, 2], [1, 2, 0]]
        z = err[half] / (h["M_sigma"][half] @ np.abs(ds.C_GS.T) + 1e-30)
        return np.sqrt(np.mean(e**2)), np.max(np.abs(z)), r

    rms, zmax, r = rms_second_half(1e-6)
    assert rms < 3e-5
    assert zmax < 6.0  # the σ history follows the error
    assert r.diagnostics["misalignment_process_noise"] == 1e-6
    rms_const, _, _ = rms_second_half(0.0)
    assert rms_const > 5e-5  # a constant-M filter does not follow it


@pytest.mark.parametrize("case", ["holds", "x only", "slow slew"])
@pytest.mark.parametrize("q_BS", [(1.0, 0, 0, 0), Q_BS_45X], ids=["S=B", "S tilted"])
def test_unobservable_parameters_keep_their_prior(case, q_BS):
    man = {"holds": [Manoeuvre("hold", duration=3600.0)],
           "x only": paper_manoeuvres(axes=((1, 0, 0),), last_hold=300.0),
           "slow slew": [Manoeuvre("hold", duration=1800.0),
                         Manoeuvre("rotate", axis_B=(0, 1, 0), angle=0.5, rate_max=1e-3, accel=1e-4,
                                   duration=1800.0)]}[case]
    ds = paper_dataset(3, manoeuvres=man, q_BS=q_BS, q_BS_actual=q_BS)
    r = calibrate_ekf(ds)
    assert np.all(np.abs(z_scores(r, ds)) < 3.0)
    assert np.all(r.bias_sigma < 2e-6)  # the bias is determined by the holds
    unobservable = {"holds": [0, 1, 2], "x only": [1, 2], "slow slew": [0]}[case]  # columns of M
    assert np.all(r.M_sigma[:, unobservable] > 0.9 * PRIOR_SIGMA_M)
    assert any("hardly determine" in w and f"M[0,{unobservable[0]}]" in w for w in r.warnings)
    assert {f"M[{i},{j}]" for i in range(3) for j in unobservable} <= set(r.diagnostics["undetermined"])
    if case == "x only":
        assert np.all(r.M_sigma[:, 0] < 2e-4)


def _with_outliers(ds, idx, rng):
    q = ds.star.q_IS.copy()
    axis = rng.standard_normal((idx.size, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q[idx] = qmul(q[idx], quat_exp(axis * rng.uniform(0.5, 5.0, idx.size)[:, None] * DEG))
    return dataclasses.replace(ds, star=StarStream(t=ds.star.t, q_IS=q))


def test_outliers_are_gated_and_counted():
    ds = paper_dataset(6)
    rng = np.random.default_rng(7)
    idx = np.concatenate([[0, 1], np.sort(rng.choice(np.arange(2, ds.star.t.size), 40, replace=False))])
    bad = _with_outliers(ds, idx, rng)
    clean, r = calibrate_ekf(ds), calibrate_ekf(bad)
    n = r.diagnostics["rejected_star_samples"]
    assert idx.size <= n <= idx.size + 3
    st = r.diagnostics["star_status"]
    rejected = np.isin(st, (StarStatus.REJECTED, StarStatus.SCREENED))
    assert set(idx) <= set(np.flatnonzero(rejected))
    from orbcal.calibration.run import data_block

    assert data_block(bad, r)["rejected_star_samples"] == bad.rejected_star_samples + n
    assert any("rejected as outliers" in w for w in r.warnings)
    assert np.all(np.abs(r.bias_G - clean.bias_G) < 0.1 * clean.bias_sigma)
    assert np.all(np.abs(r.M - clean.M) < 0.1 * clean.M_sigma)
    # the NIS gate alone (no pre-screen) after the start catches them too
    r2 = calibrate_ekf(bad, screen=False)
    assert r2.diagnostics["gated_star_samples"] >= idx.size - 2
    assert np.all(np.abs(z_scores(r2, ds)) < 3.0)


def test_noise_levels_estimated_without_specs():
    ds = paper_dataset(8, state_spec=False)
    r = calibrate_ekf(ds)
    assert np.all(np.abs(z_scores(r, ds)) < 3.0)
    noise = r.diagnostics["noise"]
    assert noise["source"]["star_sigma"] == "estimated"
    assert np.allclose(noise["star_sigma"], [5 * 4.8481e-6, 5 * 4.8481e-6, 40 * 4.8481e-6], rtol=0.1)
    assert any("estimated from the data" in w for w in r.warnings)


def test_history_and_settings():
    ds = paper_dataset(9, manoeuvres=paper_manoeuvres(axes=((0, 0, 1),), last_hold=100.0))
    f = CalibrationKalmanFilter(history_dt=2.0)
    r = f.fit(ds).result_
    h = r.diagnostics["history"]
    assert np.allclose(np.diff(h["t"])[:-1], 2.0, atol=1e-6)
    assert h["M"].shape == (h["t"].size, 3, 3) and h["bias_sigma"].shape == (h["t"].size, 3)
    assert np.allclose(h["M"][-1], r.M) and np.allclose(h["M_sigma"][-1], r.M_sigma)
    assert np.all(np.diff(h["M_sigma"][:, :, 2], axis=0) <= 1e-15)  # constant M: σ never grows
    assert f.bias_G_ is r.bias_G and f.covariance_ is r.covariance
    with pytest.raises(ValueError, match="misalignment_process_noise"):
        calibrate_ekf(ds, misalignment_process_noise=np.ones(4))


DRIVER = r'''
import json, sys
import numpy as np
sys.path.insert(0, {here!r})
from _paper_scenarios import paper_dataset, paper_manoeuvres
from orbcal.calibration.joint.ekf import calibrate_ekf
ds = paper_dataset(11, manoeuvres=paper_manoeuvres(hold=20.0, first_hold=20.0, rate=0.2, accel=0.05,
                                                    axes=((1, 0, 0), (0, 1, 1))))
r = calibrate_ekf(ds, misalignment_process_noise=1e-6)
print(json.dumps({{"b": r.bias_G.tolist(), "M": r.M.ravel().tolist(), "P": r.covariance.ravel().tolist(),
                  "n": int(ds.gyro.t.size)}}))
'''


def test_same_numbers_with_the_jit_off():
    assert isinstance(_ekf_kernels.run_filter, numba.core.registry.CPUDispatcher)
    a, b = runs_with_jit_on_and_off(DRIVER.format(here=str(Path(__file__).parent)))
    assert a["n"] > 1000
    assert np.allclose(a["b"], b["b"], rtol=0, atol=1e-15)
    assert np.allclose(a["M"], b["M"], rtol=0, atol=1e-13)
    assert np.allclose(a["P"], b["P"], rtol=1e-9, atol=1e-30)
