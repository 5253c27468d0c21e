"""``orbcal import`` at the edges: a leap second inside the data, counter wraps and resets,
duplicates across daily files, missing channels of an N-gyro unit and of a triad, and the
kernels compiled against plain Python."""

import numpy as np
import pytest
from import_cases import read_out, run_import, simulated, write_text

from orbcal.telemetry.importer.channels import _angle_kernel, _group_kernel, angle_increments, group_instants
from orbcal.telemetry.reader import read_dataset
from orbcal.units import DEG

STAR_ISO = """
[star]
files = ["star.csv"]
time = { columns = ["time"], kind = "iso" }
quaternion = { columns = ["q0", "q1", "q2", "q3"] }
"""


def _leap_times():
    """2016-12-31T23:59:58 .. 2017-01-01T00:00:02 every 0.25 s on UTC, through 23:59:60."""
    out = []
    for sec in ("58", "59", "60"):
        out += [f"2016-12-31T23:59:{sec}.{f:02d}" for f in (0, 25, 50, 75)]
    for sec in ("00", "01"):
        out += [f"2017-01-01T00:00:{sec}.{f:02d}Z" for f in (0, 25, 50, 75)]
    return out + ["2017-001T00:00:02"]


def _iso_files(folder, times, epoch, scale):
    """gyro.csv and star.csv stamped with the ISO ``times``, and their mapping (the path)."""
    write_text(folder / "gyro.csv", "time,a,b,c\n" + "".join(f"{s},1e-3,2e-3,3e-3\n" for s in times))
    write_text(folder / "star.csv", "time,q0,q1,q2,q3\n" + "".join(f"{s},1,0,0,0\n" for s in times))
    return write_text(folder / "m.toml", f"""
[time]
epoch = "{epoch}"
time_system = "{scale}"
[gyro]
files = ["gyro.csv"]
time = {{ columns = ["time"], kind = "iso" }}
channels = ["a", "b", "c"]
{STAR_ISO}""")


def test_a_leap_second_inside_the_data_is_one_more_second(tmp_path):
    times = _leap_times()
    m = _iso_files(tmp_path, times, "2016-12-31T23:59:58", "UTC")
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    gyro, star, _ = read_out(tmp_path / "out")
    np.testing.assert_array_equal(gyro["t"], np.arange(len(times)) * 0.25)  # 23:59:60 is a second of its own
    np.testing.assert_array_equal(star["t"], gyro["t"])
    # the same instants on TAI: 23:59:58 UTC is 00:00:34 TAI (TAI - UTC = 36 s, then 37 s)
    tai_text = [f"2017-01-01T00:00:{34 + x:09.6f}" for x in np.arange(len(times)) * 0.25]
    m = _iso_files(tmp_path, tai_text, "2017-01-01T00:00:34", "TAI")
    res = run_import(m, tmp_path / "out_tai")
    assert res.exit_code == 0, res.output
    gyro_tai, _, _ = read_out(tmp_path / "out_tai")
    np.testing.assert_allclose(gyro_tai["t"], gyro["t"], rtol=0, atol=1e-12)


def test_a_sixtieth_second_off_a_leap_day_is_refused(tmp_path):
    write_text(tmp_path / "gyro.csv", "time,a,b,c\n2016-12-30T23:59:59,0,0,0\n2016-12-30T23:59:60,0,0,0\n")
    write_text(tmp_path / "star.csv", "time,q0,q1,q2,q3\n2016-12-30T23:59:59,1,0,0,0\n")
    m = write_text(tmp_path / "m.toml", f"""
[time]
epoch = "2016-12-30T00:00:00"
[gyro]
files = ["gyro.csv"]
time = {{ columns = ["time"], kind = "iso" }}
channels = ["a", "b", "c"]
{STAR_ISO}""")
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 2 and "gyro.csv line 3" in res.output and "gyro.time.columns" in res.output


def _counter(cum_deg, reset_at=None):
    """A running angle counter in deg that wraps at ±180 deg and restarts from 0 at ``reset_at``."""
    c = cum_deg.copy()
    if reset_at is not None:
        c[reset_at:] -= c[reset_at]
    return (c + 180.0) % 360.0 - 180.0


