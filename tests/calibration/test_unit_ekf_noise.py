"""The unit EKF's noise levels re-estimated from its residuals (:mod:`orbcal.calibration.joint.unit_noise`).

Oracles: the simulated levels; exact truth of ``b``, ``M``, ``α`` (and ``τ``); the unit batch on the
same data (the same re-estimation on its iterated passes); and, for the stated path, the filter as
committed before the re-estimation (:data:`REFERENCE`, read from git): bit-identical. The kinematic
data carry a body wobble the gyro measures (0.2-0.4 Hz, 60-80″), which the star-only provisional
σ (second differences of the star attitudes) takes for noise: 1.2-1.5x the truth there, so the
levels must come from the residuals.
"""

import dataclasses
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orbcal.attitude.quaternion import qconj, qmul, quat_exp
from orbcal.calibration.joint import unit_ekf
from orbcal.calibration.joint.unit import unit_model
from orbcal.calibration.joint.unit_batch import fit_unit
from orbcal.calibration.joint.unit_ekf import calibrate_unit_ekf

sys.path.insert(0, str(Path(__file__).parent))
from _unit_data import cone, perturb, unit_dataset  # noqa: E402

# the last commit of unit_ekf.py before the re-estimation (its kernels are unchanged since): the
# reference of the stated path; a deliberate change of that path must move this
REFERENCE = "3c7b488f1fc2c6bf8b99eda8639999fed4a790ea"
SIGMA = np.array([3e-5, 3e-5, 2e-4])  # rad, both heads of the kinematic data
Q_HEAD_1 = quat_exp(np.array([np.pi / 2, 0.0, 0.0]))
ALPHA_1 = np.array([2e-4, -3e-4, 1e-4])
WOBBLE = (np.array([4e-4, 4e-4, 3e-4]), np.array([0.40, 0.31, 0.23]), np.array([0.0, 1.0, 2.0]))  # rad, Hz, rad


def _wobble(t):
    """``w_S`` (n, 3) rad and its rate: the reference head's frame turned by ``exp(w_S)``."""
    amp, f, ph = WOBBLE
    a = 2 * np.pi * f * t[:, None] + ph
    return amp * np.sin(a), amp * 2 * np.pi * f * np.cos(a)


def _wobbled(seed, rrw):
    """A pyramid, two heads, no noise level stated; the body wobbles (``q_IS ⊗ exp(w_S)``, the gyro
    reading ``ω − w×ω + ẇ − ½ w×ẇ``: first order in ``w``, 1e-9 rad/s left) and each channel's
    bias walks with ``rrw`` (rad/s^1.5). Returns the dataset and ``[b̄, vec M, α]`` (b̄ the mean)."""
    H = cone(4)
    rng = np.random.default_rng(seed)
    M, b = perturb(H, rng), rng.normal(0, 1e-4, 4)
    ds, w_S = unit_dataset(seed + 1, H, M, b, heads={1: (Q_HEAD_1, ALPHA_1, SIGMA)}, state_noise=False,
                           with_rates=True)
    t_g = ds.gyro.t
    w, wd = _wobble(t_g)
    walk = np.zeros((t_g.size, 4))
    walk[1:] = np.cumsum(rng.standard_normal((t_g.size - 1, 4)) * rrw * np.sqrt(np.diff(t_g))[:, None], axis=0)
    y = ds.gyro.omega_G + (wd - np.cross(w, w_S) - 0.5 * np.cross(w, wd)) @ M.T + walk
    e = quat_exp(_wobble(ds.star.t)[0])
    q, heads = ds.star.q_IS.copy(), ds.star.head_ids()
    for h, q_SS in ((0, np.array([1.0, 0, 0, 0])), (1, qmul(Q_HEAD_1, quat_exp(ALPHA_1)))):
        r = heads == h  # head k: q_IS_k ⊗ q_SS_k⁻¹ exp(w_S) q_SS_k
        q[r] = qmul(q[r], qmul(qconj(q_SS), qmul(e[r], q_SS)))
    ds = dataclasses.replace(ds, gyro=dataclasses.replace(ds.gyro, omega_G=y),
                             star=dataclasses.replace(ds.star, q_IS=q))
    return ds, np.concatenate([b + walk.mean(axis=0), M.ravel(), ALPHA_1])


