"""The unit EKF's parity outputs and its isolation of a jumping gyro, against truth and the batch.

Oracles: the data's own truth (the jump's channel and time, the failure time set in the
scenario), the batch on the same data (``unit_batch.fit_unit``, which isolates and leaves out
in the same way), the normalised errors against the simulated parameters.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

import orbcal
from orbcal.attitude.quaternion import quat_exp
from orbcal.calibration.joint.unit_batch import fit_unit
from orbcal.calibration.joint.unit_ekf import calibrate_unit_ekf

sys.path.insert(0, str(Path(__file__).parent))
from _unit_data import six_with_a_jump as _six_with_a_jump  # noqa: E402

Q_HEAD_1 = quat_exp(np.array([np.pi / 2, 0.0, 0.0]))
ALPHA_1 = np.array([2e-4, -3e-4, 1e-4])


@pytest.fixture(scope="module")
def six_with_a_jump():
    return _six_with_a_jump(Q_HEAD_1, ALPHA_1)[:3]


def test_the_ekf_isolates_a_jumping_gyro_and_leaves_it_out(six_with_a_jump):
    ds, M, b = six_with_a_jump
    r = calibrate_unit_ekf(ds, estimate_latency=True)
    jumps = [f for f in r.diagnostics["faults"] if f["kind"] == "parity"]
    assert len(jumps) == 1 and jumps[0]["channel"] == 4 and 0.0 <= jumps[0]["t"] - 1500.0 <= 1.0
    (left,) = r.diagnostics["left_out"]
    assert left["channel"] == 4 and left["t"] < 1500.0
    assert any("gyro 5 left out of the estimate" in w for w in r.warnings)
    assert not any(w.startswith("parity: gyro 5 stopped") for w in r.warnings)  # the masking is not a failure
    sig = np.sqrt(np.diag(r.covariance))
    z = (np.concatenate([r.bias_G, r.M.ravel()]) - np.concatenate([b, M.ravel()])) / sig
    det = np.array([n not in r.diagnostics["undetermined"] for n in r.diagnostics["parameter_names"][:z.size]])
    assert np.all(np.abs(z[det]) < 3.0), z  # without the isolation gyro 5's bias is off by the jump's share
    rb = fit_unit(ds, estimate_latency=True)
    assert rb.diagnostics["left_out"] == r.diagnostics["left_out"]
    sb = np.sqrt(np.diag(rb.covariance))
    d = (np.concatenate([r.bias_G, r.M.ravel()]) - np.concatenate([rb.bias_G, rb.M.ravel()])) / sb
    assert np.all(np.abs(d[det]) < 1.0), d


def test_the_ekf_reports_the_failed_gyro_and_the_parity_residual():
    sc = orbcal.load_scenario("redundant")
    ds = orbcal.simulate(sc, seed=2, duration=2700.0)
    r = calibrate_unit_ekf(ds, estimate_latency=True)
    stopped = [f for f in r.diagnostics["faults"] if f["kind"] == "stopped"]
    assert [f["channel"] for f in stopped] == [1] and 0.0 <= stopped[0]["t"] - 2160.0 <= 1.0
    assert any(w.startswith("parity: gyro 2 stopped") for w in r.warnings)
    assert r.diagnostics["left_out"] == []  # four gyros: a fault is not isolable, nothing is left out
    par = r.diagnostics["parity"]
    assert len(par["sigma"]) == 1 and np.asarray(par["p"]).shape[1] == 1
    # the calibrated unit's parity is noise at its ARW's σ: its normalised RMS near 1
    assert 0.8 < par["normalised_rms"][0] < 1.25, par["normalised_rms"]
    t = np.asarray(par["t"])
    before = np.asarray(par["p"])[t < 2150.0, 0]
    assert np.isfinite(before).all() and not np.isfinite(np.asarray(par["p"])[t > 2170.0, 0]).any()
