"""CSV dataset tables.

Reading has two paths. The fast path is pyarrow's multithreaded CSV parser with explicit
float64 types for the columns the dataset needs (extra columns are skipped unparsed).
Only when it fails (a text cell, a truncated line, a bad byte ...) does a string-based
pass with the standard library's ``csv`` module run: it finds the offending line, and
decides, since rows marked ``valid = 0`` may hold anything.

Both paths follow one rule set:

- line numbers are 1-based file lines (header = line 1);
- a cell is a number if Python's ``float`` reads it (surrounding blanks allowed, ``nan``
  and ``inf`` included, no ``_``); an empty cell is a missing value (NaN);
- a line whose needed cells (``t``, data, ``valid``) are all empty is blank and skipped;
- in a row not marked ``valid = 0``, a text cell, a truncated line or a line with more
  cells than the header is an error.

Writing uses pyarrow's CSV writer, whose float64 text is the shortest that reads back to
the same double (tested bit for bit).
"""

import csv
import io
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pa_compute
import pyarrow.csv as pa_csv

from orbcal.errors import DatasetError
from orbcal.telemetry._tables import (
    VALID,
    RawTable,
    TableFormat,
    TableSpec,
    format_cell,
    register_table_format,
    valid_mask,
)

__all__ = ["read_csv_table", "write_csv_table"]

_NUMBER, _EMPTY, _TEXT, _ABSENT = 0, 1, 2, 3
_PROBE = 8192
_HEAD = 1 << 16
_SIMPLE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*")
_LINE_END = re.compile(rb"\r\n|\n|\r")
_NON_BLANK = re.compile(rb"[^\s,]")


def _header(data: bytes, name: str) -> tuple[list[str], int]:
    """The header cells (line 1) of the file's bytes and where line 2 starts; errors for
    empty or non-text bytes and a header-only file."""
    if not data.strip():
        raise DatasetError(f"{name}: the file is empty, expected a CSV header and rows")
    probe = data[:_PROBE]
    if probe.startswith(b"PAR1"):
        raise DatasetError(f"{name}: not a CSV file (these are Parquet bytes; name it .parquet)")
    if b"\x00" in probe:
        raise DatasetError(f"{name}: not a CSV file (binary bytes)")
    m = _LINE_END.search(data)
    first, body = (data[: m.start()], m.end()) if m else (data, len(data))
    try:
        text = first.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{name} line 1: not a CSV file (bytes that are not UTF-8 text)") from exc
    text = text.removeprefix("\ufeff")
    if not text.strip():
        raise DatasetError(f"{name} line 1: the header is empty, expected column names")
    try:
        cells = next(csv.reader([text]))
    except csv.Error as exc:
        raise DatasetError(f"{name} line 1: not a CSV header ({exc})") from exc
    if not _NON_BLANK.search(data, body):
        raise DatasetError(f"{name}: header only, expected data rows after line 1")
    return cells, body


def read_csv_table(path: Path, spec: TableSpec) -> RawTable:
    """Read the numeric columns ``spec`` selects from a CSV file (see the module docstring)."""
    name = path.name
    with open(path, "rb") as f:
        head = f.read(_HEAD)
    if len(head) == _HEAD:
        try:
            header, _ = _header(head, name)
        except DatasetError:  # a header or first row longer than the probe: look at it all
            header, _ = _header(path.read_bytes(), name)
    else:
        header, _ = _header(head, name)
    names = [h.strip() for h in header]
    cols = spec.columns(names, name)
    raw_names = {c: header[names.index(c)] for c in cols}
    try:
        values, null = _fast(path, raw_names)
    except pa.ArrowException:
        return _slow(path.read_bytes(), name, header, names, cols, spec.has_valid and VALID in cols)
    rows = np.arange(2, len(values[cols[0]]) + 2)
    keep = ~np.all(np.column_stack([null[c] for c in cols]), axis=1)  # blank lines out
    if not keep.all():
        values = {c: v[keep] for c, v in values.items()}
        rows = rows[keep]
    if len(rows) == 0:
        raise DatasetError(f"{name}: header only, expected data rows after line 1")
    if VALID in values and spec.has_valid:
        invalid = valid_mask(values[VALID], name, rows, "line")
    else:
        invalid = np.zeros(len(rows), bool)
    return RawTable(name, values, invalid, rows, "line")


