"""Scale factor from the turns (the 360° manoeuvre): exactness, geometry, what is not determined."""

import numpy as np
import pytest
from _paper_scenarios import B_G, DK, DPSI, paper_dataset, paper_manoeuvres

from orbcal.calibration.paper import prepare, scale_factor_manoeuvres

Q_BG_TILT = (np.cos(0.3), 0.0, 0.6 * np.sin(0.3), 0.8 * np.sin(0.3))
Q_BS_TILT = (np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0)


@pytest.fixture(scope="module")
def clean():
    ds = paper_dataset(0, noise=False)
    return ds, prepare(ds)


def test_the_360_estimate_is_exact_without_noise():
    """One +360° turn about x, no misalignment: the excess rotation is 2π·(−δK_x) exactly."""
    man = paper_manoeuvres(axes=((1, 0, 0),), both_ways=False, first_hold=200.0, hold=200.0)
    ds = paper_dataset(0, noise=False, manoeuvres=man, E=-np.diag(DK))
    r = scale_factor_manoeuvres(ds, B_G)
    turns = r.diagnostics["turns"]
    assert len(turns) == 1 and turns[0]["gyro_axis"] == 0
    assert turns[0]["angle"] == pytest.approx(2 * np.pi, abs=1e-9)
    assert abs(turns[0]["estimate"] - DK[0]) < 1e-9
    assert abs(r.scale_factor_error[0] - DK[0]) < 1e-9
    # y and z: no turn about them -> zero with σ = 0.1, and a warning each
    assert np.all(r.scale_factor_error[1:] == 0.0) and np.allclose(r.scale_factor_error_sigma[1:], 0.1)
    assert sum("not determined" in w for w in r.warnings) == 2


def test_all_turns_with_misalignment(clean):
    ds, prep = clean
    r = scale_factor_manoeuvres(ds, B_G, prep=prep)
    assert [t["gyro_axis"] for t in r.diagnostics["turns"]] == [0, 0, 1, 1, 2, 2]
    # first pass: the misalignment's second-order term ½|E_⊥u|² per turn (< 1e-5 here)
    assert np.max(np.abs(r.scale_factor_error - DK)) < 1e-5
    # with the misalignment and a previous δK compensated, exact
    r2 = scale_factor_manoeuvres(ds, B_G, misalignment=DPSI, dK_prior=r.scale_factor_error, prep=prep)
    assert np.max(np.abs(r2.scale_factor_error - DK)) < 1e-7
    assert [t["estimate"] for t in r2.diagnostics["turns"]] == pytest.approx(np.repeat(DK, 2), abs=1e-7)
    assert r.diagnostics["condition_number"] == pytest.approx(1.0, abs=0.01)
    # the bias is not estimated here, nor the misalignment: large σ
    assert np.all(r.bias_sigma > 1e-3) and np.all(r.misalignment_sigma[~np.eye(3, dtype=bool)] > 0.05)


def test_oblique_gyro_least_squares_and_condition_number():
    ds = paper_dataset(0, noise=False, q_BG=Q_BG_TILT, q_BS=Q_BS_TILT)
    r = scale_factor_manoeuvres(ds, B_G)
    axes = np.array([t["axis_G"] for t in r.diagnostics["turns"]])
    assert np.all(np.max(np.abs(axes), axis=1) < 0.99)  # no turn is about a gyro axis
    assert 1.5 < r.diagnostics["condition_number"] < 1e3
    assert np.max(np.abs(r.scale_factor_error - DK)) < 3e-5
    r2 = scale_factor_manoeuvres(ds, B_G, misalignment=DPSI, dK_prior=r.scale_factor_error)
    assert np.max(np.abs(r2.scale_factor_error - DK)) < 1e-7


def test_bias_error_enters_as_predicted():
    P_b = np.diag([1e-6, 2e-6, 3e-6]) ** 2
    man = paper_manoeuvres(both_ways=False)  # one-way turns: the bias does not cancel
    ds1 = paper_dataset(0, noise=False, manoeuvres=man)
    p1 = prepare(ds1)
    r0 = scale_factor_manoeuvres(ds1, B_G, cov_bias=P_b, prep=p1)
    eps = np.array([2e-6, -1e-6, 1.5e-6])
    r1 = scale_factor_manoeuvres(ds1, B_G + eps, cov_bias=P_b, prep=p1)
    J = r0.diagnostics["jac_dK_b"]
    # linear to 1 %: the rest is second order (the bias error across the turn times E)
    np.testing.assert_allclose(r1.scale_factor_error - r0.scale_factor_error, J @ eps, rtol=0.01)
    # the bias uncertainty is carried into the σ (about T/Φ · σ_b ≈ 60 · σ_b)
    assert np.all(r0.scale_factor_error_sigma > 0.5 * 60 * np.sqrt(np.diag(P_b)))
    np.testing.assert_allclose(r0.diagnostics["cov_dK_b"], J @ P_b, rtol=1e-12)


def test_noisy_estimate_is_within_its_sigma():
    ds = paper_dataset(7)
    r = scale_factor_manoeuvres(ds, B_G)
    assert np.all(np.abs(r.scale_factor_error - DK) < 3 * r.scale_factor_error_sigma)
    assert np.all(r.scale_factor_error_sigma < 1.5e-4)
    for t in r.diagnostics["turns"]:
        assert 1e-4 < t["sigma"] < 2e-4
