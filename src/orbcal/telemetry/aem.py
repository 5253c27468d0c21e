"""CCSDS ADM Attitude Ephemeris Messages (AEM, CCSDS 504.0-B-2; KVN, versions 1.0 and 2.0).

:func:`read_aem` reads a message into :class:`AemData`: time tags as seconds since an
epoch, and the star-tracker attitude as the contract's ``q_IS`` (Hamilton, scalar first,
``v_I = q_IS ⊗ v_S ⊗ q_IS*``). :func:`write_aem` writes an attitude history ``q_IB`` as AEM
2.0. Importing this module registers ``.aem`` as a star-tracker table format, so a dataset
folder may hold ``star.aem`` instead of ``star.csv`` (docs/aem.md).

The quaternion (504.0-B-2 §4 and annex; 504.0-B-1 §3.2.5.3, §4.2.5.4.4; SANA "Quaternion":
"the quaternion represents the coordinate transformation from frame A to frame B",
``Q = [Q1, Q2, Q3, QC]``, ``Qi = e_i sin(φ/2)``, ``QC = cos(φ/2)``): B is A turned by φ
about e, so with A inertial and B the tracker the four numbers are ``q_IS`` (scalar last in
the file); ``v_B = C_AB^T v_A``. v1.0 ``QUATERNION_TYPE`` says where QC is; ``B2A`` gives
the transformation from B to A, the conjugate. Orekit reads them the same way
(``AttitudeType.QUATERNION.build``: ``Rotation(QC, Q1, Q2, Q3)`` as the frame transform A → B).
"""

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orbcal.errors import DatasetError
from orbcal.telemetry._aem_kvn import parse_kvn
from orbcal.telemetry._aem_meta import AemSegment, segment_meta
from orbcal.telemetry._aem_write import write_aem
from orbcal.telemetry._tables import RawTable, TableFormat, TableSpec, register_table_format, table_formats
from orbcal.telemetry.timescales import (
    DEFAULT_EPOCH,
    TIME_SYSTEMS,
    EpochFields,
    check_fields,
    elapsed_s,
    epoch_instant,
    fields_to_instants,
)

__all__ = ["AemData", "AemSegment", "read_aem", "write_aem", "read_star_aem", "AEM_FORMAT", "DEFAULT_EPOCH"]

_NUM = r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
_EPOCH = r"([0-9]{4})-(?:([0-9]{2})-([0-9]{2})|([0-9]{3}))T([0-9]{2}):([0-9]{2}):([0-9]{2}(?:\.[0-9]*)?)Z?"
_ROW = rf"{_EPOCH}[ \t]+({_NUM})[ \t]+({_NUM})[ \t]+({_NUM})[ \t]+({_NUM})"
_DATA_LINE = re.compile(_ROW)
_DATA_BLOCK = re.compile(rf"^{_ROW}$", re.MULTILINE)  # one match per line at most: no newline in it
_EPOCH_RE = re.compile(_EPOCH)
_EPOCH_NAMED = (r"(?P<y>[0-9]{4})-(?:(?P<mo>[0-9]{2})-(?P<d>[0-9]{2})|(?P<doy>[0-9]{3}))T(?P<h>[0-9]{2}):"
                r"(?P<mi>[0-9]{2}):(?P<s>[0-9]{2}(?:\.[0-9]*)?)Z?")
_NUM_RE = re.compile(_NUM)
_TAG_FORM = "YYYY-MM-DDThh:mm:ss[.f] or YYYY-DDDThh:mm:ss[.f]"


@dataclass(frozen=True)
class AemData:
    """An AEM as read: every data line of every segment, in file order.

    Attributes
    ----------
    name : str
        The file name, for messages.
    version : str
        ``CCSDS_AEM_VERS``: ``"1.0"`` or ``"2.0"``.
    t : ndarray, shape (n,)
        Seconds since ``epoch`` on ``time_system`` (elapsed SI seconds: a leap second inside
        the data counts).
    q_IS : ndarray, shape (n, 4)
        Hamilton, scalar first: the orientation of the segment's tracker frame in the
        inertial frame, as written (not normalised, either sign).
    segment : ndarray of int, shape (n,)
        Index into ``segments`` of each row.
    lines : ndarray of int, shape (n,)
        1-based line number of each row.
    segments : tuple of AemSegment
    header : dict
        Header keys -> values (``CREATION_DATE``, ``ORIGINATOR``, ...), and ``"COMMENT"`` a
        tuple of the header comments.
    epoch, time_system : str
        What ``t = 0`` is: the epoch string and its time scale.
    """

    name: str
    version: str
    t: np.ndarray
    q_IS: np.ndarray
    segment: np.ndarray
    lines: np.ndarray
    segments: tuple
    header: dict = field(default_factory=dict)
    epoch: str = DEFAULT_EPOCH
    time_system: str = "UTC"

    @property
    def tracker_frame(self) -> np.ndarray:
        """The tracker frame (``REF_FRAME_B`` in the contract's case) of each row, shape (n,)."""
        frames = np.array([s.tracker_frame for s in self.segments], dtype=object)
        return frames[self.segment]


