"""Noise identification: the Allan fit against known noise, the simulator's gyro, a moving
spacecraft and the command line."""

import json
import math
import tomllib
from importlib import resources

import numpy as np
import pytest
from typer.testing import CliRunner

from orbcal.cli.app import app
from orbcal.scenario import build_params, load_scenario, scenario_from_dict
from orbcal.sensors.noise_allan import allan_curve
from orbcal.sensors.noise_dataset import identify_noise, noise_report, noise_spec_from_dataset
from orbcal.sensors.noise_id import (
    FLICKER_FLOOR,
    GM_PEAK_RATIO,
    GM_PEAK_TAU_RATIO,
    fit_allan,
    gauss_markov_avar,
    term_regressors,
)
from orbcal.sim.simulator import simulate
from orbcal.units import DEG_PER_H, DEG_PER_SQRT_H

runner = CliRunner()


def _scenario(name):
    return tomllib.loads((resources.files("orbcal.scenario") / "builtin" / f"{name}.toml").read_text())


def _hold(name, hours, rate_hz=10.0, **gyro):
    """The scenario's gyro and star tracker on an inertial hold (no flexible modes)."""
    d = _scenario(name)
    d["manoeuvres"] = [{"type": "hold", "duration_s": hours * 3600.0}]
    d["simulation"]["dt_s"] = 1.0 / rate_hz
    d["gyro"]["rate_hz"] = rate_hz
    d["star_tracker"]["rate_hz"] = min(rate_hz, 5.0)
    d["spacecraft"]["modes"] = []
    d["gyro"].update(gyro)
    return build_params(scenario_from_dict(d))


def _within(term, truth, n_sigma=2.0):
    return term.resolved and abs(term.value - truth) <= n_sigma * term.sigma


# --- the model's closed forms -------------------------------------------------------------

def test_gauss_markov_allan_variance_limits_and_peak():
    T = 300.0
    tau = np.geomspace(1e-2, 1e5, 200_001)
    a = gauss_markov_avar(tau, T)
    # τ ≪ T: a rate random walk K² τ/3 with K² = 2σ²/T; τ ≫ T: white, N² = 2σ²T
    assert gauss_markov_avar(np.array([1e-2]), T)[0] == pytest.approx(2 / T * 1e-2 / 3, rel=1e-4)
    assert gauss_markov_avar(np.array([3e6]), T)[0] == pytest.approx(2 * T / 3e6, rel=1e-3)
    i = np.argmax(a)
    assert math.sqrt(a[i]) == pytest.approx(GM_PEAK_RATIO, rel=1e-5)
    assert tau[i] / T == pytest.approx(GM_PEAK_TAU_RATIO, rel=1e-3)
    # read as the flicker floor 0.664 B, the maximum is B = 0.929 σ
    assert GM_PEAK_RATIO / FLICKER_FLOOR == pytest.approx(0.9294, abs=1e-4)
    # the series branch joins the exact one
    x = np.array([0.999e-3, 1.001e-3]) * T
    assert gauss_markov_avar(x, T)[0] == pytest.approx(gauss_markov_avar(x, T)[1] * 0.999 / 1.001, rel=1e-5)


def test_synthetic_white_noise_random_walk_and_ramp_are_recovered_within_their_sigma():
    rng = np.random.default_rng(20261217)
    # each term dominates a decade: white to ~100 s, random walk to ~3000 s, then the ramp
    N, K, R, dt, n = 2e-4, 3.5e-6, 5e-8, 0.5, 200_000  # rad/√s, rad/s^1.5, rad/s², s
    t = np.arange(n) * dt
    rate = (rng.standard_normal((n, 3)) * N / math.sqrt(dt)
            + np.cumsum(rng.standard_normal((n, 3)) * K * math.sqrt(dt), axis=0) + R * t[:, None])
    curves = [allan_curve(rate[:, i], dt) for i in range(3)]
    for c in curves:
        assert np.all(c.lo < c.adev) and np.all(c.adev < c.hi) and np.all(np.diff(c.edf) < 0)
    fit = fit_allan(curves)  # the three axes jointly
    assert _within(fit.terms["N"], N) and _within(fit.terms["K"], K) and _within(fit.terms["R"], R)
    assert abs(fit.terms["N"].value / N - 1) < 0.02
    for absent in ("Q", "B"):  # not in the data: bounds, never made-up values
        assert not fit.terms[absent].resolved and fit.terms[absent].reason
    # a flicker floor at its bound would still lie under the whole measured curve
    assert FLICKER_FLOOR * fit.terms["B"].upper < min(c.adev.min() for c in curves)
    assert 0.3 < fit.chi2_red < 3.0
    # the fitted model is the sum of its terms
    F = term_regressors(fit.tau[0])
    assert np.allclose(fit.avar_model[0], F @ fit.c, rtol=1e-12)


