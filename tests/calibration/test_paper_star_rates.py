"""Angular rate from star-tracker quaternions: exactness, stated noise, gaps, irregular times."""

import numpy as np
import pytest

from orbcal.attitude.quaternion import dcm_from_quat, qmul, quat_exp
from orbcal.estimation.star_rates import star_rates
from orbcal.units import ARCSEC

Q0 = np.array([0.3, -0.5, 0.7, 0.4]) / np.linalg.norm([0.3, -0.5, 0.7, 0.4])
Q_BS = np.array([np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0])


def _fixed_axis(t, axis, theta):
    """``q_IS(t) = Q0 ⊗ exp(axis θ(t))``: a rotation about a body-fixed axis."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return qmul(Q0, quat_exp(theta[:, None] * axis))


def test_exact_for_quadratic_angle_about_a_fixed_axis_with_irregular_sampling():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.1, 0.3, 2000))
    axis = np.array([1.0, -2.0, 0.5])
    th = 0.02 * t + 1e-5 * t**2  # accelerating: degree 2 is exact
    q = _fixed_axis(t, axis, th)
    q[::7] *= -1.0  # sign flips are the same attitudes
    r = star_rates(t, q, window_s=10.0, degree=2)
    truth = (0.02 + 2e-5 * r.t)[:, None] * axis / np.linalg.norm(axis)
    assert len(r.t) > 1900
    assert np.max(np.abs(r.omega_S - truth)) < 1e-12


def test_stated_noise_matches_the_scatter():
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 4000.0, 0.2)
    sigma = np.array([5.0, 5.0, 40.0]) * ARCSEC
    th = np.deg2rad(1.0) * t
    axis = dcm_from_quat(Q_BS).T @ np.array([0.0, 1.0, 0.0])  # a body-y turn seen in a tilted S
    q = qmul(_fixed_axis(t, axis, th), quat_exp(rng.standard_normal((len(t), 3)) * sigma))
    r = star_rates(t, q, window_s=10.0, centres="tiles", star_sigma=sigma)
    err = r.omega_S - np.deg2rad(1.0) * axis
    # the reference is re-centred on the fitted attitude, so the boresight noise does not
    # leak into the cross axes as ω × n
    np.testing.assert_allclose(err.std(0), r.sigma.mean(0), rtol=0.1)
    # closed form of the white factor for a full uniform window: 12 / (n (n²−1) Δt²), n = 51
    n = 51
    assert np.median(r.white) == pytest.approx(12.0 / (n * (n * n - 1) * 0.04), rel=1e-6)


def test_no_rate_across_a_gap():
    t = np.arange(0.0, 200.0, 0.2)
    t = np.concatenate([t[t < 100.0], t[t > 130.0]])
    q = _fixed_axis(t, [0, 0, 1], 0.01 * t)
    r = star_rates(t, q, window_s=10.0)
    t_lo, t_hi = t[r.lo], t[r.hi - 1]
    crosses = (t_lo < 100.0) & (t_hi > 130.0)
    assert not crosses.any()
    # windows near the gap lose more than half of one side: no rate there
    assert not np.any((r.t > 99.0) & (r.t < 131.0))
    assert np.max(np.abs(r.omega_S - [0, 0, 0.01])) < 1e-12


def test_input_checks():
    with pytest.raises(ValueError, match="shape"):
        star_rates(np.arange(10.0), np.zeros((9, 4)))
    with pytest.raises(ValueError, match="degree"):
        star_rates(np.arange(10.0), np.tile([1.0, 0, 0, 0], (10, 1)), degree=3)
