"""``orbcal plan`` for a unit of N gyros, several tracker heads and a latency (the ``redundant``
built-in): the per-gyro table, the heads, τ, what is undetermined by name, and the numbers
against the bound computed independently on the simulated flight."""

import json
import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

import orbcal
from orbcal.attitude.quaternion import dcm_from_quat
from orbcal.calibration.joint.unit_bound import unit_bound
from orbcal.calibration.result import per_gyro_errors
from orbcal.cli.app import app
from orbcal.units import ARCSEC, DEG_PER_H, PPM

runner = CliRunner()


def _plan(*args):
    return runner.invoke(app, ["plan", *args], env={"COLUMNS": "200"})


def _flat(text):
    return " ".join(text.split())


@pytest.fixture(scope="module")
def truth_bound():
    """unit_bound on the simulated redundant built-in along its true rates and true M (seed 1)."""
    ds = orbcal.simulate(orbcal.load_scenario("redundant"), seed=1)
    T = ds.truth
    w_B = np.column_stack([np.interp(ds.gyro.t, T.t, T.omega_B[:, k]) for k in range(3)])
    b = unit_bound(ds, T.gyro_matrix, w_B @ dcm_from_quat(T.q_BS_actual), estimate_latency=True)
    cov_M = np.where(np.isfinite(b.cov), b.cov, 0.0)[4:16, 4:16]
    _, _, s_sk, s_ax = per_gyro_errors(T.gyro_matrix, ds.nominal_M, cov_M)
    return b, s_sk, s_ax


def test_evaluate_a_unit_per_gyro_heads_latency_and_json(tmp_path, truth_bound):
    js = tmp_path / "bound.json"
    res = _plan("--evaluate", "redundant", "--outages", "--json", str(js))
    assert res.exit_code == 0, res.output
    out = _flat(res.output)
    for text in ("predicted 1σ per gyro", "bias °/h", "δk ppm", "axis error u ″", "axis error v ″", "fails at s",
                 "head alignment 1σ", "latency τ (stated 50 ms): 1σ 1.49 ms",
                 "not determined by this plan (bound near the planning prior): gyro 2 scale factor and axis "
                 "error u (M[1,2])", "gyro 2's scale factor and axis error u are not determined by this plan (it "
                 "fails during the plan, at 2160 s)"):
        assert text in out, text
    doc = json.loads(js.read_text())
    gy = doc["gyros"]
    assert [g["gyro"] for g in gy] == [1, 2, 3, 4] and [g["determined"] for g in gy] == [True, False, True, True]
    assert gy[1]["failure_time_s"] == 2160.0 and gy[1]["scale_factor_ppm"] is None
    assert gy[1]["axis_error_arcsec"][0] is None and gy[1]["not_determined"] == "scale factor and axis error u"
    assert gy[1]["bias_deg_h"] is not None
    assert doc["not_determined"] == ["M[1,2]"]
    # the numbers against the bound on the simulated closed-loop flight (computed independently)
    b, s_sk, s_ax = truth_bound
    ok = [0, 2, 3]
    np.testing.assert_allclose([g["bias_deg_h"] for g in gy], b.sigma[:4] / DEG_PER_H, rtol=0.03)
    np.testing.assert_allclose([gy[i]["scale_factor_ppm"] for i in ok], s_sk[ok] / PPM, rtol=0.03)
    np.testing.assert_allclose([gy[i]["axis_error_arcsec"] for i in ok], s_ax[ok] / ARCSEC, rtol=0.03)
    assert gy[1]["axis_error_arcsec"][1] == pytest.approx(s_ax[1, 1] / ARCSEC, rel=0.03)  # gyro 2's v: determined
    np.testing.assert_allclose(doc["star_heads"]["2"]["relative_alignment_arcsec"],
                               [b.sigma_of(f"alpha_2_{a}") / ARCSEC for a in "xyz"], rtol=0.03)
    assert doc["latency_ms"] == pytest.approx(1e3 * b.sigma_of("tau"), rel=0.03)


def test_the_default_plan_of_a_unit_with_a_latency_has_rate_steps(tmp_path):
    out = tmp_path / "plan.toml"
    res = _plan("--scenario", "redundant", "--out", str(out))
    assert res.exit_code == 0, res.output
    assert "after each axis's ±360° pair a +90°, −90° reversal" in _flat(res.output)
    doc = tomllib.loads(out.read_text())
    info = doc["calibration_plan"]
    assert info["latency_steps"] is True
    ps = info["predicted_sigma"]
    assert len(ps["bias_deg_h"]) == len(ps["scale_factor_ppm"]) == 4
    assert np.shape(ps["axis_error_arcsec"]) == (4, 2) and list(ps["relative_alignment_arcsec"]) == ["2"]
    assert sum(m["type"] == "rotate" for m in doc["manoeuvres"]) == 12
    off = tmp_path / "off.toml"
    res = _plan("--scenario", "redundant", "--out", str(off), "--no-latency-steps")
    assert res.exit_code == 0, res.output
    d_off = tomllib.loads(off.read_text())
    assert "latency_steps" not in d_off["calibration_plan"]
    assert sum(m["type"] == "rotate" for m in d_off["manoeuvres"]) == 6
    assert d_off["calibration_plan"]["predicted_sigma"]["latency_ms"] > ps["latency_ms"]


def test_a_plan_without_rate_changes_names_the_latency_and_the_gyros(tmp_path):
    frag = tmp_path / "hold.toml"
    frag.write_text('[[manoeuvres]]\ntype = "hold"\nduration_s = 600.0\n', encoding="utf-8")
    res = _plan("--evaluate", str(frag), "--scenario", "redundant")
    assert res.exit_code == 0, res.output
    out = _flat(res.output)
    assert "latency τ (stated 50 ms): 1σ not determined" in out
    nd = out.split("not determined by this plan (bound near the planning prior): ")[1].split(" note:")[0]
    assert nd.startswith("gyro 1 scale factor and both axis errors (M[0,0], M[0,1], M[0,2])")
    assert nd.endswith("latency τ (tau)")
    assert "the latency τ is not determined: it shows only at changes of rate" in out


def test_the_latency_requirement_is_bad_input_without_a_latency_or_optimise():
    res = _plan("--require-latency", "1")
    assert res.exit_code == 2 and "--require-*: only with --optimise" in res.output
    res = _plan("--optimise", "--require-latency", "1")  # the paper scenario declares no latency
    assert res.exit_code == 2 and "--require-latency: the scenario declares no star-tracker latency" in res.output
    assert "Traceback" not in res.output
