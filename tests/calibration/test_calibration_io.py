"""``read_calibration`` on hostile files: every one a one-line CalibrationFileError (exit 2)."""

import json

import numpy as np
import pytest

from orbcal.calibration.io import calibration_document, read_calibration, write_calibration
from orbcal.calibration.result import CalibrationResult
from orbcal.errors import CalibrationFileError


def _file(tmp_path, edit=None):
    cov = np.diag(np.r_[np.full(3, 1e-6), np.full(9, 1e-4)] ** 2)
    r = CalibrationResult("batch", np.array([1e-4, 0.0, -1e-4]), np.eye(3), cov, np.eye(3))
    e = CalibrationResult("ekf", np.array([1e-4, 0.0, -1e-4]), np.eye(3), cov, np.eye(3))
    doc = calibration_document({"batch": r, "ekf": e}, "batch", {})
    if edit:
        edit(doc)
    return write_calibration(tmp_path / "calibration.json", doc)


def test_a_good_file_reads_back(tmp_path):
    cal = read_calibration(_file(tmp_path), "ekf")
    assert cal.method == "ekf" and cal.covariance[0, 0] == pytest.approx(1e-12)


def _negative_diagonal(doc):
    doc["per_method"]["ekf"]["covariance"][0][0] = -1e-12


def _asymmetric(doc):
    doc["per_method"]["ekf"]["covariance"][0][1] = 1e-9


def _indefinite(doc):  # diagonal fine, correlation above 1
    doc["per_method"]["ekf"]["covariance"][0][1] = doc["per_method"]["ekf"]["covariance"][1][0] = 1e-11


def _negative_sigma(doc):
    del doc["per_method"]["ekf"]["covariance"]
    doc["per_method"]["ekf"]["gyro_bias_sigma"] = [-1e-6, 1e-6, 1e-6]


def _per_method_text(doc):
    doc["per_method"] = "ekf"


@pytest.mark.parametrize("edit, needle", [
    (_negative_diagonal, "'covariance'"), (_asymmetric, "'covariance'"), (_indefinite, "'covariance'"),
    (_negative_sigma, "'gyro_bias_sigma'"), (_per_method_text, "'per_method'"),
])
def test_damaged_blocks_are_rejected_naming_the_key(tmp_path, edit, needle):
    with pytest.raises(CalibrationFileError) as info:
        read_calibration(_file(tmp_path, edit), "ekf")
    msg = str(info.value)
    assert needle in msg and "calibration.json" in msg and "\n" not in msg


def test_a_folder_is_rejected_not_an_internal_error(tmp_path):
    with pytest.raises(CalibrationFileError, match="cannot read"):
        read_calibration(tmp_path)


def test_the_headline_keeps_its_full_covariance(tmp_path):
    # the top level holds only the σ; the headline's block under per_method the covariance
    # with its correlations, which reading the headline once dropped
    def correlate(doc):
        for blk in doc["per_method"].values():
            blk["covariance"][0][1] = blk["covariance"][1][0] = 0.5e-12
    cal = read_calibration(_file(tmp_path, correlate))
    assert cal.method == "batch" and cal.covariance[0, 1] == pytest.approx(0.5e-12)


def test_the_written_file_is_json(tmp_path):
    assert json.loads(_file(tmp_path).read_text())["method"] == "batch"