def _fast(path: Path, raw_names: dict) -> tuple[dict, dict]:
    """pyarrow's parser; raises ``pa.ArrowException`` on anything it cannot take."""
    table = pa_csv.read_csv(
        path,
        read_options=pa_csv.ReadOptions(use_threads=True),
        parse_options=pa_csv.ParseOptions(ignore_empty_lines=False),  # keeps line = row + 2
        convert_options=pa_csv.ConvertOptions(
            column_types={raw: pa.float64() for raw in raw_names.values()},
            include_columns=list(raw_names.values()),
            null_values=[""],
            strings_can_be_null=False,
        ),
    )
    values, null = {}, {}
    for c, raw in raw_names.items():
        col = table.column(raw)
        null[c] = (
            np.asarray(col.is_null().to_numpy(zero_copy_only=False), bool)
            if col.null_count
            else np.zeros(len(col), bool)
        )
        if col.null_count:
            col = pa_compute.fill_null(col, np.nan)
        values[c] = np.ascontiguousarray(col.to_numpy(), dtype=np.float64)
    return values, null


def _parse_column(cells: list) -> tuple[np.ndarray, np.ndarray]:
    """Cells (str, or None where a truncated line lacks them) to float64 and a status code."""
    vals, status = [], []
    nan = float("nan")
    for s in cells:
        try:
            v = float(s)
        except (TypeError, ValueError):
            vals.append(nan)
            status.append(_ABSENT if s is None else (_TEXT if s.strip() else _EMPTY))
            continue
        if "_" in s:
            vals.append(nan)
            status.append(_TEXT)
        else:
            vals.append(v)
            status.append(_NUMBER)
    return np.array(vals, dtype=np.float64), np.array(status, dtype=np.int8)


def _slow(data, name, header, names, cols, has_valid) -> RawTable:
    """The string-based pass: locate the offending line, or read what the fast path could not."""
    text = data.decode("utf-8", errors="replace").removeprefix("\ufeff")
    reader = csv.reader(io.StringIO(text, newline=""))
    lines, rows = [], []
    try:
        next(reader)
        for cells in reader:
            if cells:
                rows.append(cells)
                lines.append(reader.line_num)
    except csv.Error as exc:
        raise DatasetError(f"{name} line {reader.line_num + 1}: not valid CSV ({exc})") from exc
    lines = np.asarray(lines, dtype=np.int64)
    lens = np.fromiter(map(len, rows), np.int64, len(rows))
    values, status = {}, {}
    for c in cols:
        p = names.index(c)
        values[c], status[c] = _parse_column([r[p] if len(r) > p else None for r in rows])
    keep = ~np.all(np.column_stack([(status[c] == _EMPTY) | (status[c] == _ABSENT) for c in cols]), axis=1)
    lines, lens = lines[keep], lens[keep]
    rows = [r for r, k in zip(rows, keep, strict=True) if k]
    values = {c: v[keep] for c, v in values.items()}
    status = {c: s[keep] for c, s in status.items()}
    if len(lines) == 0:
        raise DatasetError(f"{name}: header only, expected data rows after line 1")

    invalid = np.zeros(len(lines), bool)
    bad_valid = np.zeros(len(lines), bool)
    if has_valid:
        v, s = values[VALID], status[VALID]
        is01 = (s == _NUMBER) & ((v == 0.0) | (v == 1.0))
        invalid = is01 & (v == 0.0)
        bad_valid = ~is01 & (s != _ABSENT)
    data_cols = [c for c in cols if not (has_valid and c == VALID)]
    bad_len = lens != len(header)
    bad_text = np.any(np.column_stack([status[c] == _TEXT for c in data_cols]), axis=1)
    bad = ~invalid & (bad_valid | bad_len | bad_text)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        where = f"{name} line {lines[i]}"
        if bad_valid[i]:
            cell = rows[i][names.index(VALID)]
            shown = "empty" if not cell.strip() else format_cell(cell)
            raise DatasetError(f"{where}: column 'valid' is {shown}, expected 0 or 1")
        if bad_len[i]:
            if lens[i] < len(header):
                raise DatasetError(
                    f"{where}: truncated line ({lens[i]} of {len(header)} cells), expected a full row"
                )
            raise DatasetError(f"{where}: {lens[i]} cells, expected {len(header)} as in the header")
        c = next(c for c in data_cols if status[c][i] == _TEXT)
        cell = rows[i][names.index(c)]
        raise DatasetError(f"{where}: column {c!r} is {format_cell(cell)}, expected a number")
    return RawTable(name, values, invalid, lines, "line")


def write_csv_table(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    """Write the columns (header line, then rows; float64 in shortest round-trip text)."""
    names = list(columns)
    for n in names:
        if not _SIMPLE_NAME.fullmatch(n):
            raise ValueError(f"column name {n!r} is not a plain name (letters, digits, _ . -)")
    table = pa.table({n: pa.array(np.ascontiguousarray(columns[n])) for n in names})
    with open(path, "wb") as f:
        f.write((",".join(names) + "\n").encode())
        pa_csv.write_csv(table, f, write_options=pa_csv.WriteOptions(include_header=False))


register_table_format(TableFormat(".csv", read_csv_table, write_csv_table))