def test_wraps_are_unwrapped_and_resets_cut():
    rng = np.random.default_rng(4)
    inc = np.column_stack([np.full(400, 1.7), rng.normal(0, 0.3, 400), np.full(400, -2.9)])
    cum = np.cumsum(inc, axis=0) + np.array([10.0, 0.0, -30.0])
    a = np.column_stack([_counter(cum[:, 0], reset_at=250), _counter(cum[:, 1]), _counter(cum[:, 2])])
    out = angle_increments(a, np.ones(a.shape, bool), wrap=360.0, max_step=5.0)
    steps = np.abs(np.diff(a, axis=0)) > 180.0  # independent count of the counter's jumps
    steps[249, 0] = False  # the reset (step into row 250) is no wrap
    assert out.resets.tolist() == [1, 0, 0]
    assert out.wraps.tolist() == steps.sum(axis=0).tolist()
    assert out.wraps[0] > 0 and out.wraps[2] > 0
    assert not out.ok[250, 0] and out.ok[251, 0] and out.ok[250, 1:].all()
    keep = out.ok.copy()
    keep[0] = False
    np.testing.assert_allclose(out.dtheta[keep], inc[keep], rtol=0, atol=1e-12)


def test_wraps_and_resets_through_the_command(tmp_path):
    inc = np.column_stack([np.full(200, 1.7), np.full(200, 0.2), np.full(200, -2.9)])
    a = np.column_stack([_counter(np.cumsum(inc[:, 0]), reset_at=120), _counter(np.cumsum(inc[:, 1])),
                         _counter(np.cumsum(inc[:, 2]))])
    rows = [f"{k * 0.1:.1f} {i + 1} {float(a[k, i])!r}" for k in range(200) for i in range(3)]
    write_text(tmp_path / "imu.txt", "t gyro angle\n" + "\n".join(rows) + "\n")
    write_text(tmp_path / "star.csv", "t,q0,q1,q2,q3\n0,1,0,0,0\n10,1,0,0,0\n")
    m = write_text(tmp_path / "m.toml", """
[time]
epoch = "2024-01-01T00:00:00"
[gyro]
files = ["imu.txt"]
format = "text"
time = { columns = ["t"] }
layout = "long"
channel_column = "gyro"
value_column = "angle"
channels = [1, 2, 3]
quantity = "angle"
unit = "deg"
angle_wrap = 360.0
angle_max_step = 5.0
[star]
files = ["star.csv"]
time = { columns = ["t"] }
quaternion = { columns = ["q0", "q1", "q2", "q3"] }
""")
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    gyro, _, meta = read_out(tmp_path / "out")
    assert meta["import"]["gyro"]["resets"] == [1, 0, 0]
    assert meta["import"]["gyro"]["wraps"][0] > 0 and meta["import"]["gyro"]["wraps"][2] > 0
    assert "resets 1" in res.output
    assert gyro["valid"].tolist().count(0) == 1 and gyro["valid"][120] == 0
    ok = gyro["valid"] == 1
    ok[0] = False
    np.testing.assert_allclose(gyro["dthz"][ok], -2.9 * DEG, rtol=1e-9)


@pytest.fixture(scope="module")
def run():
    return simulated("rate", 30.0)


def _csv(path, t, cols):
    header = "t," + ",".join(cols)
    body = "".join(f"{x!r}," + ",".join(repr(v) for v in row) + "\n"
                   for x, row in zip(t.tolist(), np.column_stack(list(cols.values())).tolist(), strict=True))
    write_text(path, header + "\n" + body)


DAILY = """
[time]
epoch = "2023-06-01T00:00:00"
[gyro]
files = ["gyro_*.csv"]
time = { columns = ["t"] }
channels = ["wx", "wy", "wz"]
[star]
files = ["star_2023-06-02.csv", "star_2023-06-01.csv"]
time = { columns = ["t"] }
quaternion = { columns = ["q0", "q1", "q2", "q3"] }
"""


