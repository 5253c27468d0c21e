"""Parquet read by row groups into preallocated arrays, and the lazy truth table (issue 8).

Oracle: pyarrow's whole-table read (``pq.read_table(...).to_pydict()``), converted to float64
by numpy. Row groups of different Arrow types (float32, integers, dictionary, nulls) in one
file, the reader's block handed on without a copy, arrays never aliased, progress, and the
truth table checked at once but read on first use.
"""

import json
import pickle

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from orbcal.errors import DatasetError
from orbcal.telemetry import _truth
from orbcal.telemetry.dataset import Dataset
from orbcal.telemetry.reader import read_dataset

_TRUTH_JSON = {"gyro_bias": [1e-4, 2e-4, 3e-4], "gyro_matrix": np.eye(3).tolist(),
               "scale_factor_error": [0, 0, 0], "misalignment": np.zeros((3, 3)).tolist(),
               "q_BS_actual": [1, 0, 0, 0], "method": "truth"}


def _write_row_groups(path, groups):
    """One Parquet file whose row groups are the given pyarrow tables (one schema)."""
    with pq.ParquetWriter(path, groups[0].schema) as w:
        for g in groups:
            w.write_table(g, row_group_size=len(g))


def _gyro_groups(rng, n_groups=4, m=500):
    out, t0 = [], 0.0
    for _ in range(n_groups):
        t = t0 + 0.1 * np.arange(1, m + 1)
        t0 = t[-1]
        w = rng.normal(0.0, 0.01, (m, 3))
        out.append(pa.table({"t": t, "wx": w[:, 0], "wy": w[:, 1], "wz": w[:, 2], "valid": np.ones(m, np.int8)}))
    return out


def _folder(tmp_path, rng, *, truth=True, gyro_groups=None):
    f = tmp_path / "ds"
    f.mkdir()
    groups = gyro_groups or _gyro_groups(rng)
    _write_row_groups(f / "gyro.parquet", groups)
    n = sum(len(g) for g in groups)
    t_end = float(groups[-1].column("t")[-1].as_py())
    ts = np.arange(0.2, t_end, 0.2)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (ts.size, 1))
    pq.write_table(pa.table({"t": ts, **{f"q{i}": q[:, i] for i in range(4)}}), f / "star.parquet",
                   row_group_size=ts.size // 3 + 1)
    if truth:
        (f / "truth.json").write_text(json.dumps(_TRUTH_JSON))
        tt = 0.1 * np.arange(1, n + 1)
        cols = {"t": tt, "q0": np.ones(n), "q1": np.zeros(n), "q2": np.zeros(n), "q3": np.zeros(n),
                "wx": np.sin(tt), "wy": np.cos(tt), "wz": tt, "bx": 2 * tt}
        pq.write_table(pa.table(cols), f / "truth.parquet", row_group_size=n // 4 + 1)
    return f


def test_row_groups_of_each_type_read_as_float64_like_the_whole_table(tmp_path):
    rng = np.random.default_rng(1)
    g = _gyro_groups(rng)
    g[1] = g[1].set_column(1, "wx", pa.array(g[1].column("wx").to_numpy().astype(np.float32)))
    g[2] = g[2].set_column(2, "wy", pa.array(np.round(g[2].column("wy").to_numpy() * 1e4).astype(np.int32)))
    wz = g[3].column("wz").to_pylist()
    wz[7] = None  # a null: NaN, the row dropped and counted
    g[3] = g[3].set_column(3, "wz", pa.array(wz, pa.float64()))
    g[0] = g[0].set_column(0, "t", pa.array(g[0].column("t").to_numpy()).dictionary_encode())
    for k, part in enumerate(g):  # one file a type (a Parquet file has one schema), each in row groups
        folder = tmp_path / f"d{k}"
        folder.mkdir()
        pq.write_table(part, folder / "gyro.parquet", row_group_size=97)  # several row groups
        t = part.column("t").to_numpy() if k else np.asarray(part.column("t").to_pylist(), float)
        pq.write_table(pa.table({"t": t, "q0": np.ones(t.size), "q1": np.zeros(t.size), "q2": np.zeros(t.size),
                                 "q3": np.zeros(t.size)}), folder / "star.parquet")
        ds = read_dataset(folder)
        ref = {c: np.array([np.nan if v is None else float(v) for v in part.column(c).to_pylist()])
               for c in ("t", "wx", "wy", "wz")}
        keep = np.isfinite(np.column_stack([ref[c] for c in ("wx", "wy", "wz")])).all(axis=1)
        np.testing.assert_array_equal(ds.gyro.t, ref["t"][keep])
        np.testing.assert_array_equal(ds.gyro.omega_G, np.column_stack([ref[c][keep] for c in ("wx", "wy", "wz")]))
        assert ds.rejected_gyro_samples == int((~keep).sum())


def test_the_block_is_handed_on_without_a_copy_and_arrays_are_never_aliased(tmp_path):
    ds = read_dataset(_folder(tmp_path, np.random.default_rng(2), truth=False))
    w = ds.gyro.omega_G
    assert w.flags.c_contiguous and w.flags.owndata and w.shape == (2000, 3)  # the reader's own (n, 3) block
    assert ds.star.q_IS.flags.c_contiguous
    t = np.arange(0.0, 100.0, 0.1)
    omega = np.zeros((t.size, 3))
    ts = np.arange(0.0, 100.0, 0.5)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (ts.size, 1))
    d = Dataset.from_arrays(t, ts, q, omega_G=omega)
    t[:] = -1.0
    omega[:] = 5.0
    assert d.gyro.t[0] == 0.0 and np.all(d.gyro.omega_G == 0.0)


def test_progress_runs_over_both_files_to_the_end(tmp_path):
    f = _folder(tmp_path, np.random.default_rng(3), truth=False)
    seen = []
    read_dataset(f, progress=lambda done, total: seen.append((done, total)))
    total = (f / "gyro.parquet").stat().st_size + (f / "star.parquet").stat().st_size
    assert len(seen) == 4 + 3 and all(t == total for _, t in seen)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen) and seen[-1][0] == total


