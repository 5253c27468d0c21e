"""From raw tables to the validated gyro and star-tracker streams (format-free checks).

Decisions (also in docs/telemetry.md):

- Rows marked ``valid = 0`` are ignored: not in the time-order check, counted as rejected.
- The time-order check runs over the rows not marked ``valid = 0`` whose ``t`` is finite;
  ``t`` must strictly increase there, else the dataset is rejected naming the line.
- A row not marked ``valid = 0`` whose ``t`` is NaN/inf/empty is dropped and counted (it
  cannot be placed in time), like a NaN in its data.

The same checks serve the files (:func:`orbcal.telemetry.reader.read_dataset`) and
in-memory arrays (:meth:`orbcal.telemetry.dataset.Dataset.from_arrays`, through
:func:`array_table`): :func:`gyro_stream`, :func:`star_stream`, :func:`check_overlap`.
"""

from collections.abc import Mapping, Sequence

import numpy as np

from orbcal.attitude import sign_continuous
from orbcal.errors import DatasetError
from orbcal.telemetry._columns import HEAD, QUAT_COLUMNS, channel_valid_columns, gyro_layout
from orbcal.telemetry._tables import VALID, RawTable, format_value, stacked, valid_mask
from orbcal.telemetry.dataset import GyroStream, StarStream

__all__ = [
    "gyro_stream", "star_stream", "check_increasing", "check_overlap", "outside_gyro_record", "array_table",
    "STAR_NORM_TOL", "GYRO_EDGE_TOL_S", "check_increasing_per_head",
]

STAR_NORM_TOL = 1e-3
GYRO_EDGE_TOL_S = 1e-6  # a star sample this close (s) outside the gyro record is inside it (joint.steps uses it)
UNIT_EXACT = 4 * np.finfo(float).eps  # |norm - 1| at or below: unit to rounding, kept as is


def check_increasing(tab: RawTable, t: np.ndarray, use: np.ndarray) -> None:
    """Error naming the first row where ``t[use]`` does not strictly increase."""
    idx = np.flatnonzero(use)
    tt = t[idx]
    bad = np.flatnonzero(tt[1:] <= tt[:-1])
    if bad.size:
        k = int(bad[0])
        prev = tab.where(int(idx[k])).split(" ", 1)[1]
        raise DatasetError(
            f"{tab.where(int(idx[k + 1]))}: t = {format_value(tt[k + 1])} does not increase "
            f"(t = {format_value(tt[k])} on {prev}); timestamps must strictly increase"
        )


def check_increasing_per_head(tab: RawTable, t: np.ndarray, use: np.ndarray, head: np.ndarray) -> None:
    """Error naming the first row (in file order) where ``t[use]`` does not strictly
    increase within its head (several heads may share a time tag)."""
    idx = np.flatnonzero(use)
    order = np.lexsort((idx, head[idx]))  # by head, then file order
    rows, hh, tt = idx[order], head[idx][order], t[idx][order]
    bad = np.flatnonzero((tt[1:] <= tt[:-1]) & (hh[1:] == hh[:-1]))
    if bad.size:
        k = int(bad[np.argmin(rows[bad + 1])])
        prev = tab.where(int(rows[k])).split(" ", 1)[1]
        raise DatasetError(
            f"{tab.where(int(rows[k + 1]))}: t = {format_value(tt[k + 1])} does not increase for head "
            f"{int(hh[k])} (t = {format_value(tt[k])} on {prev}); timestamps must strictly increase within a head"
        )


def _head_column(tab: RawTable) -> np.ndarray:
    """The ``head`` column as int64 (0 in rows marked ``valid = 0``); an integer in every other row."""
    h = tab.columns[HEAD]
    usable = ~tab.invalid
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(h) & (h == np.round(h)) & (np.abs(h) < 2.0**53)
    bad = usable & ~ok
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        shown = "empty or NaN" if np.isnan(h[k]) else format_value(h[k])
        raise DatasetError(f"{tab.where(k)}: column 'head' is {shown}, expected an integer head id")
    return np.where(usable & ok, h, 0.0).astype(np.int64)