def _vec(r, head, latency=False):
    h = r.star_heads[head]
    est = [r.bias_G, r.M.ravel(), h["relative_alignment_error"]] + ([[r.star_latency_s]] if latency else [])
    sig = [np.sqrt(np.diag(r.covariance)), h["relative_alignment_error_sigma"]] + \
        ([[r.star_latency_s_sigma]] if latency else [])
    return np.concatenate(est), np.concatenate(sig)


def test_star_sigma_per_head_and_the_rrw_from_the_residuals():
    ds, true = _wobbled(3, rrw=1e-6)
    provisional = unit_model(ds).star_sigma
    assert provisional[0, 0] > 1.3 * SIGMA[0]  # the wobble fools the star-only estimate
    r, rb = calibrate_unit_ekf(ds), fit_unit(ds)
    noise, noise_b = r.diagnostics["noise"], rb.diagnostics["noise"]
    assert r.diagnostics["passes"] in (2, 3)
    assert all(noise["source"][k] == "estimated" for k in ("star_sigma_0", "star_sigma_1", "gyro_rrw"))
    assert any(w.startswith("ekf: noise levels estimated") and "gyro_rrw" in w and "star_sigma_1" in w
               for w in r.warnings)
    sig = np.asarray(noise["star_sigma"])
    np.testing.assert_allclose(sig / SIGMA, 1.0, atol=0.1)  # measured within 2 %
    np.testing.assert_allclose(sig / np.asarray(noise_b["star_sigma"]), 1.0, atol=0.03)  # measured 0.1 %
    u = np.asarray(noise["gyro_rrw"])  # a rough estimate (few independent long lags): 1.4e-6
    assert np.all(u == u[0]) and 0.5e-6 < u[0] < 2e-6
    assert 1 / 1.3 < u[0] / noise_b["gyro_rrw"][0] < 1.3
    est, s = _vec(r, "1")
    assert np.all(np.abs(est - true) / s < 3.0), (est - true) / s
    ratio = s / _vec(rb, "1")[1]
    assert np.all((ratio > 1 / 1.3) & (ratio < 1.3)), ratio  # M: 1.18 (1.13 with the true RRW stated)


def _silent(ds):
    """``ds`` with no noise level stated: no ARW, RRW, star σ (of any head), nor bias process."""
    spec = dataclasses.replace(ds.spec, gyro_arw=None, gyro_rrw=None, star_sigma=None)
    heads = {h: dataclasses.replace(e, star_sigma=None) for h, e in ds.star_heads.items()}
    meta = {k: v for k, v in ds.meta.items() if k not in ("gyro_arw", "gyro_rrw", "star_sigma", "star_heads")
            and not k.startswith("gyro_bias_instability")}
    return dataclasses.replace(ds, spec=spec, star_heads=heads, meta=meta)


@pytest.fixture(scope="module")
def redundant():
    import orbcal

    return orbcal.simulate(orbcal.load_scenario("redundant"), seed=3, duration=2500.0)  # gyro 2 fails at 2160 s


def test_redundant_with_nothing_stated(redundant):
    """Closed loop, four gyros (one fails), two heads, 50 ms latency: every level from the data."""
    ds = _silent(redundant)
    T = redundant.truth
    r, rb = calibrate_unit_ekf(ds, estimate_latency=True), fit_unit(ds, estimate_latency=True)
    noise = r.diagnostics["noise"]
    for k, h in enumerate(r.diagnostics["head_ids"]):  # measured within 3.3 %
        np.testing.assert_allclose(np.asarray(noise["star_sigma"][k]) / redundant.star_heads[h].star_sigma, 1.0,
                                   atol=0.1)
    np.testing.assert_allclose(np.asarray(noise["gyro_arw"]) / redundant.spec.gyro_arw, 1.0, atol=0.05)
    np.testing.assert_allclose(np.asarray(noise["star_sigma"]) / np.asarray(rb.diagnostics["noise"]["star_sigma"]),
                               1.0, atol=0.03)
    assert noise["gyro_rrw"] == rb.diagnostics["noise"]["gyro_rrw"] and "gyro_rrw_fit" in noise["source"]
    true = np.concatenate([T.gyro_bias, T.gyro_matrix.ravel(), T.star_heads[2]["relative_alignment_error"],
                           [T.star_latency_s]])
    est, s = _vec(r, "2", latency=True)
    und = np.array([n in r.diagnostics["undetermined"] for n in r.diagnostics["parameter_names"]])
    assert r.diagnostics["undetermined"] == [f"M[{i},2]" for i in range(4)]  # no turn about S z yet
    assert np.all(np.abs(est - true)[~und] / s[~und] < 3.0), (est - true) / s
    ratio = s[~und] / _vec(rb, "2", latency=True)[1][~und]
    assert np.all((ratio > 1 / 1.3) & (ratio < 1.3)), ratio