def test_duplicates_across_daily_files_are_removed_and_counted(run, tmp_path):
    w = {"wx": run.gyro[:, 0], "wy": run.gyro[:, 1], "wz": run.gyro[:, 2].copy()}
    q = {f"q{i}": run.q_IS[:, i] for i in range(4)}
    _csv(tmp_path / "gyro_2023-06-01.csv", run.t_gyro[:180], {k: v[:180] for k, v in w.items()})
    w2 = {k: v[170:].copy() for k, v in w.items()}
    w2["wz"][0] += 1e-9  # one repeated row that differs: the first file's row is kept
    _csv(tmp_path / "gyro_2023-06-02.csv", run.t_gyro[170:], w2)
    _csv(tmp_path / "star_2023-06-01.csv", run.t_star[:80], {k: v[:80] for k, v in q.items()})
    _csv(tmp_path / "star_2023-06-02.csv", run.t_star[75:], {k: v[75:] for k, v in q.items()})
    m = write_text(tmp_path / "m.toml", DAILY)
    res = run_import(m, tmp_path / "out", "--format", "csv")
    assert res.exit_code == 0, res.output
    gyro, star, meta = read_out(tmp_path / "out")
    np.testing.assert_array_equal(gyro["t"], run.t_gyro)
    np.testing.assert_array_equal(np.column_stack([gyro["wx"], gyro["wy"], gyro["wz"]]), run.gyro)
    np.testing.assert_array_equal(star["t"], run.t_star)
    g, s = meta["import"]["gyro"], meta["import"]["star"]
    assert (g["duplicates_removed"], g["duplicates_differing"]) == (10, 1)
    assert (s["duplicates_removed"], s["duplicates_differing"]) == (5, 0)
    assert [f["rows"] for f in g["files"]] == [180, len(run.t_gyro) - 170]
    assert "10 duplicate(s) removed (1 with different values)" in res.output
    read_dataset(tmp_path / "out")


def test_a_time_repeated_within_one_file_is_refused(run, tmp_path):
    t = run.t_gyro[:50].copy()
    t[20] = t[19]
    _csv(tmp_path / "gyro_a.csv", t, {"wx": run.gyro[:50, 0], "wy": run.gyro[:50, 1], "wz": run.gyro[:50, 2]})
    _csv(tmp_path / "star_2023-06-01.csv", run.t_star[:10], {f"q{i}": run.q_IS[:10, i] for i in range(4)})
    _csv(tmp_path / "star_2023-06-02.csv", run.t_star[10:20], {f"q{i}": run.q_IS[10:20, i] for i in range(4)})
    m = write_text(tmp_path / "m.toml", DAILY)
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 2 and "gyro_a.csv line 22" in res.output and "line 21" in res.output


