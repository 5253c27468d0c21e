"""The maximum-likelihood Gauss-Markov fit (debiased Whittle): its expected periodogram
against the brute-force covariance sum and the aliased continuous spectrum, the kernel with
the JIT off, and the honesty of its σ over 50 seeded records."""

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from orbcal.sensors.noise_ml import LR_MIN, fit_gauss_markov_ml, fit_gauss_markov_ml_axes
from orbcal.sensors.noise_whittle import (
    expected_periodogram,
    periodogram,
    whittle_kernel,
    whittle_nll,
    whittle_scores,
)
from orbcal.units import DEG_PER_H, DEG_PER_SQRT_H

SIGMA, TAU_C, ARW = 0.5 * DEG_PER_H, 300.0, 0.15 * DEG_PER_SQRT_H  # the paper scenario's gyro


def _gm_white(rng, n, dt, sigma=SIGMA, tau_c=TAU_C, arw=ARW, n_axes=3, q=0.0):
    """A stationary AR(1) Gauss-Markov bias (σ, τ_c) + white rate (ARW) + white phase (q)."""
    phi = math.exp(-dt / tau_c)
    x0 = rng.standard_normal(n_axes) * sigma
    e = rng.standard_normal((n, n_axes)) * sigma * math.sqrt(1.0 - phi**2)
    x = lfilter([1.0], [1.0, -phi], e, axis=0, zi=(phi * x0)[None, :])[0]
    u = rng.standard_normal((n + 1, n_axes)) * q
    return 2e-4 + x + rng.standard_normal((n, n_axes)) * arw / math.sqrt(dt) + np.diff(u, axis=0) / dt


