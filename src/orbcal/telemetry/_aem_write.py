"""Write an attitude history as a CCSDS AEM 2.0 in KVN (504.0-B-2 §4), one segment."""

import re
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from orbcal.telemetry.timescales import DEFAULT_EPOCH, TIME_SYSTEMS, format_epochs_arrow

__all__ = ["write_aem"]


def _kv(key: str, value) -> str:
    return f"{key:<14} = {value}"


def _plain(text: str, what: str) -> str:
    text = str(text).strip()
    if not text or "\n" in text or "\r" in text:
        raise ValueError(f"Expected {what} as one non-empty line, got {text!r}")
    return text


def _data_lines(tags, q: np.ndarray) -> list[str]:
    """``tag Q1 Q2 Q3 QC`` lines; numbers in the shortest text that reads back to the same
    float64 (pyarrow's cast, tested bit for bit by the round trip)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    cols = [pc.cast(pa.array(np.ascontiguousarray(q[:, k])), pa.string()) for k in (1, 2, 3, 0)]
    return pc.binary_join_element_wise(tags, *cols, " ").to_pylist()


def write_aem(path, t, q_IB, *, epoch: str | None = None, time_system: str = "UTC",
              object_name: str = "SATELLITE", object_id: str = "UNKNOWN", originator: str = "ORBCAL",
              ref_frame_a: str = "EME2000", ref_frame_b: str = "SC_BODY_1", creation_date: str | None = None,
              comments=(), ndp: int = 9) -> Path:
    """Write ``q_IB`` at times ``t`` as an AEM 2.0 KVN message (one segment).

    Parameters
    ----------
    path : str or Path
    t : array_like, shape (n,)
        Seconds since ``epoch`` on ``time_system``, strictly increasing, finite.
    q_IB : array_like, shape (n, 4)
        Hamilton, scalar first: the body frame's orientation in the inertial frame. Written as
        ``Q1 Q2 Q3 QC`` (the rotation from ``REF_FRAME_A`` = inertial to ``REF_FRAME_B`` =
        body), with the sign that makes ``QC >= 0`` (504.0-B-1 §3.2.5.3.1 recommends it).
    epoch : str, optional
        ISO 8601 date-time for ``t = 0`` on ``time_system``. Default
        :data:`~orbcal.telemetry.timescales.DEFAULT_EPOCH` (``2000-01-01T12:00:00``); a COMMENT
        in the message says so.
    time_system : {"UTC", "TAI", "TT", "GPS"}
        The message's ``TIME_SYSTEM`` (and the scale of ``epoch``).
    object_name, object_id, originator, ref_frame_a, ref_frame_b : str
        The header and metadata values.
    creation_date : str, optional
        ``CREATION_DATE`` (default: now, UTC).
    comments : sequence of str
        Header COMMENT lines.
    ndp : int
        Decimal places of the seconds in the time tags (9: 1 ns).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        For bad arguments (shapes, non-finite or non-increasing ``t``, zero or non-finite
        quaternions, an unknown time system or an unreadable epoch).
    """
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q_IB, dtype=np.float64)
    if t.ndim != 1 or len(t) == 0 or q.shape != (len(t), 4):
        raise ValueError(f"Expected t of shape (n,) with n >= 1 and q_IB of shape (n, 4), got {t.shape}, {q.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("Expected t finite and strictly increasing")
    norm = np.linalg.norm(q, axis=1) if np.all(np.isfinite(q)) else np.zeros(len(q))
    if not np.all(norm > 0):
        raise ValueError("Expected q_IB finite and non-zero in every row")
    scale = str(time_system).upper()
    if scale not in TIME_SYSTEMS:
        raise ValueError(f"Expected time_system one of {', '.join(TIME_SYSTEMS)}, got {time_system!r}")
    default = epoch is None
    epoch = DEFAULT_EPOCH if default else epoch
    tags = format_epochs_arrow(t, epoch, scale, ndp)  # ValueError for an epoch that does not read
    for tag in (tags[0].as_py(), tags[-1].as_py()):  # t increases: the extremes are at the ends
        if not re.fullmatch(r"[0-9]{4}-[0-9]{2}-[0-9]{2}T.*", tag) or (scale == "UTC" and tag < "1960"):
            raise ValueError(f"Expected times between the years 0000 and 9999 (1960 on UTC), got {tag!r}")
    q = np.where(q[:, :1] < 0, -q, q)
    if creation_date is None:
        creation_date = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S")
    out = ["CCSDS_AEM_VERS = 2.0"]
    out += [f"COMMENT {_plain(c, 'a comment')}" for c in comments]
    out += [f"COMMENT t = 0 is {epoch} {scale}" + (" (no epoch given: orbcal's default)" if default else ""),
            _kv("CREATION_DATE", _plain(creation_date, "CREATION_DATE")),
            _kv("ORIGINATOR", _plain(originator, "ORIGINATOR")), "",
            "META_START",
            _kv("OBJECT_NAME", _plain(object_name, "OBJECT_NAME")),
            _kv("OBJECT_ID", _plain(object_id, "OBJECT_ID")),
            _kv("REF_FRAME_A", _plain(ref_frame_a, "REF_FRAME_A")),
            _kv("REF_FRAME_B", _plain(ref_frame_b, "REF_FRAME_B")),
            _kv("TIME_SYSTEM", scale),
            _kv("START_TIME", tags[0].as_py()),
            _kv("STOP_TIME", tags[-1].as_py()),
            _kv("ATTITUDE_TYPE", "QUATERNION"),
            "META_STOP", "",
            "DATA_START"]
    out += _data_lines(tags, q)
    out += ["DATA_STOP", ""]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out), encoding="utf-8")
    return path
