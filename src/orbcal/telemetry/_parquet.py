"""Parquet dataset tables.

A needed column must be a floating-point (float64, float32, float16) or integer column;
``valid`` may also be boolean. Any other type (string, timestamp, ...) is an error, even
if only rows marked ``valid = 0`` hold text: a typed column holds one type. Nulls read as
missing values (NaN). Rows are numbered from 1 in messages (``gyro.parquet row 17``).
"""

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pa_compute
import pyarrow.parquet as pq

from orbcal.errors import DatasetError
from orbcal.telemetry._tables import (
    VALID,
    RawTable,
    TableFormat,
    TableSpec,
    register_table_format,
    valid_mask,
)

__all__ = ["read_parquet_table", "write_parquet_table", "check_types"]


def _numeric(t: pa.DataType, allow_bool: bool) -> bool:
    if pa.types.is_dictionary(t):
        t = t.value_type
    return (
        pa.types.is_floating(t)
        or pa.types.is_integer(t)
        or (allow_bool and pa.types.is_boolean(t))
    )


def check_types(schema: pa.Schema, cols, name: str, has_valid: bool) -> None:
    """Error naming the first of ``cols`` whose type is no number (``valid``: or boolean)."""
    for c in cols:
        t = schema.field(c).type
        if not _numeric(t, allow_bool=has_valid and c == VALID):
            expected = "0/1 (integer or boolean)" if c == VALID else "numbers (float64, float32 or integer)"
            raise DatasetError(f"{name}: column {c!r} has type {t}, expected {expected}")


def read_parquet_table(path: Path, spec: TableSpec, *, progress=None) -> RawTable:
    """Read the numeric columns ``spec`` selects from a Parquet file.

    One row group at a time into preallocated float64 arrays (the columns of
    ``spec.block_columns`` as one (n, k) array): the peak is the final arrays plus one row
    group, and Arrow's pool keeps no copy of the file. ``progress(rows_done, rows)`` is
    called after each row group."""
    name = path.name
    if path.stat().st_size == 0:
        raise DatasetError(f"{name}: the file is empty, expected Parquet data")
    try:
        pf = pq.ParquetFile(path)
        schema = pf.schema_arrow
    except (pa.ArrowException, OSError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DatasetError(f"{name}: not a Parquet file ({reason})") from exc
    names = list(schema.names)
    cols = spec.columns(names, name)
    has_valid = spec.has_valid and VALID in cols
    check_types(schema, cols, name, has_valid)
    n = pf.metadata.num_rows
    if n == 0:
        raise DatasetError(f"{name}: no data rows")
    values = _allocate(cols, spec.block_columns(cols), n)
    done = 0
    for g in range(pf.num_row_groups):  # one row group at a time, into the final arrays
        try:
            part = pf.read_row_group(g, columns=cols)
        except (pa.ArrowException, OSError) as exc:
            raise DatasetError(f"{name}: cannot read the Parquet data ({str(exc).splitlines()[0]})") from exc
        m = part.num_rows
        if done + m > n:
            raise DatasetError(f"{name}: cannot read the Parquet data (row group {g} runs past the {n} rows "
                               "the footer states)")
        for c in cols:
            _fill(values[c][done:done + m], part.column(c), name, c)
        done += m
        del part
        if progress is not None:
            progress(done, n)
    if done != n:
        raise DatasetError(f"{name}: cannot read the Parquet data ({done} rows in the row groups, the footer "
                           f"states {n})")
    rows = np.arange(1, n + 1)
    invalid = valid_mask(values[VALID], name, rows, "row") if has_valid else np.zeros(n, bool)
    return RawTable(name, values, invalid, rows, "row", owned=True)


def _allocate(cols, block, n):
    """Empty float64 columns; those of ``block`` as the consecutive columns of one (n, k)
    C-contiguous array (handed on without a copy by :func:`~orbcal.telemetry._tables.stacked`)."""
    values = {}
    if len(block) > 1 and all(c in cols for c in block):
        arr = np.empty((n, len(block)))
        values.update({c: arr[:, i] for i, c in enumerate(block)})
    for c in cols:
        if c not in values:
            values[c] = np.empty(n)
    return values


def _fill(out: np.ndarray, col: pa.ChunkedArray, name: str, c: str) -> None:
    """``out[:] = col`` as float64, NaN for nulls, chunk by chunk (no concatenated copy)."""
    k = 0
    for chunk in col.chunks:
        try:
            if pa.types.is_dictionary(chunk.type):
                chunk = chunk.cast(chunk.type.value_type)
            chunk = chunk.cast(pa.float64(), safe=False)
        except pa.ArrowException as exc:
            raise DatasetError(f"{name}: column {c!r} cannot be read as numbers ({exc})") from exc
        if chunk.null_count:
            chunk = pa_compute.fill_null(chunk, np.nan)
        m = len(chunk)
        out[k:k + m] = chunk.to_numpy(zero_copy_only=False)
        k += m


def write_parquet_table(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    """Write the columns as one Parquet table (float64 as given, ``valid`` as int8)."""
    table = pa.table({n: pa.array(np.ascontiguousarray(v)) for n, v in columns.items()})
    pq.write_table(table, path, use_dictionary=False, compression="snappy")


register_table_format(TableFormat(".parquet", read_parquet_table, write_parquet_table))
