"""A calibration EKF whose attitude restart was on bad data goes back to its state before it, not to the prior.

A star tracker that matches the wrong stars for 15 s (its attitude 0.29° off, flagged valid): the
filter rejects 50 samples in a row, restarts its attitude on a wrong sample, accepts a few, then
rejects the good data that follow and restarts again. The second restart comes fewer than 100
samples after the first, so the first was suspect and its updates are undone. The filters used to
undo everything since the *first* start, the prior: half the record lost (σ_b 2.1x on the triad,
1.5x on the unit). Now they go back to the state before the suspect restart, its bias process
(Gauss-Markov term, integrated bias) carried over the samples in between.

Oracles: the same data without the glitch (σ within 10 %: the ~160 samples lost), the truth,
and the batch, whose restarts never touch the parameters.
"""

import dataclasses

import numpy as np
import pytest

import orbcal
from orbcal.attitude.quaternion import qmul, quat_exp

GLITCH_S = 15.0
OFFSET = np.array([0.0, 5e-3, 0.0])  # rad: a wrong star match


def _glitched(ds):
    t = np.asarray(ds.star.t)
    t0 = float(t[t.size // 2])
    sel = (t >= t0) & (t < t0 + GLITCH_S)
    q = np.array(ds.star.q_IS, float)
    q[sel] = qmul(q[sel], quat_exp(OFFSET))
    return dataclasses.replace(ds, star=dataclasses.replace(ds.star, q_IS=q)), int(sel.sum())


def _vec(r):
    n = r.bias_G.size
    return np.concatenate([r.bias_G, r.M.ravel()]), np.sqrt(np.diag(r.covariance))[:4 * n]


@pytest.mark.parametrize("scenario", ["paper", "redundant"])
def test_a_restart_on_bad_data_is_undone_to_the_state_before_it(scenario):
    ds = orbcal.simulate(orbcal.load_scenario(scenario), seed=1, duration=1800.0)
    bad, n_bad = _glitched(ds)
    assert n_bad > 50  # long enough to make the filter restart inside the glitch
    clean = orbcal.calibrate(ds, method="ekf")
    r = orbcal.calibrate(bad, method="ekf")
    rb = orbcal.calibrate(bad, method="batch")
    assert r.diagnostics["reinitialisations"] == 2
    assert any("1 of these restarts lost the attitude again within 100 samples and were undone" in w
               for w in r.warnings), r.warnings
    est, sig = _vec(r)
    est_c, sig_c = _vec(clean)
    det = sig_c < 1e-3  # what the data determine (the z column is not turned about in 1800 s)
    ratio = sig[det] / sig_c[det]
    assert np.all(ratio < 1.1), ratio  # measured: ≤ 1.07 (was 2.1 triad, 1.5 unit: back to the prior)
    assert np.all(np.abs(est - est_c)[det] / sig_c[det] < 1.0)  # measured ≤ 0.6
    est_b, sig_b = _vec(rb)
    assert np.all(np.abs(est - est_b)[det] / sig[det] < 0.5)  # the batch never reset (measured ≤ 0.3)
    T = bad.truth
    true = np.concatenate([T.gyro_bias, T.gyro_matrix.ravel()])
    assert np.all(np.abs(est - true)[det] / sig[det] < 3.5)  # clean 2.8 (triad); the glitch adds ≤ 0.3
