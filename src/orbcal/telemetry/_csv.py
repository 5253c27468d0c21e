"""CSV dataset tables.

The fast path is pyarrow's multithreaded CSV parser with explicit float64 types for the
columns the dataset needs (extra columns are skipped unparsed). Only when it fails (a text
cell, a truncated line, a bad byte ...) do the string-based passes of
:mod:`orbcal.telemetry._csv_fallback` run: they find the offending line, and decide, since
rows marked ``valid = 0`` may hold anything.

All paths follow one rule set:

- line numbers are 1-based file lines (header = line 1);
- a cell is a number if it is a decimal number with optional exponent, ``inf``,
  ``infinity`` or ``nan`` (any case, optional sign, surrounding blanks allowed); an empty
  cell is a missing value (NaN); anything else is text;
- a line whose needed cells (``t``, data, ``valid``) are all empty is blank and skipped;
- in a row not marked ``valid = 0``, a text cell, a truncated line or a line with more
  cells than the header is an error.

Writing uses pyarrow's CSV writer, whose float64 text is the shortest that reads back to
the same double (tested bit for bit).
"""

import csv
import os
import re
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pa_compute
import pyarrow.csv as pa_csv

from orbcal.errors import DatasetError
from orbcal.telemetry._csv_fallback import from_arrow_strings, from_python_csv
from orbcal.telemetry._tables import (
    VALID,
    RawTable,
    TableFormat,
    TableSpec,
    register_table_format,
    valid_mask,
)

__all__ = ["read_csv_table", "write_csv_table"]

_PROBE = 8192
_HEAD = 1 << 16
_WRITE_CHUNK = 1 << 17  # rows per parallel CSV-writing chunk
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
        values = None
    if values is None:  # outside the except block: no chained pyarrow traceback
        return _fallback(path, name, header, names, cols, spec.has_valid and VALID in cols)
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


def _fallback(path, name, header, names, cols, has_valid) -> RawTable:
    """The string-based passes (see :mod:`orbcal.telemetry._csv_fallback`)."""
    data = path.read_bytes()
    if b'"' not in data:  # one row per line: pyarrow's line numbers hold
        try:
            table = from_arrow_strings(path, name, header, names, cols, has_valid)
        except pa.ArrowException:
            table = None
        if table is not None:
            return table
    return from_python_csv(data, name, header, names, cols, has_valid)


def write_csv_table(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    """Write the columns (header line, then rows; float64 in shortest round-trip text)."""
    names = list(columns)
    for n in names:
        if not _SIMPLE_NAME.fullmatch(n):
            raise ValueError(f"column name {n!r} is not a plain name (letters, digits, _ . -)")
    table = pa.table({n: pa.array(np.ascontiguousarray(columns[n])) for n in names})
    options = pa_csv.WriteOptions(include_header=False)

    def text(start: int) -> pa.Buffer:  # pyarrow formats without the GIL: chunks in parallel
        sink = pa.BufferOutputStream()
        pa_csv.write_csv(table.slice(start, _WRITE_CHUNK), sink, write_options=options)
        return sink.getvalue()

    workers = min(os.cpu_count() or 1, 8)
    with open(path, "wb") as f:
        f.write((",".join(names) + "\n").encode())
        if workers == 1 or table.num_rows <= _WRITE_CHUNK:
            pa_csv.write_csv(table, f, write_options=options)
            return
        with ThreadPoolExecutor(workers) as pool:
            for buf in pool.map(text, range(0, table.num_rows, _WRITE_CHUNK)):
                f.write(buf)


register_table_format(TableFormat(".csv", read_csv_table, write_csv_table))
