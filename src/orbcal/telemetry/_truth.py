"""``truth.json`` and ``truth.csv``/``truth.parquet``: what ``orbcal simulate`` knows.

``truth.json`` of a triad must hold ``gyro_bias`` (3), ``gyro_matrix`` (3x3),
``scale_factor_error`` (3), ``misalignment`` (3x3) and ``q_BS_actual`` (4). Of a unit of N
single-axis gyros (``axis_error`` present, ``misalignment`` absent): ``gyro_bias`` (N),
``gyro_matrix`` (N x 3), ``scale_factor_error`` (N), ``axis_error`` (N x 2) and
``q_BS_actual`` (4). Optional: ``star_heads`` ``{"<id>": {"q_BS_actual": [4],
"relative_alignment_error": [3]}}`` and ``star_latency_s`` (s). ``q_BG``, ``method``,
``data`` and any other keys are kept in ``Truth.raw``. The truth table must hold ``t,
q0..q3, wx, wy, wz`` (``q_IB`` and ``omega_B``, as written); every other column (``bx,
by, bz``, ``m00 .. m22``, ...) is kept in ``Truth.raw["history"]`` (name -> float64
array). Truth rows are taken as they are: no ``valid`` column meaning, no drops; ``t``
must strictly increase.

A ``truth.parquet`` is read lazily (a week of 10 Hz truth is 0.5 GB that ``orbcal
calibrate`` never looks at): its columns and types, and its ``t`` (strictly increasing),
are checked when the dataset is read; ``q_IB``, ``omega_B`` and the history columns are
read on first use (:class:`LazyTruth`, a :class:`Truth` like any other).
"""

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from orbcal.errors import DatasetError
from orbcal.telemetry._columns import QUAT_COLUMNS, RATE_COLUMNS
from orbcal.telemetry._meta import number_array, read_json_object, shown
from orbcal.telemetry._streams import check_increasing
from orbcal.telemetry._tables import TableSpec, find_table, read_table, table_format
from orbcal.telemetry.dataset import Truth

__all__ = ["TRUTH_SPEC", "TRUTH_TABLE_COLUMNS", "read_truth", "LazyTruth"]

TRUTH_TABLE_COLUMNS = ("t", *QUAT_COLUMNS, *RATE_COLUMNS)

_TRUTH_KEYS = (
    ("gyro_bias", (3,), "3 numbers (rad/s)"),
    ("gyro_matrix", (3, 3), "a 3x3 matrix (list of 3 rows of 3 numbers)"),
    ("scale_factor_error", (3,), "3 numbers"),
    ("misalignment", (3, 3), "a 3x3 matrix (list of 3 rows of 3 numbers)"),
    ("q_BS_actual", (4,), "4 numbers [q0, q1, q2, q3]"),
)


def _unit_keys(n: int) -> tuple:
    return (
        ("gyro_bias", (n,), f"{n} numbers (rad/s, one per gyro)"),
        ("gyro_matrix", (n, 3), f"an {n}x3 matrix (list of {n} rows of 3 numbers)"),
        ("scale_factor_error", (n,), f"{n} numbers (one per gyro)"),
        ("axis_error", (n, 2), f"an {n}x2 matrix (rad, list of {n} rows of 2 numbers)"),
        ("q_BS_actual", (4,), "4 numbers [q0, q1, q2, q3]"),
    )


def _heads(raw: dict) -> dict:
    value = raw["star_heads"]
    if not isinstance(value, dict):
        raise DatasetError(f"truth.json: key 'star_heads' must be an object {{\"<id>\": {{...}}}}, got {shown(value)}")
    heads = {}
    for hid, entry in value.items():
        try:
            k = int(hid)
        except ValueError:
            raise DatasetError(f"truth.json: key 'star_heads' id {hid!r} is not an integer head id") from None
        base = f'star_heads."{hid}"'
        if not isinstance(entry, dict):
            raise DatasetError(f"truth.json: key {base!r} must be an object, got {shown(entry)}")
        out = {}
        for key, shape, what in (("q_BS_actual", (4,), "4 numbers [q0, q1, q2, q3]"),
                                 ("relative_alignment_error", (3,), "3 numbers (rad)")):
            if entry.get(key) is not None:
                out[key] = number_array({f"{base}.{key}": entry[key]}, f"{base}.{key}", shape, "truth.json", what)
        heads[k] = out
    return heads


def _truth_columns(names: Sequence[str], file_name: str) -> list[str]:
    for c in TRUTH_TABLE_COLUMNS:
        if c not in names:
            raise DatasetError(f"{file_name}: missing column {c!r}")
    return [*TRUTH_TABLE_COLUMNS, *(n for n in names if n not in TRUTH_TABLE_COLUMNS and n)]


TRUTH_SPEC = TableSpec("truth", _truth_columns, has_valid=False)


def _t_column(names: Sequence[str], file_name: str) -> list[str]:
    _truth_columns(names, file_name)  # every column there
    return ["t"]


