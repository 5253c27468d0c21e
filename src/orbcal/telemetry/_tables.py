"""Tables of numbers from dataset files: the per-format registry and the checks all formats share.

A *table format* (CSV, Parquet, CCSDS AEM ...) is a :class:`TableFormat`: a file
suffix, a reader and optionally a writer::

    TableFormat(suffix: str,
                read: Callable[[Path, TableSpec, Meta], RawTable],
                write: Callable[[Path, Mapping[str, ndarray]], None] | None = None,
                kinds: tuple[str, ...] | None = None)

    read(path: Path, spec: TableSpec, meta: orbcal.telemetry._meta.Meta) -> RawTable

``meta`` is the dataset's parsed ``meta.json`` (:class:`orbcal.telemetry._meta.Meta`;
the defaults when the folder has none): a reader that needs the epoch or the time scale
(a CCSDS AEM star reader) takes ``meta.epoch`` and ``meta.raw["time_system"]`` from it.
The reader runs after ``meta.json`` is validated, so ``meta`` is always well formed. A
reader of the older two-argument form ``read(path, spec)`` (the built-in CSV and Parquet
readers, which need no meta) is still accepted and called without it.

Registering one with :func:`register_table_format` is all it takes for
:func:`orbcal.telemetry.reader.read_dataset` to find and read ``<kind><suffix>`` (for the
kinds it serves: ``"gyro"``, ``"star"``, ``"truth"``). An example, a tab-separated format::

    def read_tsv(path, spec, meta):
        ...  # -> RawTable(name=path.name, columns=..., invalid=..., rows=...)

    register_table_format(TableFormat(".tsv", read_tsv, kinds=("gyro", "star")))

A reader's duties (so that the stream checks downstream are format-free):

- raise :class:`~orbcal.errors.DatasetError` for a missing column, an empty or header-only
  file, bytes that are not of its format, a column of the wrong type, and a text cell or
  truncated line in a row that is not marked ``valid = 0``; every message one line,
  starting with the file name and naming the line, row, column or key;
- return every requested column as float64 (NaN where a cell is empty, anything in rows
  marked ``valid = 0``) and the mask of rows marked ``valid = 0``.

A reader may also fill the columns ``spec.block(columns)`` names (the gyro channels, the
quaternion) as the consecutive columns of one C-contiguous (n, k) array that it allocated
(:func:`stacked` then hands that array on instead of a copy: the Parquet reader does, so
that a week of gyro rows is read into its final array once).
"""

import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from orbcal.errors import DatasetError

if TYPE_CHECKING:
    from orbcal.telemetry._meta import Meta

__all__ = [
    "TableSpec", "RawTable", "TableFormat", "register_table_format", "table_formats",
    "table_format", "find_table", "read_table", "valid_mask", "format_value", "format_cell", "VALID",
    "stacked",
]

VALID = "valid"


@dataclass(frozen=True)
class TableSpec:
    """What one dataset file must hold.

    Attributes
    ----------
    kind : str
        The file stem: ``"gyro"``, ``"star"`` or ``"truth"``.
    select : callable ``(names, file_name) -> list[str]``
        From the column names of the file to the numeric columns to load; raises
        :class:`DatasetError` naming a missing column.
    has_valid : bool
        Whether a ``valid`` column (1/0) marks rows to ignore; it is then loaded too.
    block : callable ``(columns) -> tuple[str, ...]``, optional
        Of the selected columns, those the stream builder stacks into one (n, k) array (in
        that order); a reader may return them as the columns of such an array (:func:`stacked`).
    """

    kind: str
    select: Callable[[Sequence[str], str], list[str]]
    has_valid: bool = True
    block: Callable[[Sequence[str]], tuple] | None = None

    def block_columns(self, columns: Sequence[str]) -> tuple:
        """The columns to stack (empty without ``block``)."""
        return tuple(self.block(columns)) if self.block is not None else ()

    def columns(self, names: Sequence[str], file_name: str) -> list[str]:
        """The columns to load from a file with these ``names`` (``valid`` last, if any)."""
        cols = list(self.select(names, file_name))
        if self.has_valid and VALID in names and VALID not in cols:
            cols.append(VALID)
        for c in cols:
            if list(names).count(c) > 1:
                raise DatasetError(f"{file_name}: column {c!r} appears more than once")
        return cols


