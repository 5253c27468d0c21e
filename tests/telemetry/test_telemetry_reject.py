"""Every rejection case of the contract: one line naming the file and the line, row, column or key."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from telemetry_cases import GYRO_CSV, STAR_CSV, make, rejects, replace_line

# ---- files ------------------------------------------------------------------------------------


def test_missing_folder(tmp_path):
    rejects(tmp_path / "nowhere", "nowhere", "not a dataset folder")


def test_missing_gyro_file(tmp_path):
    rejects(make(tmp_path, gyro=None), "gyro.csv", "missing file", "gyro.parquet")


def test_missing_star_file(tmp_path):
    rejects(make(tmp_path, star=None), "star.csv", "missing file")


def test_gyro_in_two_formats(tmp_path):
    folder = make(tmp_path, files={"gyro.parquet": b"PAR1"})
    rejects(folder, "gyro.csv and gyro.parquet", "both exist")


def test_missing_star_column(tmp_path):
    star = STAR_CSV.replace("t,q0,q1,q2,q3,valid", "t,q0,q1,q2,qz,valid")
    assert rejects(make(tmp_path, star=star)) == "star.csv: missing column 'q3'"


def test_missing_gyro_column(tmp_path):
    gyro = GYRO_CSV.replace("t,wx,wy,wz", "t,wx,wv,wz")
    rejects(make(tmp_path, gyro=gyro), "gyro.csv: missing column 'wy'")


def test_missing_time_column(tmp_path):
    gyro = GYRO_CSV.replace("t,wx,wy,wz", "time,wx,wy,wz")
    rejects(make(tmp_path, gyro=gyro), "gyro.csv: missing column 't'")


def test_rate_and_increment_columns_both(tmp_path):
    gyro = "t,wx,wy,wz,dthx,dthy,dthz\n0,1,2,3,4,5,6\n1,1,2,3,4,5,6\n"
    rejects(make(tmp_path, gyro=gyro), "gyro.csv", "both rate columns", "increment columns")


def test_duplicate_column(tmp_path):
    star = STAR_CSV.replace("t,q0,q1,q2,q3,valid", "t,q0,q1,q2,q3,q0")
    rejects(make(tmp_path, star=star), "star.csv", "column 'q0' appears more than once")


def test_empty_file(tmp_path):
    rejects(make(tmp_path, gyro=""), "gyro.csv", "empty")


def test_blank_file(tmp_path):
    rejects(make(tmp_path, star="\n\r\n  \n"), "star.csv", "empty")


def test_header_only_file(tmp_path):
    rejects(make(tmp_path, star="t,q0,q1,q2,q3,valid\n"), "star.csv", "header only")


def test_header_and_blank_lines_only(tmp_path):
    rejects(make(tmp_path, gyro="t,wx,wy,wz\r\n\r\n,,,\r\n"), "gyro.csv", "header only")


def test_empty_header_line(tmp_path):
    rejects(make(tmp_path, gyro="\n" + GYRO_CSV), "gyro.csv line 1", "header is empty")


def test_binary_bytes_as_csv(tmp_path):
    noise = np.random.default_rng(3).integers(0, 256, 4000, dtype=np.uint8).tobytes()
    rejects(make(tmp_path, gyro=b"\x89PNG\r\n\x1a\n" + noise), "gyro.csv", "not a CSV file")


def test_non_utf8_header(tmp_path):
    rejects(make(tmp_path, gyro=b"t,w\xff\xfe,wy,wz\n0,1,2,3\n"), "gyro.csv line 1", "not a CSV file")


def test_parquet_bytes_named_csv(tmp_path):
    pq.write_table(pa.table({"t": [0.0, 1.0]}), tmp_path / "x.parquet")
    folder = make(tmp_path / "d", star=(tmp_path / "x.parquet").read_bytes())
    rejects(folder, "star.csv", "not a CSV file", "Parquet")


def test_csv_bytes_named_parquet(tmp_path):
    folder = make(tmp_path, gyro=None, files={"gyro.parquet": GYRO_CSV})
    rejects(folder, "gyro.parquet", "not a Parquet file")


def test_empty_parquet(tmp_path):
    folder = make(tmp_path, star=None, files={"star.parquet": b""})
    rejects(folder, "star.parquet", "empty")


def test_parquet_without_rows(tmp_path):
    empty = pa.table({c: pa.array([], pa.float64()) for c in ("t", "q0", "q1", "q2", "q3")})
    pq.write_table(empty, tmp_path / "star.parquet")
    rejects(make(tmp_path, star=None), "star.parquet", "no data rows")


# ---- cells and lines --------------------------------------------------------------------------


def test_text_cell_in_valid_row(tmp_path):
    gyro = replace_line(GYRO_CSV, 18 - 10, "0.6,1e-3,abc,3e-4")
    assert rejects(make(tmp_path, gyro=gyro)) == "gyro.csv line 8: column 'wy' is 'abc', expected a number"


def test_text_cell_in_row_marked_valid(tmp_path):
    star = replace_line(STAR_CSV, 4, "0.4,1,0,0,oops,1")
    assert rejects(make(tmp_path, star=star)) == "star.csv line 4: column 'q3' is 'oops', expected a number"


def test_text_time_in_valid_row(tmp_path):
    gyro = replace_line(GYRO_CSV, 5, "0.3s,1e-3,2e-3,3e-4")
    rejects(make(tmp_path, gyro=gyro), "gyro.csv line 5: column 't' is '0.3s'")


def test_na_spelling_is_text(tmp_path):
    gyro = replace_line(GYRO_CSV, 3, "0.1,NA,2e-3,3e-4")
    rejects(make(tmp_path, gyro=gyro), "gyro.csv line 3: column 'wx' is 'NA'")


def test_underscore_number_is_text(tmp_path):
    gyro = replace_line(GYRO_CSV, 3, "0.1,1_0,2e-3,3e-4")
    rejects(make(tmp_path, gyro=gyro), "gyro.csv line 3: column 'wx' is '1_0'")


def test_truncated_line_in_valid_row(tmp_path):
    gyro = replace_line(GYRO_CSV, 6, "0.4,1e-3")
    rejects(make(tmp_path, gyro=gyro), "gyro.csv line 6: truncated line (2 of 4 cells)")


def test_truncated_line_of_bytes_that_are_not_utf8(tmp_path, capfd):
    # pyarrow's invalid-row callback cannot decode the row: its traceback must not be printed
    gyro = replace_line(GYRO_CSV, 6, "@@").encode().replace(b"@@", b"0.4,\xff\xfe")
    rejects(make(tmp_path, gyro=gyro), "gyro.csv line 6: truncated line (2 of 4 cells)")
    assert "Traceback" not in capfd.readouterr().err


def test_truncated_last_line(tmp_path):
    star = STAR_CSV + "1.2,0.99"  # the file ends mid-row
    rejects(make(tmp_path, star=star), "star.csv line 8: truncated line")


def test_truncated_before_valid_cell(tmp_path):
    star = replace_line(STAR_CSV, 3, "0.2,1,0,0,0")  # the valid cell is lost too: not marked 0
    rejects(make(tmp_path, star=star), "star.csv line 3: truncated line (5 of 6 cells)")


def test_too_many_cells(tmp_path):
    gyro = replace_line(GYRO_CSV, 4, "0.2,1e-3,2e-3,3e-4,9")
    rejects(make(tmp_path, gyro=gyro), "gyro.csv line 4: 5 cells, expected 4")


@pytest.mark.parametrize(
    "cell, shown", [("2", "is 2"), ("yes", "'yes'"), ("", "empty"), ("0.5", "is 0.5"), ("1 x", "'1 x'")]
)
def test_valid_cell_not_zero_or_one(tmp_path, cell, shown):
    star = replace_line(STAR_CSV, 5, f"0.6,1,0,0,0,{cell}")
    rejects(make(tmp_path, star=star), "star.csv line 5: column 'valid' is", shown, "expected 0 or 1")


def test_valid_cell_not_zero_or_one_fast_path(tmp_path):
    star = replace_line(STAR_CSV, 5, "0.6,1,0,0,0,3")  # all numbers: pyarrow reads it, then the check
    rejects(make(tmp_path, star=star), "star.csv line 5: column 'valid' is 3, expected 0 or 1")


def test_parquet_column_of_wrong_type(tmp_path):
    tab = pa.table({"t": [0.0, 0.5, 1.0], "wx": ["1", "2", "3"], "wy": [0.0] * 3, "wz": [0.0] * 3})
    pq.write_table(tab, tmp_path / "gyro.parquet")
    rejects(make(tmp_path, gyro=None), "gyro.parquet: column 'wx' has type string, expected numbers")


def test_parquet_time_as_timestamp(tmp_path):
    t = pa.array([0, 500_000, 1_000_000], pa.timestamp("us"))
    tab = pa.table({"t": t, "wx": [0.0] * 3, "wy": [0.0] * 3, "wz": [0.0] * 3})
    pq.write_table(tab, tmp_path / "gyro.parquet")
    rejects(make(tmp_path, gyro=None), "gyro.parquet: column 't' has type timestamp")


def test_parquet_valid_column_of_text(tmp_path):
    tab = pa.table({"t": [0.0, 1.0], "q0": [1.0, 1.0], "q1": [0.0] * 2, "q2": [0.0] * 2,
                    "q3": [0.0] * 2, "valid": ["1", "1"]})
    pq.write_table(tab, tmp_path / "star.parquet")
    rejects(make(tmp_path, star=None), "star.parquet: column 'valid' has type string")


def test_parquet_valid_value_not_zero_or_one(tmp_path):
    tab = pa.table({"t": [0.0, 0.5, 1.0], "q0": [1.0] * 3, "q1": [0.0] * 3, "q2": [0.0] * 3,
                    "q3": [0.0] * 3, "valid": pa.array([1, 7, 1], pa.int8())})
    pq.write_table(tab, tmp_path / "star.parquet")
    rejects(make(tmp_path, star=None), "star.parquet row 2: column 'valid' is 7")


# ---- time -------------------------------------------------------------------------------------


def test_time_repeated(tmp_path):
    gyro = replace_line(GYRO_CSV, 7, "0.4,1e-3,2e-3,3e-4")  # line 6 holds t = 0.4 too
    rejects(make(tmp_path, gyro=gyro), "gyro.csv line 7: t = 0.4 does not increase", "on line 6")


def test_time_decreasing_star(tmp_path):
    star = replace_line(STAR_CSV, 4, "0.1,1,0,0,0,1")
    rejects(make(tmp_path, star=star), "star.csv line 4: t = 0.1 does not increase", "t = 0.2 on line 3")


def test_time_decreasing_after_invalid_rows(tmp_path):
    # valid=0 rows are skipped; the check compares line 6 with line 3, the last row in use
    star = STAR_CSV.splitlines()
    star[3] = "9,1,0,0,0,0"
    star[4] = "nan,,,,,0"
    star[5] = "0.1,1,0,0,0,1"
    rejects(make(tmp_path, star="\n".join(star) + "\n"), "star.csv line 6: t = 0.1", "on line 3")


def test_time_decreasing_parquet_row(tmp_path):
    tab = pa.table({"t": [0.0, 0.5, 0.25, 1.0], "wx": [0.0] * 4, "wy": [0.0] * 4, "wz": [0.0] * 4})
    pq.write_table(tab, tmp_path / "gyro.parquet")
    rejects(make(tmp_path, gyro=None), "gyro.parquet row 3: t = 0.25 does not increase", "on row 2")


def test_streams_do_not_overlap(tmp_path):
    star = STAR_CSV.replace("\n0.", "\n10.").replace("\n1.0,", "\n11.0,")
    rejects(make(tmp_path, star=star), "gyro.csv and star.csv", "do not overlap")


def test_latency_shift_removes_overlap(tmp_path):
    # star tags 0..1 s, latency 1 s: measurements at -1..0 s, touching gyro 0..1 s in one instant
    msg = rejects(make(tmp_path, meta={"star_latency_s": 1.0}), "do not overlap", "star_latency_s = 1")
    assert "star t from -1" in msg


def test_no_usable_star_sample(tmp_path):
    star = "t,q0,q1,q2,q3,valid\n0,1,0,0,0,0\n0.5,nan,0,0,0,1\n1,2,0,0,0,1\n"
    rejects(make(tmp_path, star=star), "star.csv: no usable star sample", "1 marked valid=0, 2 dropped")


def test_no_usable_gyro_sample(tmp_path):
    gyro = "t,wx,wy,wz,valid\n0,1,2,3,0\n1,nan,2,3,1\n"
    rejects(make(tmp_path, gyro=gyro), "gyro.csv: no usable gyro data")


def test_single_increment_row(tmp_path):
    gyro = "t,dthx,dthy,dthz\n0,0,0,0\n"
    rejects(make(tmp_path, gyro=gyro), "gyro.csv", "at least 2 usable increment rows")


def test_increment_rows_none_consecutive(tmp_path):
    # rows 0 and 2 kept, row 1 dropped: row 2's interval has no start in the data, and no
    # neighbouring interval to bridge it from (was a ValueError from np.interp: exit 1)
    gyro = "t,dthx,dthy,dthz,valid\n0,0,0,0,1\n1,x,0,0,0\n2,1e-3,0,0,1\n"
    rejects(make(tmp_path, gyro=gyro), "gyro.csv", "no usable gyro data", "2 consecutive", "line 4")


# ---- meta.json --------------------------------------------------------------------------------


def test_meta_not_json(tmp_path):
    rejects(make(tmp_path, meta='{"q_BS": [1, 0, 0, 0],}'), "meta.json: not valid JSON (line 1")


def test_meta_not_utf8(tmp_path):
    rejects(make(tmp_path, meta=b'{"a": "\xff"}'), "meta.json: not JSON")


def test_meta_not_an_object(tmp_path):
    rejects(make(tmp_path, meta="[1, 0, 0, 0]"), "meta.json: expected a JSON object", "list")


@pytest.mark.parametrize("key", ["q_BG", "q_BS"])
@pytest.mark.parametrize(
    "value, fragment",
    [
        ([1, 0, 0], "must be 4 numbers"),
        ([1, 0, 0, "0"], "must be 4 numbers"),
        ([True, 0, 0, 0], "must be 4 numbers"),
        ([[1, 0, 0, 0]], "must be 4 numbers"),
        (1.0, "must be 4 numbers"),
        ([0, 0, 0, 0], "non-zero norm"),
        ([2, 0, 0, 0], "must be a unit quaternion"),
        ([1.00001, 0, 0, 0], "must be a unit quaternion"),
    ],
)
def test_meta_quaternion_wrong(tmp_path, key, value, fragment):
    rejects(make(tmp_path, meta={key: value}), f"meta.json: key {key!r}", fragment)


def test_meta_quaternion_nan(tmp_path):
    rejects(make(tmp_path, meta='{"q_BS": [NaN, 0, 0, 1]}'), "meta.json: key 'q_BS' must be 4 numbers")


@pytest.mark.parametrize("key", ["gyro_arw", "gyro_rrw"])
@pytest.mark.parametrize("value", [-1e-5, "4e-5", [4e-5], True])
def test_meta_gyro_noise_wrong(tmp_path, key, value):
    rejects(make(tmp_path, meta={key: value}), f"meta.json: key {key!r} must be a non-negative number",
            f"got {json.dumps(value)}")


@pytest.mark.parametrize("value", [[1, 2], [1e-5, 1e-5, 0.0], [1e-5, -1e-5, 1e-4], 1e-5, [1, 2, "3"]])
def test_meta_star_sigma_wrong(tmp_path, value):
    rejects(make(tmp_path, meta={"star_sigma": value}),
            "meta.json: key 'star_sigma' must be 3 positive numbers",
            f"got {json.dumps(value)}")


def test_meta_star_sigma_message_as_briefed(tmp_path):
    msg = rejects(make(tmp_path, meta={"star_sigma": [1, 2]}))
    assert msg == ("meta.json: key 'star_sigma' must be 3 positive numbers (rad, 1σ about S x, y, z), "
                   "got [1, 2]")


@pytest.mark.parametrize("value", ["0.1", [0.1], False])
def test_meta_latency_wrong(tmp_path, value):
    rejects(make(tmp_path, meta={"star_latency_s": value}),
            "meta.json: key 'star_latency_s' must be a finite number")


@pytest.mark.parametrize("value", ["yesterday", "2024-13-01T00:00:00Z", 20240101, ["2024-01-01"]])
def test_meta_epoch_wrong(tmp_path, value):
    rejects(make(tmp_path, meta={"epoch": value}), "meta.json: key 'epoch' must be an ISO 8601")


# ---- truth ------------------------------------------------------------------------------------

_TRUTH = {"gyro_bias": [0, 0, 0], "gyro_matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
          "scale_factor_error": [0, 0, 0], "misalignment": [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
          "q_BS_actual": [1, 0, 0, 0], "method": "truth"}


def test_truth_json_missing_key(tmp_path):
    truth = {k: v for k, v in _TRUTH.items() if k != "misalignment"}
    rejects(make(tmp_path, files={"truth.json": json.dumps(truth)}), "truth.json: missing key 'misalignment'")


def test_truth_json_wrong_shape(tmp_path):
    truth = dict(_TRUTH, gyro_matrix=[[1, 0, 0], [0, 1, 0]])
    rejects(make(tmp_path, files={"truth.json": json.dumps(truth)}),
            "truth.json: key 'gyro_matrix' must be a 3x3")


def test_truth_table_missing_column(tmp_path):
    files = {"truth.json": json.dumps(_TRUTH), "truth.csv": "t,q0,q1,q2,q3,wx,wy\n0,1,0,0,0,0,0\n"}
    rejects(make(tmp_path, files=files), "truth.csv: missing column 'wz'")


def test_truth_table_time_not_increasing(tmp_path):
    table = "t,q0,q1,q2,q3,wx,wy,wz\n0,1,0,0,0,0,0,0\n0,1,0,0,0,0,0,0\n"
    files = {"truth.json": json.dumps(_TRUTH), "truth.csv": table}
    rejects(make(tmp_path, files=files), "truth.csv line 3: t = 0 does not increase")


@pytest.mark.parametrize("bad_cell", ["", "x"])  # "": the fast path; "x" in a valid=0 row: the slow one
def test_line_numbers_count_blank_lines(tmp_path, bad_cell):
    lines = GYRO_CSV.replace("t,wx,wy,wz", "t,wx,wy,wz,valid").splitlines()
    lines = [lines[0]] + [f"{r},1" for r in lines[1:]]
    lines[2] = f"0.1,{bad_cell},0,0,0"  # line 3, marked valid = 0
    lines[4:4] = ["", "\r"]  # blank lines 5 and 6
    lines[9] = "0.3,0,0,0,1"  # line 10 goes back to t = 0.3 after t = 0.5 on line 9
    rejects(make(tmp_path, gyro="\n".join(lines) + "\n"), "gyro.csv line 10: t = 0.3", "t = 0.5 on line 9")