def test_truth_table_is_checked_at_once_and_read_on_first_use(tmp_path):
    f = _folder(tmp_path, np.random.default_rng(4))
    ds = read_dataset(f)
    tr = ds.truth
    assert isinstance(tr, _truth.LazyTruth)
    file = object.__getattribute__(tr, "_truth_file")
    assert file.fields is None and list(tr.raw["history"]) == ["bx"]  # names known, nothing read
    np.testing.assert_array_equal(tr.gyro_bias, [1e-4, 2e-4, 3e-4])
    assert file.fields is None
    ref = pq.read_table(f / "truth.parquet").to_pydict()
    back = pickle.loads(pickle.dumps(tr))  # a Dask worker gets it unread
    np.testing.assert_array_equal(tr.t, ref["t"])
    np.testing.assert_array_equal(tr.omega_B, np.column_stack([ref[c] for c in ("wx", "wy", "wz")]))
    np.testing.assert_array_equal(tr.q_IB[:, 0], ref["q0"])
    np.testing.assert_array_equal(tr.raw["history"]["bx"], ref["bx"])
    assert file.fields is not None
    np.testing.assert_array_equal(back.omega_B, tr.omega_B)
    with pytest.raises(KeyError):
        tr.raw["history"]["by"]


@pytest.mark.parametrize("damage, message", [
    ("t", "truth.parquet row 3: t = 0.1 does not increase"),
    ("type", "truth.parquet: column 'wz' has type string"),
    ("missing", "truth.parquet: missing column 'wz'"),
])
def test_a_damaged_truth_table_is_rejected_when_the_dataset_is_read(tmp_path, damage, message):
    f = _folder(tmp_path, np.random.default_rng(5))
    tab = pq.read_table(f / "truth.parquet")
    if damage == "t":
        t = tab.column("t").to_numpy().copy()
        t[2] = t[0]
        tab = tab.set_column(0, "t", pa.array(t))
    elif damage == "type":
        tab = tab.set_column(tab.column_names.index("wz"), "wz", pa.array([str(v) for v in range(tab.num_rows)]))
    else:
        tab = tab.drop(["wz"])
    pq.write_table(tab, f / "truth.parquet")
    with pytest.raises(DatasetError, match=message.replace("(", r"\(")):
        read_dataset(f)