@dataclass(frozen=True)
class RawTable:
    """The numbers of one file, before the stream checks.

    Attributes
    ----------
    name : str
        The file name, for messages (``"gyro.csv"``).
    columns : dict of str to ndarray, shape (n,)
        float64; NaN where a cell is empty; anything in rows marked ``valid = 0``.
    invalid : ndarray of bool, shape (n,)
        Rows marked ``valid = 0`` (all False without a ``valid`` column).
    rows : ndarray of int, shape (n,)
        The file position of each row, for messages: the 1-based line number for text
        formats (header = line 1), the 1-based row number for Parquet.
    row_word : str
        ``"line"`` or ``"row"``.
    owned : bool
        The columns are the reader's own fresh arrays (no caller holds them): the stream
        builders may hand them on without a copy.
    """

    name: str
    columns: dict
    invalid: np.ndarray
    rows: np.ndarray
    row_word: str = "line"
    owned: bool = False

    def __len__(self) -> int:
        return len(self.invalid)

    def where(self, i: int) -> str:
        """``"gyro.csv line 18"`` for row index ``i``."""
        return f"{self.name} {self.row_word} {int(self.rows[i])}"


@dataclass(frozen=True)
class TableFormat:
    """A file format for dataset tables.

    Attributes
    ----------
    suffix : str
        ``".csv"``; the file of kind ``k`` is ``k + suffix``.
    read : callable ``(path, spec, meta) -> RawTable``
        ``meta`` the dataset's parsed :class:`~orbcal.telemetry._meta.Meta`. A reader
        ``(path, spec) -> RawTable`` is accepted too (called without ``meta``).
    write : callable ``(path, columns) -> None`` or None
        ``columns`` an ordered mapping name -> 1-D ndarray (float64, or int8 for ``valid``).
    kinds : tuple of str or None
        The file kinds this format serves (None: all).
    """

    suffix: str
    read: Callable[..., RawTable]
    write: Callable[[Path, Mapping[str, np.ndarray]], None] | None = None
    kinds: tuple | None = None
    takes_meta: bool = field(init=False, repr=False, compare=False)
    takes_progress: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "takes_meta", _takes_meta(self.read))
        object.__setattr__(self, "takes_progress", _takes_keyword(self.read, "progress"))

    def serves(self, kind: str) -> bool:
        return self.kinds is None or kind in self.kinds

    def load(self, path: Path, spec: TableSpec, meta: "Meta", progress=None) -> RawTable:
        """``read(path, spec, meta)`` (or ``read(path, spec)`` for a two-argument reader);
        ``progress(rows_done, rows)`` is handed to a reader with a ``progress`` keyword."""
        kw = {"progress": progress} if progress is not None and self.takes_progress else {}
        return self.read(path, spec, meta, **kw) if self.takes_meta else self.read(path, spec, **kw)


def _takes_meta(read: Callable) -> bool:
    """Whether ``read`` accepts a third positional argument (``meta``)."""
    try:
        params = inspect.signature(read).parameters.values()
    except (TypeError, ValueError):  # a builtin without a signature: assume the current form
        return True
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return any(p.kind is p.VAR_POSITIONAL for p in params) or len(positional) >= 3


def _takes_keyword(read: Callable, name: str) -> bool:
    """Whether ``read`` names the keyword argument ``name`` in its signature."""
    try:
        p = inspect.signature(read).parameters.get(name)
    except (TypeError, ValueError):
        return False
    return p is not None and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)


_FORMATS: dict[str, TableFormat] = {}


def register_table_format(fmt: TableFormat) -> None:
    """Add (or replace) the format of ``fmt.suffix``."""
    _FORMATS[fmt.suffix] = fmt


def _load_builtin() -> None:
    if ".csv" not in _FORMATS or ".parquet" not in _FORMATS:
        from orbcal.telemetry import _csv, _parquet  # noqa: F401  (they register themselves)


