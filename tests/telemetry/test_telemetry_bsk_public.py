"""A foreign dataset (Basilisk 2.12.1, shared/data/bsk_public) read by orbcal."""

from pathlib import Path

import numpy as np
import pytest

from orbcal.attitude import qmul
from orbcal.telemetry.reader import read_dataset

BSK = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "bsk_public"
pytestmark = pytest.mark.skipif(not (BSK / "gyro.csv").is_file(), reason="shared/data/bsk_public absent")


@pytest.fixture(scope="module")
def bsk():
    return read_dataset(BSK)


def test_counts(bsk):
    assert bsk.data_summary()["gyro_samples"] == 54000
    assert bsk.data_summary()["star_samples"] == 27001
    assert bsk.rejected_gyro_samples == 0 and bsk.rejected_star_samples == 0
    # Basilisk's first star sample (t = 0) precedes its first gyro sample (t = 0.1 s): kept, said
    assert bsk.warnings == ("star.csv: 1 sample outside the gyro record (1 before t = 0.1 s, 0 after t = 5400 s): "
                            "kept in the dataset, not used by the estimators",)
    assert bsk.gyro.kind == "rate"
    assert bsk.span_s == pytest.approx(5400.0 - 0.1, abs=1e-9)


def test_star_quaternions_unit_and_sign_continuous(bsk):
    q = bsk.star.q_IS
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0.99)  # 0.2 s apart at < 1 °/s
    raw = np.loadtxt(BSK / "star.csv", delimiter=",", skiprows=1, usecols=(1, 2, 3, 4))
    flips = np.count_nonzero(np.einsum("ij,ij->i", raw[1:], raw[:-1]) < 0)
    assert flips > 0  # the file does flip signs, and the reader undid them
    assert np.allclose(np.abs(np.einsum("ij,ij->i", q, raw)), 1.0, rtol=0, atol=1e-12)


def test_meta_mounting_and_specs(bsk):
    # the boresight is tilted 45° about body x
    assert np.allclose(bsk.q_BS, [np.cos(np.pi / 8), np.sin(np.pi / 8), 0, 0], rtol=0, atol=1e-15)
    assert np.array_equal(bsk.q_BG, [1, 0, 0, 0])
    assert bsk.spec.gyro_arw == 4e-5
    assert np.allclose(bsk.spec.star_sigma, np.array([6, 6, 45]) * np.pi / 180 / 3600, rtol=1e-12)


def test_truth_agrees_with_star_tracker(bsk):
    """q_IS from star.csv is q_IB (truth) ⊗ q_BS_actual within a few star σ."""
    tr = bsk.truth
    idx = np.searchsorted(tr.t, bsk.star.t)
    assert np.array_equal(tr.t[idx], bsk.star.t)  # the star times are on the truth grid
    q_IS_true = qmul(tr.q_IB[idx], np.broadcast_to(tr.q_BS_actual, (len(idx), 4)))
    dq = qmul(q_IS_true * np.array([1, -1, -1, -1]), bsk.star.q_IS)
    angle = 2 * np.abs(dq[:, 1:]) / np.abs(dq[:, :1])
    assert np.median(angle[:, 2]) < 5 * bsk.spec.star_sigma[2]
    assert np.median(angle[:, 0]) < 5 * bsk.spec.star_sigma[0]