def test_expected_periodogram_is_the_quadratic_form_of_the_covariance():
    L, dt, tau_c = 40, 0.5, 3.0
    k = np.arange(L)
    lag = np.abs(k[:, None] - k[None, :])
    phi = math.exp(-dt / tau_c)
    covs = [phi**lag,  # unit σ²
            np.eye(L) / dt,  # unit N²: white rate of variance N²/Δ
            (2.0 * (lag == 0) - 1.0 * (lag == 1)) / dt**2]  # unit Q²: (u_k − u_{k−1})/Δ
    j = np.arange(1, (L - 1) // 2 + 1)
    e = np.exp(-2j * np.pi * np.outer(j, k) / L)
    for g, C in zip(expected_periodogram(L, dt, tau_c), covs, strict=True):
        brute = (dt / L) * np.einsum("jk,kl,jl->j", e, C, e.conj()).real
        assert np.allclose(g, brute, rtol=1e-12, atol=0)


def test_long_record_expectation_is_the_aliased_lorentzian():
    # the sampled Gauss-Markov's spectrum is the continuous 2σ²τ_c/(1 + (2πfτ_c)²) folded
    # over the sampling rate; the finite record's leakage vanishes as 1/L
    L, dt, tau_c = 2_000_001, 1.0, 1.5
    g = expected_periodogram(L, dt, tau_c)[0]
    j = np.array([1, 10, 1000, 100_000, 500_000, 999_999])
    f = j / (L * dt)
    folded = sum(2 * tau_c / (1 + (2 * np.pi * (f + m / dt) * tau_c) ** 2) for m in range(-20000, 20001))
    assert np.allclose(g[j - 1], folded, rtol=2e-4)


def test_periodogram_of_white_noise_has_the_arw_level():
    rng = np.random.default_rng(3)
    dt = 0.1
    y = rng.standard_normal(200_000) * ARW / math.sqrt(dt)
    assert np.mean(periodogram(y, dt)) == pytest.approx(ARW**2, rel=0.01)


def test_whittle_kernel_same_numbers_without_the_jit():
    rng = np.random.default_rng(5)
    I = rng.exponential(size=(3, 500))
    g, gp = rng.uniform(0.5, 2.0, 500), rng.uniform(0.0, 4.0, 500)
    theta = np.array([0.3, 1.0, 0.1, 1.2, 0.2, 0.9, 0.0])
    out = []
    for fn in (whittle_kernel, whittle_kernel.py_func):
        G, F = np.zeros(7), np.zeros((7, 7))
        out.append((fn(I, g, gp, theta, True, G, F), G, F))
    assert out[0][0] == pytest.approx(out[1][0], rel=1e-13)
    assert np.allclose(out[0][1], out[1][1], rtol=1e-12) and np.allclose(out[0][2], out[1][2], rtol=1e-12)
    # the gradient is the derivative of −ln L (central differences)
    h = 1e-6
    for k in range(6):
        tp, tm = theta.copy(), theta.copy()
        tp[k] += h
        tm[k] -= h
        G0, F0 = np.zeros(7), np.zeros((7, 7))
        d = (whittle_kernel(I, g, gp, tp, True, G0, F0) - whittle_kernel(I, g, gp, tm, True, G0, F0)) / (2 * h)
        assert d == pytest.approx(out[0][1][k], rel=1e-5, abs=1e-6)


def _gm_closed_form_long_double(L, dt, tau_c, j):
    """The AR(1)'s expected periodogram from its complex closed form
    ``Δ(2 Re[1/(1−z) − z(1 − φ^L)/(L(1−z)²)] − 1)``, z = φe^{−iω}, in long double (the
    cancellations of 1 − z at low frequency and of 2 Re s − 1 at high cost 3 fewer digits)."""
    ld = np.longdouble
    pi = ld("3.14159265358979323846264338327950288")
    w = 2 * pi * np.asarray(j, ld) / ld(L)
    phi = np.exp(-ld(dt) / ld(tau_c))
    z = phi * np.exp(-1j * w.astype(np.clongdouble))
    s = 1 / (1 - z) - z * (1 - phi ** ld(L)) / (ld(L) * (1 - z) ** 2)
    return ld(dt) * (2 * s.real - 1)


@pytest.mark.parametrize("tau_c", [1.0, 300.0, 120_960.0])  # a week at 10 Hz: 10 Δ to a fifth of L Δ
def test_expected_periodogram_of_a_week_matches_the_closed_form_in_long_double(tau_c):
    if np.finfo(np.longdouble).eps > 1e-18:
        pytest.skip("no extended precision here")
    L, dt = 6_048_001, 0.1
    m = (L - 1) // 2
    j = np.array([1, 2, 3, 10, 1000, 100_000, m // 2, m - 1, m])
    g = expected_periodogram(L, dt, tau_c)[0][j - 1]
    ref = _gm_closed_form_long_double(L, dt, tau_c, j)
    assert np.all(np.abs(g - ref) <= 1e-12 * np.abs(ref))


def test_the_scoring_kernels_give_the_full_kernels_numbers_bit_for_bit():
    # a scoring step needs G and F only, a profile −ln L only: the same loop, the same sums
    rng = np.random.default_rng(8)
    for fit_phase, n_ax in ((True, 3), (False, 3), (True, 1), (False, 1)):
        p = 1 + n_ax * (2 if fit_phase else 1)
        I = rng.exponential(size=(n_ax, 2001))
        g, gp = rng.uniform(0.5, 2.0, 2001), rng.uniform(0.0, 4.0, 2001)
        theta = rng.uniform(0.1, 1.0, p)
        theta[-1] = 0.0
        G, F, G2, F2 = np.zeros(p), np.zeros((p, p)), np.full(p, 7.0), np.full((p, p), 7.0)
        nll = whittle_kernel(I, g, gp, theta, fit_phase, G, F)
        whittle_scores(I, g, gp, theta, fit_phase, G2, F2)
        assert whittle_nll(I, g, gp, theta, fit_phase) == nll
        np.testing.assert_array_equal(G2, G)
        np.testing.assert_array_equal(F2, F)
        np.testing.assert_array_equal(F, F.T)


def test_joint_and_per_axis_fits_from_one_set_of_periodograms_are_the_separate_fits():
    dt = 2.0
    y = _gm_white(np.random.default_rng(21), 5400, dt, q=1e-5)
    segs = [y[:2000], y[2100:]]
    steps = []
    joint, *per_axis = fit_gauss_markov_ml_axes(segs, dt, progress=lambda d, t: steps.append((d, t)))
    alone = [fit_gauss_markov_ml(segs, dt)] + [fit_gauss_markov_ml([s[:, a] for s in segs], dt, axes=(0,))
                                               for a in range(3)]
    for a, b in zip([joint] + per_axis, alone, strict=True):
        np.testing.assert_array_equal(a.cov, b.cov)
        assert (a.sigma, a.tau_c, a.tau_c_sigma, a.arw, a.white_phase, a.neg_loglik, a.lr_white) == (
            b.sigma, b.tau_c, b.tau_c_sigma, b.arw, b.white_phase, b.neg_loglik, b.lr_white)
    done = [d for d, _ in steps]
    assert done == sorted(done) and done[-1] == steps[-1][1]


def test_ml_sigma_is_honest_over_50_seeds():
    # 6 h of the paper gyro's Gauss-Markov + white noise on three axes (2 s samples: the
    # information on σ lies below 0.01 Hz). The Cramér-Rao σ of σ here is 12 %: the white
    # noise is only 1/1.85 of the Gauss-Markov's low-frequency level
    dt, n = 2.0, 10_800
    est, sd, tau, z_arw, cover, gated = [], [], [], [], 0, 0
    for seed in range(50):
        # the estimator's σ over every seed (lr_min=0: no seed left out for its low
        # likelihood gain over white noise, which would bias the spread)
        r = fit_gauss_markov_ml([_gm_white(np.random.default_rng(1000 + seed), n, dt)], dt, lr_min=0.0)
        assert r.resolved
        gated += r.lr_white < LR_MIN
        est.append(r.sigma.value)
        sd.append(r.sigma.sigma)
        tau.append(r.tau_c)
        cover += abs(r.sigma.value - SIGMA) <= 2.0 * r.sigma.sigma
        z_arw += [(t.value - ARW) / t.sigma for t in r.arw]
    est, sd = np.array(est), np.array(sd)
    spread = est.std(ddof=1)
    assert 0.75 < np.mean(sd) / spread < 1.25  # the reported σ is the spread over seeds
    assert abs(est.mean() - SIGMA) < 3.0 * spread / math.sqrt(50)  # no bias beyond the seeds' noise
    assert cover >= 44  # 2σ intervals: 47.7 expected of 50
    assert 0.8 < np.median(tau) / TAU_C < 1.25
    assert 0.8 < math.sqrt(np.mean(np.square(z_arw))) < 1.2  # the ARW's σ too (150 axis-records)
    assert gated <= 2  # by default, a bound instead of a value for 1 of these 50 (0.52 ± 0.14 σ)


def test_white_phase_and_the_three_axes_jointly():
    # a white phase term (a quantised integrating gyro's, or the star noise of gyro minus
    # star) is separated from the white rate and the Gauss-Markov bias
    dt, n, q = 1.0, 43_200, 2e-5  # 12 h, rad
    y = _gm_white(np.random.default_rng(11), n, dt, sigma=2 * SIGMA, q=q)
    r = fit_gauss_markov_ml([y[: n // 3], y[n // 3 + 50:]], dt)  # a gap: two segments
    assert r.resolved and abs(r.sigma.value - 2 * SIGMA) < 3 * r.sigma.sigma
    for a in range(3):
        assert abs(r.white_phase[a].value - q) < 3 * r.white_phase[a].sigma
        assert abs(r.arw[a].value - ARW) < 3 * r.arw[a].sigma


def test_too_short_a_record_gives_an_upper_bound_and_its_reason():
    dt = 1.0
    y = _gm_white(np.random.default_rng(2), 1200, dt)  # 20 min: 4 correlation times
    r = fit_gauss_markov_ml([y], dt)
    assert not r.resolved and r.sigma.value is None and r.tau_c_sigma is None
    assert r.sigma.upper > SIGMA and "not resolved" in r.sigma.reason
    per_axis = fit_gauss_markov_ml([y[:, 0]], dt, axes=(0,))
    assert not per_axis.resolved and per_axis.sigma.upper > SIGMA


def test_white_noise_alone_resolves_no_gauss_markov():
    # σ ≥ 0 and a searched τ_c make a chance bump look like a term: the likelihood-ratio gate
    # (LR_MIN) keeps white noise unresolved; 20 seeds of 6 h × 3 axes at 2 s
    for seed in range(20):
        y = np.random.default_rng(2000 + seed).standard_normal((10_800, 3)) * ARW / math.sqrt(2.0)
        r = fit_gauss_markov_ml([y], 2.0)
        assert not r.resolved and r.sigma.upper > 0 and r.lr_white < LR_MIN
        assert all(abs(t.value / ARW - 1) < 0.05 for t in r.arw)
