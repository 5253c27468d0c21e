"""Every bad mapping (and every mismatch between a mapping and its files) exits 2 with one
line that names the mapping key, and the file and its line where there is one."""

import re

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from import_cases import SHARED, one_line_error, run_import, write_text

from orbcal.errors import ImportMappingError
from orbcal.telemetry.importer import parse_mapping

BASE = """
[time]
epoch = "2023-06-01T00:00:00"
time_system = "UTC"
[gyro]
files = ["gyro.csv"]
time = { columns = ["t"] }
channels = ["wx", "wy", "wz"]
unit = "rad/s"
valid = { column = "flag", equals = [0] }
[star]
files = ["star.csv"]
time = { columns = ["t"] }
head_column = "head"
quaternion = { columns = ["q0", "q1", "q2", "q3"] }
valid = { column = "ok", bits_clear = 1 }
heads = { 1 = { q_BS = [1, 0, 0, 0] }, 2 = { q_BS = [0.5, 0.5, 0.5, 0.5] } }
"""

LONG = """
[time]
epoch = "2023-06-01T00:00:00"
[gyro]
files = ["imu.txt"]
format = "text"
header_end = "# end"
names = ["t", "id", "angle"]
time = { columns = ["t"] }
layout = "long"
channel_column = "id"
value_column = "angle"
channels = [1, 2, 3]
quantity = "angle"
unit = "deg"
[star]
files = ["star.csv"]
time = { columns = ["t"] }
quaternion = { columns = ["q0", "q1", "q2", "q3"] }
"""

GYRO = "t,wx,wy,wz,flag\n" + "".join(f"{k * 0.1:.1f},1e-3,2e-3,3e-3,0\n" for k in range(10))
STAR = "t,q0,q1,q2,q3,head,ok\n" + "".join(f"{k * 0.2:.1f},1,0,0,0,{1 + k % 2},0\n" for k in range(10))
IMU = "# a header\n# end\n" + "".join(f"{k * 0.1:.1f} {i} {k * 0.01:.3f}\n" for k in range(10) for i in (1, 2, 3))


def _setup(tmp_path, mapping=BASE):
    write_text(tmp_path / "gyro.csv", GYRO)
    write_text(tmp_path / "star.csv", STAR)
    write_text(tmp_path / "imu.txt", IMU)
    return write_text(tmp_path / "m.toml", mapping)


def _line(text: str, n: int, new: str) -> str:
    lines = text.splitlines(keepends=True)
    lines[n - 1] = new + "\n"
    return "".join(lines)


