"""AEM 2.0 writer -> reader round trip, ``star.aem`` in a dataset folder, ``orbcal filter --aem``."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from orbcal.attitude.quaternion import qmul, quat_exp
from orbcal.errors import DatasetError
from orbcal.telemetry import read_dataset, write_dataset
from orbcal.telemetry.aem import read_aem, write_aem

US = 1e-6  # s
runner = CliRunner()


@pytest.mark.parametrize("ts", ["UTC", "TAI", "TT", "GPS"])
def test_round_trip_to_1e_12_and_1_us(tmp_path, ts):
    """Irregular times across the 2016-12-31 leap second (for UTC), random attitudes."""
    rng = np.random.default_rng(11)
    t = np.cumsum(rng.uniform(0.01, 0.4, 2000)) - 100.0  # 23:56:20 .. 00:04:40
    q_IB = Rotation.random(len(t), random_state=rng).as_quat(scalar_first=True)
    epoch = "2016-12-31T23:58:00"
    path = write_aem(tmp_path / "q.aem", t, q_IB, epoch=epoch, time_system=ts, creation_date="2024-01-01T00:00:00")
    d = read_aem(path, epoch=epoch, time_system=ts)
    assert d.version == "2.0" and d.segments[0].time_system == ts
    assert np.max(np.abs(d.t - t)) < US
    assert np.max(np.abs(d.t - t)) < 1e-8  # 9 decimals of the second: ns tags
    dots = np.sum(d.q_IS * q_IB, axis=1)
    assert np.all(d.q_IS[:, 0] >= 0)  # written with QC >= 0 (504.0-B-1 3.2.5.3.1)
    np.testing.assert_allclose(d.q_IS * np.sign(dots)[:, None], q_IB, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(d.q_IS, np.where(q_IB[:, :1] < 0, -q_IB, q_IB))  # shortest exact text
    text = path.read_text()
    for key in ("CCSDS_AEM_VERS = 2.0", "CREATION_DATE  = 2024-01-01T00:00:00", "ORIGINATOR     = ORBCAL",
                "OBJECT_NAME", "OBJECT_ID", "REF_FRAME_A    = EME2000", "REF_FRAME_B    = SC_BODY_1",
                f"TIME_SYSTEM    = {ts}", "START_TIME", "STOP_TIME", "ATTITUDE_TYPE  = QUATERNION"):
        assert key in text, key
    if ts == "UTC":
        assert "2016-12-31T23:59:60." in text  # the leap second is written as such


def test_round_trip_with_the_default_epoch(tmp_path):
    t = np.array([0.0, 0.5, 1.0])
    q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    path = write_aem(tmp_path / "q.aem", t, q)
    assert "COMMENT t = 0 is 2000-01-01T12:00:00 UTC (no epoch given" in path.read_text()
    np.testing.assert_allclose(read_aem(path).t, t, atol=US)


@pytest.mark.parametrize("kw, fragment", [
    ({"t": [1.0, 0.5]}, "strictly increasing"), ({"q_IB": [[0.0] * 4] * 2}, "non-zero"),
    ({"time_system": "UT1"}, "time_system"), ({"epoch": "noon"}, "noon"), ({"object_name": "A\nB"}, "one"),
])
def test_writer_refuses_bad_arguments(tmp_path, kw, fragment):
    args = {"t": [0.0, 1.0], "q_IB": [[1.0, 0, 0, 0]] * 2} | kw
    with pytest.raises(ValueError, match=fragment):
        write_aem(tmp_path / "x.aem", args.pop("t"), args.pop("q_IB"), **args)


# --- a dataset folder with star.aem instead of star.csv -----------------------------------------

EPOCH = "2016-12-31T23:59:00"  # the data cross the leap second


def _twin_datasets(tmp_path, meta_extra=None):
    """The same telemetry twice: star.csv and star.aem (6 segments, the tracker frame named)."""
    rng = np.random.default_rng(5)
    w_B = np.array([0.01, -0.02, 0.015])  # rad/s, constant
    t_g = np.arange(0.0, 120.0 + 1e-9, 0.1)
    t_s = np.arange(0.05, 120.0, 0.2)  # between the gyro samples
    q0 = Rotation.random(random_state=rng).as_quat(scalar_first=True)
    q_IS = qmul(q0, quat_exp(t_s[:, None] * w_B))  # q_BS identity: S = B
    noise = rng.normal(scale=2e-5, size=(len(t_s), 3))
    q_IS = qmul(q_IS, quat_exp(noise))
    omega_G = w_B + rng.normal(scale=1e-4, size=(len(t_g), 3))
    meta = {"epoch": EPOCH, "star_sigma": [2e-5, 2e-5, 2e-5], "gyro_arw": 3e-5} | (meta_extra or {})
    csv = write_dataset(tmp_path / "csv", gyro_t=t_g, omega_G=omega_G, star_t=t_s, q_IS=q_IS, meta=meta)
    aem = write_dataset(tmp_path / "aem", gyro_t=t_g, omega_G=omega_G, star_t=t_s, q_IS=q_IS, meta=meta)
    (aem / "star.csv").unlink()
    ts = meta.get("time_system", "UTC")
    text = []
    for k in range(6):  # segments of 100 samples; segment k+1 starts at segment k's last epoch
        sel = slice(100 * k, 100 * k + 101)
        part = write_aem(tmp_path / f"seg{k}.aem", t_s[sel], q_IS[sel], epoch=EPOCH, time_system=ts,
                         ref_frame_b="STARTRACKER_1").read_text()
        text.append(part if k == 0 else part[part.index("META_START"):])
    (aem / "star.aem").write_text("\n".join(text))
    return csv, aem


def test_star_aem_reads_as_star_csv(tmp_path):
    csv, aem = _twin_datasets(tmp_path)
    a, b = read_dataset(csv), read_dataset(aem)
    assert len(a.star.t) == len(b.star.t) == 600
    assert np.max(np.abs(a.star.t - b.star.t)) < US
    np.testing.assert_allclose(np.abs(np.sum(a.star.q_IS * b.star.q_IS, axis=1)), 1.0, atol=1e-12)
    assert b.rejected_star_samples == 5  # the repeated boundary epochs, marked valid = 0
    assert b.warnings == ()


def test_star_aem_filters_as_star_csv(tmp_path):
    from orbcal.attitude.quaternion import attitude_error
    from orbcal.estimation.onboard import filter_dataset

    csv, aem = _twin_datasets(tmp_path)
    fa, fb = filter_dataset(read_dataset(csv)), filter_dataset(read_dataset(aem))
    np.testing.assert_array_equal(fa["t"], fb["t"])
    assert np.max(np.linalg.norm(attitude_error(fa["q_IB"], fb["q_IB"]), axis=-1)) < 1e-9  # rad


def test_star_aem_on_tai(tmp_path):
    csv, aem = _twin_datasets(tmp_path, {"time_system": "TAI"})
    assert "TIME_SYSTEM    = TAI" in (aem / "star.aem").read_text()
    assert np.max(np.abs(read_dataset(csv).star.t - read_dataset(aem).star.t)) < US


def test_star_aem_needs_an_epoch(tmp_path):
    _, aem = _twin_datasets(tmp_path)
    meta = json.loads((aem / "meta.json").read_text())
    del meta["epoch"]
    (aem / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"^meta.json: key 'epoch' is required with star.aem"):
        read_dataset(aem)


def test_an_epoch_before_utc_is_refused_naming_meta_json(tmp_path):
    _, aem = _twin_datasets(tmp_path)
    meta = json.loads((aem / "meta.json").read_text()) | {"epoch": "1950-01-01T00:00:00"}
    (aem / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"^meta.json: key 'epoch' '1950-01-01T00:00:00' is no instant on UTC "
                                           r"\(UTC is not defined before 1960\)$"):
        read_dataset(aem)


def test_star_aem_and_star_csv_together_are_refused(tmp_path):
    csv, aem = _twin_datasets(tmp_path)
    (aem / "star.csv").write_bytes((csv / "star.csv").read_bytes())
    with pytest.raises(DatasetError, match="star.csv and star.aem: both exist"):
        read_dataset(aem)


@pytest.mark.parametrize("value", ["UT1", 3, ""])
def test_meta_time_system_is_validated(tmp_path, value):
    csv, _ = _twin_datasets(tmp_path)
    meta = json.loads((csv / "meta.json").read_text()) | {"time_system": value}
    (csv / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"^meta.json: key 'time_system' must be one of \"UTC\", \"TAI\""):
        read_dataset(csv)


def test_several_tracker_frames_need_star_heads(tmp_path):
    _, aem = _twin_datasets(tmp_path)
    text = (aem / "star.aem").read_text()
    i = text.rindex("STARTRACKER_1")
    (aem / "star.aem").write_text(text[:i] + "STARTRACKER_2" + text[i + len("STARTRACKER_1"):])
    with pytest.raises(DatasetError, match=r"\(segment 6\): tracker frame 'STARTRACKER_2' differs"):
        read_dataset(aem)
    meta = json.loads((aem / "meta.json").read_text())
    meta["star_heads"] = {"1": {"aem_frame": "STARTRACKER_1"}, "2": {"aem_frame": "STARTRACKER_2"}}
    (aem / "meta.json").write_text(json.dumps(meta))
    from orbcal.telemetry._columns import STAR_SPEC
    from orbcal.telemetry._meta import read_meta
    from orbcal.telemetry.aem import read_star_aem

    tab = read_star_aem(aem / "star.aem", STAR_SPEC, read_meta(aem / "meta.json"))
    assert tab.columns["head"].tolist() == [1.0] * 505 + [2.0] * 100  # 5 segments of 101 rows, then 100


# --- orbcal filter --aem ------------------------------------------------------------------------

def test_filter_writes_q_IB_as_aem(tmp_path):
    import pyarrow.csv as pc

    from orbcal.cli.app import app

    _, aem = _twin_datasets(tmp_path)
    out = tmp_path / "out"
    res = runner.invoke(app, ["filter", str(aem), "--out", str(out), "--aem", str(out / "q_IB.aem")])
    assert res.exit_code == 0, res.output
    f = pc.read_csv(out / "filter.csv").to_pydict()
    d = read_aem(out / "q_IB.aem", epoch=EPOCH, time_system="UTC")
    assert d.segments[0].ref_frame_b == "SC_BODY_1" and d.segments[0].ref_frame_a == "EME2000"
    assert np.max(np.abs(d.t - np.array(f["t"]))) < US
    q = np.column_stack([f[c] for c in ("q0", "q1", "q2", "q3")])
    np.testing.assert_allclose(np.abs(np.sum(d.q_IS * q, axis=1)), 1.0, atol=1e-12)
    assert "2016-12-31T23:59:60." in (out / "q_IB.aem").read_text()


def test_filter_aem_without_an_epoch_says_what_it_assumes(tmp_path):
    from orbcal.cli.app import app

    csv, _ = _twin_datasets(tmp_path)
    meta = json.loads((csv / "meta.json").read_text())
    del meta["epoch"]
    (csv / "meta.json").write_text(json.dumps(meta))
    res = runner.invoke(app, ["filter", str(csv), "--out", str(tmp_path / "o"), "--aem", str(tmp_path / "o" / "q.aem")])
    assert res.exit_code == 0, res.output
    assert "t = 0 as 2000-01-01T12:00:00 UTC" in " ".join(res.output.split())
    d = read_aem(tmp_path / "o" / "q.aem")  # the reader's default epoch is the same
    assert d.t[0] == pytest.approx(0.0, abs=US)
