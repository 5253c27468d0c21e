"""What the reader accepts, drops and counts: valid=0 rows, NaN rows, bad quaternions, sign
flips, CRLF, extra columns, column order, float32, increments, latency, meta defaults."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from telemetry_cases import GYRO_CSV, STAR_CSV, STAR_Q, make, rejects, replace_line

from orbcal.errors import DatasetError
from orbcal.telemetry import _csv, _csv_fallback
from orbcal.telemetry._columns import GYRO_SPEC, STAR_SPEC
from orbcal.telemetry.reader import read_dataset

GYRO_T = np.round(0.1 * np.arange(11), 1)


def _no_slow_path(monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("the string-based fallback ran on a clean file")

    monkeypatch.setattr(_csv, "_fallback", fail)


def test_clean_dataset(tmp_path, monkeypatch):
    _no_slow_path(monkeypatch)
    d = read_dataset(make(tmp_path))
    assert np.array_equal(d.gyro.t, GYRO_T)
    assert d.gyro.kind == "rate"
    assert np.array_equal(d.gyro.omega_G[:, 0], 1e-3 * np.arange(11))
    assert (d.rejected_gyro_samples, d.rejected_star_samples, d.warnings) == (0, 0, ())
    assert d.source == str(tmp_path)


def test_no_meta_json_defaults(tmp_path):
    d = read_dataset(make(tmp_path))
    assert np.array_equal(d.q_BG, [1, 0, 0, 0]) and np.array_equal(d.q_BS, [1, 0, 0, 0])
    assert d.spec.gyro_arw is None and d.spec.gyro_rrw is None and d.spec.star_sigma is None
    assert d.star_latency_s == 0.0 and d.epoch is None and d.meta == {} and d.truth is None


def test_meta_values_and_unknown_keys(tmp_path):
    q = [np.cos(0.3), np.sin(0.3), 0.0, 0.0]
    meta = {"q_BS": q, "q_BG": [0, 0, 0, 1], "gyro_arw": 4e-5, "gyro_rrw": 0,
            "star_sigma": [3e-5, 3e-5, 2e-4], "epoch": "2024-03-01T12:00:00Z", "star_latency_s": 0.0,
            "spacecraft": {"name": "X"}, "gyro_rrw_2": None}
    d = read_dataset(make(tmp_path, meta=meta))
    assert np.array_equal(d.q_BS, q) and np.array_equal(d.q_BG, [0, 0, 0, 1])
    assert d.spec.gyro_arw == 4e-5 and d.spec.gyro_rrw == 0.0
    assert np.array_equal(d.spec.star_sigma, [3e-5, 3e-5, 2e-4])
    assert d.epoch == "2024-03-01T12:00:00Z"
    assert d.meta["spacecraft"] == {"name": "X"}


def test_meta_quaternion_near_unit_is_normalised(tmp_path):
    d = read_dataset(make(tmp_path, meta={"q_BS": [1 + 5e-7, 0, 0, 0]}))
    assert np.linalg.norm(d.q_BS) == pytest.approx(1.0, abs=1e-15)


def test_meta_null_means_absent(tmp_path):
    d = read_dataset(make(tmp_path, meta={"q_BS": None, "gyro_arw": None, "epoch": None}))
    assert np.array_equal(d.q_BS, [1, 0, 0, 0]) and d.spec.gyro_arw is None and d.epoch is None


def test_latency_shifts_star_times(tmp_path):
    d = read_dataset(make(tmp_path, meta={"star_latency_s": 0.05}))
    assert np.allclose(d.star.t, 0.2 * np.arange(6) - 0.05, atol=1e-15, rtol=0)
    assert d.star_latency_s == 0.05
    assert np.array_equal(d.gyro.t, GYRO_T)  # the gyro clock is untouched


def test_sign_flips_made_continuous(tmp_path):
    d = read_dataset(make(tmp_path))
    q = d.star.q_IS
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)
    assert np.allclose(np.abs(np.einsum("ij,ij->i", q, STAR_Q)), 1.0, atol=1e-15)  # same attitudes
    assert np.array_equal(q[0], STAR_Q[0])  # the first sample keeps its sign


def test_crlf_extra_columns_any_order_bom(tmp_path, monkeypatch):
    _no_slow_path(monkeypatch)
    rows = [line.split(",") for line in GYRO_CSV.splitlines()[1:]]
    gyro = "\ufeffmode,wz,temp_C,t,wy,wx\r\n" + "".join(
        f"FINE,{r[3]},21.5,{r[0]},{r[2]},{r[1]}\r\n" for r in rows
    )
    star = STAR_CSV.replace("\n", "\r\n").replace("t,q0,q1,q2,q3,valid", "valid,q3,q2,q1,q0,t")
    star = "\r\n".join(",".join(reversed(line.split(","))) if i else line
                       for i, line in enumerate(star.split("\r\n")))
    d = read_dataset(make(tmp_path, gyro=gyro, star=star))
    ref = read_dataset(make(tmp_path / "ref"))
    assert np.array_equal(d.gyro.t, ref.gyro.t) and np.array_equal(d.gyro.omega_G, ref.gyro.omega_G)
    assert np.array_equal(d.star.t, ref.star.t) and np.array_equal(d.star.q_IS, ref.star.q_IS)


def test_quoted_cells_and_blanks(tmp_path):
    gyro = 't,"wx",wy,wz,note\n' + "".join(
        f'{0.1 * k:.1f}, {1e-3 * k} ,-2e-3,"3e-4","a, b"\n' for k in range(11)
    ) + "\n\n"
    d = read_dataset(make(tmp_path, gyro=gyro))
    assert np.array_equal(d.gyro.t, GYRO_T) and np.allclose(d.gyro.omega_G[:, 2], 3e-4, rtol=0, atol=0)


def test_valid_zero_rows_hold_anything(tmp_path):
    gyro = "t,valid,wx,wy,wz\n" + "".join(f"{0.1 * k:.1f},1,{1e-3 * k},2e-3,3e-4\n" for k in range(11))
    gyro = replace_line(gyro, 3, "0.1,0,nan,nan,nan")  # NaN
    gyro = replace_line(gyro, 4, "0,0,0,0,0")  # zeros, t out of order: ignored
    gyro = replace_line(gyro, 5, "spike,0,text,more text,x")  # text everywhere
    gyro = replace_line(gyro, 6, "0.4,0")  # a truncated line
    gyro = replace_line(gyro, 7, "0.5,0,1,2,3,4,5")  # too many cells
    d = read_dataset(make(tmp_path, gyro=gyro))
    assert np.array_equal(d.gyro.t, np.delete(GYRO_T, [1, 2, 3, 4, 5]))
    assert d.rejected_gyro_samples == 5 and d.warnings == ()


def test_valid_zero_star_rows_and_text(tmp_path):
    star = replace_line(STAR_CSV, 4, "garbage,,,,,0")
    star = replace_line(star, 5, "0.6,0,0,0,0,0")
    d = read_dataset(make(tmp_path, star=star))
    assert np.allclose(d.star.t, [0.0, 0.2, 0.8, 1.0], atol=1e-15) and d.rejected_star_samples == 2


def test_parquet_valid_zero_rows_with_nan_and_null(tmp_path):
    tab = pa.table({"t": [0.0, np.nan, 0.5, 1.0], "wx": pa.array([0.0, None, 1.0, 2.0]), "wy": [0.0] * 4,
                    "wz": [0.0] * 4, "valid": pa.array([True, False, True, True])})
    pq.write_table(tab, tmp_path / "gyro.parquet")
    d = read_dataset(make(tmp_path, gyro=None))
    assert np.array_equal(d.gyro.t, [0.0, 0.5, 1.0]) and d.rejected_gyro_samples == 1


def test_nan_gyro_rows_dropped_and_counted(tmp_path):
    gyro = replace_line(GYRO_CSV, 3, "0.1,nan,2e-3,3e-4")
    gyro = replace_line(gyro, 6, "0.4,1e-3,inf,3e-4")
    gyro = replace_line(gyro, 8, "0.6,1e-3,,3e-4")  # an empty cell: a missing value
    gyro = replace_line(gyro, 9, "0.7,-Infinity,2e-3,3e-4")
    d = read_dataset(make(tmp_path, gyro=gyro))
    assert np.array_equal(d.gyro.t, np.delete(GYRO_T, [1, 4, 6, 7]))
    assert d.rejected_gyro_samples == 4
    assert d.warnings == ("gyro.csv: dropped 4 valid row(s) with NaN or inf in wx, wy, wz",)


def test_non_finite_time_in_valid_row_dropped(tmp_path):
    gyro = replace_line(GYRO_CSV, 4, "nan,1e-3,2e-3,3e-4")
    gyro = replace_line(gyro, 5, ",1e-3,2e-3,3e-4")
    d = read_dataset(make(tmp_path, gyro=gyro))
    assert d.rejected_gyro_samples == 2 and np.array_equal(d.gyro.t, np.delete(GYRO_T, [2, 3]))
    assert d.warnings == ("gyro.csv: dropped 2 row(s) whose t is NaN, inf or empty",)


def test_bad_star_quaternions_dropped_and_counted(tmp_path):
    star = "t,q0,q1,q2,q3,valid\n" + "".join(f"{0.1 * k:.1f},1,0,0,0,1\n" for k in range(11))
    star = replace_line(star, 3, "0.1,nan,0,0,0,1")  # non-finite
    star = replace_line(star, 4, "0.2,1,0,inf,0,1")  # non-finite
    star = replace_line(star, 5, "0.3,0,0,0,0,1")  # zero
    star = replace_line(star, 6, "0.4,1.0011,0,0,0,1")  # off unit by 1.1e-3
    star = replace_line(star, 7, "0.5,0,0.9985,0,0,1")  # off unit by 1.5e-3
    star = replace_line(star, 8, "0.6,0.6,0.8008,0,0,1")  # |q| - 1 = 6.4e-4: normalised
    star = replace_line(star, 9, "0.7,1,0,0,0,0")  # marked invalid
    d = read_dataset(make(tmp_path, star=star))
    assert np.allclose(d.star.t, [0.0, 0.6, 0.8, 0.9, 1.0], atol=1e-15)
    assert d.rejected_star_samples == 6
    assert set(d.warnings) == {
        "star.csv: dropped 2 valid row(s) with a non-finite quaternion",
        "star.csv: dropped 1 valid row(s) with a zero quaternion",
        "star.csv: dropped 2 valid row(s) with a quaternion whose norm is off 1 by more than 0.001",
    }
    n = np.hypot(0.6, 0.8008)
    assert np.allclose(d.star.q_IS[1], [0.6 / n, 0.8008 / n, 0, 0], rtol=0, atol=1e-16)
    assert np.allclose(np.linalg.norm(d.star.q_IS, axis=1), 1.0, rtol=0, atol=4e-16)


def test_star_without_valid_column(tmp_path):
    star = "\n".join(line.rsplit(",", 1)[0] for line in STAR_CSV.splitlines()) + "\n"
    d = read_dataset(make(tmp_path, star=star))
    assert len(d.star.t) == 6 and d.rejected_star_samples == 0


def test_increment_gyro(tmp_path):
    gyro = "t,dthx,dthy,dthz\n" + "".join(f"{0.1 * k:.1f},{1e-4 * k},0,0\n" for k in range(11))
    d = read_dataset(make(tmp_path, gyro=gyro))
    assert d.gyro.kind == "increment" and d.gyro.omega_G is None
    t_mid, omega = d.gyro.rates()
    assert np.allclose(omega[:, 0], 1e-3 * np.arange(1, 11), rtol=1e-12, atol=0)


def test_increment_gyro_gap_warned(tmp_path):
    gyro = "t,dthx,dthy,dthz,valid\n" + "".join(f"{0.1 * k:.1f},1e-4,0,0,1\n" for k in range(11))
    gyro = replace_line(gyro, 5, "0.3,1e-4,0,0,0")
    d = read_dataset(make(tmp_path, gyro=gyro))
    assert d.rejected_gyro_samples == 1
    assert d.warnings == ("gyro.csv: 1 increment row(s) follow dropped rows: their intervals are bridged "
                          "by interpolating the neighbouring rates",)
    # the gap is bridged, not read as half the rate: every interval's rate is the true 1e-3 rad/s
    t_mid, omega = d.gyro.rates()
    assert np.allclose(omega[:, 0], 1e-3, rtol=1e-9)
    assert len(t_mid) == len(d.gyro.t) - 1


def test_float32_parquet_columns(tmp_path):
    rng = np.random.default_rng(5)
    w = rng.standard_normal((11, 3)).astype(np.float32) * np.float32(1e-3)
    q = np.tile(np.array([0.6, 0.8, 0, 0], np.float32), (6, 1))
    pq.write_table(pa.table({"t": GYRO_T.astype(np.float32), "wx": w[:, 0], "wy": w[:, 1], "wz": w[:, 2]}),
                   tmp_path / "gyro.parquet")
    quat = {f"q{k}": q[:, k] for k in range(4)}
    pq.write_table(pa.table({"t": (0.2 * np.arange(6)).astype(np.float32), **quat,
                             "valid": pa.array([1] * 6, pa.uint8())}), tmp_path / "star.parquet")
    d = read_dataset(make(tmp_path, gyro=None, star=None))
    assert d.gyro.omega_G.dtype == np.float64 and np.array_equal(d.gyro.omega_G, w.astype(np.float64))
    assert np.array_equal(d.gyro.t, GYRO_T.astype(np.float32).astype(np.float64))
    assert np.allclose(np.linalg.norm(d.star.q_IS, axis=1), 1.0, rtol=0, atol=4e-16)


def test_integer_parquet_time(tmp_path):
    pq.write_table(pa.table({"t": pa.array(np.arange(3), pa.int64()), "wx": [0.0] * 3, "wy": [0.0] * 3,
                             "wz": [0.0] * 3}), tmp_path / "gyro.parquet")
    d = read_dataset(make(tmp_path, gyro=None))
    assert np.array_equal(d.gyro.t, [0.0, 1.0, 2.0])


def _all_paths(path, spec):
    """The table as the fast path, the pyarrow string pass and the Python csv pass read it."""
    header = path.read_text().splitlines()[0].split(",")
    cols = spec.columns(header, path.name)
    has_valid = "valid" in cols
    return [_csv.read_csv_table(path, spec),
            _csv_fallback.from_arrow_strings(path, path.name, header, header, cols, has_valid),
            _csv_fallback.from_python_csv(path.read_bytes(), path.name, header, header, cols, has_valid)]


def test_fast_and_fallback_paths_agree(tmp_path):
    gyro = replace_line(GYRO_CSV, 4, "0.2,nan,-2e-3, 3e-4")
    gyro = replace_line(gyro, 7, "0.5,,1e300,-0")
    gyro = replace_line(gyro, 9, ",,,")  # blank
    folder = make(tmp_path, gyro=gyro + "\n")
    for path, spec in ((folder / "gyro.csv", GYRO_SPEC), (folder / "star.csv", STAR_SPEC)):
        fast, arrow, python = _all_paths(path, spec)
        for other in (arrow, python):
            assert np.array_equal(fast.rows, other.rows) and np.array_equal(fast.invalid, other.invalid)
            for c in fast.columns:
                assert np.array_equal(fast.columns[c].view(np.int64), other.columns[c].view(np.int64)), c


def test_fallback_paths_agree_on_damaged_rows(tmp_path):
    gyro = "t,valid,wx,wy,wz\n" + "".join(f"{0.1 * k:.1f},1,{1e-3 * k},2e-3,3e-4\n" for k in range(11))
    gyro = replace_line(gyro, 3, "0.1,0,x,y,z")
    gyro = replace_line(gyro, 5, "0.3,0")
    gyro = replace_line(gyro, 6, "0.4,0,1,2,3,extra")
    gyro = replace_line(gyro, 7, "")
    gyro = replace_line(gyro, 8, " 0.6 , 1 , +1.5E-3 ,INF,-nan")
    path = make(tmp_path, gyro=gyro) / "gyro.csv"
    header = ["t", "valid", "wx", "wy", "wz"]
    cols = ["t", "wx", "wy", "wz", "valid"]
    arrow = _csv_fallback.from_arrow_strings(path, "gyro.csv", header, header, cols, True)
    python = _csv_fallback.from_python_csv(path.read_bytes(), "gyro.csv", header, header, cols, True)
    assert np.array_equal(arrow.rows, [2, 3, 4, 5, 6, 8, 9, 10, 11, 12])
    for tab in (arrow, python):
        assert np.array_equal(tab.rows, arrow.rows)
        assert np.array_equal(tab.invalid, [False, True, False, True, True] + [False] * 5)
        assert tab.columns["wx"][5] == 1.5e-3 and tab.columns["wy"][5] == np.inf
        for c in cols:
            assert np.array_equal(tab.columns[c], arrow.columns[c], equal_nan=True), c


@pytest.mark.parametrize("line, expected", [
    ("0.3,abc,0,0,1", "gyro.csv line 5: column 'wx' is 'abc', expected a number"),
    ("0.3,0,0", "gyro.csv line 5: truncated line (3 of 5 cells), expected a full row"),
    ("0.3,0,0,0,1,1", "gyro.csv line 5: 6 cells, expected 5 as in the header"),
    ("0.3,0,0,0,x", "gyro.csv line 5: column 'valid' is 'x', expected 0 or 1"),
    ("0.3,0,0,0,", "gyro.csv line 5: column 'valid' is empty, expected 0 or 1"),
])
def test_fallback_paths_agree_on_errors(tmp_path, line, expected):
    gyro = "t,wx,wy,wz,valid\n" + "".join(f"{0.1 * k:.1f},{1e-3 * k},2e-3,3e-4,1\n" for k in range(11))
    gyro = replace_line(replace_line(gyro, 3, "0.1,x,y,z,0"), 5, line)
    path = make(tmp_path, gyro=gyro) / "gyro.csv"
    header = ["t", "wx", "wy", "wz", "valid"]
    for read in (lambda: _csv.read_csv_table(path, GYRO_SPEC),
                 lambda: _csv_fallback.from_python_csv(path.read_bytes(), "gyro.csv", header, header,
                                                       header, True)):
        with pytest.raises(DatasetError) as info:
            read()
        assert str(info.value) == expected


def test_quoted_newline_uses_the_python_pass(tmp_path):
    gyro = 't,wx,wy,wz,note\n0,1,2,3,"two\nlines"\n0.5,1,2,3,x\n1,1,2,oops,y\n'
    msg = rejects(make(tmp_path, gyro=gyro), "gyro.csv line 5: column 'wz' is 'oops'")
    assert msg


def test_truth_loaded_with_history(tmp_path):
    truth = {"gyro_bias": [1e-4, 2e-4, 3e-4], "gyro_matrix": np.eye(3).tolist(),
             "scale_factor_error": [0.0, 0.0, 0.0], "misalignment": np.zeros((3, 3)).tolist(),
             "q_BS_actual": [1.0, 0.0, 0.0, 0.0], "q_BG": [1.0, 0.0, 0.0, 0.0], "method": "truth",
             "data": {"gyro_samples": 11}}
    table = "t,q0,q1,q2,q3,wx,wy,wz,bx,by,bz,m00\n" + "".join(
        f"{0.1 * k:.1f},1,0,0,0,0.001,0,0,{k},0,0,1\n" for k in range(11))
    folder = make(tmp_path, files={"truth.json": json.dumps(truth), "truth.csv": table})
    d = read_dataset(folder)
    assert np.array_equal(d.truth.gyro_bias, [1e-4, 2e-4, 3e-4]) and d.truth.raw["method"] == "truth"
    assert d.truth.q_IB.shape == (11, 4) and np.array_equal(d.truth.omega_B[:, 0], [0.001] * 11)
    assert list(d.truth.raw["history"]) == ["bx", "by", "bz", "m00"]
    assert np.array_equal(d.truth.raw["history"]["bx"], np.arange(11.0))
    assert read_dataset(folder, load_truth=False).truth is None


def test_truth_table_without_truth_json_is_not_loaded(tmp_path):
    folder = make(tmp_path, files={"truth.csv": "t,q0,q1,q2,q3,wx,wy,wz\n0,1,0,0,0,0,0,0\n"})
    d = read_dataset(folder)
    assert d.truth is None and d.warnings == ("truth.csv: present without truth.json, not loaded",)


def test_star_samples_outside_the_gyro_record_are_kept_counted_and_warned(tmp_path):
    # the estimators propagate the attitude on the gyro only: a star sample before the first or
    # after the last gyro sample cannot be used; it is never lost silently
    star = STAR_CSV.splitlines(keepends=True)
    last_t = float(GYRO_CSV.strip().splitlines()[-1].split(",")[0])
    star_late = "".join(star) + f"{last_t + 0.5},1,0,0,0,1\n"
    ds = read_dataset(make(tmp_path, star=star_late))
    assert len(ds.star.t) == len(star)  # kept: the header line gives way to the added row
    w = [x for x in ds.warnings if "outside the gyro record" in x]
    assert w == [f"star.csv: 1 sample outside the gyro record (0 before t = 0 s, 1 after t = {last_t:g} s): "
                 "kept in the dataset, not used by the estimators"]
    assert not [x for x in read_dataset(make(tmp_path / "ok")).warnings if "outside" in x]