def table_formats() -> tuple[TableFormat, ...]:
    """The registered formats, the built-in CSV and Parquet first."""
    _load_builtin()
    return tuple(_FORMATS.values())


def table_format(name: str) -> TableFormat:
    """The format named ``"csv"``, ``"parquet"``, ... (with or without the dot)."""
    _load_builtin()
    suffix = name if name.startswith(".") else "." + name
    if suffix not in _FORMATS:
        known = ", ".join(s.lstrip(".") for s in _FORMATS)
        raise ValueError(f"unknown table format {name!r}; expected one of {known}")
    return _FORMATS[suffix]


def find_table(folder: Path, kind: str, *, required: bool = True) -> tuple[Path, TableFormat] | None:
    """The file of ``kind`` in ``folder`` and its format; error if none (when required) or
    if it exists in more than one format."""
    found = [(folder / (kind + f.suffix), f) for f in table_formats() if f.serves(kind)]
    names = [p.name for p, _ in found]
    found = [(p, f) for p, f in found if p.is_file()]
    if len(found) > 1:
        both = " and ".join(p.name for p, _ in found)
        raise DatasetError(f"{both}: both exist in {folder}; expected only one {kind} file")
    if not found:
        if required:
            raise DatasetError(f"{names[0]}: missing file (expected {' or '.join(names)} in {folder})")
        return None
    return found[0]


def read_table(path: Path, fmt: TableFormat, spec: TableSpec, meta: "Meta | None" = None, *,
               progress=None) -> RawTable:
    """``fmt.read(path, spec, meta)``, with an unreadable file (permissions, I/O) a DatasetError.

    ``meta`` None stands for a folder without ``meta.json`` (the defaults, ``Meta()``);
    ``progress(rows_done, rows)``, for a reader that reports it (Parquet: per row group).
    """
    if meta is None:
        from orbcal.telemetry._meta import Meta

        meta = Meta()
    try:
        return fmt.load(path, spec, meta, progress)
    except OSError as exc:
        raise DatasetError(f"{path.name}: cannot read the file ({exc.strerror or exc})") from exc


def stacked(tab: RawTable, names: Sequence[str]) -> np.ndarray:
    """The columns ``names`` of ``tab`` as one new (n, k) float64 array: the reader's own
    block when the table is ``owned`` and they are that block's consecutive columns (no
    copy), else ``np.column_stack``. Either way the caller may modify it."""
    cols = [tab.columns[c] for c in names]
    base = cols[0].base
    k = len(cols)
    if (tab.owned and isinstance(base, np.ndarray) and base.ndim == 2 and base.shape == (cols[0].shape[0], k)
            and base.dtype == np.float64 and base.flags.c_contiguous and base.flags.owndata):
        start = base.__array_interface__["data"][0]
        if all(c.base is base and c.__array_interface__["data"][0] == start + 8 * i
               and c.strides == (8 * k,) for i, c in enumerate(cols)):
            return base
    return np.column_stack(cols)


def format_value(x: float) -> str:
    """A number as it would read in a message (shortest round-trip form)."""
    x = float(x)
    return repr(int(x)) if x.is_integer() and abs(x) < 1e16 else repr(x)


def format_cell(text: str, limit: int = 40) -> str:
    """A cell's text quoted for a message, shortened when long."""
    text = text if len(text) <= limit else text[: limit - 3] + "..."
    return repr(text)


def valid_mask(values: np.ndarray, table_name: str, rows: np.ndarray, row_word: str) -> np.ndarray:
    """Rows marked ``valid = 0`` from the float ``valid`` column; error on any other value.

    ``values`` holds NaN for an empty cell; only 0 and 1 are allowed.
    """
    ok = (values == 0.0) | (values == 1.0)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        v = values[i]
        shown = "empty or NaN" if np.isnan(v) else format_value(v)
        raise DatasetError(
            f"{table_name} {row_word} {int(rows[i])}: column 'valid' is {shown}, expected 0 or 1"
        )
    return values == 0.0
