"""Recursive least squares against batch weighted least squares (independent oracles)."""

import numpy as np
import pytest

from orbcal.estimation.rls import batch_wls, rls


def _problem(seed, N=400, m=3, n=9):
    rng = np.random.default_rng(seed)
    H = rng.standard_normal((N, m, n))
    x = rng.standard_normal(n)
    A = rng.standard_normal((N, m, m))
    R = np.einsum("kij,klj->kil", A, A) + 0.5 * np.eye(m)
    v = np.einsum("kij,kj->ki", np.linalg.cholesky(R), rng.standard_normal((N, m)))
    y = np.einsum("kmn,n->km", H, x) + v
    return H, y, R, x


@pytest.mark.parametrize("seed", [0, 1])
def test_rls_without_forgetting_equals_batch_least_squares(seed):
    H, y, R, _ = _problem(seed)
    res = rls(H, y, R)
    # the oracle: numpy's lstsq on the whitened stacked system
    L = np.linalg.cholesky(np.linalg.inv(R))
    Hw = np.einsum("kji,kjn->kin", L, H).reshape(-1, H.shape[2])
    yw = np.einsum("kji,kj->ki", L, y).reshape(-1)
    x_ls = np.linalg.lstsq(Hw, yw, rcond=None)[0]
    P_ls = np.linalg.inv(Hw.T @ Hw)
    assert np.max(np.abs(res.x - x_ls)) < 1e-10
    assert np.max(np.abs(res.P - P_ls)) < 1e-10 * np.max(np.abs(P_ls))


def test_rls_history_is_the_batch_solution_of_each_prefix():
    H, y, R, _ = _problem(2, N=60)
    res = rls(H, y, R)
    for k in (res.k_start + 3, 30, 59):
        xb, Pb = batch_wls(H[: k + 1], y[: k + 1], R[: k + 1])
        assert np.max(np.abs(res.x_history[k] - xb)) < 1e-10
        assert np.max(np.abs(res.sigma_history[k] - np.sqrt(np.diag(Pb)))) < 1e-10


def test_rls_with_prior_equals_regularised_batch():
    H, y, R, _ = _problem(3, N=50)
    n = H.shape[2]
    x0 = np.arange(n) * 0.1
    P0 = np.diag(np.linspace(0.5, 2.0, n))
    res = rls(H, y, R, x0=x0, P0=P0)
    Ri = np.linalg.inv(R)
    info = np.linalg.inv(P0) + np.einsum("kji,kjl,klm->im", H, Ri, H)
    rhs = np.linalg.inv(P0) @ x0 + np.einsum("kji,kjl,kl->i", H, Ri, y)
    assert np.max(np.abs(res.x - np.linalg.solve(info, rhs))) < 1e-10


def test_forgetting_factor_equals_exponentially_weighted_batch():
    H, y, R, _ = _problem(4, N=300)
    lam = 0.98
    res = rls(H, y, R, lam=lam)
    xb, Pb = batch_wls(H, y, R, weights=lam ** (len(H) - 1 - np.arange(len(H))))
    assert np.max(np.abs(res.x - xb)) < 1e-10
    assert np.max(np.abs(res.P - Pb)) < 1e-10 * np.max(np.abs(Pb))


def test_forgetting_tracks_a_step_and_growing_memory_does_not():
    rng = np.random.default_rng(5)
    N = 2000
    H = rng.standard_normal((N, 1, 2))
    x_true = np.where(np.arange(N)[:, None] < 1000, [1.0, -1.0], [2.0, 0.0])
    y = np.einsum("kmn,kn->km", H, x_true) + 0.01 * rng.standard_normal((N, 1))
    R = np.full((1, 1), 1e-4)
    tracked = rls(H, y, R, lam=0.98).x
    frozen = rls(H, y, R, lam=1.0).x
    assert np.max(np.abs(tracked - [2.0, 0.0])) < 0.01
    assert np.max(np.abs(frozen - [2.0, 0.0])) > 0.3


def test_scalar_measurements_and_bad_inputs():
    rng = np.random.default_rng(6)
    H = rng.standard_normal((100, 3))
    x = np.array([0.5, -2.0, 3.0])
    y = H @ x
    assert np.max(np.abs(rls(H, y).x - x)) < 1e-10
    with pytest.raises(ValueError, match="forgetting factor"):
        rls(H, y, lam=1.5)
    with pytest.raises(ValueError, match="shape"):
        rls(H, y[:50])
    with pytest.raises(ValueError, match="well conditioned"):
        rls(np.zeros((10, 3)), np.zeros(10))
