"""The CSV reader's string-based passes, run only when the float64 fast path fails.

They locate the offending line and decide, since rows marked ``valid = 0`` may hold
anything. Two passes, one rule set (:func:`decide`):

- :func:`from_arrow_strings`: pyarrow reads the needed columns as strings; cells are
  classified by one regular expression and cast in C++; malformed lines (too few or too
  many cells) come back through pyarrow's invalid-row handler with their line number.
  Used when the file holds no ``"`` (so that one row is one line).
- :func:`from_python_csv`: the standard library's ``csv`` module over the whole text,
  which counts physical lines itself (quoted newlines, odd bytes); the last resort.
"""

import csv
import io
import re
import sys
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pa_compute
import pyarrow.csv as pa_csv

from orbcal.errors import DatasetError
from orbcal.telemetry._tables import VALID, RawTable, format_cell

__all__ = ["decide", "from_arrow_strings", "from_python_csv", "unraisable_kept", "NUMBER", "EMPTY", "TEXT", "ABSENT"]

NUMBER, EMPTY, TEXT, ABSENT = 0, 1, 2, 3
# what a number cell is (after trimming blanks): decimal with optional exponent, inf, infinity, nan
_NUMBER_RE = r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|(?i:inf|infinity|nan))"
_NUMBER_PY = re.compile(_NUMBER_RE)


def parse_cells(cells: list) -> tuple[np.ndarray, np.ndarray]:
    """Cells (str, or None where a short line lacks them) to float64 and a status code each."""
    vals, status = [], []
    nan = float("nan")
    for s in cells:
        if s is None:
            vals.append(nan)
            status.append(ABSENT)
            continue
        s = s.strip()
        if not s:
            vals.append(nan)
            status.append(EMPTY)
        elif _NUMBER_PY.fullmatch(s):
            vals.append(float(s))
            status.append(NUMBER)
        else:
            vals.append(nan)
            status.append(TEXT)
    return np.array(vals, dtype=np.float64), np.array(status, dtype=np.int8)


def decide(name: str, n_header: int, cols: list, has_valid: bool, lines: np.ndarray, lens: np.ndarray,
           values: dict, status: dict, cell: Callable[[int, str], str]) -> RawTable:
    """Apply the rules to classified cells (rows in file order).

    ``lens`` is the number of cells of each line, ``cell(i, c)`` the raw text of row ``i``,
    column ``c`` (for messages). Blank rows (every needed cell empty or absent) are skipped.
    """
    keep = ~np.all(np.column_stack([(status[c] == EMPTY) | (status[c] == ABSENT) for c in cols]), axis=1)
    if not keep.all():
        idx = np.flatnonzero(keep)
        lines, lens = lines[idx], lens[idx]
        values = {c: v[idx] for c, v in values.items()}
        status = {c: s[idx] for c, s in status.items()}
        inner = cell
        cell = lambda i, c: inner(int(idx[i]), c)  # noqa: E731
    if len(lines) == 0:
        raise DatasetError(f"{name}: header only, expected data rows after line 1")
    invalid = np.zeros(len(lines), bool)
    bad_valid = np.zeros(len(lines), bool)
    if has_valid:
        v, s = values[VALID], status[VALID]
        is01 = (s == NUMBER) & ((v == 0.0) | (v == 1.0))
        invalid = is01 & (v == 0.0)
        bad_valid = ~is01 & (s != ABSENT)
    data_cols = [c for c in cols if not (has_valid and c == VALID)]
    bad_len = lens != n_header
    bad_text = np.any(np.column_stack([status[c] == TEXT for c in data_cols]), axis=1)
    bad = ~invalid & (bad_valid | bad_len | bad_text)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        where = f"{name} line {lines[i]}"
        if bad_valid[i]:
            text = cell(i, VALID)
            shown = "empty" if not text.strip() else format_cell(text)
            raise DatasetError(f"{where}: column 'valid' is {shown}, expected 0 or 1")
        if bad_len[i]:
            if lens[i] < n_header:
                raise DatasetError(
                    f"{where}: truncated line ({lens[i]} of {n_header} cells), expected a full row"
                )
            raise DatasetError(f"{where}: {lens[i]} cells, expected {n_header} as in the header")
        c = next(c for c in data_cols if status[c][i] == TEXT)
        raise DatasetError(f"{where}: column {c!r} is {format_cell(cell(i, c))}, expected a number")
    return RawTable(name, values, invalid, np.asarray(lines, np.int64), "line")


def _one_line(text: str) -> list[str]:
    try:
        return next(csv.reader([text]), [])
    except csv.Error:
        return [text]