# (id, base mapping, mapping edits [(old, new)], file edits {name: text or bytes}, expected fragments)
CASES = [
    ("unknown top-level key", BASE, [("[star]", "[extra]\nx = 1\n[star]")], {}, ["m.toml", "key extra", "unknown key"]),
    ("unknown gyro key", BASE, [('unit = "rad/s"', 'unit = "rad/s"\nlayot = "long"')], {},
     ["key gyro.layot", "unknown key"]),
    ("unknown key in an inline table", BASE, [('time = { columns = ["t"] }\nchannels',
                                               'time = { columns = ["t"], kinds = "iso" }\nchannels')], {},
     ["key gyro.time.kinds", "unknown key"]),
    ("unknown key in a head", BASE, [("2 = { q_BS", "2 = { qBS")], {}, ["key star.heads.2.qBS", "unknown key"]),
    ("not TOML", BASE, [("[gyro]", "[gyro")], {}, ["m.toml", "not valid TOML"]),
    ("no star section", BASE.split("[star]")[0], [], {}, ["key star", "missing"]),
    ("unknown unit", BASE, [('unit = "rad/s"', 'unit = "rpm"')], {}, ["key gyro.unit", "'rpm'", "rad/s, deg/s"]),
    ("a rate unit for increments", BASE, [('unit = "rad/s"', 'unit = "deg/s"\nquantity = "increment"')], {},
     ["key gyro.unit", "'deg/s'", "increment"]),
    ("unknown time system", BASE, [('"UTC"', '"UT1"')], {}, ["key time.time_system", "UT1"]),
    ("epoch no ISO time", BASE, [('"2023-06-01T00:00:00"', '"June 1st"')], {}, ["key time.epoch", "June 1st"]),
    ("origin no ISO time", BASE, [('time = { columns = ["t"] }\nchannels',
                                   'time = { columns = ["t"], origin = "noon" }\nchannels')], {},
     ["key gyro.time.origin", "noon"]),
    ("fraction_unit with seconds", BASE, [('time = { columns = ["t"] }\nchannels',
                                           'time = { columns = ["t"], fraction_unit = "us" }\nchannels')], {},
     ["key gyro.time.fraction_unit"]),
    ("axes_B of the wrong shape", BASE, [('unit = "rad/s"', 'unit = "rad/s"\naxes_B = [[1, 0, 0], [0, 1, 0]]')], {},
     ["key gyro.axes_B", "3x3"]),
    ("q_BS not unit", BASE, [("2 = { q_BS = [0.5, 0.5, 0.5, 0.5] }", "2 = { q_BS = [1, 1, 0, 0] }")], {},
     ["key star.heads.2.q_BS", "unit quaternion"]),
    ("glob matches no file", BASE, [('files = ["gyro.csv"]', 'files = ["gyro_*.csv"]')], {},
     ["key gyro.files", "'gyro_*.csv'", "matches no file"]),
    ("missing time column", BASE, [('time = { columns = ["t"] }\nchannels', 'time = { columns = ["time"] }\nchannels')],
     {}, ["key gyro.time.columns", "gyro.csv", "no column 'time'"]),
    ("missing channel column", BASE, [('"wx", "wy", "wz"', '"wx", "wy", "w_z"')], {},
     ["key gyro.channels", "gyro.csv", "no column 'w_z'"]),
    ("missing valid column", BASE, [('column = "flag"', 'column = "status"')], {},
     ["key gyro.valid.column", "gyro.csv", "'status'"]),
    ("missing channel in long", LONG, [("channels = [1, 2, 3]", "channels = [1, 2, 4]")], {},
     ["key gyro.channels", "channel 4", "imu.txt"]),
    ("missing head", BASE, [("heads = { 1 =", "heads = { 3 = { q_BS = [1, 0, 0, 0] }, 1 =")], {},
     ["key star.heads.3", "head 3", "star.csv"]),
    ("text in a valid row", BASE, [], {"gyro.csv": _line(GYRO, 5, "0.3,abc,2e-3,3e-3,0")},
     ["key gyro.channels", "gyro.csv line 5", "'wx'"]),
    ("text time in a valid row", BASE, [], {"gyro.csv": _line(GYRO, 4, "x,1e-3,2e-3,3e-3,0")},
     ["key gyro.time.columns", "gyro.csv line 4"]),
    ("bad ISO time in a valid row", BASE, [('time = { columns = ["t"] }\nchannels',
                                            'time = { columns = ["t"], kind = "iso" }\nchannels')],
     {"gyro.csv": "t,wx,wy,wz,flag\n2023-06-01T00:00:00,0,0,0,0\n2023-06-01T00:00:61,0,0,0,0\n"},
     ["key gyro.time.columns", "gyro.csv line 3", "00:00:61"]),
    ("a flag that is no integer", BASE, [], {"star.csv": _line(STAR, 3, "0.2,1,0,0,0,2,zero")},
     ["key star.valid.column", "star.csv line 3", "'zero'"]),
    ("a head id that is no integer", BASE, [], {"star.csv": _line(STAR, 2, "0.0,1,0,0,0,one,0")},
     ["key star.head_column", "star.csv line 2", "'one'"]),
    ("a truncated line", BASE, [], {"gyro.csv": _line(GYRO, 7, "0.5,1e-3")}, ["key gyro.files", "gyro.csv line 7",
                                                                               "2 cells, expected 5"]),
    ("header_end absent", LONG, [('header_end = "# end"', 'header_end = "# End of header"')], {},
     ["key gyro.header_end", "imu.txt", "'# End of header'"]),
    ("binary bytes", BASE, [], {"gyro.csv": b"\x00\x01\x02PK\x03\x04" * 20}, ["key gyro.files", "gyro.csv", "binary"]),
    ("bytes that are not UTF-8", BASE, [], {"gyro.csv": GYRO.encode() + b"1.0,\xff\xfe,0,0,0\n"},
     ["key gyro.files", "gyro.csv line 12", "UTF-8"]),
    ("a short row that is not UTF-8 (pyarrow's row callback cannot decode it)", BASE, [],
     {"gyro.csv": GYRO.encode() + b"\xff.0,1\n"}, ["key gyro.files", "gyro.csv line 12", "UTF-8"]),
    ("csv declared parquet", BASE, [('files = ["gyro.csv"]', 'files = ["gyro.csv"]\nformat = "parquet"')], {},
     ["key gyro.files", "gyro.csv", "not a Parquet file"]),
    ("a within-file repeat", BASE, [], {"gyro.csv": _line(GYRO, 4, "0.1,1e-3,2e-3,3e-3,0")},
     ["key gyro.time", "gyro.csv line 4", "line 3"]),
]


