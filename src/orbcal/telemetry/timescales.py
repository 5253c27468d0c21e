"""Time scales: ISO 8601 / CCSDS time tags on UTC, TAI, TT or GPS to SI seconds since an epoch.

The one home of orbcal's time conversions: the importer's time columns and origins
(:mod:`orbcal.telemetry.importer`), the AEM reader's and writer's time tags
(:mod:`orbcal.telemetry.aem`). The time library is ERFA (pyerfa); there is no leap-second
table of our own.

An instant is held as :class:`Instants`: its modified Julian day (an integer), its whole
seconds of that day *on TAI's count* and a fraction of a second, so that the elapsed time
between two instants is integer arithmetic plus one fraction, exact to the float64 rounding
of the fractions whatever the span (23 years between the GRACE-FO time origin and its data
cost nothing; a tag ``hh:mm:ss`` reads back as whole seconds exactly).

- UTC (1972 on): ``erfa.cal2jd`` gives the day number and ``erfa.dat`` TAI−UTC of the day
  (a day whose successor has one second more is a leap-second day: 86401 s, ``23:59:60.x``
  valid in its last minute and only there); UTC 1960-1971 (the AEM reader only: the
  importer refuses it) goes through ``erfa.dtf2d`` and ``erfa.utctai`` (two-part Julian
  dates, ~1e-11 s: its rubber seconds and fractional steps are ERFA's business).
- TAI as it is; GPS = TAI − 19 s (ERFA has no GPS scale); TT = TAI + 32.184 s, whose 0.184 s
  is kept apart (``Instants.sub``) so that two instants on one scale differ by exactly their
  fractions.
- Beyond the last leap second ERFA knows, none are assumed: a note (``Instants.notes``).

The writer's inverse, :func:`format_epochs_arrow`, goes through ``erfa.taiutc`` /
``erfa.taitt`` and ``erfa.d2dtf``, which writes ``23:59:60.x`` inside a leap second.

Two grammars read text: :func:`parse_iso` (the importer's columns, vectorised:
``YYYY-MM-DDThh:mm:ss[.f]`` or ``YYYY-DDDThh:mm:ss[.f]``, ``T`` or one blank, ``Z`` or
``+00:00`` on UTC only) and :func:`epoch_instant` (an epoch string of ``meta.json`` or of
the AEM functions: ``datetime.fromisoformat``, a UTC offset taken off). The AEM reader splits
its own tags into :class:`EpochFields` and checks them with :func:`check_fields`, which says
why a tag is invalid.
"""

import warnings
from dataclasses import dataclass
from datetime import datetime

import erfa
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

__all__ = ["SCALES", "TIME_SYSTEMS", "GPS_MINUS_TAI_S", "TT_MINUS_TAI_S", "DEFAULT_EPOCH", "Instants", "EpochFields",
           "parse_iso", "parse_instant", "check_fields", "fields_to_instants", "epoch_instant", "elapsed_s",
           "count_offset_s", "format_epochs", "format_epochs_arrow", "format_instant"]

SCALES = ("UTC", "TAI", "TT", "GPS")
TIME_SYSTEMS = SCALES
GPS_MINUS_TAI_S = -19.0  # GPS = TAI − 19 s (constant since 1980-01-06, IS-GPS-200)
TT_MINUS_TAI_S = 32.184
_TT_WHOLE_S, _TT_SUB_S = 32.0, 0.184  # its parts, each exact as written (32.184 - 32 is not 0.184)
DEFAULT_EPOCH = "2000-01-01T12:00:00"  # t = 0 when no epoch is given (J2000.0's label, on the named scale)
_DAY_S = 86400.0
_MJD0 = 2400000.5
_CUM_DAYS = np.array([0, 31, 59, 90, 120, 151, 181, 212, 243, 273, 304, 334, 365])
_HMS = r"[T ](?P<h>[0-9]{2}):(?P<mi>[0-9]{2}):(?P<s>[0-9]{2})(?P<f>\.[0-9]*)?(?P<z>Z|[+-]00:?00)?\s*$"
_CAL = r"^\s*(?P<y>[0-9]{4})-(?P<mo>[0-9]{2})-(?P<d>[0-9]{2})" + _HMS
_DOY = r"^\s*(?P<y>[0-9]{4})-(?P<doy>[0-9]{3})" + _HMS


