"""``orbcal calibrate`` on a unit of four single-axis gyros with two tracker heads (the
``redundant`` built-in): checked, calibrated per gyro, tabulated; a unit's mistake is named."""

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest
from typer.testing import CliRunner

from orbcal.cli.app import app

runner = CliRunner()


@pytest.fixture(scope="module")
def redundant(tmp_path_factory):
    d = tmp_path_factory.mktemp("redundant") / "ds"
    res = runner.invoke(app, ["simulate", "redundant", "--out", str(d), "--seed", "3"])
    assert res.exit_code == 0, res.output
    return d


def test_a_unit_is_calibrated_per_gyro_and_tabulated(redundant, tmp_path):
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", str(redundant), "--out", str(out), "--no-report", "--no-compare"])
    assert res.exit_code == 0, res.output
    assert "least-squares three-axis rate" in res.output  # how the unit was checked
    for label in ("b_4 (°/h)", "δk_4 (ppm)", "axis_4 v (″)", "head"):
        assert label in res.output
    doc = json.loads((out / "calibration.json").read_text())
    truth = json.loads((redundant / "truth.json").read_text())
    assert len(doc["gyro_bias"]) == 4 and np.shape(doc["axis_error"]) == (4, 2) and "misalignment" not in doc
    z = (np.asarray(doc["gyro_bias"]) - np.asarray(truth["gyro_bias"])) / np.asarray(doc["gyro_bias_sigma"])
    assert np.all(np.abs(z) < 3), z


def test_a_unit_in_deg_per_s_is_named(redundant, tmp_path):
    d = tmp_path / "ds"
    d.mkdir()
    for f in redundant.iterdir():
        (d / f.name).write_bytes(f.read_bytes())
    tab = pacsv.read_csv(d / "gyro.csv")
    cols = {c: tab[c].to_numpy(zero_copy_only=False) for c in tab.column_names}
    for c in cols:
        if c.startswith("w"):
            cols[c] = np.rad2deg(cols[c])
    pacsv.write_csv(pa.table(cols), d / "gyro.csv")
    res = runner.invoke(app, ["calibrate", str(d), "--out", str(tmp_path / "cal"), "--no-report"])
    assert res.exit_code == 2, res.output
    assert "deg/s" in res.output.strip().splitlines()[-1]


# the calibration EKF on the unit ---------------------------------------------------------------

def test_the_ekf_calibrates_the_unit_per_the_contract(redundant, tmp_path):
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", str(redundant), "--out", str(out), "--method", "ekf", "--estimate-latency",
                              "--no-report", "--no-compare"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "calibration.json").read_text())
    truth = json.loads((redundant / "truth.json").read_text())
    assert doc["method"] == "ekf" and list(doc["per_method"]) == ["ekf"]
    assert len(doc["gyro_bias"]) == 4 and np.shape(doc["gyro_matrix"]) == (4, 3) and "misalignment" not in doc
    assert np.shape(doc["axis_error"]) == (4, 2) and np.shape(doc["axis_error_sigma"]) == (4, 2)
    assert len(doc["scale_factor_error"]) == 4 and len(doc["scale_factor_error_sigma"]) == 4
    (head,) = doc["star_heads"]
    assert doc["star_heads"][head]["star_samples"] > 0 and len(doc["star_heads"][head]["relative_alignment_error"]) == 3
    z_tau = (doc["star_latency_s"] - truth["star_latency_s"]) / doc["star_latency_s_sigma"]
    assert abs(z_tau) < 3 and doc["star_latency_s_sigma"] < 3e-3
    z_a = ((np.asarray(doc["star_heads"][head]["relative_alignment_error"])
            - np.asarray(truth["star_heads"][head]["relative_alignment_error"]))
           / np.asarray(doc["star_heads"][head]["relative_alignment_error_sigma"]))
    assert np.all(np.abs(z_a) < 3), z_a
    und = np.asarray(doc["gyro_matrix_sigma"]) > 0.1 * 0.05  # the one rule: left to the prior (M[1,2], said)
    assert und.sum() == 1 and und[1, 2]
    for key in ("gyro_bias", "gyro_matrix", "scale_factor_error"):
        z = (np.asarray(doc[key]) - np.asarray(truth[key])) / np.asarray(doc[key + "_sigma"])
        if key == "gyro_matrix":
            z = z[~und]
        assert np.all(np.abs(z) < 3), (key, z)


def test_the_unit_ekf_is_compared_with_the_batch(redundant, tmp_path):
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", str(redundant), "--out", str(out), "--no-report"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "calibration.json").read_text())
    assert "ekf" in doc["per_method"] and doc["method"] == "batch"
    assert not any("not run: ekf" in w for w in doc.get("warnings", []))
    b, e = doc["per_method"]["batch"], doc["per_method"]["ekf"]
    d = (np.asarray(e["gyro_bias"]) - np.asarray(b["gyro_bias"])) / np.asarray(e["gyro_bias_sigma"])
    assert np.all(np.abs(d) < 3), d


# the paper's methods as the headline, the report of per-gyro levels, the filter on the unit ----

def test_the_paper_methods_as_the_headline_of_a_unit(redundant, tmp_path):
    """Their virtual triad heads the file (3 values, as they can give no more) with no bound of
    its own; the unit's methods stay under per_method (exit 1 before: the bound's IndexError)."""
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", str(redundant), "--out", str(out), "--method", "paper", "--no-report"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "calibration.json").read_text())
    assert doc["method"] == "paper" and len(doc["gyro_bias"]) == 3 and doc.get("crlb") is None
    assert len(doc["per_method"]["batch"]["gyro_bias"]) == 4
    assert any("virtual triad" in w for w in doc["warnings"])


SIX = Path(__file__).resolve().parents[2] / "examples" / "units" / "six_gyro.toml"


@pytest.mark.skipif(not SIX.is_file(), reason="examples/units/six_gyro.toml absent")
def test_a_unit_with_per_gyro_noise_gets_its_report_and_filter(tmp_path):
    """Six gyros, each its own ARW (the report's sensor table raised on it: exit 1), then
    ``orbcal filter`` with that calibration (it raised on an N×3 calibration: exit 1)."""
    ds, out = tmp_path / "six", tmp_path / "cal"
    assert runner.invoke(app, ["simulate", str(SIX), "--out", str(ds)]).exit_code == 0
    res = runner.invoke(app, ["calibrate", str(ds), "--out", str(out), "--no-compare"])
    assert res.exit_code == 0, res.output
    html = (out / "report.html").read_text()
    assert "°/√h per gyro" in html and "gyro 6 sensing axis in B" in html
    res = runner.invoke(app, ["filter", str(ds), "--calibration", str(out / "calibration.json"), "--out",
                              str(tmp_path / "f")])
    assert res.exit_code == 0, res.output
    rows = pacsv.read_csv(tmp_path / "f" / "filter.csv")
    assert rows.num_rows > 1000 and "(0 rejected" in res.output
