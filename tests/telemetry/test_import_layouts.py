"""One simulated dataset written in several layouts imports to the same arrays and calibrates
to the same result.

Rate gyro: the contract's CSV, a vendor CSV (ISO 8601 UTC times, deg/s, scalar-last q_SI,
semicolons, a bit-flag column), Parquet (seconds from an origin, a string flag). Increment
gyro: the contract's CSV and a text file of split GPS seconds with the running angle in one
row per gyro and instant (long layout). Times agree to 1 µs, rates to 1e-12 relative,
increments from running angles to the float64 spacing of the running angle. (AEM, the fifth
layout of the star stream: test_aem_calibrate.py.)

Calibration: each imported folder is calibrated (``orbcal.calibrate``, batch) against the
contract folder of the same data with the same ``meta.json`` specs: every estimate within
1e-6 of its σ and every σ within 1e-9 relative (measured: 0 for the contract CSV, 4e-11 σ
and 3e-14 for the vendor CSV, 7e-11 σ and 1.3e-10 for the running angles), except Parquet,
whose times are one float64 of GPS seconds since 2000 (7.4e8 s: spacing 1.2e-7 s, so up to
6e-8 s off): the gyro intervals (0.1 s) change by up to 6e-7 relative, and so may the σ
(asserted 2e-6; measured 1.2e-7), and a star sample moves by |ω| · 6e-8 s ≤ 3e-9 rad, 1e-4
of the tracker's noise (asserted 1e-5 σ; measured 4e-7 σ).
600 s of the ``paper`` scenario: enough to calibrate, a second or two each.
"""

import json
from datetime import datetime, timedelta

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from import_cases import calibration_difference, read_out, run_import, simulated, write_text

import orbcal
from orbcal.telemetry.reader import read_dataset
from orbcal.telemetry.writer import write_dataset
from orbcal.units import DEG

US = 1e-6
EST_SIGMA = 1e-6  # |Δ estimate| / σ
SIGMA_REL = 1e-9  # |Δσ| / σ
DURATION = 600.0  # s

CONTRACT = """
[time]
epoch = "2023-06-01T00:00:00"
time_system = "{scale}"
[gyro]
files = ["gyro.csv"]
time = {{ columns = ["t"] }}
channels = [{channels}]
quantity = "{quantity}"
unit = "{unit}"
q_BG = [1, 0, 0, 0]
valid = {{ column = "valid", equals = [1] }}
[star]
files = ["star.csv"]
time = {{ columns = ["t"] }}
quaternion = {{ columns = ["q0", "q1", "q2", "q3"] }}
valid = {{ column = "valid", equals = [1] }}
q_BS = [1, 0, 0, 0]
"""


@pytest.fixture(scope="module")
def rate_run():
    return simulated("rate", DURATION)


@pytest.fixture(scope="module")
def inc_run():
    return simulated("increment", DURATION)


def _contract(run, folder, meta=None):
    kw = {"omega_G": run.gyro} if not run.increments else {"dtheta_G": run.gyro}
    write_dataset(folder, gyro_t=run.t_gyro, star_t=run.t_star, q_IS=run.q_IS, star_valid=run.star_valid,
                  gyro_valid=np.ones(len(run.t_gyro), np.int8), fmt="csv", meta=meta, **kw)
    return folder


SPEC_KEYS = ("gyro_arw", "gyro_rrw", "star_sigma")


def _calibrates_as_contract(run, imported, folder, est_tol=EST_SIGMA, sig_tol=SIGMA_REL):
    """The imported folder and the contract folder of the same data (and the imported specs) give
    the same batch calibration; -> (estimates in σ, σ relative)."""
    meta = json.loads((imported / "meta.json").read_text())
    ref = folder if (folder / "gyro.csv").exists() else _contract(run, folder, {k: meta[k] for k in SPEC_KEYS
                                                                                  if k in meta})
    a = orbcal.calibrate(read_dataset(ref), method="batch")
    b = orbcal.calibrate(read_dataset(imported), method="batch")
    est, sig = calibration_difference(a.to_contract(), b.to_contract())
    print(f"{imported.name}: estimates {est:.2e} σ, σ {sig:.2e} relative")
    assert est < est_tol and sig < sig_tol, (est, sig)
    assert {k: a.data[k] for k in ("gyro_samples", "star_samples")} == \
        {k: b.data[k] for k in ("gyro_samples", "star_samples")}
    # span_s may end on a star time, each within US of the contract's (_check_star): 2 US (s)
    assert abs(a.data["span_s"] - b.data["span_s"]) < 2 * US
    return est, sig


