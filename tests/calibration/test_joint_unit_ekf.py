"""The unit calibration EKF (:mod:`orbcal.calibration.joint.unit_ekf`) against its oracles.

Oracles: the triad EKF (an orthogonal triad through the unit EKF gives its numbers, the
Gauss-Markov bias included), exact truth of kinematic data (``_unit_data``), the batch of the
same data (an independent implementation of the same model, iterated), the bound along the
true rates (``unit_bound``), the NEES over 20 seeds in its χ² interval, and the built-in
``redundant`` scenario's truth (closed loop). Tolerances are in the estimator's σ.
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from orbcal.attitude.quaternion import dcm_from_quat, quat_exp
from orbcal.calibration.joint.batch import calibrate_batch
from orbcal.calibration.joint.ekf import calibrate_ekf
from orbcal.calibration.joint.unit_bound import unit_bound
from orbcal.calibration.joint.unit_ekf import calibrate_unit_ekf
from orbcal.errors import ScenarioError
from orbcal.sim.kinematic import kinematic_dataset

sys.path.insert(0, str(Path(__file__).parent))
from _unit_data import (  # noqa: E402
    cone,
    nees_over_20_seeds,
    perturb,
    runs_with_jit_on_and_off,
    sequence,
    six,
    unit_dataset,
)

E_TRUE = np.array([[-0.004, 1.0e-3, -2.0e-3], [1.5e-3, 0.003, 8.0e-4], [-1.0e-3, 2.0e-3, -0.002]])
Q_HEAD_1 = quat_exp(np.array([np.pi / 2, 0.0, 0.0]))  # a second head 90° from the first
ALPHA_1 = np.array([2e-4, -3e-4, 1e-4])


def _params(r):
    return np.concatenate([r.bias_G, r.M.ravel()])


def _full(r, head="1"):
    """``[b, vec M, α, τ]`` and their σ of a result with one further head and the latency."""
    h = r.star_heads[head]
    return (np.concatenate([_params(r), h["relative_alignment_error"], [r.star_latency_s]]),
            np.concatenate([np.sqrt(np.diag(r.covariance)), h["relative_alignment_error_sigma"],
                            [r.star_latency_s_sigma]]))


@pytest.mark.parametrize("output", ["rate", "increment"])
def test_a_triad_through_the_unit_ekf_gives_the_triad_ekf_numbers(output):
    q_BS = quat_exp(np.array([0.3, -0.5, 0.2]))  # S tilted: body turns mix S axes
    ds = kinematic_dataset(sequence(), rng=np.random.default_rng(3), b_G=[1e-4, -2e-4, 1.5e-4],
                           M=(np.eye(3) + E_TRUE) @ dcm_from_quat(q_BS), q_BS=q_BS, arw=4e-5,
                           star_sigma=[3e-5, 3e-5, 2e-4], output=output)
    a, u = calibrate_ekf(ds), calibrate_unit_ekf(ds, jacobian_window_s=1.0)  # the triad EKF's window
    sa = np.sqrt(np.diag(a.covariance))
    np.testing.assert_allclose((_params(u) - _params(a)) / sa, 0.0, atol=1e-3)
    np.testing.assert_allclose(np.sqrt(np.diag(u.covariance)) / sa, 1.0, atol=1e-3)
    assert u.method == "ekf" and u.warnings == [] and u.diagnostics["rejected_star_samples"] == 0


def test_the_gauss_markov_bias_as_the_triad_ekf_models_it():
    import orbcal

    ds = orbcal.simulate(orbcal.load_scenario("paper"), seed=5)  # meta.json states the GM bias
    a, u = calibrate_ekf(ds), calibrate_unit_ekf(ds, jacobian_window_s=1.0)
    assert "gyro_bias_instability" in u.diagnostics["noise"] and len(u.diagnostics["bias_end_G"]) == 3
    sa = np.sqrt(np.diag(a.covariance))
    np.testing.assert_allclose((_params(u) - _params(a)) / sa, 0.0, atol=1e-3)  # the mean bias over the span
    np.testing.assert_allclose(np.sqrt(np.diag(u.covariance)) / sa, 1.0, atol=1e-3)


def _check_against_truth_batch_and_bound(ds, w_S, true, *, undetermined=()):
    r = calibrate_unit_ekf(ds, estimate_latency=True)
    rb = calibrate_batch(ds, estimate_latency=True)
    est, sig = _full(r)
    z = (est - true) / sig
    assert np.all(np.abs(z) < 3.0), z
    N = r.n_gyros
    bound = unit_bound(ds, true[N:4 * N].reshape(N, 3), w_S, estimate_latency=True)
    assert [n for n, u in zip(bound.names, bound.undetermined, strict=True) if u] == list(undetermined)
    assert r.diagnostics["undetermined"] == list(undetermined)
    det = ~bound.undetermined
    ratio = sig[det] / bound.sigma[det]
    assert np.all((ratio > 1 / 1.2) & (ratio < 1.2)), ratio
    est_b, _ = _full(rb)
    d = (est - est_b) / sig
    assert np.all(np.abs(d[det]) < 0.35), d  # the one-pass filter against the iterated batch
    return r


def test_pyramid_two_heads_latency_and_a_failed_gyro():
    H = cone(4)
    rng = np.random.default_rng(0)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 4)
    ds, w_S = unit_dataset(1, H, M, b, heads={1: (Q_HEAD_1, ALPHA_1, (3e-5, 3e-5, 2e-4))}, tau=0.05,
                           tau_prior=0.02, fail=(2, 1200.0), with_rates=True)
    # gyro 3 fails before the turn about z: its z component is left to the prior, and said
    r = _check_against_truth_batch_and_bound(ds, w_S, np.concatenate([b, M.ravel(), ALPHA_1, [0.05]]),
                                             undetermined=["M[2,2]"])
    assert r.n_gyros == 4 and np.shape(r.axis_error) == (4, 2)
    assert r.star_latency_s_sigma < 2e-3 and any("M[2,2]" in w for w in r.warnings)
    assert r.star_heads["1"]["star_samples"] > 11000
    c = r.to_contract()
    assert "misalignment" not in c and "star_latency_s" in c and "1" in c["star_heads"]


@pytest.mark.parametrize("fail", [None, (4, 1500.0)], ids=["all gyros", "gyro 5 fails"])
def test_six_gyros_two_heads_latency(fail):
    H = six()
    rng = np.random.default_rng(6)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 6)
    ds, w_S = unit_dataset(2, H, M, b, heads={1: (Q_HEAD_1, ALPHA_1, (3e-5, 3e-5, 2e-4))}, tau=0.03,
                           tau_prior=0.03, fail=fail, with_rates=True)
    r = _check_against_truth_batch_and_bound(ds, w_S, np.concatenate([b, M.ravel(), ALPHA_1, [0.03]]),
                                             undetermined=[] if fail is None else ["M[4,2]"])
    assert r.n_gyros == 6


def test_the_parity_determines_the_bias_direction_the_stars_cannot_see():
    """With four gyros of equal noise the least-squares rate has ``G u = 0`` for the parity direction
    ``u`` (``uᵀH = 0``): the star samples see nothing of ``uᵀb``, only the parity updates do (without
    them its σ would stay at the prior's 1e-2 rad/s)."""
    H = cone(4)
    rng = np.random.default_rng(0)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 4)
    ds = unit_dataset(1, H, M, b)
    r = calibrate_unit_ekf(ds)
    u = np.linalg.svd(H.T)[2][3]  # the parity direction of the nominal (uᵀH = 0)
    var = u @ r.covariance[:4, :4] @ u
    assert np.sqrt(var) < 1e-3 * 1e-2  # the prior's σ is 1e-2 rad/s
    assert abs(u @ (r.bias_G - b)) < 3.0 * np.sqrt(var)


