"""One stream (gyro or star) from its files: read, flag, time-tag, join.

Every message names the mapping key, the file and the line (or Parquet row).
"""

import glob
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from orbcal.errors import ImportMappingError
from orbcal.telemetry.importer.mapping import FRACTION_UNITS
from orbcal.telemetry.importer.rows import JoinCounts, Rows, join_rows, valid_mask
from orbcal.telemetry.importer.tables import SourceTable, read_source
from orbcal.telemetry.timescales import Instants, count_offset_s, elapsed_s, parse_instant, parse_iso

__all__ = ["Clock", "FileCounts", "StreamRows", "expand_files", "read_stream"]


@dataclass(frozen=True)
class Clock:
    """The mapping's epoch and time system, parsed once."""

    epoch: Instants
    scale: str


@dataclass
class FileCounts:
    """Per file: rows read, rows the valid rule marks invalid, rows of channels or heads the
    mapping does not list, valid rows without a usable time (dropped)."""

    path: str
    rows: int = 0
    invalid: int = 0
    other: int = 0
    no_time: int = 0


@dataclass
class StreamRows:
    rows: Rows
    tables: list
    files: list
    joined: JoinCounts
    keys_found: dict = field(default_factory=dict)  # key -> rows (before the join)
    notes: tuple = ()


def expand_files(patterns: list[str], base: Path, key: str) -> list[Path]:
    """Globs relative to ``base`` (absolute ones as they are), each matching at least one file;
    sorted by name within a pattern, each file once."""
    out: list[Path] = []
    for pat in patterns:
        full = pat if Path(pat).is_absolute() else str(base / pat)
        hits = sorted(Path(p) for p in glob.glob(full, recursive=True) if Path(p).is_file())
        if not hits:
            raise ImportMappingError(f"key {key}.files: {pat!r} matches no file in {base}")
        out += [h for h in hits if h not in out]
    return out


def _numbers_ok(tab: SourceTable, col: str, valid: np.ndarray, key: str) -> np.ndarray:
    bad = tab.text_cells[col] & valid
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ImportMappingError(f"key {key}: {tab.path.name} {tab.where(i)}: column {col!r} holds text, "
                                 "expected a number")
    return tab.numbers[col]


def _times(tab: SourceTable, sec, valid: np.ndarray, clock: Clock, key: str) -> tuple[np.ndarray, tuple]:
    tc = sec.time
    k = f"{key}.time.columns"
    if tc.kind == "iso":
        inst = parse_iso(tab.texts[tc.columns[0]], clock.scale)
        bad = inst.bad & valid
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            cell = tab.texts[tc.columns[0]][i].as_py()
            raise ImportMappingError(f"key {k}: {tab.path.name} {tab.where(i)}: {cell!r} is no ISO 8601 time "
                                     f"on {clock.scale}")
        return elapsed_s(inst, clock.epoch), inst.notes
    whole, frac = 0.0, 0.0
    if tc.origin is not None:
        origin = parse_instant(tc.origin, clock.scale)
        if origin is None:
            raise ImportMappingError(f"key {key}.time.origin: {tc.origin!r} is no ISO 8601 time on {clock.scale}")
        whole, frac = count_offset_s(origin, clock.epoch)
    first = _numbers_ok(tab, tc.columns[0], valid, k)
    if tc.kind == "seconds":
        return (first + whole) + frac, ()
    divisor = FRACTION_UNITS[tc.fraction_unit or "s"]
    second = _numbers_ok(tab, tc.columns[1], valid, k)
    return (first + whole) + (second / divisor + frac), ()


def _int_ids(text: pa.Array) -> tuple[np.ndarray, np.ndarray]:
    s = pc.utf8_trim_whitespace(pc.fill_null(text, ""))
    ok = pc.match_substring_regex(s, r"^[+-]?[0-9]{1,18}$")
    ids = pc.cast(pc.if_else(ok, s, "0"), pa.int64()).to_numpy(zero_copy_only=False)
    return ids, ~ok.to_numpy(zero_copy_only=False)


