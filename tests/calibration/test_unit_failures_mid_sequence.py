"""Gyros of the ``redundant`` pyramid failing at other times than the built-in 2160 s.

1. Gyro 1 failing at 1000 s (in the turns about x, before those about y and z): the unit batch's
   Gauss-Newton passes used to alternate between the solution and a point 10-150σ away on the
   other gyros' x and z sensitivities, where the next pass lost the attitude after the failure
   (4 of 6 seeds/outputs did not converge, one ended 224σ off). A pass that loses the attitude
   where the pass before held it is now not taken: the point goes back half way
   (``unit_batch._gauss_newton``, ``diagnostics["lost_passes"]``).
2. Gyros 1 and 3 failed (1000 s, 3000 s): the two left do not span three axes, no rate carries
   the attitude from 3000 s on. The batch and the EKF used to thrash there (thousands of samples
   "rejected as outliers", the attitude restarted again and again; the EKF lost everything to
   its prior); those star samples are now not used, counted and said once
   (``unit_faults.rateless``).

Oracles: the simulated truth (every determined parameter within 3σ), the two estimators against
each other, and the counts of the samples the span holds.
"""

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

import orbcal
from orbcal.scenario.loader import scenario_from_dict

BUILTIN = tomllib.loads(resources.files("orbcal.scenario.builtin").joinpath("redundant.toml").read_text())


def _redundant(failures, output="rate", seed=3):
    d = copy.deepcopy(BUILTIN)
    d["gyro"]["output"] = output
    d["gyro"]["failure_time_s"] = failures
    return orbcal.simulate(scenario_from_dict(d), seed=seed)


def _z(r, T):
    sig = np.sqrt(np.diag(r.covariance))[:16]
    z = (np.concatenate([r.bias_G, r.M.ravel()]) - np.concatenate([T.gyro_bias, T.gyro_matrix.ravel()])) / sig
    det = np.array([n not in r.diagnostics["undetermined"] for n in r.diagnostics["parameter_names"][:16]])
    return z[det]


@pytest.mark.parametrize("seed", [3, 4])
def test_the_batch_converges_when_a_gyro_fails_in_the_turns_about_x(seed):
    ds = _redundant({"1": 1000.0}, seed=seed)
    r = orbcal.calibrate(ds, method="batch", estimate_latency=True)
    assert r.diagnostics["converged"], r.diagnostics["steps_sigma"]
    # the safeguard was needed here (lost_passes 1-3 on this machine; without it no convergence, 224σ on
    # seed 4), but whether a pass is lost depends on the passes' rounding: the mechanism itself is tested
    # deterministically below
    assert r.diagnostics["undetermined"] == ["M[0,1]", "M[0,2]"]  # gyro 1 never saw a turn about y or z
    z = _z(r, ds.truth)
    assert np.all(np.abs(z) < 3.0), z  # measured: max 1.21 (seed 3), 1.27 (seed 4)
    assert r.diagnostics["rejected_star_samples"] == 0
    assert abs(r.star_latency_s - ds.truth.star_latency_s) < 3.0 * r.star_latency_s_sigma


def test_a_unit_left_with_two_gyros_stops_using_the_stars_it_cannot_follow():
    ds = _redundant({"1": 1000.0, "3": 3000.0}, output="increment")
    t_s = np.asarray(ds.star.t)
    n_tail = int(np.sum(t_s >= 3000.0))
    for method in ("batch", "ekf"):
        r = orbcal.calibrate(ds, method=method, estimate_latency=True)
        (said,) = [w for w in r.warnings if w.startswith("gyro unit: the live gyros do not span three axes")]
        assert "t = 3000.000-4320.000 s (live gyros: 2, 4)" in said, said
        n_said = int(said.split("its ")[1].split(" star samples")[0])
        assert abs(n_said - n_tail) <= 2, (n_said, n_tail)  # the star samples from the failure on
        # still counted as not used (but for the last samples after the last gyro sample, counted apart)
        assert r.diagnostics["rejected_star_samples"] >= n_said - 2
        assert not any("rejected as outliers" in w for w in r.warnings), r.warnings  # none else (was 6,000-8,800)
        assert r.diagnostics["reinitialisations"] == 0  # (was 5 and 85)
        z = _z(r, ds.truth)
        assert np.all(np.abs(z) < 3.0), (method, z)  # measured: max 1.12 (batch), 1.11 (ekf)
        if method == "batch":
            assert r.diagnostics["converged"]


def test_a_pass_that_loses_the_attitude_is_not_taken(monkeypatch):
    """The second full pass is made to lose the attitude (every star sample rejected): it is not a
    step; the point goes back half way and the passes go on to the same solution."""
    from dataclasses import replace

    import orbcal.calibration.joint.unit_batch as ub
    from orbcal.calibration.joint.status import REJECTED

    ds = orbcal.simulate(orbcal.load_scenario("redundant"), seed=1, duration=1200.0)
    clean = orbcal.calibrate(ds, method="batch")
    calls = {"full": 0}
    run_pass = ub.run_pass

    def losing(um, b, M, alpha, tau, latency, prev, *args, **kw):
        res = run_pass(um, b, M, alpha, tau, latency, prev, *args, **kw)
        if prev is not None and kw.get("cov", True):
            calls["full"] += 1
            if calls["full"] == 2:
                return replace(res, status=np.full_like(res.status, REJECTED))
        return res

    monkeypatch.setattr(ub, "run_pass", losing)
    r = orbcal.calibrate(ds, method="batch")
    assert r.diagnostics["lost_passes"] == 1 and clean.diagnostics["lost_passes"] == 0
    assert r.diagnostics["converged"]
    sig = np.sqrt(np.diag(clean.covariance))[:16]
    d = (np.concatenate([r.bias_G, r.M.ravel()]) - np.concatenate([clean.bias_G, clean.M.ravel()])) / sig
    assert np.all(np.abs(d) < 0.05), d  # both converged (steps < 0.01σ) on the same data
