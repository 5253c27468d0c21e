"""The gyro and star tables' column layouts: the column names, the header checks of
:class:`orbcal.telemetry._tables.TableSpec` (which columns a file must have, which sets may
not be mixed) and the two specs, ``GYRO_SPEC`` and ``STAR_SPEC``.

Gyro: ``t`` and one of ``wx, wy, wz`` (rad/s), ``dthx, dthy, dthz`` (rad), ``w1 ... wN`` or
``dth1 ... dthN`` (N >= 3 unit channels, optional ``valid_i``). Star: ``t, q0 ... q3`` and an
optional ``head``. The stream checks that use them are in :mod:`orbcal.telemetry._streams`.
"""

import re
from collections.abc import Sequence

from orbcal.errors import DatasetError
from orbcal.telemetry._tables import TableSpec

__all__ = [
    "GYRO_SPEC", "STAR_SPEC", "RATE_COLUMNS", "INCREMENT_COLUMNS", "QUAT_COLUMNS", "HEAD",
    "numbered_columns", "channel_valid_columns", "gyro_layout",
]

RATE_COLUMNS = ("wx", "wy", "wz")
INCREMENT_COLUMNS = ("dthx", "dthy", "dthz")
QUAT_COLUMNS = ("q0", "q1", "q2", "q3")


def _require(names: Sequence[str], wanted: Sequence[str], file_name: str, hint: str = "") -> list[str]:
    for c in wanted:
        if c not in names:
            raise DatasetError(f"{file_name}: missing column {c!r}{hint}")
    return list(wanted)


_NUMBERED = {"w": re.compile(r"w([1-9][0-9]*)"), "dth": re.compile(r"dth([1-9][0-9]*)")}
_CHANNEL_VALID = re.compile(r"valid([1-9][0-9]*)")
HEAD = "head"


def _numbered(names: Sequence[str], prefix: str) -> list[int]:
    pat = _NUMBERED[prefix]
    return sorted(int(m.group(1)) for n in names if (m := pat.fullmatch(n)))


def numbered_columns(prefix: str, n: int) -> tuple[str, ...]:
    """``("w1", ..., "wN")`` or ``("dth1", ..., "dthN")``."""
    return tuple(f"{prefix}{i}" for i in range(1, n + 1))


def channel_valid_columns(n: int) -> tuple[str, ...]:
    """``("valid1", ..., "validN")``."""
    return tuple(f"valid{i}" for i in range(1, n + 1))


def _unit_columns(names: Sequence[str], file_name: str, prefix: str, ids: list[int]) -> list[str]:
    """``w1 … wN`` (or ``dth…``) contiguous from 1, N >= 3, and the ``valid_i`` present."""
    n = ids[-1]
    missing = sorted(set(range(1, n + 1)) - set(ids))
    if missing:
        raise DatasetError(f"{file_name}: missing column '{prefix}{missing[0]}' (gyro channels must be "
                           f"{prefix}1 ... {prefix}N without a gap; found up to {prefix}{n})")
    if n < 3:
        raise DatasetError(f"{file_name}: {n} gyro channel(s) {', '.join(numbered_columns(prefix, n))}, "
                           f"expected at least 3 ({prefix}1 ... {prefix}N)")
    valid_ids = sorted(int(m.group(1)) for c in names if (m := _CHANNEL_VALID.fullmatch(c)))
    beyond = [i for i in valid_ids if i > n]
    if beyond:
        raise DatasetError(f"{file_name}: column 'valid{beyond[0]}' has no gyro channel '{prefix}{beyond[0]}' "
                           f"(the channels are {prefix}1 ... {prefix}{n})")
    return ["t", *numbered_columns(prefix, n), *(f"valid{i}" for i in valid_ids)]


def _gyro_columns(names: Sequence[str], file_name: str) -> list[str]:
    _require(names, ("t",), file_name)
    rate = all(c in names for c in RATE_COLUMNS)
    incr = all(c in names for c in INCREMENT_COLUMNS)
    if rate and incr:
        raise DatasetError(
            f"{file_name}: has both rate columns (wx, wy, wz) and increment columns "
            "(dthx, dthy, dthz), expected one set"
        )
    w_ids, dth_ids = _numbered(names, "w"), _numbered(names, "dth")
    sets = [label for label, present in (("wx, wy, wz", rate), ("dthx, dthy, dthz", incr),
                                         ("w1 ... wN", bool(w_ids)), ("dth1 ... dthN", bool(dth_ids))) if present]
    if len(sets) > 1:
        raise DatasetError(f"{file_name}: has gyro columns {sets[0]} and {sets[1]}, expected one set "
                           "(wx, wy, wz | dthx, dthy, dthz | w1 ... wN | dth1 ... dthN)")
    if rate or incr:
        return ["t", *(RATE_COLUMNS if rate else INCREMENT_COLUMNS)]
    if w_ids or dth_ids:
        return _unit_columns(names, file_name, "w" if w_ids else "dth", w_ids or dth_ids)
    n_rate = sum(c in names for c in RATE_COLUMNS)
    n_incr = sum(c in names for c in INCREMENT_COLUMNS)
    group = INCREMENT_COLUMNS if n_incr > n_rate else RATE_COLUMNS
    _require(names, group, file_name, " (expected wx, wy, wz or dthx, dthy, dthz, or w1 ... wN or dth1 ... dthN)")
    raise AssertionError("unreachable")  # pragma: no cover


def _star_columns(names: Sequence[str], file_name: str) -> list[str]:
    cols = _require(names, ("t", *QUAT_COLUMNS), file_name)
    return [*cols, HEAD] if HEAD in names else cols


def gyro_layout(columns) -> tuple[str, tuple[str, ...]]:
    """``("triad" | "unit", data column names)`` of a gyro table's columns."""
    if "wx" in columns:
        return "triad", RATE_COLUMNS
    if "dthx" in columns:
        return "triad", INCREMENT_COLUMNS
    prefix = "w" if "w1" in columns else "dth"
    return "unit", numbered_columns(prefix, len(_numbered(list(columns), prefix)))


def _gyro_block(columns) -> tuple[str, ...]:
    return gyro_layout(columns)[1]


def _star_block(columns) -> tuple[str, ...]:
    return QUAT_COLUMNS


GYRO_SPEC = TableSpec("gyro", _gyro_columns, has_valid=True, block=_gyro_block)
STAR_SPEC = TableSpec("star", _star_columns, has_valid=True, block=_star_block)
