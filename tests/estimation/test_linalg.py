"""The shared 3x3 innovation-covariance algebra against numpy."""

import numpy as np

from orbcal.estimation._linalg import sym3_inverse, sym3_quadratic


def test_inverse_and_quadratic_form_match_numpy():
    rng = np.random.default_rng(2)
    for scale in (1e-12, 1e-6, 1.0):
        A = rng.standard_normal((3, 3))
        S = (A @ A.T + 0.1 * np.eye(3)) * scale
        ok, i00, i01, i02, i11, i12, i22 = sym3_inverse(S[0, 0], S[1, 1], S[2, 2], S[0, 1], S[0, 2], S[1, 2])
        Si = np.array([[i00, i01, i02], [i01, i11, i12], [i02, i12, i22]])
        assert ok
        np.testing.assert_allclose(Si, np.linalg.inv(S), rtol=1e-10)
        v = rng.standard_normal(3) * np.sqrt(scale)
        assert np.isclose(sym3_quadratic(i00, i01, i02, i11, i12, i22, v), v @ np.linalg.solve(S, v), rtol=1e-10)


def test_not_positive_definite_is_refused():
    assert not sym3_inverse(1.0, 1.0, -1.0, 0.0, 0.0, 0.0)[0]
    assert not sym3_inverse(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)[0]
    assert not sym3_inverse(np.nan, 1.0, 1.0, 0.0, 0.0, 0.0)[0]
