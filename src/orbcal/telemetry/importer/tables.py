"""Read one source file (csv, whitespace-separated text or Parquet) into named columns.

CSV and text go through pyarrow's CSV reader (multithreaded, explicit column types). Text
files are made single-space separated first (runs of blanks and tabs become one blank, a
line's leading and trailing blanks go) so that pyarrow's one-character delimiter fits; a
``header_end`` line and everything before it is cut, lines that start with ``comment`` are
blanked. Line numbers in messages stay the file's physical lines (1-based).

Numeric columns come back as float64 with NaN where a cell is empty; a cell that is no
number is NaN too and marked in :attr:`SourceTable.text_cells`, so that the caller can
refuse it in a valid row and ignore it in an invalid one (rows marked invalid may hold
anything). Text columns come back as pyarrow string arrays.
"""

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from orbcal.errors import ImportMappingError
from orbcal.telemetry._csv_fallback import unraisable_kept

__all__ = ["SourceTable", "read_source", "NUMBER_RE"]

#: what a number cell is (after trimming blanks)
NUMBER_RE = r"^\s*[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|(?i:inf|infinity|nan))\s*$"
_BLOCK = 1 << 24


@dataclass
class SourceTable:
    """The needed columns of one file.

    Attributes
    ----------
    path : Path
    n : int
        Data rows.
    numbers : dict of str to ndarray of float64, shape (n,)
    text_cells : dict of str to ndarray of bool, shape (n,)
        Per numeric column: True where the cell holds text that is no number.
    texts : dict of str to pyarrow.StringArray
    """

    path: Path
    n: int
    numbers: dict = field(default_factory=dict)
    text_cells: dict = field(default_factory=dict)
    texts: dict = field(default_factory=dict)
    _lines: object = None  # callable () -> ndarray of line numbers, or None (Parquet)
    _cache: object = None

    def where(self, i: int) -> str:
        """``line N`` (csv, text) or ``row N`` (Parquet) of data row ``i``."""
        if self._lines is None:
            return f"row {i + 1}"
        if self._cache is None:
            self._cache = self._lines()
        return f"line {int(self._cache[i])}" if i < len(self._cache) else f"data row {i + 1}"


def _fail(key: str, path: Path, what: str, where: str | None = None):
    at = f"{path.name} {where}" if where else path.name
    raise ImportMappingError(f"key {key}: {at}: {what}")


def _line_of_offset(data: bytes, pos: int) -> int:
    return data.count(b"\n", 0, pos) + 1


def _find_line(data: bytes, text: bytes) -> tuple[int, int] | None:
    """(start, end) of the first line that is ``text`` with blanks around, by substring search."""
    pos = data.find(text)
    while pos >= 0:
        a = data.rfind(b"\n", 0, pos) + 1
        b = data.find(b"\n", pos)
        b = len(data) if b < 0 else b
        if data[a:b].strip() == text:
            return a, b
        pos = data.find(text, pos + 1)
    return None


def _needs_blanks_fixed(data: bytes) -> bool:
    return (b"\t" in data or b"  " in data or data.startswith(b" ") or b"\n " in data or b" \n" in data
            or b" \r" in data or data.endswith(b" "))