@pytest.mark.parametrize("unit", ["pyramid", "six"])
def test_nees_over_20_seeds(unit):
    total, lo, hi = nees_over_20_seeds(calibrate_unit_ekf, cone(4) if unit == "pyramid" else six())
    assert lo < total < hi, (total, lo, hi)


@pytest.fixture(scope="module")
def redundant():
    import orbcal

    try:
        sc = orbcal.load_scenario("redundant")
    except ScenarioError:
        pytest.skip("the redundant built-in scenario is not in this tree")
    return orbcal.simulate(sc, seed=1)


def test_redundant_within_3_sigma_and_on_the_bound(redundant):
    """Closed loop: four gyros (one fails half-way), two heads, 50 ms latency, a Gauss-Markov bias
    (``meta.json``; the batch and the bound model it too): every error inside 3σ, σ on the bound,
    the one pass on the iterated batch."""
    ds = redundant
    T = ds.truth
    true = np.concatenate([T.gyro_bias, T.gyro_matrix.ravel(), T.star_heads[2]["relative_alignment_error"],
                           [T.star_latency_s]])
    r = calibrate_unit_ekf(ds, estimate_latency=True)
    assert "gyro_bias_instability" in r.diagnostics["noise"]
    est, sig = _full(r, "2")
    z = (est - true) / sig
    und = np.array([n in r.diagnostics["undetermined"] for n in r.diagnostics["parameter_names"]])
    assert r.diagnostics["undetermined"] == ["M[1,2]"]  # gyro 2 fails before the turn about body z
    assert np.all(np.abs(z) < 3.0), z
    w_B = np.column_stack([np.interp(ds.gyro.t, T.t, T.omega_B[:, k]) for k in range(3)])
    bound = unit_bound(ds, T.gyro_matrix, w_B @ dcm_from_quat(T.q_BS_actual), estimate_latency=True)
    assert np.array_equal(bound.undetermined, und)
    ratio = sig[~und] / bound.sigma[~und]
    assert np.all((ratio > 1 / 1.2) & (ratio < 1.2)), ratio
    rb = calibrate_batch(ds, estimate_latency=True)
    est_b, _ = _full(rb, "2")
    d = (est - est_b) / sig
    assert np.all(np.abs(d[~und]) < 0.35), d
    assert r.star_latency_s_sigma < 1.2 * bound.sigma_of("tau")