@contextmanager
def unraisable_kept(caught: list):
    """pyarrow reports an exception raised inside its invalid-row callback (a row that is no
    UTF-8 text cannot become the row's text) through ``sys.unraisablehook``, which prints a
    traceback: keep it in ``caught`` instead (the caller refuses the file in one line)."""
    old = sys.unraisablehook
    sys.unraisablehook = lambda u: caught.append(u.exc_value)
    try:
        yield
    finally:
        sys.unraisablehook = old


def from_arrow_strings(path: Path, name: str, header: list, names: list, cols: list,
                       has_valid: bool) -> RawTable:
    """pyarrow string pass; raises ``pa.ArrowException`` when it cannot take the file."""
    raw = [header[names.index(c)] for c in cols]
    for threads in (True, False):  # line numbers of malformed lines need the serial reader
        skipped = []

        def keep_aside(row, skipped=skipped):
            skipped.append((row.number, row.text))
            return "skip"

        caught = []
        with unraisable_kept(caught):
            table = pa_csv.read_csv(
                path,
                read_options=pa_csv.ReadOptions(use_threads=threads),
                parse_options=pa_csv.ParseOptions(ignore_empty_lines=False, invalid_row_handler=keep_aside),
                convert_options=pa_csv.ConvertOptions(
                    column_types={r: pa.string() for r in raw}, include_columns=raw,
                    strings_can_be_null=False, quoted_strings_can_be_null=False, null_values=[],
                ),
            )
        if caught:  # a malformed row that is no UTF-8 text: the standard library's pass names it
            raise pa.ArrowInvalid(f"a malformed row that is not UTF-8 text ({caught[0]})")
        if all(number is not None for number, _ in skipped):
            break
    n_tab, n_skip = table.num_rows, len(skipped)
    all_lines = np.arange(2, 2 + n_tab + n_skip)
    skip_lines = np.array([number for number, _ in skipped], dtype=np.int64)
    from_table = ~np.isin(all_lines, skip_lines)
    if np.count_nonzero(~from_table) != n_skip:
        raise pa.ArrowInvalid("line numbers of malformed lines do not add up")
    values, status = {}, {}
    for c, r in zip(cols, raw, strict=True):
        text = pa_compute.utf8_trim_whitespace(table.column(r))
        is_num = pa_compute.match_substring_regex(text, "^" + _NUMBER_RE + "$")
        num = pa_compute.cast(pa_compute.if_else(is_num, text, None), pa.float64())
        num = pa_compute.fill_null(num, np.nan)
        is_num = np.asarray(is_num.to_numpy(zero_copy_only=False), bool)
        empty = np.asarray(pa_compute.equal(text, "").to_numpy(zero_copy_only=False), bool)
        values[c] = np.asarray(num.to_numpy(), np.float64)
        status[c] = np.where(is_num, NUMBER, np.where(empty, EMPTY, TEXT)).astype(np.int8)
    lens = np.full(n_tab, len(header), np.int64)
    skip_cells = [_one_line(text) for _, text in sorted(skipped)]
    if skip_cells:  # the malformed lines, parsed one by one and put back in file order
        order = np.argsort(np.concatenate([all_lines[from_table], np.sort(skip_lines)]), kind="stable")
        for c in cols:
            p = names.index(c)
            v, s = parse_cells([cells[p] if len(cells) > p else None for cells in skip_cells])
            values[c] = np.concatenate([values[c], v])[order]
            status[c] = np.concatenate([status[c], s])[order]
        lens = np.concatenate([lens, [len(cells) for cells in skip_cells]])[order]
        source = order
    else:
        source = np.arange(n_tab)
    columns = {c: table.column(r) for c, r in zip(cols, raw, strict=True)}

    def cell(i: int, c: str) -> str:
        k = int(source[i])
        if k < n_tab:
            return columns[c][k].as_py()
        cells = skip_cells[k - n_tab]
        p = names.index(c)
        return cells[p] if len(cells) > p else ""

    return decide(name, len(header), cols, has_valid, all_lines, lens, values, status, cell)


def from_python_csv(data: bytes, name: str, header: list, names: list, cols: list,
                    has_valid: bool) -> RawTable:
    """The standard library's csv module over the whole text (the last resort)."""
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
    if not rows:
        raise DatasetError(f"{name}: header only, expected data rows after line 1")
    lens = np.fromiter(map(len, rows), np.int64, len(rows))
    values, status = {}, {}
    for c in cols:
        p = names.index(c)
        values[c], status[c] = parse_cells([r[p] if len(r) > p else None for r in rows])

    def cell(i: int, c: str) -> str:
        p = names.index(c)
        return rows[i][p] if len(rows[i]) > p else ""

    return decide(name, len(header), cols, has_valid, np.asarray(lines, np.int64), lens, values, status, cell)
