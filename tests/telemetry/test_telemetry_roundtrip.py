"""write_dataset -> read_dataset returns every float64 bit for bit, in CSV and Parquet."""

import json

import numpy as np
import pyarrow.csv as pa_csv
import pytest

from orbcal.telemetry.reader import read_dataset
from orbcal.telemetry.writer import write_dataset


def _hard_floats(rng, shape):
    """Floats that stress text round trips: every exponent, subnormals, -0, 17-digit mantissas."""
    x = rng.standard_normal(shape) * 10.0 ** rng.integers(-300, 300, shape)
    flat = x.reshape(-1)
    flat[:8] = [5e-324, -2.2250738585072014e-308, 1.7976931348623157e308, -0.0, 0.1, 1 / 3, 2.0**-1074 * 3,
                9007199254740993.0]
    return x


def _arrays(seed=0, n=400, k=201, increments=False):
    rng = np.random.default_rng(seed)
    t_g = np.cumsum(rng.uniform(0.05, 0.15, n)) + 1e5 / 3  # irregular, 17 digits
    t_s = np.linspace(t_g[0], t_g[-1], k) + rng.uniform(-1e-3, 1e-3, k)
    q = rng.standard_normal((k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[rng.random(k) < 0.3] *= -1
    valid = (rng.random(k) > 0.1).astype(int)
    x = _hard_floats(rng, (n, 3))
    truth_table = {"t": t_g, **{c: rng.standard_normal(n) for c in ("q0", "q1", "q2", "q3")},
                   **{c: rng.standard_normal(n) for c in ("wx", "wy", "wz")},
                   "bx": _hard_floats(rng, n), "m22": rng.standard_normal(n)}
    meta = {"q_BG": [1.0, 0.0, 0.0, 0.0], "q_BS": list(q[0] if q[0, 0] >= 0 else -q[0]),
            "gyro_arw": 1 / 3 * 1e-4, "star_sigma": [2.908882086657216e-05] * 2 + [0.0002181661564992912],
            "epoch": "2024-01-01T00:00:00Z", "note": "kept"}
    truth = {"gyro_bias": list(rng.standard_normal(3) * 1e-4), "gyro_matrix": (np.eye(3) + 1e-3).tolist(),
             "scale_factor_error": [4e-3, -3e-3, 2.5e-3], "misalignment": np.zeros((3, 3)).tolist(),
             "q_BS_actual": meta["q_BS"], "q_BG": [1.0, 0.0, 0.0, 0.0], "method": "truth"}
    gyro = {"dtheta_G": x} if increments else {"omega_G": x}
    return dict(gyro_t=t_g, star_t=t_s, q_IS=q, star_valid=valid, meta=meta, truth=truth,
                truth_table=truth_table, **gyro)


def _bits(a):
    return np.asarray(a, np.float64).view(np.int64)


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
@pytest.mark.parametrize("increments", [False, True])
def test_round_trip_bit_exact(tmp_path, fmt, increments):
    a = _arrays(increments=increments)
    folder = write_dataset(tmp_path / "ds", fmt=fmt, **a)
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [f"gyro.{fmt}", f"star.{fmt}", f"truth.{fmt}", "meta.json", "truth.json"])
    d = read_dataset(folder)
    x = d.gyro.dtheta_G if increments else d.gyro.omega_G
    assert np.array_equal(_bits(d.gyro.t), _bits(a["gyro_t"]))
    assert np.array_equal(_bits(x), _bits(a["dtheta_G" if increments else "omega_G"]))
    keep = a["star_valid"] == 1
    assert np.array_equal(_bits(d.star.t), _bits(a["star_t"][keep]))
    # unit quaternions come back bit for bit, up to the sign the reader makes continuous
    q_in = a["q_IS"][keep]
    sign = np.sign(np.einsum("ij,ij->i", d.star.q_IS, q_in))
    assert np.array_equal(_bits(d.star.q_IS), _bits(q_in * sign[:, None]))
    assert d.rejected_star_samples == int((~keep).sum()) and d.rejected_gyro_samples == 0
    assert d.meta == a["meta"] and np.array_equal(_bits(d.q_BS), _bits(a["meta"]["q_BS"]))
    assert d.spec.gyro_arw == a["meta"]["gyro_arw"]
    for c, v in a["truth_table"].items():
        got = {"t": d.truth.t}.get(c)
        if c in ("bx", "m22"):
            got = d.truth.raw["history"][c]
        elif c in ("q0", "q1", "q2", "q3"):
            got = d.truth.q_IB[:, int(c[1])]
        elif c in ("wx", "wy", "wz"):
            got = d.truth.omega_B[:, "xyz".index(c[1])]
        assert np.array_equal(_bits(got), _bits(v)), c
    assert np.array_equal(_bits(d.truth.gyro_bias), _bits(a["truth"]["gyro_bias"]))
    assert {k: v for k, v in d.truth.raw.items() if k != "history"} == a["truth"]


def test_csv_text_is_plain(tmp_path):
    folder = write_dataset(tmp_path, gyro_t=[0.0, 0.1], omega_G=np.zeros((2, 3)), gyro_valid=[1, 0],
                           star_t=[0.0, 0.1], q_IS=[[1, 0, 0, 0], [0, 1, 0, 0]])
    assert (folder / "gyro.csv").read_text().splitlines()[:2] == ["t,wx,wy,wz,valid", "0,0,0,0,1"]
    assert (folder / "star.csv").read_text().splitlines()[0] == "t,q0,q1,q2,q3,valid"
    assert not (folder / "meta.json").exists()


def test_csv_numbers_read_back_by_an_independent_parser(tmp_path):
    """The text itself is exact: Python's float() on each cell gives back the double."""
    x = _hard_floats(np.random.default_rng(9), (300, 3))
    folder = write_dataset(tmp_path, gyro_t=np.arange(300.0), omega_G=x, star_t=[0.0], q_IS=[[1, 0, 0, 0]])
    rows = (folder / "gyro.csv").read_text().splitlines()[1:]
    back = np.array([[float(c) for c in r.split(",")[1:]] for r in rows])
    assert np.array_equal(_bits(back), _bits(x))
    table = pa_csv.read_csv(folder / "gyro.csv")  # and pyarrow's own reader
    assert np.array_equal(_bits(table.column("wy").to_numpy()), _bits(x[:, 1]))


def test_writer_replaces_an_older_dataset(tmp_path):
    a = _arrays(n=50, k=20)
    write_dataset(tmp_path, fmt="parquet", **a)
    (tmp_path / "notes.txt").write_text("mine")
    write_dataset(tmp_path, gyro_t=a["gyro_t"], omega_G=a["omega_G"], star_t=a["star_t"], q_IS=a["q_IS"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gyro.csv", "notes.txt", "star.csv"]
    read_dataset(tmp_path)


def test_writer_json_is_indented_and_exact(tmp_path):
    meta = {"q_BS": np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0]), "n": np.int64(3), "x": np.float32(0.5)}
    write_dataset(tmp_path, gyro_t=[0.0, 1.0], omega_G=np.zeros((2, 3)), star_t=[0.0, 1.0],
                  q_IS=np.tile([1.0, 0, 0, 0], (2, 1)), meta=meta)
    text = (tmp_path / "meta.json").read_text()
    assert text.startswith('{\n  "q_BS": [\n    0.99')
    back = json.loads(text)
    assert back["q_BS"] == meta["q_BS"].tolist() and back["n"] == 3 and back["x"] == 0.5


@pytest.mark.parametrize(
    "kw, fragment",
    [
        (dict(omega_G=np.zeros((3, 3)), dtheta_G=np.zeros((3, 3))), "exactly one"),
        (dict(), "exactly one"),
        (dict(omega_G=np.zeros((3, 2))), "omega_G: expected shape (3, 3)"),
        (dict(omega_G=np.zeros((3, 3)), gyro_valid=[1, 2, 1]), "gyro_valid: expected only 0/1"),
        (dict(omega_G=np.zeros((3, 3)), fmt="hdf5"), "unknown table format 'hdf5'"),
        (dict(omega_G=np.zeros((3, 3)), truth_table={"time": [0.0]}), "first column must be 't'"),
        (dict(omega_G=np.zeros((3, 3)), truth_table={"t": [0.0, 1.0], "a,b": [0.0, 1.0]}),
         "not a plain name"),
    ],
)
def test_writer_rejects_bad_arguments(tmp_path, kw, fragment):
    with pytest.raises(ValueError, match=None) as info:
        write_dataset(tmp_path, gyro_t=[0.0, 1.0, 2.0], star_t=[0.0], q_IS=[[1.0, 0, 0, 0]], **kw)
    assert fragment in str(info.value)


def test_parallel_csv_chunks_equal_one_pass(tmp_path, monkeypatch):
    from orbcal.telemetry import _csv

    x = _hard_floats(np.random.default_rng(2), (100, 3))
    columns = {"t": np.arange(100.0), "wx": x[:, 0], "wy": x[:, 1], "wz": x[:, 2]}
    monkeypatch.setattr(_csv.os, "cpu_count", lambda: 1)
    _csv.write_csv_table(tmp_path / "one.csv", columns)
    monkeypatch.setattr(_csv.os, "cpu_count", lambda: 3)
    monkeypatch.setattr(_csv, "_WRITE_CHUNK", 7)
    _csv.write_csv_table(tmp_path / "chunked.csv", columns)
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "chunked.csv").read_bytes()
    assert len((tmp_path / "one.csv").read_text().splitlines()) == 101
