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

__all__ = ["read_parquet_table", "write_parquet_table"]


def _numeric(t: pa.DataType, allow_bool: bool) -> bool:
    if pa.types.is_dictionary(t):
        t = t.value_type
    return (
        pa.types.is_floating(t)
        or pa.types.is_integer(t)
        or (allow_bool and pa.types.is_boolean(t))
    )


def read_parquet_table(path: Path, spec: TableSpec) -> RawTable:
    """Read the numeric columns ``spec`` selects from a Parquet file."""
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
    for c in cols:
        t = schema.field(c).type
        if not _numeric(t, allow_bool=has_valid and c == VALID):
            expected = "0/1 (integer or boolean)" if c == VALID else "numbers (float64, float32 or integer)"
            raise DatasetError(f"{name}: column {c!r} has type {t}, expected {expected}")
    try:
        table = pf.read(columns=cols)
    except (pa.ArrowException, OSError) as exc:
        raise DatasetError(f"{name}: cannot read the Parquet data ({str(exc).splitlines()[0]})") from exc
    n = table.num_rows
    if n == 0:
        raise DatasetError(f"{name}: no data rows")
    values = {}
    for c in cols:
        col = table.column(c)
        try:
            if pa.types.is_dictionary(col.type):
                col = col.cast(col.type.value_type)
            col = col.cast(pa.float64(), safe=False)
        except pa.ArrowException as exc:
            raise DatasetError(f"{name}: column {c!r} cannot be read as numbers ({exc})") from exc
        if col.null_count:
            col = pa_compute.fill_null(col, np.nan)
        values[c] = np.ascontiguousarray(col.to_numpy(), dtype=np.float64)
    rows = np.arange(1, n + 1)
    invalid = valid_mask(values[VALID], name, rows, "row") if has_valid else np.zeros(n, bool)
    return RawTable(name, values, invalid, rows, "row")


def write_parquet_table(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    """Write the columns as one Parquet table (float64 as given, ``valid`` as int8)."""
    table = pa.table({n: pa.array(np.ascontiguousarray(v)) for n, v in columns.items()})
    pq.write_table(table, path, use_dictionary=False, compression="snappy")


register_table_format(TableFormat(".parquet", read_parquet_table, write_parquet_table))