@dataclass(frozen=True)
class Instants:
    """Instants on TAI's count.

    Attributes
    ----------
    mjd : ndarray of float64, shape (n,)
        Modified Julian day (whole days) of the calendar date on its own scale.
    sec : ndarray of float64, shape (n,)
        Whole seconds of that day plus the scale's whole offset to TAI (UTC: TAI−UTC; GPS:
        19 s; TT: −32 s) (s); whole numbers.
    frac : ndarray of float64, shape (n,)
        Fraction of a second (s), [0, 1) as written.
    bad : ndarray of bool, shape (n,)
        True where the text is no instant (then the other fields are 0).
    notes : tuple of str
        Caveats (a date past the leap-second table's validity).
    sub : ndarray of float64, shape (n,)
        The sub-second rest of the offset to TAI (TT: −0.184 s; else 0).
    """

    mjd: np.ndarray
    sec: np.ndarray
    frac: np.ndarray
    bad: np.ndarray
    notes: tuple = ()
    sub: np.ndarray | float = 0.0


class EpochFields:
    """Calendar fields of n time tags: int arrays ``year, month, day, hour, minute, sec``
    (whole seconds), float ``frac`` (the fraction of the second, [0, 1)); ``doy`` holds the
    day of year where the tag was written ``YYYY-DDD`` (else 0)."""

    __slots__ = ("year", "month", "day", "doy", "hour", "minute", "sec", "frac")

    def __init__(self, year, month, day, doy, hour, minute, sec, frac):
        self.year = np.array(year, dtype=np.int64)
        self.month = np.array(month, dtype=np.int64)
        self.day = np.array(day, dtype=np.int64)
        self.doy = np.array(doy, dtype=np.int64)
        self.hour = np.array(hour, dtype=np.int64)
        self.minute = np.array(minute, dtype=np.int64)
        self.sec = np.array(sec, dtype=np.int64)
        self.frac = np.array(frac, dtype=np.float64)


# --- the calendar ---------------------------------------------------------------------------------

def _is_leap_year(y: np.ndarray) -> np.ndarray:
    return ((y % 4 == 0) & (y % 100 != 0)) | (y % 400 == 0)


def _days_in_month(y: np.ndarray, m: np.ndarray) -> np.ndarray:
    return np.diff(_CUM_DAYS)[np.clip(m, 1, 12) - 1] + ((m == 2) & _is_leap_year(y))


