"""A dataset whose star stream is ``star.aem`` calibrates as the contract CSV of the same data.

600 s of the built-in ``paper`` scenario (``orbcal simulate paper --duration 600``), put at
2016-12-31T23:55:00 UTC so that the data cross the leap second 23:59:60 (t = 300 s). The
star stream's valid samples are written as AEM 2.0 by orbcal's writer on each time scale,
and by hand (datetime arithmetic in integer nanoseconds, none of orbcal's time code) in the
standard's other forms: v1.0 ``QUATERNION_TYPE = LAST``/``FIRST``, ``ATTITUDE_DIR = B2A``,
the tracker as frame A, random sign flips, several segments, day-of-year tags, CRLF, a
message scale other than the ``meta.json`` epoch's.

Tolerance. The tags carry 9 decimals of the second (1 ns). The tracker's times are
multiples of 0.2 s, exact in those digits, so the text loses nothing; what is left is the
reader's float arithmetic (two-part Julian dates, measured below 2e-11 s, asserted 1e-10 s).
A time error δt moves a sample's attitude by |ω| δt ≤ 0.1 rad/s · 1e-10 s = 1e-11 rad, 4e-7
of the tracker's 2.4e-5 rad noise; over 2129 samples that is at most √2129 · 4e-7 ≈ 2e-5 σ
of an estimate in the worst alignment, and about 4e-7/√2129 in the mean. Asserted: every
estimate within 1e-6 of its σ, every σ within 1e-9 relative (measured: see the report in
docs/aem.md, "A dataset with star.aem calibrates as star.csv").
"""

import json
import shutil
from datetime import datetime

import numpy as np
import pyarrow.csv as pa_csv
import pytest
from aem_cases import hand_tags, star_message
from import_cases import calibration_difference
from typer.testing import CliRunner

import orbcal
from orbcal.cli.app import app
from orbcal.telemetry import read_dataset
from orbcal.telemetry.aem import write_aem

runner = CliRunner()
EST_SIGMA = 1e-6  # |Δ estimate| / σ
SIGMA_REL = 1e-9  # |Δσ| / σ
T_TOL = 1e-10  # s, star times read from the tags
LEAP_T = 300.0  # t of 2016-12-31T23:59:60 UTC
# the instant t = 0 on each scale (TAI − UTC = 36 s until the leap second; GPS = TAI − 19 s; TT = TAI + 32.184 s)
START = {"UTC": datetime(2016, 12, 31, 23, 55, 0), "TAI": datetime(2016, 12, 31, 23, 55, 36),
         "GPS": datetime(2016, 12, 31, 23, 55, 17), "TT": datetime(2016, 12, 31, 23, 56, 8, 184000)}


def _iso(dt: datetime) -> str:
    return dt.isoformat(timespec="microseconds")


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    root = tmp_path_factory.mktemp("aem_calibrate")
    res = runner.invoke(app, ["simulate", "paper", "--duration", "600", "--seed", "3", "--out", str(root / "sim")])
    assert res.exit_code == 0, res.output
    meta = json.loads((root / "sim" / "meta.json").read_text())
    star = pa_csv.read_csv(root / "sim" / "star.csv").to_pydict()
    valid = np.array(star["valid"]) == 1
    t = np.array(star["t"])[valid]
    q_IS = np.column_stack([star[f"q{i}"] for i in range(4)])[valid]
    ref = root / "csv"
    _folder(root, ref, meta, "UTC")
    shutil.copy(root / "sim" / "star.csv", ref / "star.csv")
    result = orbcal.calibrate(read_dataset(ref), method="batch")
    return {"root": root, "meta": meta, "t": t, "q_IS": q_IS, "n_invalid": int(np.sum(~valid)), "ref": ref,
            "result": result}


def _folder(root, folder, meta, scale):
    """gyro.csv of the simulation and its meta.json with the epoch t = 0 on ``scale``."""
    folder.mkdir()
    shutil.copy(root / "sim" / "gyro.csv", folder / "gyro.csv")
    (folder / "meta.json").write_text(json.dumps(meta | {"epoch": _iso(START[scale]), "time_system": scale}))
    return folder


def _numbers(q: np.ndarray) -> list[str]:
    return [" ".join(repr(float(x)) for x in row) for row in q]


def _by_writer(sim, scale, name=None):
    """orbcal's writer: AEM 2.0, one segment, 9 decimals; meta.json on the message's scale."""
    folder = _folder(sim["root"], sim["root"] / (name or f"writer_{scale}"), sim["meta"], scale)
    write_aem(folder / "star.aem", sim["t"], sim["q_IS"], epoch=_iso(START[scale]), time_system=scale,
              ref_frame_b="STARTRACKER_1")
    return folder