def test_missing_channels_of_a_skewed_unit_and_of_a_triad(run, tmp_path):
    n = 40
    axes = np.array([[1, 0, 1], [0, 1, 1], [-1, 0, 1], [0, -1, 1]]) / np.sqrt(2)
    w = run.gyro[:n] @ axes.T
    w[5, 2] = np.nan  # gyro 3 fails for one row
    _csv(tmp_path / "g.csv", run.t_gyro[:n], {f"g{i + 1}": w[:, i] for i in range(4)})
    _csv(tmp_path / "star.csv", run.t_star[:20], {f"q{i}": run.q_IS[:20, i] for i in range(4)})
    rows = ", ".join(f"[{a:.4f}, {b:.4f}, {c:.4f}]" for a, b, c in axes)
    m = write_text(tmp_path / "m.toml", f"""
[time]
epoch = "2023-06-01T00:00:00"
[gyro]
files = ["g.csv"]
time = {{ columns = ["t"] }}
channels = ["g1", "g2", "g3", "g4"]
axes_B = [{rows}]
[star]
files = ["star.csv"]
time = {{ columns = ["t"] }}
quaternion = {{ columns = ["q0", "q1", "q2", "q3"] }}
""")
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    gyro, _, meta = read_out(tmp_path / "out")
    assert [k for k in gyro if k.startswith("w")] == ["w1", "w2", "w3", "w4"]
    assert np.flatnonzero(gyro["valid3"] == 0).tolist() == [5] and gyro["valid1"].all()
    np.testing.assert_allclose(np.linalg.norm(meta["gyro_axes_B"], axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(meta["gyro_axes_B"], axes, atol=1e-4)
    assert "q_BG" not in meta
    # a triad: the row is marked invalid as a whole
    _csv(tmp_path / "g.csv", run.t_gyro[:n], {"a": w[:, 0], "b": w[:, 1], "c": w[:, 2]})
    m.write_text(m.read_text().replace('"g1", "g2", "g3", "g4"', '"a", "b", "c"').replace(f"axes_B = [{rows}]", ""))
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    gyro, _, meta = read_out(tmp_path / "out")
    assert np.flatnonzero(gyro["valid"] == 0).tolist() == [5] and "w1" not in gyro
    assert meta["q_BG"] == [1.0, 0.0, 0.0, 0.0]


def test_the_kernels_compiled_equal_plain_python():
    rng = np.random.default_rng(11)
    t = np.sort(rng.uniform(0, 10, 300))
    ch = rng.integers(0, 3, 300)
    a, b = np.empty(300, np.int64), np.empty(300, np.int64)
    assert _group_kernel(t, ch, 3, 0.05, a) == _group_kernel.py_func(t, ch, 3, 0.05, b)
    np.testing.assert_array_equal(a, b)
    assert group_instants(t, ch, 3, 0.05)[1] == int(a.max()) + 1
    ang = np.cumsum(rng.normal(0, 2.0, (200, 3)), axis=0) % 360.0
    present = rng.uniform(size=(200, 3)) > 0.05
    outs = []
    for k in (_angle_kernel, _angle_kernel.py_func):
        d, ok = np.empty((200, 3)), np.empty((200, 3), bool)
        wr, rs = np.zeros(3, np.int64), np.zeros(3, np.int64)
        k(ang, present, 360.0, 4.0, d, ok, wr, rs)
        outs.append((d, ok, wr, rs))
    for x, y in zip(*outs, strict=True):
        np.testing.assert_array_equal(x, y)


def test_parquet_timestamps_read_as_iso_times(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    stamps = np.array(["2023-06-01T00:00:00.1", "2023-06-01T00:00:00.35", "2023-06-01T00:00:01"], "datetime64[us]")
    for tz, scale in ((None, "GPS"), ("UTC", "UTC")):
        col = pa.array(stamps, pa.timestamp("us", tz=tz))
        pq.write_table(pa.table({"ts": col, "a": [0.0] * 3, "b": [0.0] * 3, "c": [0.0] * 3}), tmp_path / "g.parquet")
        pq.write_table(pa.table({"ts": col, "q0": [1.0] * 3, "q1": [0.0] * 3, "q2": [0.0] * 3, "q3": [0.0] * 3}),
                       tmp_path / "s.parquet")
        m = write_text(tmp_path / "m.toml", f"""
[time]
epoch = "2023-06-01T00:00:00"
time_system = "{scale}"
[gyro]
files = ["g.parquet"]
format = "parquet"
time = {{ columns = ["ts"], kind = "iso" }}
channels = ["a", "b", "c"]
[star]
files = ["s.parquet"]
format = "parquet"
time = {{ columns = ["ts"], kind = "iso" }}
quaternion = {{ columns = ["q0", "q1", "q2", "q3"] }}
""")
        res = run_import(m, tmp_path / "out")
        assert res.exit_code == 0, res.output
        gyro, star, _ = read_out(tmp_path / "out")
        np.testing.assert_allclose(gyro["t"], [0.1, 0.35, 1.0], rtol=0, atol=1e-12)


def test_a_day_of_year_epoch_is_written_to_meta_json_in_its_calendar_form(tmp_path):
    # the mapping may name its epoch as a day of the year; meta.json, which the dataset reader
    # and a star.aem take as datetime.fromisoformat does, gets the same instant as a date
    m = _iso_files(tmp_path, [f"2023-152T00:00:0{k}" for k in range(5)], "2023-152T00:00:01.5", "GPS")
    res = run_import(m, tmp_path / "out")
    assert res.exit_code == 0, res.output
    ds = read_dataset(tmp_path / "out")
    assert ds.epoch == "2023-06-01T00:00:01.500000000" and ds.meta["time_system"] == "GPS"
    np.testing.assert_array_equal(ds.gyro.t, np.arange(5) - 1.5)
