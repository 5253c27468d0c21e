"""``orbcal calibrate`` and ``orbcal filter`` end to end, against the contract and the truth."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from orbcal.cli.app import app

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
BSK = SHARED / "data" / "bsk_public"
runner = CliRunner()
needs_bsk = pytest.mark.skipif(not BSK.exists(), reason="shared/data/bsk_public absent")

CONTRACT_KEYS = ("gyro_bias", "gyro_bias_sigma", "gyro_matrix", "gyro_matrix_sigma", "scale_factor_error",
                 "scale_factor_error_sigma", "misalignment", "misalignment_sigma", "method", "per_method", "data",
                 "orbcal_version")


@pytest.fixture(scope="module")
def bsk_calibration(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal")
    res = runner.invoke(app, ["calibrate", str(BSK), "--out", str(out), "--no-report"])
    assert res.exit_code == 0, res.output
    return out


@needs_bsk
def test_calibration_json_follows_the_contract(bsk_calibration):
    doc = json.loads((bsk_calibration / "calibration.json").read_text())
    for k in CONTRACT_KEYS:
        assert k in doc, k
    assert doc["method"] == "batch"
    assert "batch" in doc["per_method"]
    for name, block in doc["per_method"].items():
        for k in CONTRACT_KEYS[:8]:
            assert np.all(np.isfinite(np.asarray(block[k], float))), (name, k)
    d = doc["data"]
    assert d["gyro_samples"] == 54000 and d["star_samples"] == 27001
    assert d["rejected_gyro_samples"] == 0 and d["span_s"] == pytest.approx(5400, abs=1)
    assert np.allclose(np.diag(doc["misalignment"]), 0.0)


@needs_bsk
def test_batch_on_basilisk_is_within_3_sigma_and_at_the_bound(bsk_calibration, tmp_path):
    """The foreign dataset: every error inside 3σ, σ within 1.2x of the independent bound."""
    bound = subprocess.run([sys.executable, str(SHARED / "tools" / "crlb.py"), str(BSK), "--json"],
                           capture_output=True, text=True, check=True).stdout
    (tmp_path / "crlb.json").write_text(bound)
    out = subprocess.run([sys.executable, str(SHARED / "tools" / "score.py"), str(bsk_calibration / "calibration.json"),
                          str(BSK / "truth.json"), "--nsigma", "3", "--crlb", str(tmp_path / "crlb.json"),
                          "--sigma-ratio", "1.2", "--bias", "3e-6", "--scale", "6e-4", "--mis", "6e-4"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


@needs_bsk
def test_filter_with_the_calibration_tracks_the_truth(bsk_calibration, tmp_path):
    res = runner.invoke(app, ["filter", str(BSK), "--calibration", str(bsk_calibration / "calibration.json"),
                              "--out", str(tmp_path / "f")])
    assert res.exit_code == 0, res.output
    import pyarrow.csv as pc

    from orbcal.attitude.quaternion import attitude_error, qconj, qmul
    from orbcal.telemetry.reader import read_dataset

    f = pc.read_csv(tmp_path / "f" / "filter.csv")
    q = np.column_stack([f[c].to_numpy() for c in ("q0", "q1", "q2", "q3")])
    t = f["t"].to_numpy()
    ds = read_dataset(BSK)
    tr = ds.truth
    # the filter's body frame is the star tracker's realisation of it: q_IS,true ⊗ conj(q_BS)
    q_true = qmul(tr.q_IB, qmul(tr.q_BS_actual, qconj(ds.q_BS)))
    idx = np.searchsorted(tr.t, t)
    err = attitude_error(q_true[idx], q)
    sig = np.column_stack([f[c].to_numpy() for c in ("sig_thx", "sig_thy", "sig_thz")])
    late = t > 600
    z = np.sqrt(np.mean((err[late] / sig[late]) ** 2, axis=0))
    assert np.all(z < 1.5) and np.all(z > 0.5)  # consistent with its own σ


def _copy_bsk(tmp_path):
    d = tmp_path / "ds"
    shutil.copytree(BSK, d)
    return d


@needs_bsk
@pytest.mark.parametrize("damage, needle", [
    (lambda d: (d / "star.csv").unlink(), "star"),
    (lambda d: (d / "gyro.csv").write_text("t,wx,wy,wz\n"), "gyro.csv"),
    (lambda d: (d / "meta.json").write_text("{not json"), "meta.json"),
    (lambda d: (d / "gyro.csv").write_bytes(b"\x00\x01\x02garbage\xff"), "gyro.csv"),
])
def test_damaged_datasets_exit_2_with_one_line(tmp_path, damage, needle):
    d = _copy_bsk(tmp_path)
    damage(d)
    res = runner.invoke(app, ["calibrate", str(d), "--out", str(tmp_path / "out"), "--no-report"])
    assert res.exit_code == 2, res.output
    msg = res.stderr.strip()
    assert needle in msg and "\n" not in msg and "Traceback" not in msg


@needs_bsk
def test_unknown_method_and_missing_dataset_exit_2(tmp_path):
    res = runner.invoke(app, ["calibrate", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    res = runner.invoke(app, ["calibrate", str(BSK), "--out", str(tmp_path / "o"), "--method", "magic"])
    assert res.exit_code == 2 and "--method" in res.stderr


@needs_bsk
def test_bad_calibration_file_exits_2(tmp_path):
    (tmp_path / "c.json").write_text(json.dumps({"gyro_bias": [1, 2]}))
    res = runner.invoke(app, ["filter", str(BSK), "--calibration", str(tmp_path / "c.json"), "--out", str(tmp_path)])
    assert res.exit_code == 2 and "gyro_bias" in res.stderr


HOLDS_AND_ONE_SLOW_SLEW = """
name = "holds"
[gyro]
arw_deg_per_sqrt_h = 0.15
bias_rad_s = [1e-4, 2e-4, -1.5e-4]
scale_factor_error = [-0.005, -0.002, -0.004]
[star_tracker]
noise_cross_arcsec = 5.0
noise_boresight_arcsec = 40.0
[[manoeuvres]]
type = "hold"
duration_s = 600.0
[[manoeuvres]]
type = "rotate"
axis_B = [1.0, 0.0, 0.0]
angle_deg = 20.0
rate_deg_s = 0.2
accel_deg_s2 = 0.02
hold_after_s = 600.0
"""


def test_data_that_cannot_determine_M_give_large_sigma_and_warnings(tmp_path):
    """Holds and one slow slew: the bias comes out right; the columns of M that no rotation
    excites keep their prior σ with a warning; the bound says null for them; every error
    inside 3σ."""
    (tmp_path / "s.toml").write_text(HOLDS_AND_ONE_SLOW_SLEW)
    assert runner.invoke(app, ["simulate", str(tmp_path / "s.toml"), "--out", str(tmp_path / "d")]).exit_code == 0
    res = runner.invoke(app, ["calibrate", str(tmp_path / "d"), "--out", str(tmp_path / "c"), "--no-report"])
    assert res.exit_code == 0, res.output
    assert "hardly determine" in res.output
    doc = json.loads((tmp_path / "c" / "calibration.json").read_text())
    truth = json.loads((tmp_path / "d" / "truth.json").read_text())
    assert doc["crlb"]["gyro_matrix_sigma"][0][1] is None  # no rotation about y: column 1 unknown
    for name in ("batch", "ekf"):
        blk = doc["per_method"][name]
        eb = np.abs(np.subtract(blk["gyro_bias"], truth["gyro_bias"]))
        assert np.all(eb < 3 * np.asarray(blk["gyro_bias_sigma"])) and np.all(eb < 3e-6)
        eM = np.abs(np.subtract(blk["gyro_matrix"], truth["gyro_matrix"]))
        sM = np.asarray(blk["gyro_matrix_sigma"])
        assert np.all(eM < 3 * sM)
        assert sM[0, 1] > 0.02  # prior-limited, not overconfident
    # the paper's geometric method reports the columns no rotation excites as not determined
    # (zero with the "not determined" σ and a warning), never a wild value
    pap = doc["per_method"]["paper"]
    for j in (1, 2):
        assert pap["misalignment"][0][j] == 0.0 and pap["misalignment_sigma"][0][j] == pytest.approx(0.1)
        assert any(f"column {j} of δΨ not determined" in w for w in pap["warnings"])


def test_stated_star_latency_is_removed_once_end_to_end(tmp_path):
    """A star tracker whose time tags are 0.5 s late, with ``star_latency_s = 0.5`` stated:
    every method, the bound and the filter give what the on-time tags give. (The reader
    shifts the tags to the measurement instants; the estimators once shifted them again.)"""
    import pyarrow as pa
    import pyarrow.csv as pc

    on_time, late = tmp_path / "on_time", tmp_path / "late"
    assert runner.invoke(app, ["simulate", "paper", "--out", str(on_time)]).exit_code == 0
    shutil.copytree(on_time, late)
    star = pc.read_csv(late / "star.csv")
    star = star.set_column(0, "t", pa.compute.add(star["t"], 0.5))
    pc.write_csv(star, late / "star.csv")
    meta = json.loads((late / "meta.json").read_text())
    meta["star_latency_s"] = 0.5
    (late / "meta.json").write_text(json.dumps(meta))
    docs, filt = [], []
    for d in (on_time, late):
        res = runner.invoke(app, ["calibrate", str(d), "--out", str(d / "cal"), "--no-report"])
        assert res.exit_code == 0, res.output
        docs.append(json.loads((d / "cal" / "calibration.json").read_text()))
        res = runner.invoke(app, ["filter", str(d), "--out", str(d / "f")])
        assert res.exit_code == 0, res.output
        filt.append(pc.read_csv(d / "f" / "filter.csv"))
    ref, got = docs
    for name in ("batch", "paper", "ekf"):
        a, b = ref["per_method"][name], got["per_method"][name]
        np.testing.assert_allclose(b["gyro_bias"], a["gyro_bias"], rtol=0, atol=1e-3 * min(a["gyro_bias_sigma"]))
        np.testing.assert_allclose(b["gyro_matrix"], a["gyro_matrix"], rtol=0,
                                   atol=1e-3 * np.min(a["gyro_matrix_sigma"]))
    np.testing.assert_allclose(got["crlb"]["gyro_bias_sigma"], ref["crlb"]["gyro_bias_sigma"], rtol=1e-6)
    t = filt[0]["t"].to_numpy()
    settled = t > 600.0  # after the filter's start-up
    for c in ("q0", "q1", "q2", "q3", "bx", "by", "bz"):
        np.testing.assert_allclose(filt[1][c].to_numpy()[settled], filt[0][c].to_numpy()[settled], rtol=0, atol=1e-9)
