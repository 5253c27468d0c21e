"""Hand-made CCSDS AEM messages for the AEM tests (imported by the test modules).

The attitude of every message is known: the tracker frame S is the inertial frame turned by
+90° about z (S's x axis is I's y axis), ``q_IS = [c, 0, 0, c]`` with ``c = cos 45°``,
written in each of the ways the standard allows.
"""

from pathlib import Path

import numpy as np

C = float(np.sqrt(0.5))
Q_IS_90Z = np.array([C, 0.0, 0.0, C])

HEADER = """CCSDS_AEM_VERS = {version}
COMMENT hand-made for orbcal's tests
CREATION_DATE = 2024-01-01T00:00:00
ORIGINATOR = ORBCAL TESTS
"""

META = """META_START
COMMENT the tracker head of the test
OBJECT_NAME = TESTSAT
OBJECT_ID = 2024-001A
CENTER_NAME = EARTH
REF_FRAME_A = {a}
REF_FRAME_B = {b}
{extra}TIME_SYSTEM = {ts}
START_TIME = {start}
STOP_TIME = {stop}
ATTITUDE_TYPE = {att}
META_STOP
"""


def segment(rows, *, a="EME2000", b="STARTRACKER_1", ts="UTC", extra="", att="QUATERNION",
            start=None, stop=None, comment=True) -> str:
    """One segment: ``rows`` a list of (epoch, "four numbers as written")."""
    start = start or rows[0][0]
    stop = stop or rows[-1][0]
    meta = META.format(a=a, b=b, ts=ts, extra=extra, att=att, start=start, stop=stop)
    data = "DATA_START\n" + ("COMMENT data comment\n" if comment else "")
    data += "".join(f"{e} {q}\n" for e, q in rows) + "DATA_STOP\n"
    return meta + "\n" + data


def message(version="2.0", *segments) -> str:
    return HEADER.format(version=version) + "\n" + "\n".join(segments)


def v2_90z(epochs=("2024-01-01T00:00:00", "2024-01-01T00:00:01.5"), **kw) -> str:
    """AEM 2.0: Q1 Q2 Q3 QC of q_IS (A = EME2000, B = the tracker)."""
    return message("2.0", segment([(e, f"0 0 {C!r} {C!r}") for e in epochs], **kw))


def v1(qtype: str, direction: str, numbers: str, **kw) -> str:
    extra = f"ATTITUDE_DIR = {direction}\n"
    text = segment([("2024-01-01T00:00:00", numbers), ("2024-01-01T00:00:02", numbers)], extra=extra, **kw)
    return message("1.0", text.replace("ATTITUDE_TYPE = QUATERNION\n",
                                       f"ATTITUDE_TYPE = QUATERNION\nQUATERNION_TYPE = {qtype}\n"))


def put(tmp_path: Path, text: str, name: str = "star.aem") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def line_of(text: str, fragment: str) -> int:
    """1-based number of the first line holding ``fragment``."""
    for n, line in enumerate(text.splitlines(), start=1):
        if fragment in line:
            return n
    raise AssertionError(f"{fragment!r} not in the message")


def hand_tags(t, start, *, leap_at_s=None, doy=False, zulu=False) -> list[str]:
    """CCSDS time tags of the instants ``start + t``, written by hand (datetime, integer ns;
    none of orbcal's time code): 9 decimals of the second.

    Parameters
    ----------
    t : array_like, shape (n,)
        Elapsed SI seconds after ``start``; whole nanoseconds (as the 5 Hz tracker's are).
    start : datetime
        The instant ``t = 0`` as a calendar time on the message's scale (microseconds allowed).
    leap_at_s : float, optional
        UTC only: ``t`` at which the day's leap second ``23:59:60`` begins; from then on the
        calendar is one second behind the elapsed time.
    doy, zulu : bool
        Write ``YYYY-DDD`` dates; end the tags with ``Z``.
    """
    from datetime import timedelta

    ns = np.round(np.asarray(t, float) * 1e9).astype(np.int64) + start.microsecond * 1000
    base = start.replace(microsecond=0)
    leap = None if leap_at_s is None else round(leap_at_s * 1e9) + start.microsecond * 1000
    out = []
    for n in ns.tolist():
        in_leap = leap is not None and leap <= n < leap + 10**9
        if leap is not None and n >= leap:
            n -= 10**9
        dt = base + timedelta(seconds=n // 10**9)
        date = f"{dt.year:04d}-{dt.timetuple().tm_yday:03d}" if doy else f"{dt:%Y-%m-%d}"
        sec = 60 if in_leap else dt.second
        out.append(f"{date}T{dt:%H:%M}:{sec:02d}.{n % 10**9:09d}" + ("Z" if zulu else ""))
    return out


def star_message(version, tags, numbers, *, ts, a="EME2000", b="STARTRACKER_1", qtype=None, direction=None,
                 cuts=()) -> str:
    """An AEM of the rows ``tags`` / ``numbers`` (the four numbers of each data line as text),
    split into segments at the row indices ``cuts``; segment k + 1 repeats segment k's last row
    (the standard allows that repeat at a boundary). v1.0 gets ``QUATERNION_TYPE`` and
    ``ATTITUDE_DIR``."""
    bounds = [0, *cuts, len(tags)]
    segs = []
    for k in range(len(bounds) - 1):
        lo = bounds[k] - 1 if k else 0
        rows = list(zip(tags[lo:bounds[k + 1]], numbers[lo:bounds[k + 1]], strict=True))
        text = segment(rows, a=a, b=b, ts=ts, comment=False,
                       extra=f"ATTITUDE_DIR = {direction}\n" if direction else "")
        if qtype:
            text = text.replace("ATTITUDE_TYPE = QUATERNION\n",
                                f"ATTITUDE_TYPE = QUATERNION\nQUATERNION_TYPE = {qtype}\n")
        segs.append(text)
    return message(version, *segs)