def _placed(tab: RawTable, warnings: list, head: np.ndarray | None = None) -> np.ndarray:
    """Rows not marked valid = 0 with a finite t (time order checked over them, within
    each head when ``head`` is given)."""
    t = tab.columns["t"]
    usable = ~tab.invalid
    finite = np.isfinite(t)
    n_bad_t = int(np.count_nonzero(usable & ~finite))
    if n_bad_t:
        warnings.append(f"{tab.name}: dropped {n_bad_t} row(s) whose t is NaN, inf or empty")
    placed = usable & finite
    if head is None:
        check_increasing(tab, t, placed)
    else:
        check_increasing_per_head(tab, t, placed, head)
    return placed


def _channel_missing(tab: RawTable, cols: Sequence[str], x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a ``w1 … wN`` table: (missing (n, N), of which marked ``valid_i = 0``), with the
    ``valid_i`` cells of the rows not marked ``valid = 0`` checked to be 0 or 1."""
    marked = np.zeros(x.shape, bool)
    usable = ~tab.invalid
    for i, vc in enumerate(channel_valid_columns(len(cols))):
        if vc not in tab.columns:
            continue
        v = tab.columns[vc]
        bad = usable & ~((v == 0.0) | (v == 1.0))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            shown = "empty or NaN" if np.isnan(v[k]) else format_value(v[k])
            raise DatasetError(f"{tab.where(k)}: column {vc!r} is {shown}, expected 0 or 1")
        marked[:, i] = v == 0.0
    return marked | ~np.isfinite(x), marked


def gyro_stream(tab: RawTable) -> tuple[GyroStream, int, list[str]]:
    """The gyro stream, the number of rejected rows and the warnings.

    A ``wx, wy, wz`` / ``dthx, dthy, dthz`` triad: rows with NaN/inf (or empty cells) in
    the rate or increment columns are dropped and counted. A ``w1 … wN`` / ``dth1 … dthN``
    unit: a channel whose value is NaN/inf/empty or whose ``valid_i`` is 0 is missing in
    that row only (0.0 with ``channel_ok`` False); a row is dropped when every channel is
    missing. For an increment gyro, a dropped row leaves its interval out: the next kept
    increment still covers only its own interval (a warning says how many such gaps).
    """
    warnings: list[str] = []
    layout, cols = gyro_layout(tab.columns)
    increments = cols[0].startswith("dth")
    placed = _placed(tab, warnings)
    x = stacked(tab, cols)  # a file's (n, N) block as read, or a new stack
    channel_ok = None
    if layout == "triad":
        keep = placed & np.isfinite(x).all(axis=1)
        n_nan = int(np.count_nonzero(placed & ~keep))
        if n_nan:
            warnings.append(f"{tab.name}: dropped {n_nan} valid row(s) with NaN or inf in {', '.join(cols)}")
    else:
        missing, marked = _channel_missing(tab, cols, x)
        keep = placed & ~missing.all(axis=1)
        n_all = int(np.count_nonzero(placed & ~keep))
        span = f"{cols[0]} ... {cols[-1]}"
        if n_all:
            warnings.append(f"{tab.name}: dropped {n_all} valid row(s) with every channel missing "
                            f"(NaN, inf or valid_i = 0) in {span}")
        nan_kept = (missing & ~marked)[keep].sum(axis=0)
        if nan_kept.any():
            per = ", ".join(f"{c} {int(k)}" for c, k in zip(cols, nan_kept, strict=True) if k)
            warnings.append(f"{tab.name}: {int(nan_kept.sum())} channel value(s) with NaN or inf in kept rows, "
                            f"missing in that row only ({per})")
        ok = ~missing[keep]
        never = [c for c, any_ok in zip(cols, ok.any(axis=0), strict=True) if not any_ok]
        if never and ok.size:
            warnings.append(f"{tab.name}: channel(s) {', '.join(never)} have no usable sample")
        x = np.where(missing, 0.0, x)
        if not ok.all():
            channel_ok = np.ascontiguousarray(ok)
    n_kept = int(np.count_nonzero(keep))
    rejected = len(tab) - n_kept
    if n_kept == 0 or (increments and n_kept < 2):
        need = "at least 2 usable increment rows" if increments else "a usable gyro sample"
        raise DatasetError(
            f"{tab.name}: no usable gyro data, expected {need} "
            f"({len(tab)} rows: {int(tab.invalid.sum())} marked valid=0, "
            f"{rejected - int(tab.invalid.sum())} dropped)"
        )
    if n_kept == len(tab):  # nothing dropped: no copy of a week of rows
        t = tab.columns["t"] if tab.owned else tab.columns["t"].copy()
        x = np.ascontiguousarray(x)
    else:
        t = np.ascontiguousarray(tab.columns["t"][keep])
        x = np.ascontiguousarray(x[keep])
    if not increments:
        return GyroStream(t=t, omega_G=x, channel_ok=channel_ok), rejected, warnings
    rows = np.flatnonzero(keep)
    restart = np.concatenate([[False], np.diff(rows) > 1])
    gaps = int(np.count_nonzero(restart))
    if gaps == n_kept - 1:  # no interval left whose start is in the data: nothing to bridge from
        raise DatasetError(
            f"{tab.name}: no usable gyro data, expected at least 2 consecutive usable increment rows "
            f"(every kept row follows a dropped one, from {tab.where(int(rows[1]))} on)"
        )
    if gaps:
        warnings.append(
            f"{tab.name}: {gaps} increment row(s) follow dropped rows: their intervals are bridged "
            "by interpolating the neighbouring rates"
        )
        return GyroStream(t=t, dtheta_G=x, restart=restart, channel_ok=channel_ok), rejected, warnings
    return GyroStream(t=t, dtheta_G=x, channel_ok=channel_ok), rejected, warnings


def star_stream(tab: RawTable, latency_s: float = 0.0) -> tuple[StarStream, int, list[str]]:
    """The star-tracker stream (unit, sign-continuous ``q_IS``, measurement instants
    ``t - latency_s``), the number of rejected rows and the warnings.

    With a ``head`` column: time order and sign continuity are per head, and the rows are
    put in time order (stable: rows of several heads sharing a time tag keep file order)."""
    warnings: list[str] = []
    head = _head_column(tab) if HEAD in tab.columns else None
    placed = _placed(tab, warnings, head)
    q = stacked(tab, QUAT_COLUMNS)
    finite = np.isfinite(q).all(axis=1)
    with np.errstate(over="ignore"):
        norm = np.linalg.norm(np.where(finite[:, None], q, 0.0), axis=1)
    zero = finite & (norm == 0.0)
    off = finite & ~zero & ~(np.abs(norm - 1.0) <= STAR_NORM_TOL)
    n_nonfinite = int(np.count_nonzero(placed & ~finite))
    n_zero = int(np.count_nonzero(placed & zero))
    n_off = int(np.count_nonzero(placed & off))
    keep = placed & finite & ~zero & ~off
    for n, why in (
        (n_nonfinite, "a non-finite quaternion"),
        (n_zero, "a zero quaternion"),
        (n_off, f"a quaternion whose norm is off 1 by more than {STAR_NORM_TOL:g}"),
    ):
        if n:
            warnings.append(f"{tab.name}: dropped {n} valid row(s) with {why}")
    n_kept = int(np.count_nonzero(keep))
    rejected = len(tab) - n_kept
    if n_kept == 0:
        raise DatasetError(
            f"{tab.name}: no usable star sample ({len(tab)} rows: {int(tab.invalid.sum())} marked "
            f"valid=0, {rejected - int(tab.invalid.sum())} dropped)"
        )
    if n_kept < len(tab):
        q, norm = q[keep], norm[keep]
    renorm = np.abs(norm - 1.0) > UNIT_EXACT  # leave unit ones bit for bit as written
    q[renorm] /= norm[renorm, None]
    t = tab.columns["t"][keep] - latency_s
    if head is None:
        q_IS = sign_continuous(q)
        return StarStream(t=np.ascontiguousarray(t), q_IS=np.ascontiguousarray(q_IS)), rejected, warnings
    h = head[keep]
    order = np.argsort(t, kind="stable")
    t, q, h = t[order], q[order], h[order]
    q_IS = q.copy()
    for k in np.unique(h):
        sel = h == k
        q_IS[sel] = sign_continuous(q[sel])
    return (StarStream(t=np.ascontiguousarray(t), q_IS=np.ascontiguousarray(q_IS), head=np.ascontiguousarray(h)),
            rejected, warnings)


def check_overlap(t_gyro: np.ndarray, t_star: np.ndarray, gyro_name: str, star_name: str,
                  latency_s: float = 0.0) -> None:
    """Error unless the usable gyro and star samples overlap over a positive time span."""
    start = max(t_gyro[0], t_star[0])
    end = min(t_gyro[-1], t_star[-1])
    if end > start:
        return
    shift = f", star t shifted by star_latency_s = {format_value(latency_s)}" if latency_s else ""
    raise DatasetError(
        f"{gyro_name} and {star_name}: the streams do not overlap in time (gyro t from "
        f"{format_value(t_gyro[0])} to {format_value(t_gyro[-1])} s, star t from {format_value(t_star[0])} to "
        f"{format_value(t_star[-1])} s{shift}), expected a common time span"
    )


def outside_gyro_record(t_gyro: np.ndarray, t_star: np.ndarray, star_name: str) -> list[str]:
    """A warning (or none) counting the star samples more than ``GYRO_EDGE_TOL_S`` before the first or
    after the last gyro sample: no estimator can use them (nothing propagates the attitude there)."""
    before = int(np.searchsorted(t_star, t_gyro[0] - GYRO_EDGE_TOL_S, side="left"))
    after = int(t_star.size - np.searchsorted(t_star, t_gyro[-1] + GYRO_EDGE_TOL_S, side="right"))
    if before + after == 0:
        return []
    n = before + after
    return [f"{star_name}: {n} sample{'s' if n > 1 else ''} outside the gyro record ({before} before t = "
            f"{format_value(t_gyro[0])} s, {after} after t = {format_value(t_gyro[-1])} s): kept in the "
            "dataset, not used by the estimators"]


def array_table(name: str, columns: Mapping[str, np.ndarray], valid=None) -> RawTable:
    """A :class:`RawTable` of in-memory columns, so that the file checks run on arrays.

    Parameters
    ----------
    name : str
        Names the table in messages (``"gyro"``): a row is ``"<name> index <i>"`` (0-based).
    columns : mapping of str to array_like, shape (n,)
        The columns the stream builders read (``t``, ``wx, wy, wz`` or ``dthx, dthy, dthz``
        or ``w1 … wN``/``dth1 … dthN`` with ``valid1 … validN``; ``t``, ``q0 … q3``,
        ``head``), each converted to float64.
    valid : array_like of bool or 0/1, shape (n,), optional
        False/0 marks a row to ignore (as ``valid = 0`` in a file).
    """
    cols = {}
    for c, v in columns.items():
        try:
            cols[c] = np.ascontiguousarray(np.asarray(v, dtype=np.float64))
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"{name}: column {c!r} must hold numbers ({exc})") from None
    n = len(next(iter(cols.values())))
    rows = np.arange(n)
    if valid is None:
        invalid = np.zeros(n, bool)
    else:
        v = np.asarray(valid)
        if v.shape != (n,):
            raise DatasetError(f"{name}: {VALID} must have shape ({n},), got {v.shape}")
        try:
            v = v.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"{name}: {VALID} must hold 0/1 or booleans ({exc})") from None
        invalid = valid_mask(v, name, rows, "index")
    return RawTable(name=name, columns=cols, invalid=invalid, rows=rows, row_word="index")
