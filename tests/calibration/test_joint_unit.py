"""The batch calibration of general gyro units, several heads and the latency, against truth.

Oracles: the triad's own code (an orthogonal triad forced through the unit filter gives its
numbers), exact truth of kinematic data (``_unit_data``), the bound along the true rates
(``unit_bound``), the NEES over seeds in its χ² interval.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from orbcal.attitude.quaternion import dcm_from_quat, quat_exp
from orbcal.calibration.joint.batch import calibrate_batch
from orbcal.calibration.joint.unit_batch import fit_unit
from orbcal.calibration.joint.unit_bound import unit_bound
from orbcal.sim.kinematic import kinematic_dataset

sys.path.insert(0, str(Path(__file__).parent))
from _unit_data import cone, nees_over_20_seeds, perturb, sequence, six, six_with_a_jump, unit_dataset  # noqa: E402

E_TRUE = np.array([[-0.004, 1.0e-3, -2.0e-3], [1.5e-3, 0.003, 8.0e-4], [-1.0e-3, 2.0e-3, -0.002]])
Q_HEAD_1 = quat_exp(np.array([np.pi / 2, 0.0, 0.0]))  # a second head 90° from the first
ALPHA_1 = np.array([2e-4, -3e-4, 1e-4])


def _params(r):
    return np.concatenate([r.bias_G, r.M.ravel()])


@pytest.mark.parametrize("output", ["rate", "increment"])
def test_a_triad_through_the_unit_filter_gives_the_triad_numbers(output):
    q_BS = quat_exp(np.array([0.3, -0.5, 0.2]))
    ds = kinematic_dataset(sequence(), rng=np.random.default_rng(3), b_G=[1e-4, -2e-4, 1.5e-4],
                           M=(np.eye(3) + E_TRUE) @ dcm_from_quat(q_BS), q_BS=q_BS, arw=4e-5,
                           star_sigma=[3e-5, 3e-5, 2e-4], output=output)
    a, u = calibrate_batch(ds), fit_unit(ds)
    sa = np.sqrt(np.diag(a.covariance))
    np.testing.assert_allclose((_params(u) - _params(a)) / sa, 0.0, atol=1e-8)
    np.testing.assert_allclose(np.sqrt(np.diag(u.covariance)) / sa, 1.0, atol=1e-8)


def test_a_triad_given_by_axes_equals_the_triad_given_by_q_BG():
    q_BG = quat_exp(np.array([0.1, 0.2, -0.3]))
    H_B = dcm_from_quat(q_BG).T  # G's axes in B, one row a gyro
    M = (np.eye(3) + E_TRUE) @ H_B
    b = np.array([1e-4, -2e-4, 1.5e-4])
    by_axes = calibrate_batch(unit_dataset(5, H_B, M, b))
    by_q = calibrate_batch(unit_dataset(5, H_B, M, b, as_triad_q_BG=q_BG))
    s = np.sqrt(np.diag(by_q.covariance))
    np.testing.assert_allclose((_params(by_axes) - _params(by_q)) / s, 0.0, atol=1e-6)
    np.testing.assert_allclose(np.sqrt(np.diag(by_axes.covariance)) / s, 1.0, atol=1e-6)
    assert by_axes.triad and by_q.triad
    np.testing.assert_allclose(by_axes.misalignment, by_q.misalignment, atol=1e-6 * s[3:].max())


def test_pyramid_two_heads_latency_and_a_failed_gyro_against_truth_and_bound():
    H = cone(4)
    rng = np.random.default_rng(0)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 4)
    t_fail = 1200.0
    ds, w_S = unit_dataset(1, H, M, b, heads={1: (Q_HEAD_1, ALPHA_1, (3e-5, 3e-5, 2e-4))}, tau=0.05,
                           tau_prior=0.02, fail=(2, t_fail), with_rates=True)
    r = calibrate_batch(ds, estimate_latency=True)
    assert r.n_gyros == 4 and not r.triad
    est = np.concatenate([_params(r), r.star_heads["1"]["relative_alignment_error"], [r.star_latency_s]])
    true = np.concatenate([b, M.ravel(), ALPHA_1, [0.05]])
    sig = np.concatenate([np.sqrt(np.diag(r.covariance)), r.star_heads["1"]["relative_alignment_error_sigma"],
                          [r.star_latency_s_sigma]])
    z = (est - true) / sig
    assert np.all(np.abs(z) < 3.0), z
    assert r.star_latency_s_sigma <= 2e-3
    bound = unit_bound(ds, M, w_S, estimate_latency=True)
    det = ~bound.undetermined
    ratio = sig[det] / bound.sigma[det]
    assert np.all((ratio > 1 / 1.2) & (ratio < 1.2)), ratio
    # the failed gyro's z component is seen only by the rotation about z, after the failure
    assert bound.names[bound.undetermined.tolist().index(True)] == "M[2,2]"
    assert "M[2,2]" in r.diagnostics["undetermined"]
    stops = [f for f in r.diagnostics["faults"] if f["kind"] == "stopped"]
    assert len(stops) == 1 and stops[0]["channel"] == 2 and 0 <= stops[0]["t"] - t_fail <= 1.0
    assert any("gyro 3 stopped at t = 1200.000 s" in w for w in r.warnings)
    c = r.to_contract()
    assert np.shape(c["axis_error"]) == (4, 2) and "misalignment" not in c and "star_latency_s" in c


@pytest.mark.parametrize("unit", ["pyramid", "six"])
def test_nees_over_20_seeds(unit):
    total, lo, hi = nees_over_20_seeds(calibrate_batch, cone(4) if unit == "pyramid" else six())
    assert lo < total < hi, (total, lo, hi)


def test_six_gyros_two_heads_and_a_jumping_gyro_against_truth_and_bound():
    from orbcal.calibration.joint.unit import unit_model
    from orbcal.calibration.joint.unit_faults import mask_channel

    ds, M, b, w_S = six_with_a_jump(Q_HEAD_1, ALPHA_1)
    r = calibrate_batch(ds, estimate_latency=True)
    assert r.n_gyros == 6 and np.shape(r.axis_error) == (6, 2)
    # gyro 5 jumps by 2e-3 rad/s at 1500 s: the parity isolates it within a second, and it is left out after
    jumps = [f for f in r.diagnostics["faults"] if f["kind"] == "parity"]
    assert len(jumps) == 1 and jumps[0]["channel"] == 4 and 0 <= jumps[0]["t"] - 1500.0 <= 1.0
    (left,) = r.diagnostics["left_out"]
    assert left["channel"] == 4 and any("gyro 5 left out of the estimate" in w for w in r.warnings)
    est = np.concatenate([_params(r), r.star_heads["1"]["relative_alignment_error"], [r.star_latency_s]])
    sig = np.concatenate([np.sqrt(np.diag(r.covariance)), r.star_heads["1"]["relative_alignment_error_sigma"],
                          [r.star_latency_s_sigma]])
    z = (est - np.concatenate([b, M.ravel(), ALPHA_1, [0.03]])) / sig
    assert np.all(np.abs(z) < 3.0), z  # gyro 5's bias too: only its samples before the jump count
    um = mask_channel(unit_model(ds), 4, left["t"])
    bound = unit_bound(ds, M, w_S, estimate_latency=True, um=um)  # the bound of the data used
    det = ~bound.undetermined
    assert bound.names[int(np.flatnonzero(~det)[0])] == "M[4,2]"  # no turn about z before the jump
    ratio = sig[det] / bound.sigma[det]
    assert np.all((ratio > 1 / 1.2) & (ratio < 1.2)), ratio


def _pyramid_two_heads(seed=0, **kw):
    H = cone(4)
    rng = np.random.default_rng(seed)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 4)
    ds = unit_dataset(seed + 1, H, M, b, heads={1: (Q_HEAD_1, ALPHA_1, (3e-5, 3e-5, 2e-4))}, **kw)
    return ds, np.concatenate([b, M.ravel(), ALPHA_1])


def _with_alignment(r):
    est = np.concatenate([_params(r), r.star_heads["1"]["relative_alignment_error"]])
    sig = np.concatenate([np.sqrt(np.diag(r.covariance)), r.star_heads["1"]["relative_alignment_error_sigma"]])
    return est, sig


def test_gross_star_outliers_of_both_heads_are_screened_before_the_first_pass():
    # the first sample of each head and a few more of each are 0.05 rad off (1000-10000 σ)
    clean, true = _pyramid_two_heads()
    heads = np.asarray(clean.star.head_ids())
    bad = np.concatenate([np.flatnonzero(heads == h)[[0, 1, 500, 2000, 2001, 4000]] for h in (0, 1)])
    ds, _ = _pyramid_two_heads(outliers=bad)
    r, c = calibrate_batch(ds), calibrate_batch(clean)
    est, sig = _with_alignment(r)
    est_c, _ = _with_alignment(c)
    assert np.all(np.abs(est - true) / sig < 3.0)
    assert np.all(np.abs(est - est_c) / sig < 0.05)  # the 12 outliers took nothing with them
    assert r.diagnostics["rejected_star_samples"] >= bad.size
    status = r.diagnostics["star_status"]
    assert np.all(status[bad] != 1)  # none of them was used


def test_star_sigma_of_each_head_and_the_arw_estimated_when_meta_is_silent():
    stated, true = _pyramid_two_heads(seed=3)
    silent, _ = _pyramid_two_heads(seed=3, state_noise=False)
    r, s = calibrate_batch(silent), calibrate_batch(stated)
    est, sig = _with_alignment(r)
    est_s, sig_s = _with_alignment(s)
    noise = r.diagnostics["noise"]
    # the re-estimated σ per head against the simulated (3e-5, 3e-5, 2e-4): within 5 %
    np.testing.assert_allclose(np.asarray(noise["star_sigma"]) / [3e-5, 3e-5, 2e-4], 1.0, atol=0.05)
    np.testing.assert_allclose(np.asarray(noise["gyro_arw"]) / 4e-5, 1.0, atol=0.05)
    assert noise["gyro_rrw"] == [0.0] * 4 and "gyro_rrw_fit" in noise["source"]  # no walk in these data
    assert np.all(np.abs(est - true) / sig < 3.0)
    np.testing.assert_allclose(sig / sig_s, 1.0, atol=0.05)  # as good as with the levels stated
    assert np.all(np.abs(est - est_s) / sig_s < 0.3)
    assert any("noise levels estimated" in w for w in r.warnings)