@pytest.fixture(scope="module")
def committed():
    """``unit_ekf`` as committed at :data:`REFERENCE` (with today's kernels and shared modules)."""
    root = Path(__file__).resolve().parents[2]
    try:
        src = subprocess.run(["git", "-C", str(root), "show", f"{REFERENCE}:src/orbcal/calibration/joint/unit_ekf.py"],
                             capture_output=True, text=True, check=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip(f"git or commit {REFERENCE[:7]} not available")
    spec = importlib.util.spec_from_loader("unit_ekf_committed", loader=None)
    mod = importlib.util.module_from_spec(spec)
    try:
        exec(compile(src, "unit_ekf_committed.py", "exec"), mod.__dict__)
    except (ImportError, AttributeError) as e:
        pytest.skip(f"the committed unit_ekf no longer imports ({e})")
    # the window means as today (a channel failing inside a window: every mean over the span all cover,
    # a deliberate change since, tests/calibration/test_unit_ekf_failure_in_a_turn.py): the comparison is
    # of the noise stages alone
    mod._channel_means = unit_ekf._channel_means
    return mod


def _same(a, b):
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple, np.ndarray)):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return a == b


FAULTS = ("faults", "parity", "left_out")  # added since the reference (joint.unit_faults): not compared


def _warnings(r):
    return [w for w in r.warnings if not w.startswith("parity: ")]


def _identical(r, c, skip=()):
    skip = tuple(skip) + FAULTS
    return all(np.array_equal(getattr(r, k), getattr(c, k)) for k in ("bias_G", "M", "covariance")) \
        and r.star_latency_s == c.star_latency_s and r.star_latency_s_sigma == c.star_latency_s_sigma \
        and _same(r.star_heads, c.star_heads) \
        and _same({k: v for k, v in r.diagnostics.items() if k not in skip},
                  {k: v for k, v in c.diagnostics.items() if k not in skip})


def test_stated_levels_give_the_committed_filter_bit_for_bit(redundant, committed):
    r = calibrate_unit_ekf(redundant, estimate_latency=True)  # every level stated (RRW, GM bias, both heads)
    c = committed.calibrate_unit_ekf(redundant, estimate_latency=True)
    assert r.diagnostics["passes"] == 1 and _warnings(r) == _warnings(c) and _identical(r, c)
    # star σ and ARW stated, the RRW not: fitted (0 here), so the estimate is the one pass's
    H = cone(4)
    rng = np.random.default_rng(0)
    ds = unit_dataset(1, H, perturb(H, rng), rng.normal(0, 1e-4, 4), heads={1: (Q_HEAD_1, ALPHA_1, SIGMA)})
    r, c = calibrate_unit_ekf(ds), committed.calibrate_unit_ekf(ds)
    noise, noise_c = r.diagnostics["noise"], c.diagnostics["noise"]
    assert r.diagnostics["passes"] == 1 and noise["gyro_rrw"] == [0.0] * 4
    assert noise["source"]["gyro_rrw"] == "estimated" and "gyro_rrw_fit" in noise["source"]
    assert _identical(r, c, skip=("noise",)) and _same({**noise, "source": None}, {**noise_c, "source": None})
    said = [w for w in r.warnings if w.startswith("ekf: noise levels estimated from the data (gyro_rrw)")]
    assert len(said) == 1 and [w for w in _warnings(r) if w not in said] == _warnings(c)
