"""The built-in ``redundant`` scenario (four-gyro pyramid, two heads 90° apart, 50 ms latency,
gyro 2 failing half-way), closed loop, against its truth and the bound along the true rates."""

import numpy as np
import pytest

import orbcal
from orbcal.attitude.quaternion import dcm_from_quat
from orbcal.calibration.joint.batch import calibrate_batch
from orbcal.calibration.joint.unit_bound import unit_bound


@pytest.fixture(scope="module")
def run():
    sc = orbcal.load_scenario("redundant")  # a built-in: an error in it fails the tests, never skips them
    ds = orbcal.simulate(sc, seed=1)
    return ds, calibrate_batch(ds, estimate_latency=True)


def test_every_parameter_within_3_sigma_and_on_the_bound(run):
    ds, r = run
    T = ds.truth
    heads = [h for h in r.star_heads]
    assert heads == ["2"]
    est = np.concatenate([r.bias_G, r.M.ravel(), r.star_heads["2"]["relative_alignment_error"], [r.star_latency_s]])
    true = np.concatenate([T.gyro_bias, T.gyro_matrix.ravel(), T.star_heads[2]["relative_alignment_error"],
                           [T.star_latency_s]])
    sig = np.concatenate([np.sqrt(np.diag(r.covariance)), r.star_heads["2"]["relative_alignment_error_sigma"],
                          [r.star_latency_s_sigma]])
    z = (est - true) / sig
    assert np.all(np.abs(z) < 3.0), z
    w_B = np.column_stack([np.interp(ds.gyro.t, T.t, T.omega_B[:, k]) for k in range(3)])
    bound = unit_bound(ds, T.gyro_matrix, w_B @ dcm_from_quat(T.q_BS_actual), estimate_latency=True)
    det = ~bound.undetermined
    ratio = sig[det] / bound.sigma[det]
    assert np.all((ratio > 1 / 1.2) & (ratio < 1.2)), ratio
    # gyro 2 fails before the turn about body z: its z component is left to the prior, and said
    assert [n for n, u in zip(bound.names, bound.undetermined, strict=True) if u] == ["M[1,2]"]
    assert r.diagnostics["undetermined"] == ["M[1,2]"]
    # the latency: the ±90° pairs at 2 °/s bring its bound to 1.49 ms on this 4320 s sequence (2.05 ms without them)
    assert r.star_latency_s_sigma < 1.02 * bound.sigma_of("tau") and r.star_latency_s_sigma <= 2.0e-3


def test_the_failed_gyro_is_detected_within_a_second(run):
    ds, r = run
    t_fail = float(orbcal.load_scenario("redundant").gyro.failure_time_s[2])  # the scenario's, whatever it is today
    stops = [f for f in r.diagnostics["faults"] if f["kind"] == "stopped"]
    assert [f["channel"] for f in stops] == [1]  # gyro 2 (the scenario counts from 1)
    assert 0.0 <= stops[0]["t"] - t_fail <= 1.0
    assert any(w.startswith(f"parity: gyro 2 stopped at t = {stops[0]['t']:.3f}") for w in r.warnings)
    assert [f for f in r.diagnostics["faults"] if f["kind"] == "parity"] == []  # no false alarm
    assert r.diagnostics["parity"]["normalised_rms"][0] == pytest.approx(1.0, abs=0.1)


def test_the_files_crlb_block_along_the_estimated_rates(run):
    from orbcal.calibration.run import crlb_block

    ds, r = run
    c = crlb_block(ds, r)
    assert c["gyro_matrix_sigma"][1][2] is None  # undetermined: null
    sb = np.array(c["gyro_bias_sigma"], float)
    np.testing.assert_allclose(r.bias_sigma / sb, 1.0, atol=0.01)
    assert c["star_latency_s_sigma"] == pytest.approx(r.star_latency_s_sigma, rel=0.01)


def test_the_gauss_markov_bias_is_modelled_per_gyro(run):
    ds, r = run
    noise = r.diagnostics["noise"]
    assert noise["source"]["gyro_bias_instability"] == "spec"
    np.testing.assert_allclose(noise["gyro_bias_instability"], [ds.meta["gyro_bias_instability"]] * 4)
    assert noise["gyro_bias_instability_tau_s"] == ds.meta["gyro_bias_instability_tau_s"]
    # meta.json's gyro_rrw is the GM's short-term equivalent 2σ²/τ: nothing is left to walk
    assert noise["gyro_rrw"] == [0.0] * 4


def test_nees_over_20_seeds_with_the_gauss_markov_bias():
    # the simulator's GM bias (0.5 °/h, 300 s per gyro) against the unit's GM states: the NEES of the
    # determined parameters (gyro, alignment, τ) summed over 20 seeds inside its 95 % χ² interval
    from scipy.stats import chi2

    sc = orbcal.load_scenario("redundant")
    nees, dof = 0.0, 0
    for seed in range(20):
        ds = orbcal.simulate(sc, seed=100 + seed)
        r = calibrate_batch(ds, estimate_latency=True)
        T = ds.truth
        est = np.concatenate([r.bias_G, r.M.ravel(), r.star_heads["2"]["relative_alignment_error"],
                              [r.star_latency_s]])
        true = np.concatenate([T.gyro_bias, T.gyro_matrix.ravel(), T.star_heads[2]["relative_alignment_error"],
                               [T.star_latency_s]])
        keep = np.array([n not in r.diagnostics["undetermined"] for n in r.diagnostics["parameter_names"]])
        C = np.asarray(r.diagnostics["parameter_covariance"])[np.ix_(keep, keep)]
        e = (est - true)[keep]
        nees += float(e @ np.linalg.solve(C, e))
        dof += int(keep.sum())
    lo, hi = chi2.ppf([0.025, 0.975], dof)
    assert lo < nees < hi, (nees, lo, hi)
