"""Misalignment by the geometric method: exactness, undetermined columns, the bias leak."""

import numpy as np
import pytest
from _paper_scenarios import B_G, DK, DPSI, paper_dataset, paper_manoeuvres

from orbcal.calibration.paper import misalignment_geometric, prepare

OFF = ~np.eye(3, dtype=bool)


@pytest.mark.parametrize("tilted", [False, True])
def test_exact_without_noise(tilted):
    kw = dict(q_BG=(np.cos(0.3), 0.0, 0.6 * np.sin(0.3), 0.8 * np.sin(0.3)),
              q_BS=(np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0)) if tilted else {}
    ds = paper_dataset(0, noise=False, **kw)
    r = misalignment_geometric(ds, B_G, DK)
    assert r.method == "geometric"
    assert np.max(np.abs(r.misalignment - DPSI)) < 1e-9
    assert np.max(np.abs(r.scale_factor_error - DK)) < 1e-9  # its own diagonal: a cross-check
    assert r.diagnostics["n_windows"] > 100
    # the same with a forgetting factor: noise-free data fit at every step
    r = misalignment_geometric(ds, B_G, DK, lam=0.999)
    assert np.max(np.abs(r.misalignment - DPSI)) < 1e-9


def test_columns_without_rotation_are_not_determined():
    man = paper_manoeuvres(axes=((1, 0, 0),))
    ds = paper_dataset(0, noise=False, manoeuvres=man)
    r = misalignment_geometric(ds, B_G, DK)
    # column x of δΨ (E_yx, E_zx) from the x turns; columns y and z: zero, σ = 0.1, warned
    assert abs(r.misalignment[1, 0] - DPSI[1, 0]) < 1e-9 and abs(r.misalignment[2, 0] - DPSI[2, 0]) < 1e-9
    for i, j in [(0, 1), (2, 1), (0, 2), (1, 2)]:
        assert r.misalignment[i, j] == 0.0 and r.misalignment_sigma[i, j] == pytest.approx(0.1)
    assert sum("not determined" in w for w in r.warnings) == 2


def test_residual_bias_leaks_as_predicted():
    man = paper_manoeuvres(both_ways=False)
    ds = paper_dataset(0, noise=False, manoeuvres=man)
    prep = prepare(ds)
    P_b = np.eye(3) * 1e-6**2
    r0 = misalignment_geometric(ds, B_G, DK, cov_bias=P_b, prep=prep)
    eps = np.array([1e-6, -2e-6, 1.5e-6])
    r1 = misalignment_geometric(ds, B_G + eps, DK, cov_bias=P_b, prep=prep)
    J = r0.diagnostics["jac_E_b"]
    np.testing.assert_allclose((r1.E - r0.E).ravel(), J @ eps, rtol=1e-3, atol=1e-12)
    # about ε/ω for a 1 °/s turn: the leak is in the σ
    lo = 0.3 * 1e-6 / np.deg2rad(1.0)
    assert np.all(r0.misalignment_sigma[OFF] > lo)


def test_noisy_estimate_is_within_its_sigma():
    ds = paper_dataset(8)
    r = misalignment_geometric(ds, B_G, DK, cov_bias=np.eye(3) * (9e-7) ** 2)
    err = (r.misalignment - DPSI)[OFF]
    assert np.all(np.abs(err) < 3 * r.misalignment_sigma[OFF])
    assert np.all(r.misalignment_sigma[OFF] < 1.5e-4)
    assert 0.8 < r.diagnostics["chi2_dof"] < 1.2
