"""``orbcal calibrate`` on the mistakes a new user makes (issue 8): each named in one line
with the key that fixes it (exit 2), before anything is estimated; ``--no-checks`` goes on,
and a result that rejects most star samples is still never written."""

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest
from typer.testing import CliRunner

from orbcal.cli.app import app

BSK = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "bsk_public"
runner = CliRunner()
pytestmark = pytest.mark.skipif(not BSK.exists(), reason="shared/data/bsk_public absent")


def _edit(tmp_path, gyro=None, star=None, meta=None):
    d = tmp_path / "ds"
    shutil.copytree(BSK, d)
    for name, fn in (("gyro.csv", gyro), ("star.csv", star)):
        if fn is not None:
            tab = pacsv.read_csv(d / name)
            cols = fn({c: tab[c].to_numpy() for c in tab.column_names})
            pacsv.write_csv(pa.table(cols), d / name)
    if meta is not None:
        m = json.loads((d / "meta.json").read_text())
        m.update(meta)
        (d / "meta.json").write_text(json.dumps(m))
    return d


def _deg(c):
    return {**c, **{k: np.rad2deg(c[k]) for k in ("wx", "wy", "wz")}}


MISTAKES = {
    "deg/s": (dict(gyro=_deg), ("57.", "deg/s", 'unit = "deg/s"')),
    "scalar last": (dict(star=lambda c: {**c, "q0": c["q1"], "q1": c["q2"], "q2": c["q3"], "q3": c["q0"]}),
                    ("scalar_last",)),
    "conjugate": (dict(star=lambda c: {**c, "q1": -c["q1"], "q2": -c["q2"], "q3": -c["q3"]}), ('gives = "q_SI"',)),
    "x and y swapped": (dict(gyro=lambda c: {**c, "wx": c["wy"], "wy": c["wx"]}), ("gyro x reads +y",)),
    "star 0.5 s late": (dict(star=lambda c: {**c, "t": c["t"] + 0.5}), ("late", "star_latency_s = 0.")),
}


@pytest.mark.parametrize("mistake", list(MISTAKES))
def test_a_mistake_is_named_in_one_line_and_nothing_is_written(tmp_path, mistake):
    edits, words = MISTAKES[mistake]
    d = _edit(tmp_path, **edits)
    res = runner.invoke(app, ["calibrate", str(d), "--out", str(tmp_path / "cal"), "--no-report"])
    assert res.exit_code == 2, res.output
    line = res.output.strip().splitlines()[-1]
    assert line.startswith("orbcal: error: ") and "--no-checks" in line
    for w in words:
        assert w in line, line
    assert not (tmp_path / "cal" / "calibration.json").exists()


def test_the_stated_latency_fixes_a_late_star_stream(tmp_path):
    d = _edit(tmp_path, star=lambda c: {**c, "t": c["t"] + 0.5}, meta={"star_latency_s": 0.5})
    res = runner.invoke(app, ["calibrate", str(d), "--out", str(tmp_path / "cal"), "--no-report", "--no-compare"])
    assert res.exit_code == 0, res.output


def test_without_checks_a_result_that_rejects_most_star_samples_is_refused(tmp_path):
    d = _edit(tmp_path, gyro=_deg)
    res = runner.invoke(app, ["calibrate", str(d), "--out", str(tmp_path / "cal"), "--no-report", "--no-compare",
                              "--no-checks"])
    assert res.exit_code == 2, res.output
    line = res.output.strip().splitlines()[-1]
    assert "no calibration written" in line and ("star samples rejected" in line or "did not converge" in line)
    assert not (tmp_path / "cal" / "calibration.json").exists()


def test_a_silent_meta_json_gets_the_identified_gyro_noise_and_says_so(tmp_path):
    d = _edit(tmp_path)
    m = json.loads((d / "meta.json").read_text())
    del m["gyro_arw"], m["gyro_rrw"]
    (d / "meta.json").write_text(json.dumps(m))
    res = runner.invoke(app, ["calibrate", str(d), "--out", str(tmp_path / "cal"), "--no-compare"])
    assert res.exit_code == 0, res.output
    assert "identified from the data by the Allan deviation" in res.output
    page = (tmp_path / "cal" / "report.html").read_text()  # with the identification's Allan figure
    assert '<figure id="allan">' in page and (tmp_path / "cal" / "figures" / "fig10_allan.png").exists()
    doc = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert "gyro_arw" in doc["noise_identification"]
    truth = json.loads((d / "truth.json").read_text())
    err = np.abs(np.asarray(doc["gyro_bias"]) - np.asarray(truth["gyro_bias"]))
    assert np.all(err <= 3 * np.asarray(doc["gyro_bias_sigma"])), err