def _prepare(data: bytes, sec, key: str, path: Path) -> tuple[bytes, int]:
    """Cut the header block, normalise blanks in text, blank comment lines; -> (bytes, lines cut).
    Substring tests first, so a clean file costs no regular expression."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    cut = 0
    if sec.header_end is not None:
        hit = _find_line(data, sec.header_end.strip().encode())
        if hit is None:
            _fail(f"{key}.header_end", path, f"the line {sec.header_end!r} is not in the file")
        end = hit[1] + 1
        cut = data.count(b"\n", 0, end)
        data = data[end:]
    if sec.format == "text" and _needs_blanks_fixed(data):
        data = re.sub(rb"[ \t]+", b" ", data)
        data = re.sub(rb"(?m)^ | (?=\r?$)", b"", data)
    if sec.comment is not None:
        c = sec.comment.encode()
        indented = sec.format == "csv" and (b"\n " in data or b"\n\t" in data or data[:1] in (b" ", b"\t"))
        if data.startswith(c) or b"\n" + c in data or (indented and re.search(rb"(?m)^[ \t]+" + re.escape(c), data)):
            data = re.sub(rb"(?m)^[ \t]*" + re.escape(c) + rb"[^\r\n]*", b"", data)
    return data, cut


def _data_lines(data: bytes, cut: int, header: bool):
    def lines() -> np.ndarray:
        b = np.frombuffer(data, np.uint8)
        nl = np.flatnonzero(b == 10)
        starts = np.concatenate([[0], nl + 1])
        ends = np.concatenate([nl, [len(b)]])
        length = ends - starts
        last = np.where(length > 0, b[np.maximum(ends - 1, 0)], 0)
        length = length - (last == 13)
        full = np.flatnonzero(length > 0)
        return full[int(header):] + 1 + cut
    return lines


def _header(data: bytes, sec, path: Path, key: str) -> list[str]:
    if sec.names is not None:
        return list(sec.names)
    pos = 0
    while pos < len(data):  # the first non-empty line
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end
        line = data[pos:end].rstrip(b"\r")
        pos = end + 1
        if line:
            try:
                text = line.decode("utf-8")
            except UnicodeDecodeError:
                _fail(key, path, "the header line is not UTF-8 text")
            if sec.format == "text":
                return text.split(" ")
            return [c.strip().strip('"') for c in text.split(sec.delimiter)]
    _fail(key, path, "the file has no header line and no data (give names if it has no header)")


def _require(names: list[str], wanted: dict, path: Path):
    for col, key in wanted.items():
        if col not in names:
            shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
            _fail(key, path, f"no column {col!r} (columns: {shown})")
        if names.count(col) > 1:
            _fail(key, path, f"the column {col!r} appears {names.count(col)} times")


def _classify(arr: pa.Array) -> tuple[np.ndarray, np.ndarray]:
    """String cells -> float64 (NaN for empty and text) and the text mask."""
    arr = pc.fill_null(pc.cast(arr, pa.string()), "")
    stripped = pc.utf8_trim_whitespace(arr)
    is_num = pc.match_substring_regex(stripped, NUMBER_RE)
    empty = pc.equal(stripped, "")
    vals = pc.cast(pc.if_else(is_num, stripped, pa.scalar(None, pa.string())), pa.float64())
    out = vals.to_numpy(zero_copy_only=False).astype(np.float64)
    text = ~(is_num.to_numpy(zero_copy_only=False) | empty.to_numpy(zero_copy_only=False))
    return out, text


def _not_utf8(data: bytes, path: Path, fkey: str, cut: int):
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as u:
        _fail(fkey, path, "bytes that are not UTF-8 text", f"line {_line_of_offset(data, u.start) + cut}")


def _read_csv(path: Path, sec, numbers: dict, texts: dict, key: str) -> SourceTable:
    fkey = f"{key}.files"
    try:
        data = path.read_bytes()
    except OSError as err:
        _fail(fkey, path, f"cannot read the file ({err.strerror or err})")
    if b"\x00" in data[:8192] or data.startswith(b"PAR1"):
        _fail(fkey, path, f"not a {sec.format} file (binary bytes)")
    data, cut = _prepare(data, sec, key, path)
    names = _header(data, sec, path, fkey)
    _require(names, {**numbers, **texts}, path)
    wanted = list(dict.fromkeys([*numbers, *texts]))
    bad_rows = []

    def on_invalid(row):
        bad_rows.append(row)
        return "skip"

    read = pa_csv.ReadOptions(column_names=list(sec.names) if sec.names else None, block_size=_BLOCK)
    parse = pa_csv.ParseOptions(delimiter=" " if sec.format == "text" else sec.delimiter,
                                quote_char=False if sec.format == "text" else '"',
                                ignore_empty_lines=True, invalid_row_handler=on_invalid)

    def convert(types):
        return pa_csv.ConvertOptions(column_types=types, include_columns=wanted, null_values=[""],
                                     strings_can_be_null=False, quoted_strings_can_be_null=False)

    as_text = {c: pa.string() for c in wanted}
    fast = {**as_text, **{c: pa.float64() for c in numbers}}
    table = None
    caught = []
    try:
        with unraisable_kept(caught):
            try:
                table = pa_csv.read_csv(pa.py_buffer(data), read_options=read, parse_options=parse,
                                        convert_options=convert(fast))
            except pa.ArrowInvalid as err:
                if "conversion error" not in str(err) or "UTF8" in str(err):
                    raise
                bad_rows.clear()
                table = pa_csv.read_csv(pa.py_buffer(data), read_options=read, parse_options=parse,
                                        convert_options=convert(as_text))
    except (pa.ArrowException, UnicodeDecodeError) as err:
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        _not_utf8(data, path, fkey, cut)
        if "Empty CSV file" in msg:
            _fail(fkey, path, "no data rows")
        _fail(fkey, path, f"cannot read as {sec.format}: {msg}")
    if caught:  # a row the callback could not see: no UTF-8 text
        _not_utf8(data, path, fkey, cut)
        _fail(fkey, path, f"cannot read as {sec.format}: {caught[0]}")
    header = sec.names is None
    lines = _data_lines(data, cut, header)
    if bad_rows:
        row = bad_rows[0]
        pos = data.find(row.text.encode()) if row.text else -1
        where = f"line {_line_of_offset(data, pos) + cut}" if pos >= 0 else None
        _fail(fkey, path, f"{row.actual_columns} cells, expected {row.expected_columns} "
                          f"({' '.join(names[:10])}{' ...' if len(names) > 10 else ''})", where)
    out = SourceTable(path, table.num_rows, _lines=lines)
    for c in numbers:
        col = table.column(c)
        if pa.types.is_floating(col.type):
            out.numbers[c] = col.to_numpy().astype(np.float64)
            out.text_cells[c] = np.zeros(table.num_rows, bool)
        else:
            out.numbers[c], out.text_cells[c] = _classify(col.combine_chunks())
    for c in texts:
        out.texts[c] = table.column(c).combine_chunks()
    return out


def _read_parquet(path: Path, numbers: dict, texts: dict, key: str) -> SourceTable:
    try:
        pf = pq.ParquetFile(path)
        names = pf.schema_arrow.names
    except (OSError, pa.ArrowException) as err:
        _fail(key, path, f"not a Parquet file ({str(err).splitlines()[0] if str(err) else 'unreadable'})")
    _require(list(names), {**numbers, **texts}, path)
    wanted = list(dict.fromkeys([*numbers, *texts]))
    try:
        table = pf.read(columns=wanted)
    except (OSError, pa.ArrowException) as err:
        _fail(key, path, f"cannot read the Parquet data ({str(err).splitlines()[0] if str(err) else 'unreadable'})")
    out = SourceTable(path, table.num_rows)
    for c, k in numbers.items():
        t = table.schema.field(c).type
        if not (pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_boolean(t) or pa.types.is_null(t)):
            _fail(k, path, f"column {c!r} is {t}, expected numbers")
        col = pc.cast(table.column(c), pa.float64()).combine_chunks()
        out.numbers[c] = col.to_numpy(zero_copy_only=False).astype(np.float64)
        out.text_cells[c] = np.zeros(table.num_rows, bool)
    for c, k in texts.items():
        try:
            out.texts[c] = pc.cast(table.column(c), pa.string()).combine_chunks()
        except pa.ArrowException:
            _fail(k, path, f"column {c!r} is {table.schema.field(c).type}, which has no text form")
    return out


def read_source(path: Path, sec, numbers: dict, texts: dict, key: str) -> SourceTable:
    """Read the columns a mapping section needs from one file.

    Parameters
    ----------
    path : Path
    sec : GyroSection or StarSection
        Its ``format``, ``header_end``, ``comment``, ``names``, ``delimiter``.
    numbers, texts : dict of column name to the mapping key that names it (for messages)
    key : str
        The section's key (``gyro`` or ``star``), for file-level messages.
    """
    if sec.format == "parquet":
        return _read_parquet(path, numbers, texts, f"{key}.files")
    return _read_csv(path, sec, numbers, texts, key)