def test_segments_edf_is_greenhalls_for_each_noise_type_asked_again_or_not():
    # the EDF of each segment is remembered by (α, m, N): a refit with other noise types, or
    # another axis with the same segments, must get Greenhall's numbers for what it asks
    import allantools

    rng = np.random.default_rng(7)
    segs = [rng.standard_normal(n) for n in (3000, 1200, 700)]
    first = allan_curve(segs, 0.5)
    for alpha in (0, -2, 2, -1, 0):
        c = first.with_alpha(np.full(first.tau.shape, alpha))
        m = np.rint(c.tau / 0.5).astype(int)
        for j in range(c.tau.size):
            inv = 0.0
            for n_s, w in zip(c.n_phase, c.weights[:, j], strict=True):
                if w > 0:
                    try:
                        e = allantools.edf_greenhall(alpha=alpha, d=2, m=int(m[j]), N=n_s, overlapping=True)
                    except NotImplementedError:
                        e = allantools.edf_greenhall(alpha=1, d=2, m=int(m[j]), N=n_s, overlapping=True)
                    inv += w * w / e
            assert c.edf[j] == 1.0 / inv


def test_increment_gyro_quantisation_is_the_white_phase_term():
    # an integrating gyro that carries its quantisation remainder: angle error uniform in ±q/2,
    # white phase noise Q = q/√12 (IEEE 952 C.1)
    q = 5e-5  # rad
    p = _hold("paper", 1.0, output="increment", quantization_rad=q, bias_instability_deg_per_h=0.0)
    ds = simulate(p, seed=4).to_dataset()
    res = identify_noise(ds, use_star=False)
    fit = res.sources["gyro"].joint
    assert _within(fit.terms["Q"], q / math.sqrt(12), 3.0)
    assert abs(fit.terms["Q"].value / (q / math.sqrt(12)) - 1) < 0.05
    assert abs(fit.terms["N"].value / p.arw - 1) < 0.05


# --- the built-in scenarios' gyro on a hold -----------------------------------------------

