"""Write a telemetry dataset folder in the contract's format (CSV or Parquet).

Floats are written at full precision: a CSV value reads back as the same float64, bit
for bit (pyarrow writes the shortest text that round-trips). The folder afterwards holds
exactly the dataset written: dataset files this call does not write (``gyro.parquet``
when writing CSV, a ``meta.json`` when ``meta`` is None, ...) are removed, so that an
older dataset cannot mix with the new one. Other files in the folder are left alone.

Star time tags are written as given: with ``star_latency_s`` in ``meta``, pass the tags
(measurement instants + latency); :func:`~orbcal.telemetry.reader.read_dataset` subtracts
it again.
"""

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from orbcal.telemetry._columns import (
    HEAD,
    INCREMENT_COLUMNS,
    QUAT_COLUMNS,
    RATE_COLUMNS,
    channel_valid_columns,
    numbered_columns,
)
from orbcal.telemetry._tables import VALID, table_format, table_formats

__all__ = ["write_dataset", "write_json"]

_KINDS = ("gyro", "star", "truth")


def _vector(x, name: str, n: int | None = None, width: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    rows = "N" if n is None else str(n)
    shape = f"({rows},)" if width is None else f"({rows}, {width})"
    ndim = 1 if width is None else 2
    if a.ndim != ndim or (width is not None and a.shape[1] != width) or (n is not None and len(a) != n):
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    return a


def _valid(x, name: str, n: int) -> np.ndarray:
    a = np.asarray(x)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    if not np.all((a == 0) | (a == 1)):
        raise ValueError(f"{name}: expected only 0/1 (or booleans)")
    return a.astype(np.int8)


def _to_json(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def write_json(path: Path, obj: Mapping) -> None:
    """Write ``obj`` as JSON (indent 2; numpy arrays and scalars converted; floats exact)."""
    Path(path).write_text(json.dumps(obj, indent=2, default=_to_json, allow_nan=False) + "\n")


def write_dataset(folder, *, gyro_t, omega_G=None, dtheta_G=None, star_t, q_IS, star_valid=None,
                  gyro_valid=None, meta=None, truth=None, truth_table=None, fmt: str = "csv",
                  channel_valid=None, star_head=None, gyro_layout: str | None = None) -> Path:
    """Write a dataset folder.

    Parameters
    ----------
    folder : str or Path
        Created if needed.
    gyro_t : ndarray, shape (n,)
        Gyro sample times (s).
    omega_G : ndarray, shape (n, N), optional
        Measured rate (rad/s): columns ``wx, wy, wz`` (a triad, in G) or ``w1 … wN``
        (along each gyro's axis).
    dtheta_G : ndarray, shape (n, N), optional
        Angle increments over (t_previous, t] (rad): columns ``dthx, dthy, dthz`` or
        ``dth1 … dthN``. Exactly one of ``omega_G`` and ``dtheta_G``.
    star_t : ndarray, shape (K,)
        Star-tracker time tags (s).
    q_IS : ndarray, shape (K, 4)
        Measured star-tracker attitude, scalar first.
    star_valid, gyro_valid : ndarray of 0/1 or bool, optional
        The ``valid`` column; star.* always has one (all 1 when not given), gyro.* only
        when given.
    channel_valid : ndarray of 0/1 or bool, shape (n, N), optional
        Per-channel validity: a column ``valid_i`` is written for each channel with a 0
        (only for ``w1 … wN``).
    star_head : ndarray of int, shape (K,), optional
        The ``head`` column (tracker head id of each row).
    gyro_layout : {"triad", "unit"}, optional
        ``"triad"``: ``wx, wy, wz`` (N must be 3); ``"unit"``: ``w1 … wN``. Default:
        ``"unit"`` when N ≠ 3, ``channel_valid`` is given or ``meta`` has ``gyro_axes_B``.
    meta, truth : dict, optional
        Written as ``meta.json`` / ``truth.json`` as given (indent 2).
    truth_table : mapping of str to ndarray, shape (M,), optional
        The truth table's columns in order, ``t`` first (``t, q0..q3, wx, wy, wz`` and
        optionally ``bx, by, bz``, ``m00 .. m22``, ...).
    fmt : {"csv", "parquet"}
        Table format (any registered format with a writer).

    Returns
    -------
    Path
        The folder.
    """
    table_fmt = table_format(fmt)
    if table_fmt.write is None:
        raise ValueError(f"table format {fmt!r} cannot be written")
    if (omega_G is None) == (dtheta_G is None):
        raise ValueError("give exactly one of omega_G (rates) and dtheta_G (increments)")
    t = _vector(gyro_t, "gyro_t")
    n = len(t)
    name = "omega_G" if omega_G is not None else "dtheta_G"
    x = np.asarray(omega_G if omega_G is not None else dtheta_G, dtype=np.float64)
    if x.ndim != 2 or len(x) != n or x.shape[1] < 3:
        raise ValueError(f"{name}: expected shape ({n}, 3) (or ({n}, N), N >= 3 gyros), got {x.shape}")
    n_ch = x.shape[1]
    if gyro_layout is None:
        axes = isinstance(meta, Mapping) and meta.get("gyro_axes_B") is not None
        gyro_layout = "unit" if (n_ch != 3 or channel_valid is not None or axes) else "triad"
    if gyro_layout == "triad":
        if n_ch != 3 or channel_valid is not None:
            raise ValueError(f"gyro_layout 'triad' (wx, wy, wz) needs N = 3 and no channel_valid, got N = {n_ch}")
        cols = RATE_COLUMNS if omega_G is not None else INCREMENT_COLUMNS
    elif gyro_layout == "unit":
        cols = numbered_columns("w" if omega_G is not None else "dth", n_ch)
    else:
        raise ValueError(f"gyro_layout must be 'triad' or 'unit', got {gyro_layout!r}")
    gyro = {"t": t}
    gyro.update(zip(cols, x.T, strict=True))
    if gyro_valid is not None:
        gyro[VALID] = _valid(gyro_valid, "gyro_valid", n)
    if channel_valid is not None:
        cv = np.asarray(channel_valid)
        if cv.shape != (n, n_ch):
            raise ValueError(f"channel_valid: expected shape ({n}, {n_ch}), got {cv.shape}")
        for i, c in enumerate(channel_valid_columns(n_ch)):
            v = _valid(cv[:, i], f"channel_valid[:, {i}]", n)
            if not v.all():
                gyro[c] = v

    ts = _vector(star_t, "star_t")
    q = _vector(q_IS, "q_IS", len(ts), 4)
    star = {"t": ts}
    star.update(zip(QUAT_COLUMNS, q.T, strict=True))
    star[VALID] = _valid(star_valid if star_valid is not None else np.ones(len(ts)), "star_valid", len(ts))
    if star_head is not None:
        h = np.asarray(star_head)
        if h.shape != (len(ts),) or not np.all(np.asarray(h, float) == np.round(np.asarray(h, float))):
            raise ValueError(f"star_head: expected ({len(ts)},) integer head ids, got shape {h.shape}")
        star[HEAD] = h.astype(np.int64)

    tables = {"gyro": gyro, "star": star}
    if truth_table is not None:
        names = list(truth_table)
        if not names or names[0] != "t":
            raise ValueError(f"truth_table: the first column must be 't', got {names[:1]}")
        m = len(np.asarray(truth_table["t"]))
        tables["truth"] = {c: _vector(truth_table[c], f"truth_table[{c!r}]", m) for c in names}

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = set()
    for kind, columns in tables.items():
        path = folder / (kind + table_fmt.suffix)
        table_fmt.write(path, columns)
        written.add(path.name)
    for name, obj in (("meta.json", meta), ("truth.json", truth)):
        if obj is not None:
            write_json(folder / name, obj)
            written.add(name)
    stale = [folder / (k + f.suffix) for k in _KINDS for f in table_formats()]
    stale += [folder / "meta.json", folder / "truth.json"]
    for path in stale:
        if path.name not in written and path.is_file():
            path.unlink()
    return folder
