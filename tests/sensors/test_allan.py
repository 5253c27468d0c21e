"""The Allan deviation against its closed forms for white noise and rate random walk."""

import numpy as np
import pytest

from orbcal.sensors.allan import allan_deviation, arw_from_allan, rrw_from_allan


def test_white_rate_noise_gives_N_over_sqrt_tau():
    rng = np.random.default_rng(3)
    N, dt = 4e-5, 0.1
    rate = rng.standard_normal((200_000, 2)) * N / np.sqrt(dt)
    taus, adev = allan_deviation(rate, dt, taus=[0.1, 1.0, 10.0])
    assert np.allclose(adev, N / np.sqrt(taus)[:, None], rtol=0.05)
    assert np.allclose(arw_from_allan(taus, adev), N, rtol=0.03)
    assert arw_from_allan(taus, adev[:, 0]) == pytest.approx(N, rel=0.03)


def test_rate_random_walk_gives_K_sqrt_tau_over_3():
    rng = np.random.default_rng(4)
    K, dt = 1e-6, 1.0
    rate = np.cumsum(rng.standard_normal((400_000, 3)) * K * np.sqrt(dt), axis=0)
    taus, adev = allan_deviation(rate, dt, taus=[100.0, 300.0, 1000.0])
    assert np.allclose(adev.mean(axis=1), K * np.sqrt(taus / 3), rtol=0.1)
    assert rrw_from_allan(taus, adev, 100.0).mean() == pytest.approx(K, rel=0.1)


def test_default_taus_are_increasing_and_within_the_record():
    taus, adev = allan_deviation(np.ones(1000), 0.5)
    assert np.all(np.diff(taus) > 0) and taus[-1] < 1000 * 0.5 / 2
    assert np.allclose(adev, 0.0)  # a constant rate has no Allan variance