def _by_hand(sim, name):
    """The hand-made messages (below, in the parametrisation)."""
    t, q = sim["t"], sim["q_IS"]
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    if name == "1.0 LAST A2B, GPS message, UTC epoch":
        meta_scale = "UTC"
        text = star_message("1.0", hand_tags(t, START["GPS"]), _numbers(q[:, [1, 2, 3, 0]]), ts="GPS",
                            qtype="LAST", direction="A2B")
    elif name == "1.0 FIRST B2A, TAI message, GPS epoch":
        meta_scale = "GPS"
        text = star_message("1.0", hand_tags(t, START["TAI"]), _numbers(conj), ts="TAI", qtype="FIRST",
                            direction="B2A")
    elif name == "1.0 LAST B2A, UTC across the leap second, day of year, Z, sign flips, TAI epoch":
        meta_scale = "TAI"
        sign = np.where(np.random.default_rng(2).random(len(t)) < 0.5, -1.0, 1.0)[:, None]
        text = star_message("1.0", hand_tags(t, START["UTC"], leap_at_s=LEAP_T, doy=True, zulu=True),
                            _numbers((sign * conj)[:, [1, 2, 3, 0]]), ts="UTC", qtype="LAST", direction="B2A")
        assert "2016-366T23:59:60." in text
    elif name == "2.0 tracker as frame A, TT, three segments, CRLF, UTC epoch":
        meta_scale = "UTC"
        text = star_message("2.0", hand_tags(t, START["TT"]), _numbers(conj[:, [1, 2, 3, 0]]), ts="TT",
                            a="STARTRACKER_1", b="ICRF", cuts=(700, 1400)).replace("\n", "\r\n")
    else:
        raise AssertionError(name)
    folder = _folder(sim["root"], sim["root"] / name.split(",")[0].replace(" ", "_"), sim["meta"], meta_scale)
    (folder / "star.aem").write_bytes(text.encode())
    return folder


def _check(sim, folder, repeats=0):
    """Star times and attitudes as the CSV's, then the batch calibration as the CSV's."""
    a, b = read_dataset(sim["ref"]), read_dataset(folder)
    assert len(b.star.t) == len(a.star.t) == len(sim["t"])  # a repeated boundary epoch is dropped
    dt = float(np.max(np.abs(b.star.t - a.star.t)))
    assert dt < T_TOL, dt
    assert float(np.max(np.abs(np.abs(np.sum(a.star.q_IS * b.star.q_IS, axis=1)) - 1.0))) < 1e-15
    res = orbcal.calibrate(b, method="batch")
    ref = sim["result"]
    est, sig = calibration_difference(ref.to_contract(), res.to_contract())
    print(f"{folder.name}: |Δt| {dt:.2e} s, estimates {est:.2e} σ, σ {sig:.2e} relative")
    assert est < EST_SIGMA and sig < SIGMA_REL, (est, sig)
    for key in ("gyro_samples", "star_samples"):
        assert res.data[key] == ref.data[key], key
    # span_s may end on a star time read from the tags: equal within their 2 T_TOL (s), not bit for bit
    assert abs(res.data["span_s"] - ref.data["span_s"]) < 2 * T_TOL
    # the CSV's invalid rows and the AEM's repeated boundary epochs are both counted as rejected
    assert ref.data["rejected_star_samples"] - sim["n_invalid"] == res.data["rejected_star_samples"] - repeats
    return est, sig


@pytest.mark.parametrize("scale", ["UTC", "TAI", "GPS", "TT"])
def test_orbcal_s_aem_2_0_calibrates_as_star_csv(sim, scale):
    folder = _by_writer(sim, scale)
    if scale == "UTC":
        assert "2016-12-31T23:59:60." in (folder / "star.aem").read_text()
    _check(sim, folder)


@pytest.mark.parametrize("name, repeats", [
    ("1.0 LAST A2B, GPS message, UTC epoch", 0),
    ("1.0 FIRST B2A, TAI message, GPS epoch", 0),
    ("1.0 LAST B2A, UTC across the leap second, day of year, Z, sign flips, TAI epoch", 0),
    ("2.0 tracker as frame A, TT, three segments, CRLF, UTC epoch", 2),
])
def test_hand_made_aem_calibrates_as_star_csv(sim, name, repeats):
    _check(sim, _by_hand(sim, name), repeats)


def test_orbcal_calibrate_method_batch_on_star_aem(sim):
    """The command line: calibration.json of the AEM folder as that of the CSV folder."""
    docs = []
    for folder in (sim["ref"], _by_writer(sim, "UTC", "cli_aem")):
        out = sim["root"] / f"out_{folder.name}"
        res = runner.invoke(app, ["calibrate", str(folder), "--out", str(out), "--method", "batch", "--no-compare",
                                  "--no-report"])
        assert res.exit_code == 0, res.output
        docs.append(json.loads((out / "calibration.json").read_text()))
    est, sig = calibration_difference(*docs)
    assert est < EST_SIGMA and sig < SIGMA_REL, (est, sig)
    assert docs[0]["method"] == docs[1]["method"] == "batch"
    assert docs[0]["data"]["star_samples"] == docs[1]["data"]["star_samples"]