def read_stream(sec, key: str, base: Path, clock: Clock, value_cols: list[str], value_key: str,
                id_column: str | None, ids: list | None, id_key: str, what: str) -> StreamRows:
    """Read every file of a section into joined :class:`Rows`.

    Parameters
    ----------
    sec : GyroSection or StarSection
    value_cols : the numeric value columns of a row (file units)
    id_column : the channel (gyro, long) or head (star) column, or None
    ids : the ids the mapping lists (None: every id found), matched as the cell's text
        (channels) or integer (heads)
    what : ``channel`` or ``head``, for messages
    """
    files = expand_files(sec.files, base, key)
    numbers = {c: value_key for c in value_cols}
    texts = {r.column: f"{key}.valid.column" for r in sec.valid_rules}
    if sec.time.kind == "iso":
        texts[sec.time.columns[0]] = f"{key}.time.columns"
    else:
        numbers.update({c: f"{key}.time.columns" for c in sec.time.columns})
    if id_column is not None:
        texts[id_column] = id_key
    parts, tables, counts, notes = [], [], [], set()
    found: dict = {}
    for f_idx, path in enumerate(files):
        tab = read_source(path, sec, numbers, texts, key)
        fc = FileCounts(str(path), rows=tab.n)
        valid = valid_mask(tab, sec.valid_rules, key)
        fc.invalid = int((~valid).sum())
        t, n = _times(tab, sec, valid, clock, key)
        notes.update(n)
        vals = np.column_stack([tab.numbers[c] for c in value_cols]) if value_cols else np.zeros((tab.n, 0))
        for c in value_cols:
            _numbers_ok(tab, c, valid, value_key)
        keep = np.ones(tab.n, bool)
        key_arr = np.zeros(tab.n, np.int64)
        if id_column is not None:
            key_arr, keep = _ids(tab, id_column, ids, valid, id_key, what)
            fc.other = int((~keep).sum())
        placed = np.isfinite(t)
        fc.no_time = int((~placed & valid & keep).sum())
        keep &= placed
        for k in np.unique(key_arr[keep]):
            found[int(k)] = found.get(int(k), 0) + int((key_arr[keep] == k).sum())
        sel = np.flatnonzero(keep)
        if len(sel) == tab.n:  # every row kept: no copies
            parts.append(Rows(t, key_arr, vals, valid, np.full(tab.n, f_idx, np.int64), sel))
        else:
            parts.append(Rows(t[sel], key_arr[sel], vals[sel], valid[sel], np.full(len(sel), f_idx, np.int64), sel))
        tables.append(tab)
        counts.append(fc)
    rows, joined = join_rows(parts, tables, key, what)
    if not rows.t.size:
        raise ImportMappingError(f"key {key}.files: no data rows with a usable time in "
                                 + ", ".join(p.name for p in files))
    return StreamRows(rows, tables, counts, joined, found, tuple(sorted(notes)))


def _ids(tab: SourceTable, col: str, ids: list | None, valid: np.ndarray, id_key: str,
         what: str) -> tuple[np.ndarray, np.ndarray]:
    """-> (key per row: channel index or head id, row kept)."""
    text = tab.texts[col]
    if what == "channel":  # channels match as text, index in the mapping's order
        s = pc.utf8_trim_whitespace(pc.fill_null(text, ""))
        idx = pc.index_in(s, value_set=pa.array([str(c) for c in ids], pa.string()))
        keep = pc.is_valid(idx).to_numpy(zero_copy_only=False)
        return pc.fill_null(idx, -1).to_numpy(zero_copy_only=False).astype(np.int64), keep
    heads, bad = _int_ids(text)
    if (bad & valid).any():
        i = int(np.flatnonzero(bad & valid)[0])
        raise ImportMappingError(f"key {id_key}: {tab.path.name} {tab.where(i)}: head id {text[i].as_py()!r} "
                                 "is no integer")
    keep = ~bad
    if ids is not None:
        keep &= np.isin(heads, np.array([int(h) for h in ids], np.int64))
    return heads, keep