@pytest.mark.parametrize("name", ["paper", "fog"])
def test_scenario_arw_and_bias_instability_from_6_hours_on_a_hold(name):
    p = _hold(name, 6.0)
    ds = simulate(p, seed=1).to_dataset()
    res = identify_noise(ds)
    assert res.selected == "gyro"
    src = res.sources["gyro"]
    N = src.joint.terms["N"]
    assert abs(N.value / p.arw - 1) < 0.10 and _within(N, p.arw)
    for f in src.per_axis:
        assert abs(f.terms["N"].value / p.arw - 1) < 0.10
    # the simulator's bias instability is a Gauss-Markov σ (bias_instability_deg_per_h,
    # τ_c 300 s). The Allan fit over 72 correlation times does not resolve it every time: its
    # 2σ interval, or its 2σ upper bound, holds the truth
    gm = src.gm_joint.terms["GM"]
    assert _within(gm, p.bi_sigma) or (not gm.resolved and gm.upper > p.bi_sigma)
    # the maximum likelihood of the three axes (efficient: its σ is the Cramér-Rao bound,
    # 12 % on paper and 8 % on fog from 6 h; over 20 seeds within 10 % 12/20 and 15/20,
    # within 2σ 20/20 each, docs/noise.md) is within 10 % and 3σ for this seed
    ml = src.ml_joint
    assert ml.resolved and abs(ml.sigma.value / p.bi_sigma - 1) < 0.10
    assert abs(ml.sigma.value - p.bi_sigma) < 3 * ml.sigma.sigma
    assert abs(ml.tau_c - 300.0) < 3 * ml.tau_c_sigma
    assert ml.sigma.sigma / p.bi_sigma < {"paper": 0.14, "fog": 0.09}[name]
    doc = noise_report(res)
    arw = doc["sources"]["gyro"]["combined"]["gyro_arw"]
    assert arw["datasheet"]["value"] == pytest.approx(arw["value"] / DEG_PER_SQRT_H, rel=1e-12)
    assert arw["datasheet"]["unit"] == "deg/sqrt(h)"
    block = doc["sources"]["gyro"]["combined"]["bias_instability_gauss_markov"]
    assert block["headline"] == "maximum_likelihood" and block["sigma"]["value"] == ml.sigma.value
    assert block["sigma"]["datasheet"]["value"] == pytest.approx(ml.sigma.value / DEG_PER_H, rel=1e-12)
    assert block["sigma"]["datasheet"]["unit"] == "deg/h"
    assert "allan_fit" in block and block["maximum_likelihood"]["tau_c_s"] == ml.tau_c
    json.dumps(doc, allow_nan=False)


@pytest.mark.parametrize("name", ["paper", "fog"])
def test_scenario_bias_instability_within_10_percent_from_48_hours(name):
    # 10 % on a Gauss-Markov σ needs ~600 correlation times: 48 h (the same sensor model at 1 Hz)
    p = _hold(name, 48.0, rate_hz=1.0)
    ds = simulate(p, seed=1).to_dataset()
    spec, doc = noise_spec_from_dataset(ds, use_star=False)
    res = doc["sources"]["gyro"]["combined"]
    gm = res["bias_instability_gauss_markov"]
    sigma = gm["sigma"]
    assert abs(sigma["value"] / p.bi_sigma - 1) < 0.10
    assert abs(sigma["value"] - p.bi_sigma) < 3 * sigma["sigma"]
    assert sigma["datasheet"]["value"] == pytest.approx(sigma["value"] / DEG_PER_H)
    assert abs(gm["tau_c_s"] / 300.0 - 1) < 0.25
    # the headline is the maximum likelihood; it agrees with the Allan fit, which resolves
    # σ too from 48 h (the two use the same data: their difference is well inside either σ)
    assert gm["headline"] == "maximum_likelihood"
    allan = gm["allan_fit"]["sigma"]
    assert allan["value"] is not None
    assert abs(sigma["value"] - allan["value"]) < 2 * math.hypot(sigma["sigma"], allan["sigma"])
    assert abs(spec.gyro_arw / p.arw - 1) < 0.10
    # what the Gauss-Markov σ implies for the IEEE flicker floor B: 0.929 σ read at the
    # maximum of the deviation, but ~0.75 σ fitted over τ up to ~60 τ_c (the bump is no floor)
    B = res["bias_instability"]
    assert GM_PEAK_RATIO / FLICKER_FLOOR == pytest.approx(0.929, abs=1e-3)
    assert B["value"] is not None and 0.6 < B["value"] / p.bi_sigma < 0.95
    # the RRW an estimator should assume, as the simulator states it in meta.json
    assert abs(spec.gyro_rrw / p.equivalent_rrw - 1) < 0.15


# --- a moving spacecraft ------------------------------------------------------------------