def _check_star(star, run):
    assert np.max(np.abs(star["t"] - run.t_star)) < US
    np.testing.assert_allclose(np.column_stack([star[f"q{i}"] for i in range(4)]), run.q_IS, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(star["valid"], run.star_valid)


def _check_rates(gyro, run):
    assert np.max(np.abs(gyro["t"] - run.t_gyro)) < US
    w = np.column_stack([gyro["wx"], gyro["wy"], gyro["wz"]])
    scale = np.max(np.abs(run.gyro))
    assert np.max(np.abs(w - run.gyro)) <= 1e-12 * scale


def test_contract_csv_imports_to_itself(rate_run, tmp_path):
    d = _contract(rate_run, tmp_path / "d")
    m = write_text(d / "mapping.toml", CONTRACT.format(scale="UTC", channels='"wx", "wy", "wz"',
                                                         quantity="rate", unit="rad/s"))
    res = run_import(m, tmp_path / "out", "--format", "csv")
    assert res.exit_code == 0, res.output
    gyro, star, meta = read_out(tmp_path / "out")
    np.testing.assert_array_equal(gyro["t"], rate_run.t_gyro)  # seconds in, seconds out: bit for bit
    np.testing.assert_array_equal(np.column_stack([gyro["wx"], gyro["wy"], gyro["wz"]]), rate_run.gyro)
    _check_star(star, rate_run)
    # the star stream too, bit for bit: what makes the exact 0 of the calibration below legitimate
    np.testing.assert_array_equal(star["t"], rate_run.t_star)
    np.testing.assert_array_equal(np.column_stack([star[f"q{i}"] for i in range(4)]), rate_run.q_IS)
    assert meta["q_BG"] == [1.0, 0.0, 0.0, 0.0] and meta["q_BS"] == [1.0, 0.0, 0.0, 0.0]
    assert meta["epoch"] == "2023-06-01T00:00:00" and meta["time_system"] == "UTC"
    assert meta["import"]["gyro"]["files"][0]["rows"] == len(rate_run.t_gyro)
    ds = read_dataset(tmp_path / "out")  # the contract reader takes what was written
    assert ds.gyro.omega_G.shape == rate_run.gyro.shape
    est, sig = _calibrates_as_contract(rate_run, tmp_path / "out", d)
    assert est == sig == 0.0  # the same numbers in (bit for bit, asserted above): the same numbers out


VENDOR = """
[time]
epoch = "2023-06-01T00:00:00"
time_system = "UTC"
[gyro]
files = ["vendor_gyro.csv"]
delimiter = ";"
comment = "%"
time = { columns = ["Time (UTC)"], kind = "iso" }
channels = ["Rate X", "Rate Y", "Rate Z"]
unit = "deg/s"
q_BG = [1, 0, 0, 0]
arw_deg_per_sqrt_h = 0.01
rrw_deg_per_h_per_sqrt_h = 0.002
[star]
files = ["vendor_star.csv"]
delimiter = ";"
comment = "%"
time = { columns = ["Time (UTC)"], kind = "iso" }
quaternion = { columns = ["QX", "QY", "QZ", "QW"], order = "scalar_last", gives = "q_SI" }
valid = { column = "Status", bits_clear = 12, radix = 16 }
noise_cross_arcsec = 5.0
noise_boresight_arcsec = 40.0
"""


def _iso(t: np.ndarray) -> list[str]:
    base = datetime(2023, 6, 1)
    return [(base + timedelta(microseconds=round(x / US))).strftime("%Y-%m-%dT%H:%M:%S.%fZ") for x in t]


def test_vendor_csv_iso_utc_deg_s_scalar_last_q_SI(rate_run, tmp_path):
    r = rate_run
    w = r.gyro / DEG
    lines = ["% exported by the vendor tool", "Time (UTC);Rate X;Rate Y;Rate Z;Temp"]
    lines += [f"{s};{a!r};{b!r};{c!r};21.5" for s, (a, b, c) in zip(_iso(r.t_gyro), w.tolist(), strict=True)]
    write_text(tmp_path / "vendor_gyro.csv", "\r\n".join(lines) + "\r\n")
    q_SI = r.q_IS * np.array([1, -1, -1, -1])
    status = np.where(r.star_valid == 1, "0x01", "0x0C")
    lines = ["Time (UTC);QX;QY;QZ;QW;Status"]
    lines += [f"{s};{q[1]!r};{q[2]!r};{q[3]!r};{q[0]!r};{f[2:]}"
              for s, q, f in zip(_iso(r.t_star), q_SI.tolist(), status, strict=True)]
    write_text(tmp_path / "vendor_star.csv", "\n".join(lines) + "\n")
    m = write_text(tmp_path / "mapping.toml", VENDOR)
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    gyro, star, meta = read_out(tmp_path / "out")
    _check_rates(gyro, r)
    _check_star(star, r)
    assert meta["gyro_arw"] == pytest.approx(0.01 * DEG / 60.0, rel=1e-15)
    assert meta["gyro_rrw"] == pytest.approx(0.002 * DEG / 3600.0 / 60.0, rel=1e-15)
    assert meta["star_sigma"] == pytest.approx(np.array([5, 5, 40]) * DEG / 3600, rel=1e-15)
    _calibrates_as_contract(r, tmp_path / "out", tmp_path / "ref")


def test_parquet_seconds_from_origin_with_string_flag(rate_run, tmp_path):
    r = rate_run
    t0 = 738849600.0  # 2023-06-01T00:00:00 GPS in seconds past 2000-01-01T12:00:00 GPS
    pq.write_table(pa.table({"gps_s": t0 + r.t_gyro, "g1": r.gyro[:, 0], "g2": r.gyro[:, 1],
                             "g3": r.gyro[:, 2].astype(np.float64)}), tmp_path / "g.parquet")
    pq.write_table(pa.table({"gps_s": t0 + r.t_star, "a": r.q_IS[:, 0], "b": r.q_IS[:, 1], "c": r.q_IS[:, 2],
                             "d": r.q_IS[:, 3], "ok": np.where(r.star_valid == 1, "Y", "N")}), tmp_path / "s.parquet")
    m = write_text(tmp_path / "m.toml", """
[time]
epoch = "2023-06-01T00:00:00"
time_system = "GPS"
[gyro]
files = "g.parquet"
format = "parquet"
time = { columns = ["gps_s"], origin = "2000-01-01T12:00:00" }
channels = ["g1", "g2", "g3"]
[star]
files = ["s.parquet"]
format = "parquet"
time = { columns = ["gps_s"], origin = "2000-01-01T12:00:00" }
quaternion = { columns = ["a", "b", "c", "d"] }
valid = { column = "ok", equals = ["Y"] }
""")
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    gyro, star, _ = read_out(tmp_path / "out")
    _check_rates(gyro, r)  # 7e8 s + t as one float64 is good to 0.1 µs
    _check_star(star, r)
    _calibrates_as_contract(r, tmp_path / "out", tmp_path / "ref", est_tol=1e-5, sig_tol=2e-6)


def _long_text(run, angle0_deg):
    """Split GPS seconds, one row a gyro and instant, running angle in deg (gyro i tagged i·100 µs later)."""
    whole0 = 738849600
    angle = angle0_deg + np.cumsum(run.gyro / DEG, axis=0)
    us = np.round(run.t_gyro / US).astype(np.int64)
    rows = ["# header", "# End of YAML header"]
    for k in range(len(us)):
        for i in range(3):
            tot = us[k] + 100 * i
            rows.append(f"{whole0 + tot // 1_000_000} {tot % 1_000_000} G C {i + 1} {float(angle[k, i])!r} 00000000")
    return "\n".join(rows) + "\n", angle


LONG = """
[time]
epoch = "2023-06-01T00:00:00"
time_system = "GPS"
[gyro]
files = ["imu.txt"]
format = "text"
header_end = "# End of YAML header"
names = ["t_int", "t_frac", "ref", "sat", "gyro_id", "angle", "flag"]
time = { columns = ["t_int", "t_frac"], kind = "split", fraction_unit = "us", origin = "2000-01-01T12:00:00" }
layout = "long"
channel_column = "gyro_id"
value_column = "angle"
channels = [1, 2, 3]
instant_tolerance_s = 0.001
quantity = "angle"
unit = "deg"
valid = { column = "flag", equals = ["00000000"] }
q_BG = [1, 0, 0, 0]
[star]
files = ["star.csv"]
time = { columns = ["t"] }
quaternion = { columns = ["q0", "q1", "q2", "q3"] }
valid = { column = "valid", equals = [1] }
"""


def test_text_split_gps_running_angles_long_equals_contract_increments(inc_run, tmp_path):
    r = inc_run
    d = _contract(r, tmp_path)
    text, angle = _long_text(r, angle0_deg=np.array([-3213.25, 2091.5, -12.2]))
    write_text(d / "imu.txt", text)
    m = write_text(d / "m.toml", LONG)
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    gyro, star, meta = read_out(tmp_path / "out")
    assert np.max(np.abs(gyro["t"] - r.t_gyro)) < US
    dth = np.column_stack([gyro["dthx"], gyro["dthy"], gyro["dthz"]])
    # the oracle: the differenced running angle, exactly as written; and the simulated increments
    # to the float64 spacing of the running angle (a few ulp of 3213 deg)
    np.testing.assert_array_equal(dth[1:], np.diff(angle, axis=0) * DEG)
    tol = 4 * np.spacing(np.max(np.abs(angle))) * DEG
    assert np.max(np.abs(dth[1:] - r.gyro[1:])) <= tol
    assert "valid" not in gyro and meta["import"]["gyro"]["wraps"] == [0, 0, 0]
    # the contract's CSV of the same increments imports to the same arrays
    m2 = write_text(d / "m2.toml", CONTRACT.format(scale="GPS", channels='"dthx", "dthy", "dthz"',
                                                      quantity="increment", unit="rad"))
    res = run_import(m2, tmp_path / "out2")
    assert res.exit_code == 0, res.output
    gyro2, star2, _ = read_out(tmp_path / "out2")
    np.testing.assert_array_equal(gyro2["t"], r.t_gyro)
    dth2 = np.column_stack([gyro2["dthx"], gyro2["dthy"], gyro2["dthz"]])
    np.testing.assert_array_equal(dth2, r.gyro)
    assert np.max(np.abs(dth[1:] - dth2[1:])) <= tol
    _check_star(star, r)
    ds = read_dataset(tmp_path / "out")
    assert ds.gyro.dtheta_G is not None
    _calibrates_as_contract(r, tmp_path / "out", d)  # the running angles as the contract's increments
    _calibrates_as_contract(r, tmp_path / "out2", d)