@pytest.mark.parametrize("base, edits, files, expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_mapping_exits_2_with_one_line(tmp_path, base, edits, files, expected):
    text = base
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    m = _setup(tmp_path, text)
    for name, content in files.items():
        (tmp_path / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    line = one_line_error(run_import(m, tmp_path / "out"))
    for frag in expected:
        assert frag in line, (frag, line)


def test_the_base_cases_import(tmp_path):
    for mapping in (BASE, LONG):
        m = _setup(tmp_path, mapping)
        res = run_import(m, tmp_path / "out")
        assert res.exit_code == 0, res.output


def test_text_in_an_invalid_row_is_ignored(tmp_path):
    m = _setup(tmp_path)
    write_text(tmp_path / "gyro.csv", _line(GYRO, 5, "0.3,abc,,x,1"))
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    assert "1 invalid" in res.output


def test_a_parquet_column_of_text_for_numbers(tmp_path):
    m = _setup(tmp_path, BASE.replace('files = ["gyro.csv"]', 'files = ["g.parquet"]\nformat = "parquet"'))
    pq.write_table(pa.table({"t": [0.0, 0.1], "wx": ["a", "b"], "wy": [0.0, 0.0], "wz": [0.0, 0.0],
                             "flag": [0, 0]}), tmp_path / "g.parquet")
    line = one_line_error(run_import(m, tmp_path / "out"))
    assert "key gyro.channels" in line and "g.parquet" in line and "'wx' is string" in line


def test_paths_the_system_refuses(tmp_path):
    m = _setup(tmp_path)
    line = one_line_error(run_import(tmp_path / "nope.toml", tmp_path / "out"))
    assert "nope.toml" in line
    line = one_line_error(run_import(m, tmp_path / "out", "--data-dir", str(tmp_path / "nodir")))
    assert "nodir" in line
    write_text(tmp_path / "afile", "x")
    line = one_line_error(run_import(m, tmp_path / "afile"))
    assert "afile" in line


def test_parse_mapping_names_the_key():
    with pytest.raises(ImportMappingError, match=r"^x.toml: key gyro.quantity: "):
        parse_mapping(BASE.replace('unit = "rad/s"', 'quantity = "speed"'), "x.toml")


def test_the_contracts_example_mapping_parses():
    page = SHARED / "interface.md"
    if not page.exists():
        pytest.skip("../shared/interface.md is absent")
    blocks = re.findall(r"```toml\n(.*?)```", page.read_text(), re.S)
    example = next(b for b in blocks if "[gyro]" in b and "[star]" in b)
    m = parse_mapping(example, "interface.md")
    assert m.gyro.layout == "long" and m.gyro.quantity == "angle" and set(m.star.heads) == {"1", "2"}