def test_moving_spacecraft_gyro_minus_star_gives_the_arw():
    p = build_params(load_scenario("paper"))
    r = simulate(p, seed=2)
    ds = r.to_dataset()
    res = identify_noise(ds)
    raw, diff = res.sources["gyro"], res.sources["gyro_minus_star"]
    assert res.selected == "gyro_minus_star"
    assert raw.joint.chi2_red > 4.0  # the raw gyro's Allan variance is the manoeuvres
    c_raw, c_diff = raw.curves[0], diff.curves[0]
    k = np.searchsorted(c_raw.tau, 100.0)
    j = np.searchsorted(c_diff.tau, c_raw.tau[k])
    assert c_raw.adev[k] > 30 * c_diff.adev[j]
    N = diff.joint.terms["N"]
    assert abs(N.value / p.arw - 1) < 0.10 and _within(N, p.arw)
    for i in (0, 1):  # the cross-boresight axes alone; z is under the 40″ boresight noise
        assert abs(diff.per_axis[i].terms["N"].value / p.arw - 1) < 0.20
    # what was regressed out is the scale-factor error, and the white phase the star noise
    E = np.array(diff.info["regressed_E"])
    assert np.allclose(np.diag(E), -np.asarray(r.truth_values()["scale_factor_error"]), atol=5e-4)
    assert np.allclose(res.spec.star_sigma, p.star_sigma, rtol=0.10)


# --- the command line ---------------------------------------------------------------------

def test_cli_noise_writes_noise_json_and_allan_png(tmp_path):
    data = tmp_path / "ds"
    r = runner.invoke(app, ["simulate", "paper", "--out", str(data), "--duration", "900", "--seed", "3"])
    assert r.exit_code == 0, r.output
    out = tmp_path / "noise"
    r = runner.invoke(app, ["noise", str(data), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "gyro_arw" in r.output
    doc = json.loads((out / "noise.json").read_text())
    assert doc["selected"] in ("gyro", "gyro_minus_star") and doc["git_revision"]
    for src in ("gyro", "gyro_minus_star"):
        comb = doc["sources"][src]["combined"]
        for key in ("gyro_arw", "bias_instability", "gyro_rrw", "rate_ramp"):
            t = comb[key]
            assert (t["value"] is None) != (t["upper_bound"] is None)
            assert (t["value"] is None) == (t["reason"] is not None)
        assert set(doc["sources"][src]["per_axis"]) == {"x", "y", "z"}
        assert comb["fit"]["tau_range_s"][0] < comb["fit"]["tau_range_s"][1]
        a = doc["sources"][src]["allan"]["x"]
        assert len(a["tau_s"]) == len(a["adev"]) == len(a["edf"]) == len(a["adev_lo68"])
    assert (out / "allan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    N = doc["sources"]["gyro_minus_star"]["combined"]["gyro_arw"]["datasheet"]
    assert abs(N["value"] / 0.15 - 1) < 0.2  # the paper's MEMS gyro: 0.15 °/√h


def test_cli_noise_bad_input_is_one_line_and_exit_2(tmp_path):
    r = runner.invoke(app, ["noise", str(tmp_path / "missing"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert len(r.output.strip().splitlines()) == 1
    # a record too short for any Allan fit: one line naming the dataset
    data = tmp_path / "short"
    assert runner.invoke(app, ["simulate", "paper", "--out", str(data), "--duration", "2"]).exit_code == 0
    r = runner.invoke(app, ["noise", str(data), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "too short" in r.output and str(data) in r.output
    assert "Traceback" not in r.output


def test_a_long_record_is_identified_from_its_leading_span(tmp_path):
    from orbcal.sensors.noise_dataset import leading_span

    ds = simulate(_hold("paper", 0.25), seed=5).to_dataset()  # 900 s
    part = leading_span(ds, 300.0)
    assert part.gyro.t[-1] == 300.0 and part.gyro.t.size == 3001
    assert part.star.t[-1] <= 300.0 and part.star.t.size == np.count_nonzero(ds.star.t <= 300.0)
    np.testing.assert_array_equal(part.gyro.values, ds.gyro.values[:3001])
    np.testing.assert_array_equal(part.star.q_IS, ds.star.q_IS[:part.star.t.size])
    assert leading_span(ds, 900.0) is ds
    spec, doc = noise_spec_from_dataset(ds, max_span_s=300.0, use_star=False)
    alone, doc_alone = noise_spec_from_dataset(part, use_star=False)
    assert doc["span_used_s"] == [0.0, 300.0] and "span_used_s" not in doc_alone
    assert spec.gyro_arw == alone.gyro_arw