def _month_day(y: np.ndarray, doy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Month and day of day-of-year ``doy`` (1-365, 366 in a leap year) of year ``y``."""
    leap = _is_leap_year(y).astype(np.int64)
    cum = _CUM_DAYS[None, :] + np.where(np.arange(13)[None, :] >= 2, leap[:, None], 0)
    month = np.clip(np.sum(doy[:, None] > cum[:, :12], axis=1), 1, 12)
    return month, doy - cum[np.arange(len(doy)), month - 1]


def _utc_days(mjd: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Per UTC day (MJD, whole): TAI−UTC at its start (s), whether it ends with a leap second
    (its successor has one second more), and whether any is past ERFA's leap-second table."""
    days, inv = np.unique(mjd, return_inverse=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", erfa.ErfaWarning)
        y, m, d, _ = erfa.jd2cal(_MJD0, days)
        dat = erfa.dat(y, m, d, 0.0)
        y2, m2, d2, _ = erfa.jd2cal(_MJD0, days + 1)
        dat_next = erfa.dat(y2, m2, d2, 0.0)
    return dat[inv], (dat_next - dat)[inv] >= 1.0, bool(caught)


def _to_instants(y, mo, d, h, mi, s, frac, good, scale, utc_from=1972) -> Instants:
    """Calendar fields (range-checked where ``good``) -> :class:`Instants`: leap seconds on UTC
    (``:60`` only in the last minute of a leap-second day), the scale's offset to TAI."""
    n = len(y)
    good = good & (y >= 1) & (mo >= 1) & (mo <= 12) & (d >= 1) & (d <= _days_in_month(y, mo))
    good &= (h <= 23) & (mi <= 59) & (s <= 60)
    good &= (s <= 59) | (scale == "UTC")
    if scale == "UTC":
        good &= y >= utc_from
    y, mo, d = np.where(good, y, 2000), np.where(good, mo, 1), np.where(good, d, 1)
    mjd = erfa.cal2jd(y, mo, d)[1]
    sec = (h * 3600 + mi * 60 + s).astype(np.float64)
    frac = np.asarray(frac, dtype=np.float64)
    sub = np.zeros(n)
    notes = []
    if scale == "UTC" and n:
        dat, leap_day, dubious = _utc_days(mjd)
        if dubious:
            notes.append("UTC dates beyond the leap-second table ERFA knows: leap seconds there are uncertain")
        good &= (s <= 59) | (leap_day & (h == 23) & (mi == 59))
        sec = sec + dat
        old = good & (y < 1972)
        if old.any():  # fractional TAI−UTC: ERFA's two-part Julian dates
            mjd, sec, frac = mjd.copy(), sec.copy(), frac.copy()
            mjd[old], sec[old], frac[old] = _erfa_utc(y[old], mo[old], d[old], h[old], mi[old], s[old] + frac[old])
    elif scale == "GPS":
        sec = sec - GPS_MINUS_TAI_S
    elif scale == "TT":
        sec, sub = sec - _TT_WHOLE_S, sub - _TT_SUB_S
    z = np.zeros(n)
    return Instants(np.where(good, mjd, 0.0), np.where(good, sec, 0.0), np.where(good, frac, z), ~good,
                    tuple(notes), np.where(good, sub, z))


def _erfa_utc(y, mo, d, h, mi, s):
    """UTC before 1972 -> (mjd, whole s, fraction) on TAI via ``erfa.dtf2d``/``erfa.utctai``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", erfa.ErfaWarning)
        t1, t2 = erfa.utctai(*erfa.dtf2d("UTC", y, mo, d, h, mi, s))
    m1 = t1 - _MJD0
    day = np.floor(m1)
    f = (m1 - day) + t2
    k = np.floor(f)
    sod = (f - k) * _DAY_S
    return day + k, np.floor(sod), sod - np.floor(sod)


# --- text -> instants -----------------------------------------------------------------------------

def _ints(struct: pa.StructArray, field: str) -> np.ndarray:
    col = pc.struct_field(struct, field)
    return pc.cast(pc.if_else(pc.is_valid(col), col, "0"), pa.int64()).to_numpy(zero_copy_only=False)


def _fixed_width(arr: pa.Array):
    """The fast path: every cell the same ``YYYY-MM-DDThh:mm:ss[.f...][Z]`` layout, read from the
    bytes at fixed positions; None if the cells are not all alike (then the regular expressions)."""
    n = len(arr)
    if n == 0 or arr.null_count:
        return None
    lens = pc.min_max(pc.binary_length(arr))
    w = lens["min"].as_py()
    if w != lens["max"].as_py() or w < 19 or w > 40:
        return None
    arr = pa.concat_arrays([arr])
    start = int(np.frombuffer(arr.buffers()[1], np.int32, count=1, offset=4 * arr.offset)[0])
    raw = np.frombuffer(arr.buffers()[2], np.uint8, count=n * w, offset=start).reshape(n, w)
    zoned = raw[0, -1] == ord("Z")
    end = w - 1 if zoned else w
    dpos = [0, 1, 2, 3, 5, 6, 8, 9, 11, 12, 14, 15, 17, 18] + list(range(20, end))
    seps = {4: b"-", 7: b"-", 13: b":", 16: b":"} | ({19: b"."} if end > 19 else {})
    if zoned and not np.all(raw[:, -1] == ord("Z")):
        return None
    if end == 20 or not np.all((raw[:, 10] == ord("T")) | (raw[:, 10] == ord(" "))):
        return None
    for i, c in seps.items():
        if not np.all(raw[:, i] == c[0]):
            return None
    dig = raw[:, dpos].astype(np.int64) - ord("0")
    if np.any((dig < 0) | (dig > 9)):
        return None
    y = dig[:, 0] * 1000 + dig[:, 1] * 100 + dig[:, 2] * 10 + dig[:, 3]
    two = [dig[:, k] * 10 + dig[:, k + 1] for k in (4, 6, 8, 10, 12)]
    frac = np.zeros(n)
    if end > 20:
        k = end - 20
        frac = (dig[:, 14:] * 10 ** np.arange(k - 1, -1, -1, dtype=np.int64)).sum(axis=1) / 10.0 ** k
    return (y, *two, frac, np.full(n, bool(zoned)))


def _regex_fields(arr: pa.Array):
    """Any mix of the two layouts (RE2): calendar fields, the day of year (0 for calendar
    dates), whether the tag is a day-of-year tag, whether it has a zone, whether it reads."""
    filled = pc.fill_null(arr, "")
    cal = pc.extract_regex(filled, _CAL)
    doy = pc.extract_regex(pc.if_else(pc.is_valid(cal), "", filled), _DOY)  # only where no calendar date
    is_cal = pc.is_valid(cal).to_numpy(zero_copy_only=False)
    is_doy = pc.is_valid(doy).to_numpy(zero_copy_only=False) & ~is_cal
    y, h, mi, s = (np.where(is_cal, _ints(cal, k), _ints(doy, k)) for k in ("y", "h", "mi", "s"))
    fcol = pc.if_else(is_cal, pc.struct_field(cal, "f"), pc.struct_field(doy, "f"))
    zcol = pc.if_else(is_cal, pc.struct_field(cal, "z"), pc.struct_field(doy, "z"))
    fcol = pc.fill_null(fcol, "")
    frac_text = pc.binary_join_element_wise("0", pc.if_else(pc.equal(fcol, "."), "", fcol), "")
    frac = pc.cast(frac_text, pa.float64()).to_numpy(zero_copy_only=False) if len(arr) else np.zeros(0)
    zoned = pc.not_equal(pc.fill_null(zcol, ""), "").to_numpy(zero_copy_only=False)
    return y, _ints(cal, "mo"), _ints(cal, "d"), _ints(doy, "doy"), is_doy, h, mi, s, frac, zoned, is_cal | is_doy


def parse_iso(text, scale: str) -> Instants:
    """Parse ISO 8601 text on ``scale`` (one of :data:`SCALES`) into :class:`Instants`.

    Parameters
    ----------
    text : pyarrow string array or sequence of str (None for a missing cell)
    scale : "UTC", "TAI", "TT" or "GPS"
    """
    arr = text if isinstance(text, pa.Array) else pa.array(list(text), pa.string())
    arr = pc.cast(arr, pa.string())
    fixed = _fixed_width(arr)
    if fixed is not None:
        y, mo, d, h, mi, s, frac, zoned = fixed
        good = np.ones(len(arr), bool)
    else:
        y, mo, d, dy, is_doy, h, mi, s, frac, zoned, good = _regex_fields(arr)
        if is_doy.any():  # day of year -> month, day
            ok = (dy >= 1) & (dy <= 365 + _is_leap_year(y))
            m_doy, d_doy = _month_day(y, np.where(ok, dy, 1))
            mo, d = np.where(is_doy, m_doy, mo), np.where(is_doy, d_doy, d)
            good &= ~is_doy | ok
    if scale != "UTC":
        good = good & ~zoned
    return _to_instants(y, mo, d, h, mi, s, frac, good, scale)


def parse_instant(text: str, scale: str) -> Instants | None:
    """One ISO 8601 instant (the importer's epoch, an origin); None if it is no instant."""
    inst = parse_iso(pa.array([text], pa.string()), scale)
    return None if inst.bad[0] else inst


def check_fields(f: EpochFields, scale: str) -> tuple[int, str] | None:
    """The first invalid tag, ``(index, reason)``, or None when all are valid on ``scale``.

    Fills month/day of day-of-year tags. Second 60 only on UTC, in the last minute of a day
    that has a leap second; UTC from 1960.
    """
    n = len(f.year)
    bad = np.zeros(n, dtype=bool)
    reason = np.full(n, "", dtype=object)

    def flag(mask, why):
        new = mask & ~bad
        reason[new] = why
        bad[new] = True

    flag((f.doy > 0) & (f.doy > 365 + _is_leap_year(f.year)), "day of year out of range (1-365, 366 in a leap year)")
    flag(f.doy < 0, "day of year out of range")
    use = f.doy > 0
    if use.any():
        f.month[use], f.day[use] = _month_day(f.year[use], f.doy[use])
    flag((f.month < 1) | (f.month > 12), "month out of range (01-12)")
    flag((f.day < 1) | (f.day > _days_in_month(f.year, f.month)), "day out of range for its month")
    flag(f.hour > 23, "hour out of range (00-23)")
    flag(f.minute > 59, "minute out of range (00-59)")
    flag(~np.isfinite(f.frac) | (f.frac < 0) | (f.frac >= 1) | (f.sec < 0) | (f.sec > 60), "second out of range")
    if scale == "UTC":
        flag(f.year < 1960, "UTC is not defined before 1960")
    high = np.flatnonzero(~bad & (f.sec == 60))
    if high.size:
        ok = np.zeros(high.size, bool)
        if scale == "UTC":
            mjd = erfa.cal2jd(f.year[high], f.month[high], f.day[high])[1]
            ok = _utc_days(mjd)[1] & (f.hour[high] == 23) & (f.minute[high] == 59)
        reason[high[~ok]] = ("second 60 outside a leap second" if scale == "UTC"
                             else f"second 60 on {scale} (a uniform scale has no leap second)")
        bad[high[~ok]] = True
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        return i, str(reason[i])
    return None


def fields_to_instants(f: EpochFields, scale: str) -> Instants:
    """Calendar fields on ``scale``, validated by :func:`check_fields` -> :class:`Instants`."""
    return _to_instants(f.year, f.month, f.day, f.hour, f.minute, f.sec, f.frac, np.ones(len(f.year), bool),
                        scale, utc_from=1960)


def epoch_instant(epoch: str, scale: str) -> Instants:
    """An ISO 8601 string (``datetime.fromisoformat``; an offset such as ``+02:00`` is taken
    off) on ``scale`` -> :class:`Instants` of one instant. ValueError when it does not read."""
    dt = datetime.fromisoformat(epoch)
    if dt.tzinfo is not None:
        dt = (dt - dt.utcoffset()).replace(tzinfo=None)
    f = EpochFields([dt.year], [dt.month], [dt.day], [0], [dt.hour], [dt.minute], [dt.second],
                    [dt.microsecond / 1e6])
    bad = check_fields(f, scale)
    if bad is not None:
        raise ValueError(bad[1])
    return fields_to_instants(f, scale)


# --- instants -> seconds, and back ----------------------------------------------------------------

def elapsed_s(inst: Instants, epoch: Instants) -> np.ndarray:
    """SI seconds from ``epoch`` (one instant) to each of ``inst``; NaN where ``inst.bad``."""
    whole = (inst.mjd - epoch.mjd[0]) * _DAY_S + (inst.sec - epoch.sec[0])
    t = whole + ((inst.frac - epoch.frac[0]) + (inst.sub - np.asarray(epoch.sub).ravel()[0]))
    return np.where(inst.bad, np.nan, t)


def count_offset_s(origin: Instants, epoch: Instants) -> tuple[float, float]:
    """The origin of a seconds count relative to the epoch, as (whole s, fraction s), so that
    ``t = (count_whole + whole) + (count_fraction + fraction)`` loses nothing."""
    whole = float((origin.mjd[0] - epoch.mjd[0]) * _DAY_S + (origin.sec[0] - epoch.sec[0]))
    sub = float(np.asarray(origin.sub).ravel()[0] - np.asarray(epoch.sub).ravel()[0])
    return whole, float(origin.frac[0] - epoch.frac[0]) + sub


def format_epochs(t: np.ndarray, epoch: str, scale: str, ndp: int = 9) -> list[str]:
    """Seconds since ``epoch`` (on ``scale``) -> CCSDS time tags (see :func:`format_epochs_arrow`)."""
    return format_epochs_arrow(t, epoch, scale, ndp).to_pylist()


def format_epochs_arrow(t: np.ndarray, epoch: str, scale: str, ndp: int = 9):
    """Seconds since ``epoch`` (on ``scale``) -> CCSDS time tags ``YYYY-MM-DDThh:mm:ss.fffffffff``
    on ``scale`` (``23:59:60.x`` inside a UTC leap second), a pyarrow string array."""
    return _format_from(epoch_instant(epoch, scale), t, scale, ndp)


def format_instant(inst: Instants, scale: str, ndp: int = 9) -> str:
    """One instant (the first of ``inst``) as its calendar time tag on ``scale``
    (``YYYY-MM-DDThh:mm:ss.fffffffff``): a day-of-year or zoned epoch in its plain form."""
    return _format_from(inst, np.zeros(1), scale, ndp).to_pylist()[0]


def _format_from(e: Instants, t, scale: str, ndp: int):
    """Seconds ``t`` after the instant ``e`` -> calendar tags on ``scale`` (pyarrow strings)."""
    t = np.asarray(t, dtype=np.float64)
    tai1 = np.full(t.shape, _MJD0 + e.mjd[0])
    tai2 = ((e.sec[0] + (e.frac[0] + np.asarray(e.sub).ravel()[0])) + t) / _DAY_S
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", erfa.ErfaWarning)
        if scale == "UTC":
            a1, a2 = erfa.taiutc(tai1, tai2)
        elif scale == "TT":
            a1, a2 = erfa.taitt(tai1, tai2)
        else:  # TAI, or GPS at its constant offset
            a1, a2 = tai1, (tai2 + GPS_MINUS_TAI_S / _DAY_S if scale == "GPS" else tai2)
        iy, im, iday, hmsf = erfa.d2dtf("UTC" if scale == "UTC" else "TAI", ndp,
                                        np.atleast_1d(a1), np.atleast_1d(a2))

    def padded(x, width):
        return pc.utf8_lpad(pc.cast(pa.array(np.asarray(x, dtype=np.int64)), pa.string()), width, padding="0")

    parts = [padded(iy, 4), "-", padded(im, 2), "-", padded(iday, 2), "T", padded(hmsf["h"], 2), ":",
             padded(hmsf["m"], 2), ":", padded(hmsf["s"], 2)]
    if ndp > 0:
        parts += [".", padded(hmsf["f"], ndp)]
    return pc.binary_join_element_wise(*parts, "")