def _epoch_fields(groups) -> EpochFields:
    """Regex groups (year, month, day, doy, hour, minute, sec), a list of tuples or an (n, >= 7)
    string array, -> calendar fields (an empty group is 0)."""
    g = np.asarray(groups, dtype=str)
    if g.size == 0:
        return EpochFields([], [], [], [], [], [], [], [])
    g = g.reshape(len(g), -1)

    def ints(c):
        return np.where(c == "", "0", c).astype(np.int64)

    sec = g[:, 6]  # "ss" or "ss.f...": whole seconds, and the fraction from its own digits
    return EpochFields(*(ints(g[:, k]) for k in range(6)), ints(np.array([x[:2] for x in sec], dtype=str)),
                       np.array(["0" + x[2:] for x in sec], dtype=np.float64))


def _data_rows(texts: list[str]) -> tuple[EpochFields, np.ndarray] | None:
    """All data lines at once (pyarrow compute, RE2): the calendar fields and the four numbers
    (n, 4) in file order, or None if a line does not read (the caller then finds it line by
    line with :data:`_DATA_LINE`, which accepts exactly what this accepts)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    parts = pc.ascii_split_whitespace(pa.array(texts, type=pa.large_string()))
    if not pc.all(pc.equal(pc.list_value_length(parts), 5)).as_py():
        return None
    cells = [pc.list_element(parts, k) for k in range(5)]
    if not pc.all(pc.match_substring_regex(cells[0], f"^{_EPOCH}$")).as_py():
        return None
    if not all(pc.all(pc.match_substring_regex(c, f"^{_NUM}$")).as_py() for c in cells[1:]):
        return None
    try:
        values = np.column_stack([pc.cast(c, pa.float64()).to_numpy() for c in cells[1:]])
    except pa.ArrowInvalid:  # a valid number pyarrow's parser does not take: Python's float does
        values = np.array([[float(x) for x in c.to_pylist()] for c in cells[1:]]).T
    ex = pc.extract_regex(cells[0], _EPOCH_NAMED)

    def ints(name):
        x = ex.field(name)
        return pc.cast(pc.if_else(pc.equal(x, ""), "0", x), pa.int64()).to_numpy()

    s = pc.cast(ex.field("s"), pa.string())  # "ss" or "ss.f...": whole seconds, the fraction from its digits
    whole = pc.cast(pc.utf8_slice_codeunits(s, 0, 2), pa.int64()).to_numpy()
    frac = pc.cast(pc.binary_join_element_wise("0", pc.utf8_slice_codeunits(s, 2), ""), pa.float64()).to_numpy()
    return EpochFields(ints("y"), ints("mo"), ints("d"), ints("doy"), ints("h"), ints("mi"), whole, frac), values


class _Tags:
    """The epoch text of data line i, for messages (split only when asked)."""

    def __init__(self, texts):
        self.texts = texts

    def __getitem__(self, i):
        return self.texts[int(i)].split()[0]


def _bad_data_line(name: str, n: int, text: str, seg: AemSegment) -> DatasetError:
    """The one-line reason a data line does not read."""
    cells = text.split()
    cols = seg.columns
    if not _EPOCH_RE.fullmatch(cells[0]):
        return DatasetError(f"{name} line {n} (segment {seg.number}): epoch {cells[0][:40]!r} is not a "
                            f"CCSDS time tag, expected {_TAG_FORM}")
    for k, cell in enumerate(cells[1:5]):
        if not _NUM_RE.fullmatch(cell):
            return DatasetError(f"{name} line {n} (segment {seg.number}): field {cols[k]} is {cell[:40]!r}, "
                                "expected a number")
    if len(cells) == 5:
        return DatasetError(f"{name} line {n} (segment {seg.number}): fields separated by {text!r:.60}, expected "
                            "blanks or tabs between them")
    return DatasetError(f"{name} line {n} (segment {seg.number}): {len(cells)} fields, expected 5 "
                        f"(epoch {' '.join(cols)}; ATTITUDE_TYPE = QUATERNION)")


def _tag_error(name, n, key, seg_no, tag, why) -> DatasetError:
    what = f"key {key!r}" if key else "epoch"
    return DatasetError(f"{name} line {n} (segment {seg_no}): {what} {tag[:40]!r}: {why}")


def _fields_to_t(f, lines, tags, name, seg_no, scale, epoch, key=None) -> np.ndarray:
    bad = check_fields(f, scale)
    if bad is not None:
        i, why = bad
        raise _tag_error(name, int(lines[i]), key, seg_no, tags[i], f"{why} ({scale})")
    return elapsed_s(fields_to_instants(f, scale), epoch)


def _meta_tag(seg_kvn, seg: AemSegment, key: str, name, epoch) -> float:
    value, n = seg_kvn.keys[key]
    m = _EPOCH_RE.fullmatch(value)
    if not m:
        raise DatasetError(f"{name} line {n} (segment {seg.number}): key {key!r} is {value[:40]!r}, "
                           f"expected a CCSDS time tag {_TAG_FORM}")
    groups = [tuple(x or "" for x in m.groups())]
    return float(_fields_to_t(_epoch_fields(groups), [n], [value], name, seg.number, seg.time_system, epoch, key)[0])


def _quaternions(values: np.ndarray, seg: AemSegment) -> np.ndarray:
    """File numbers (n, 4) in file order -> ``q_IS`` scalar first."""
    q = values[:, [0, 1, 2, 3]] if seg.scalar_first else values[:, [3, 0, 1, 2]]  # q_AB or q_BA
    conj = (seg.attitude_dir == "B2A") != (not seg.a_is_inertial)  # file holds q_SI: conjugate
    if conj:
        q = q * np.array([1.0, -1.0, -1.0, -1.0])
    return q


def read_aem(path, *, epoch: str | None = None, time_system: str = "UTC") -> AemData:
    """Read a CCSDS AEM in KVN (504.0-B-1 or -B-2, ``ATTITUDE_TYPE = QUATERNION``).

    Parameters
    ----------
    path : str or Path
    epoch : str, optional
        ISO 8601 date-time (``datetime.fromisoformat``) on ``time_system`` for ``t = 0``.
        Default :data:`DEFAULT_EPOCH` (``2000-01-01T12:00:00``), the writer's default too.
    time_system : {"UTC", "TAI", "TT", "GPS"}
        The scale of ``epoch``. The message's own ``TIME_SYSTEM`` may differ: ``t`` is the
        elapsed time between the two instants.

    Returns
    -------
    AemData
        ``t`` (n,) s, ``q_IS`` (n, 4) scalar first, per-row segment and line numbers.

    Raises
    ------
    orbcal.errors.DatasetError
        One line naming the file, the line and the key or field: not an AEM; a version,
        key or time system it does not know; a missing mandatory key; another attitude
        type; v2.0 with ``QUATERNION_TYPE = FIRST`` or ``ATTITUDE_DIR = B2A``; a data line
        outside ``DATA_START``/``DATA_STOP``; a non-numeric field; an invalid time tag;
        epochs that do not increase (a segment may start at the previous one's last epoch).
    """
    path = Path(path)
    name = path.name
    scale = str(time_system).upper()
    if scale not in TIME_SYSTEMS:
        raise DatasetError(f"{name}: time_system {time_system!r} is not UTC, TAI, TT or GPS")
    epoch = DEFAULT_EPOCH if epoch is None else epoch
    try:
        e0 = epoch_instant(epoch, scale)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{name}: epoch {epoch!r} is not an ISO 8601 date-time on {scale} ({exc})") from exc
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DatasetError(f"{name}: cannot read the file ({exc.strerror or exc})") from exc
    msg = parse_kvn(raw, name)
    for key in ("CREATION_DATE", "ORIGINATOR"):
        if key not in msg.header:
            raise DatasetError(f"{name} line {msg.segments[0].meta_line}: missing mandatory header key {key!r} "
                               "before the first META_START")
    ts, qs, segs, lines, seg_idx = [], [], [], [], []
    prev = None  # (t, line) of the last data line so far
    for k, sk in enumerate(msg.segments):
        seg = segment_meta(sk, msg.version, name)
        if segs and seg.time_system != segs[0].time_system:
            n = sk.keys["TIME_SYSTEM"][1]
            raise DatasetError(f"{name} line {n} (segment {seg.number}): key 'TIME_SYSTEM' is "
                               f"{seg.time_system}, expected {segs[0].time_system} as in segment 1 (it must "
                               "remain fixed within an AEM)")
        segs.append(seg)
        _meta_tag(sk, seg, "START_TIME", name, e0)
        _meta_tag(sk, seg, "STOP_TIME", name, e0)
        nums = np.array([n for n, _ in sk.data], dtype=np.int64)
        texts = [text for _, text in sk.data]
        rows = _data_rows(texts)
        if rows is None:  # find the line that does not read (or read them one by one)
            groups = []
            for n, text in sk.data:
                m = _DATA_LINE.fullmatch(text)
                if not m:
                    raise _bad_data_line(name, n, text, seg)
                groups.append(tuple(x or "" for x in m.groups()))
            rows = _epoch_fields([g[:7] for g in groups]), np.array([[float(x) for x in g[7:]] for g in groups])
        fields, values = rows
        tags = _Tags(texts)
        t = _fields_to_t(fields, nums, tags, name, seg.number, seg.time_system, e0)
        bad = np.flatnonzero(np.diff(t) <= 0)
        if prev is not None and t[0] < prev[0]:
            j, (t_prev, n_prev) = 0, prev
        elif bad.size:
            j, t_prev, n_prev = int(bad[0]) + 1, t[bad[0]], nums[bad[0]]
        else:
            j = None
        if j is not None:
            raise DatasetError(f"{name} line {nums[j]} (segment {seg.number}): epoch {tags[j]!r} is not after "
                               f"the epoch on line {n_prev} (t = {t[j]:.9g} s, before: {t_prev:.9g} s); epochs "
                               "must increase")
        prev = (float(t[-1]), nums[-1])
        ts.append(t)
        qs.append(_quaternions(values, seg))
        lines.append(nums)
        seg_idx.append(np.full(len(t), k, dtype=np.int64))
    header = {k: v for k, (v, _) in msg.header.items()}
    header["COMMENT"] = tuple(msg.comments)
    return AemData(name=name, version=msg.version, t=np.concatenate(ts), q_IS=np.concatenate(qs),
                   segment=np.concatenate(seg_idx), lines=np.concatenate(lines), segments=tuple(segs),
                   header=header, epoch=epoch, time_system=scale)


def _head_ids(data: AemData, meta) -> np.ndarray | None:
    """Head id per row from ``star_heads."<id>".aem_frame``; None for one frame and no mapping."""
    heads = (meta.raw or {}).get("star_heads") if meta is not None else None
    mapping = {}
    if isinstance(heads, dict):
        for hid, spec in heads.items():
            if isinstance(spec, dict) and isinstance(spec.get("aem_frame"), str):
                mapping[spec["aem_frame"].strip().upper()] = hid
    frames = [s.tracker_frame for s in data.segments]
    if not mapping:
        if len(set(frames)) > 1:
            seg = next(s for s in data.segments if s.tracker_frame != frames[0])
            raise DatasetError(f"{data.name} line {seg.meta_line} (segment {seg.number}): tracker frame "
                               f"{seg.tracker_frame!r} differs from {frames[0]!r} of segment 1; with several "
                               "heads meta.json must name each: star_heads.\"<id>\".aem_frame")
        return None
    ids = []
    for s in data.segments:
        if s.tracker_frame not in mapping:
            raise DatasetError(f"{data.name} line {s.meta_line} (segment {s.number}): tracker frame "
                               f"{s.tracker_frame!r} is no head's star_heads.\"<id>\".aem_frame in meta.json")
        try:
            ids.append(float(int(mapping[s.tracker_frame])))
        except ValueError as exc:
            raise DatasetError(f"meta.json: key 'star_heads' id {mapping[s.tracker_frame]!r} is not an "
                               "integer") from exc
    return np.array(ids)[data.segment]


def read_star_aem(path: Path, spec: TableSpec, meta) -> RawTable:
    """The registry's reader of ``star.aem``: a :class:`RawTable` of ``t, q0..q3`` (``q_IS``).

    ``t`` is seconds since ``meta.json`` ``epoch`` on its ``time_system`` (an epoch is
    required: it places the message on the gyro clock). A data line whose epoch repeats the
    previous segment's last one (allowed by the standard at a segment boundary) is marked as
    ``valid = 0`` (the first is kept). With ``star_heads."<id>".aem_frame`` in ``meta.json``
    a ``head`` column gives each row's head id.
    """
    epoch = getattr(meta, "epoch", None)
    if epoch is None:
        raise DatasetError(f"meta.json: key 'epoch' is required with {path.name} (t = 0 of the gyro clock, "
                           "to place the message's time tags on it)")
    ts = str(getattr(meta, "time_system", None) or (meta.raw or {}).get("time_system") or "UTC").upper()
    try:
        epoch_instant(epoch, ts)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"meta.json: key 'epoch' {epoch!r} is no instant on {ts} ({exc})") from exc
    data = read_aem(path, epoch=epoch, time_system=ts)
    names = ["t", "q0", "q1", "q2", "q3"]
    spec.columns(names, path.name)
    columns = {"t": data.t.copy(), **{c: np.ascontiguousarray(data.q_IS[:, i]) for i, c in enumerate(names[1:])}}
    heads = _head_ids(data, meta)
    if heads is not None:
        columns["head"] = heads
    invalid = np.zeros(len(data.t), dtype=bool)
    invalid[1:] = data.t[1:] == data.t[:-1]
    return RawTable(name=path.name, columns=columns, invalid=invalid, rows=data.lines, row_word="line")


AEM_FORMAT = TableFormat(".aem", read_star_aem, kinds=("star",))
table_formats()  # the built-in CSV and Parquet first (messages name star.csv first)
register_table_format(AEM_FORMAT)