_T_ONLY = TableSpec("truth", _t_column, has_valid=False)


def _checked_t(tab) -> np.ndarray:
    t = tab.columns["t"]
    if not np.isfinite(t).all():
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DatasetError(f"{tab.where(i)}: t is not a finite number")
    check_increasing(tab, t, np.ones(len(t), bool))
    return t


def _table_fields(tab) -> dict:
    """``t``, ``q_IB``, ``omega_B`` and the ``history`` columns of a truth table."""
    return {"t": _checked_t(tab),
            "q_IB": np.column_stack([tab.columns[c] for c in QUAT_COLUMNS]),
            "omega_B": np.column_stack([tab.columns[c] for c in RATE_COLUMNS]),
            "history": {c: v for c, v in tab.columns.items() if c not in TRUTH_TABLE_COLUMNS}}


class _TruthFile:
    """The truth table's file, read on first use (picklable: a path and a format suffix)."""

    def __init__(self, path: Path, suffix: str, history: tuple):
        self.path, self.suffix, self.history = Path(path), suffix, history
        self.fields = None

    def load(self) -> dict:
        if self.fields is None:
            self.fields = _table_fields(read_table(self.path, table_format(self.suffix), TRUTH_SPEC))
        return self.fields


class _History(Mapping):
    """``Truth.raw["history"]`` of a lazy truth: the column names now, the values on first use."""

    def __init__(self, file: _TruthFile):
        self._file = file

    def __getitem__(self, name):
        if name not in self._file.history:
            raise KeyError(name)
        return self._file.load()["history"][name]

    def __iter__(self):
        return iter(self._file.history)

    def __len__(self):
        return len(self._file.history)


_LAZY = frozenset(("t", "q_IB", "omega_B"))


class LazyTruth(Truth):
    """A :class:`Truth` whose ``t``, ``q_IB`` and ``omega_B`` (and ``raw["history"]``) come
    from the truth table on first access (read once, then kept)."""

    def __getattribute__(self, name):
        if name in _LAZY:
            d = object.__getattribute__(self, "__dict__")
            file = d.get("_truth_file")
            if file is not None and d.get(name) is None:
                f = file.load()
                for k in _LAZY:
                    object.__setattr__(self, k, f[k])
        return object.__getattribute__(self, name)


def _lazy_truth(values: dict, raw: dict, path: Path, fmt) -> LazyTruth:
    """The truth with its table checked now (columns, types, ``t``) and read on first use."""
    import pyarrow.parquet as pq

    from orbcal.telemetry._parquet import check_types

    _checked_t(read_table(path, fmt, _T_ONLY))
    schema = pq.ParquetFile(path).schema_arrow
    cols = _truth_columns(list(schema.names), path.name)
    check_types(schema, cols, path.name, has_valid=False)
    history = tuple(c for c in cols if c not in TRUTH_TABLE_COLUMNS)
    file = _TruthFile(path, fmt.suffix, history)
    truth = LazyTruth(**values, raw={**raw, "history": _History(file)})
    object.__setattr__(truth, "_truth_file", file)
    return truth


def read_truth(folder: Path) -> tuple[Truth | None, list[str]]:
    """The truth of a simulated dataset, or None without ``truth.json``; and warnings."""
    json_path = folder / "truth.json"
    table = find_table(folder, "truth", required=False)
    if not json_path.is_file():
        warnings = [f"{table[0].name}: present without truth.json, not loaded"] if table else []
        return None, warnings
    raw = read_json_object(json_path)
    values = {}
    if raw.get("axis_error") is not None and raw.get("misalignment") is None:  # a unit of N gyros
        bias = raw.get("gyro_bias")
        n = len(bias) if isinstance(bias, list) and len(bias) >= 3 else 3
        keys = _unit_keys(n)
    else:
        keys = _TRUTH_KEYS
    for key, shape, what in keys:
        if key not in raw:
            raise DatasetError(f"truth.json: missing key {key!r}")
        values[key] = number_array(raw, key, shape, "truth.json", what)
    if raw.get("star_heads") is not None:
        values["star_heads"] = _heads(raw)
    if raw.get("star_latency_s") is not None:
        lat = raw["star_latency_s"]
        if not isinstance(lat, int | float) or isinstance(lat, bool) or not np.isfinite(lat):
            raise DatasetError(f"truth.json: key 'star_latency_s' must be a finite number (s), got {shown(lat)}")
        values["star_latency_s"] = float(lat)
    if raw.get("q_BG") is not None:
        number_array(raw, "q_BG", (4,), "truth.json", "4 numbers [q0, q1, q2, q3]")
    raw = dict(raw)
    kw = {}
    if table is not None:
        path, fmt = table
        if fmt.suffix == ".parquet":
            return _lazy_truth(values, raw, path, fmt), []
        f = _table_fields(read_table(path, fmt, TRUTH_SPEC))
        raw["history"] = f.pop("history")
        kw.update(f)
    return Truth(**values, **kw, raw=raw), []