DRIVER = r'''
import json, sys
import numpy as np
sys.path.insert(0, {here!r})
from _unit_data import cone, perturb, sequence, unit_dataset
from orbcal.attitude.quaternion import quat_exp
from orbcal.calibration.joint.unit_ekf import calibrate_unit_ekf
H = cone(4)
rng = np.random.default_rng(0)
M, b = perturb(H, rng), rng.normal(0, 1e-4, 4)
ds = unit_dataset(1, H, M, b, manoeuvres=sequence(angle=0.6, rate=0.05, accel=0.02, hold=3.0), tau=0.05,
                  tau_prior=0.02, fail=(2, 50.0), heads={{1: (quat_exp(np.array([np.pi / 2, 0, 0])),
                                                            np.array([2e-4, -3e-4, 1e-4]), (3e-5, 3e-5, 2e-4))}})
r = calibrate_unit_ekf(ds, estimate_latency=True)
print(json.dumps({{"b": r.bias_G.tolist(), "M": r.M.ravel().tolist(), "P": r.covariance.ravel().tolist(),
                  "tau": r.star_latency_s, "n": int(ds.gyro.t.size)}}))
'''


def test_same_numbers_with_the_jit_off():
    import numba

    from orbcal.calibration.joint import _unit_ekf_kernels

    assert isinstance(_unit_ekf_kernels.run_unit_filter, numba.core.registry.CPUDispatcher)
    a, b = runs_with_jit_on_and_off(DRIVER.format(here=str(Path(__file__).parent)))
    assert a["n"] > 800
    np.testing.assert_allclose(a["b"], b["b"], rtol=0, atol=1e-14)
    np.testing.assert_allclose(a["M"], b["M"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["tau"], b["tau"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["P"], b["P"], rtol=1e-8, atol=1e-30)


def test_outliers_of_both_heads_are_screened_gated_and_counted():
    from orbcal.attitude.quaternion import qmul
    from orbcal.calibration.joint.status import StarStatus

    H = cone(4)
    rng = np.random.default_rng(0)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 4)
    ds = unit_dataset(1, H, M, b, heads={1: (Q_HEAD_1, ALPHA_1, (3e-5, 3e-5, 2e-4))})
    q = ds.star.q_IS.copy()
    idx = np.concatenate([[0, 1], np.sort(rng.choice(np.arange(2, q.shape[0]), 40, replace=False))])
    axis = rng.standard_normal((idx.size, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q[idx] = qmul(q[idx], quat_exp(axis * rng.uniform(0.5, 5.0, idx.size)[:, None] * np.pi / 180))
    bad = dataclasses.replace(ds, star=dataclasses.replace(ds.star, q_IS=q))
    clean, r = calibrate_unit_ekf(ds), calibrate_unit_ekf(bad)
    st = r.diagnostics["star_status"]
    assert set(idx) <= set(np.flatnonzero(np.isin(st, (StarStatus.REJECTED, StarStatus.SCREENED))))
    assert idx.size <= r.diagnostics["rejected_star_samples"] <= idx.size + 3
    assert any("rejected as outliers" in w for w in r.warnings)
    sig = np.sqrt(np.diag(clean.covariance))
    assert np.all(np.abs(_params(r) - _params(clean)) < 0.1 * sig)
    r2 = calibrate_unit_ekf(bad, screen=False)  # the NIS gate alone after the start
    assert r2.diagnostics["gated_star_samples"] >= idx.size - 2
    z = (_params(r2) - np.concatenate([b, M.ravel()])) / np.sqrt(np.diag(r2.covariance))
    assert np.all(np.abs(z) < 3.0), z


SIX_GYRO = Path(__file__).resolve().parents[2] / "examples" / "units" / "six_gyro.toml"


@pytest.mark.skipif(not SIX_GYRO.is_file(), reason="examples/units/six_gyro.toml absent")
def test_six_gyro_example_closed_loop():
    """Six FOG gyros (increments, per-gyro ARW, quantised), one head, 0.1 s latency, closed loop:
    every error inside 3σ, σ on the bound, the EKF on the batch (τ included: the 0.3-s Jacobian
    window, ``unit_ekf.JACOBIAN_WINDOW_S``)."""
    import orbcal

    ds = orbcal.simulate(orbcal.load_scenario(str(SIX_GYRO)), seed=6)
    T = ds.truth
    r = calibrate_unit_ekf(ds, estimate_latency=True)
    rb = calibrate_batch(ds, estimate_latency=True)

    def vec(x):
        return (np.concatenate([_params(x), [x.star_latency_s]]),
                np.concatenate([np.sqrt(np.diag(x.covariance)), [x.star_latency_s_sigma]]))

    est, sig = vec(r)
    true = np.concatenate([T.gyro_bias, T.gyro_matrix.ravel(), [T.star_latency_s]])
    z = (est - true) / sig
    assert np.all(np.abs(z) < 3.0), z
    t_mid = 0.5 * (ds.gyro.t[1:] + ds.gyro.t[:-1])  # increments: the bound's rates at the interval midpoints
    w_B = np.column_stack([np.interp(t_mid, T.t, T.omega_B[:, k]) for k in range(3)])
    bound = unit_bound(ds, T.gyro_matrix, w_B @ dcm_from_quat(T.q_BS_actual), estimate_latency=True)
    assert not bound.undetermined.any()
    ratio = sig / bound.sigma
    assert np.all((ratio > 1 / 1.2) & (ratio < 1.2)), ratio
    d = (est - vec(rb)[0]) / sig
    assert np.all(np.abs(d) < 0.35), d
