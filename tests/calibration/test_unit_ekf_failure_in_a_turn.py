"""A gyro that fails while the rate changes: the unit EKF's window means stay consistent.

The EKF's δM Jacobian rate comes from each channel's mean over a short (0.3 s) and a long
(10 s) window. A channel that fails inside a window used to be averaged over the part it
covered while the others were averaged over the whole window; in the deceleration at the end
of a turn the least-squares rate of those means then had a component about an axis nothing
turned about, and the filter took the z column of ``M`` from a turn about y, 10σ wrong. The
attitude was lost at the next turn and the filter went back to its prior (every x and y column
undetermined) and isolated false parity faults on two healthy gyros.

Oracles: the simulated truth, the batch on the same data (its Jacobian rate is averaged after the
least-squares combination and never had the fault), and the same unit without the failure.
Tolerances in the estimators' σ.
"""

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

import orbcal
from orbcal.calibration.joint.batch import calibrate_batch
from orbcal.calibration.joint.unit_ekf import _common_span, calibrate_unit_ekf
from orbcal.scenario.loader import scenario_from_dict

SIX_GYRO = Path(__file__).resolve().parents[2] / "examples" / "units" / "six_gyro.toml"
FAIL_S = {"195": 195.0, "200": 200.0}  # in the deceleration at the end of the turn about y (145-200 s)


def _six_failing(t_fail):
    d = copy.deepcopy(tomllib.loads(SIX_GYRO.read_text()))
    d["gyro"]["failure_time_s"] = {"1": t_fail}
    return orbcal.simulate(scenario_from_dict(d), seed=3)


def _vec(r):
    return np.concatenate([r.bias_G, r.M.ravel()]), np.sqrt(np.diag(r.covariance))[:r.bias_G.size * 4]


@pytest.mark.skipif(not SIX_GYRO.is_file(), reason="examples/units/six_gyro.toml absent")
@pytest.mark.parametrize("case", list(FAIL_S))
def test_a_gyro_failing_in_a_rate_change_keeps_the_estimate(case):
    ds = _six_failing(FAIL_S[case])
    T = ds.truth
    r, rb = calibrate_unit_ekf(ds), calibrate_batch(ds)
    est, sig = _vec(r)
    true = np.concatenate([T.gyro_bias, T.gyro_matrix.ravel()])
    # what the batch determines, the EKF determines: all but M[0,2] (gyro 1 fails before the turn about z)
    assert r.diagnostics["undetermined"] == rb.diagnostics["undetermined"] == ["M[0,2]"]
    det = np.array([n not in r.diagnostics["undetermined"] for n in r.diagnostics["parameter_names"][:est.size]])
    est_b, _ = _vec(rb)
    z = (est - true)[det] / sig[det]
    assert np.all(np.abs(z) < 3.0), z  # measured: max 1.6 (was 10 on M's z column, then the prior)
    d = (est - est_b)[det] / sig[det]
    assert np.all(np.abs(d) < 0.5), d  # measured: 0.38
    assert r.diagnostics["left_out"] == []  # no healthy gyro isolated (was gyros 4 and 2)
    assert r.diagnostics["reinitialisations"] == 0
    assert not any(f["kind"] == "parity" for f in r.diagnostics["faults"]), r.diagnostics["faults"]
    (stop,) = [f for f in r.diagnostics["faults"] if f["kind"] == "stopped"]
    assert stop["channel"] == 0 and 0.0 <= stop["t"] - FAIL_S[case] <= 1.0


def test_the_common_span_cuts_every_live_channel_to_where_all_are_covered():
    t_g = np.arange(0.0, 20.5, 1.0)  # 20 intervals
    okk = np.ones((20, 3), bool)
    okk[12:, 1] = False  # channel 1 stops at t = 12
    okk[:3, 2] = False  # channel 2 starts at t = 3
    t_mid = 0.5 * (t_g[1:] + t_g[:-1])
    lo, hi = np.maximum(t_mid - 5.0, 0.0), np.minimum(t_mid + 5.0, 20.0)
    lo_c, hi_c = _common_span(t_g, okk, lo, hi)
    # interval 10 (t 10-11): channel 1 live, covered to 12: every mean over [5.5, 12]
    assert (lo_c[10], hi_c[10]) == (5.5, 12.0)
    # interval 14: channel 1 not live there: the full window
    assert (lo_c[14], hi_c[14]) == (lo[14], hi[14])
    # interval 4 (t 4-5): channel 2 live from 3: [3, 9.5]
    assert (lo_c[4], hi_c[4]) == (3.0, 9.5)
    # interval 1: channel 2 not live; channel 1 covered: the full window
    assert (lo_c[1], hi_c[1]) == (lo[1], hi[1])
    # every interval keeps its own instant inside its span
    assert np.all((lo_c <= t_mid) & (t_mid <= hi_c))
