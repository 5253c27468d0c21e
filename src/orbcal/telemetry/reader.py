"""Read a telemetry dataset folder (the contract's format) into a validated :class:`Dataset`.

The folder holds ``gyro.<fmt>``, ``star.<fmt>`` and optionally ``meta.json``,
``truth.json`` and ``truth.<fmt>``, where ``<fmt>`` is any registered table format
(``csv``, ``parquet``; see :mod:`orbcal.telemetry._tables` to add one: a format's
reader is called as ``read(path, spec, meta)`` with the parsed ``meta.json``). Every damaged
input the contract lists raises :class:`orbcal.errors.DatasetError` with one line naming
the file and the line, row, column or key; the recoverable ones (NaN gyro rows, bad star
quaternions) are dropped, counted in ``rejected_*`` and told in ``Dataset.warnings``.
See docs/telemetry.md for every rule.
"""

import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np

from orbcal.errors import DatasetError
from orbcal.telemetry._columns import (
    GYRO_SPEC,
    HEAD,
    INCREMENT_COLUMNS,
    QUAT_COLUMNS,
    RATE_COLUMNS,
    STAR_SPEC,
    channel_valid_columns,
    numbered_columns,
)
from orbcal.telemetry._meta import Meta, read_meta, shown
from orbcal.telemetry._streams import array_table, check_overlap, gyro_stream, outside_gyro_record, star_stream
from orbcal.telemetry._tables import RawTable, find_table, read_table
from orbcal.telemetry._truth import read_truth
from orbcal.telemetry.dataset import Dataset, StarHead

__all__ = ["read_dataset", "dataset_from_arrays"]


def read_dataset(folder, *, load_truth: bool = True, progress=None) -> Dataset:
    """Read and validate a dataset folder.

    Parameters
    ----------
    folder : str or Path
        The dataset folder.
    load_truth : bool
        Attach ``truth.json`` (+ the truth table) as ``Dataset.truth`` when present (a
        ``truth.parquet`` is checked now and read on first use: ``_truth.LazyTruth``).
    progress : callable ``(done, total)``, optional
        Told as the gyro and star tables are read (Parquet: after each row group), in
        bytes of the two files.

    Returns
    -------
    Dataset
        Gyro samples in G (``omega_G`` rad/s or ``dtheta_G`` rad), star-tracker ``q_IS``
        (unit, sign-continuous) at measurement instants (file ``t`` minus
        ``star_latency_s``), nominal ``q_BG``/``q_BS``, specs, counts and warnings.

    Raises
    ------
    orbcal.errors.DatasetError
        For a dataset the contract rejects; the message is one line naming the file and
        the line, row, column or key.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: not a dataset folder (no such directory)")
    meta_path = folder / "meta.json"
    meta = read_meta(meta_path) if meta_path.is_file() else Meta()
    gyro_path, gyro_fmt = find_table(folder, "gyro")
    star_path, star_fmt = find_table(folder, "star")
    sizes = (gyro_path.stat().st_size, star_path.stat().st_size)
    gyro_tab = read_table(gyro_path, gyro_fmt, GYRO_SPEC, meta, progress=_share(progress, 0, sizes[0], sum(sizes)))
    star_tab = read_table(star_path, star_fmt, STAR_SPEC, meta,
                          progress=_share(progress, sizes[0], sizes[1], sum(sizes)))
    return _assemble(gyro_tab, star_tab, meta, source=str(folder),
                     truth=(lambda: read_truth(folder)) if load_truth else None)


def _share(progress, offset: int, size: int, total: int):
    """A table reader's ``(rows_done, rows)`` as ``progress(bytes_done, bytes_total)`` over the files."""
    if progress is None:
        return None
    return lambda done, n: progress(offset + (size * done) // max(n, 1), total)


def _assemble(gyro_tab: RawTable, star_tab: RawTable, meta: Meta, *, truth=None, source: str = "") -> Dataset:
    """The stream checks on the two tables, and the validated :class:`Dataset`.

    ``truth``: None, a :class:`Truth`, or a callable ``() -> (Truth or None, warnings)``
    called after the stream checks."""
    gyro, rejected_gyro, warn_gyro = gyro_stream(gyro_tab)
    star, rejected_star, warn_star = star_stream(star_tab, meta.star_latency_s)
    check_overlap(gyro.t, star.t, gyro_tab.name, star_tab.name, meta.star_latency_s)
    warn_star = warn_star + outside_gyro_record(gyro.t, star.t, star_tab.name)
    spec = _check_gyro_meta(meta, gyro.n_channels, gyro_tab.name)
    heads, q_BS, star_sigma, warn_heads = _heads(meta, star)
    if star_sigma is not spec.star_sigma:
        spec = dataclasses.replace(spec, star_sigma=star_sigma)
    warn_truth = []
    if callable(truth):
        truth, warn_truth = truth()
    return Dataset(
        gyro=gyro,
        star=star,
        q_BG=meta.q_BG,
        q_BS=q_BS,
        spec=spec,
        star_latency_s=meta.star_latency_s,
        epoch=meta.epoch,
        rejected_gyro_samples=rejected_gyro,
        rejected_star_samples=rejected_star,
        warnings=tuple(warn_gyro + warn_star + warn_heads + list(warn_truth)),
        truth=truth,
        source=source,
        meta=meta.raw,
        gyro_axes_B=meta.gyro_axes_B,
        star_heads=heads,
    )


def _check_gyro_meta(meta: Meta, n: int, gyro_name: str):
    """The per-gyro meta keys against the N channels of the gyro file; the spec."""
    name = meta.file_name
    if meta.gyro_axes_B is not None and len(meta.gyro_axes_B) != n:
        raise DatasetError(f"{name}: key 'gyro_axes_B' has {len(meta.gyro_axes_B)} rows, expected {n} "
                           f"(one per gyro channel of {gyro_name})")
    if meta.gyro_axes_B is None and n != 3:
        raise DatasetError(f"{name}: key 'gyro_axes_B' is missing: {gyro_name} has {n} gyro channels, expected "
                           f"their {n}x3 nominal sensing axes in B")
    spec = meta.spec
    for key in ("gyro_arw", "gyro_rrw"):
        v = getattr(spec, key)
        if isinstance(v, np.ndarray) and v.shape != (n,):
            raise DatasetError(f"{name}: key {key!r} has {v.size} values, expected one or {n} "
                               f"(one per gyro channel of {gyro_name}), got {shown(meta.raw.get(key))}")
    return spec


def _heads(meta: Meta, star):
    """``(star_heads, q_BS, star_sigma, warnings)``: a :class:`StarHead` for every head of
    the star stream (its ``meta.json`` entry, else the top-level values), and the reference
    head's mounting and noise."""
    q_top, sigma_top = meta.q_BS, meta.spec.star_sigma

    def entry(k):
        e = meta.star_heads.get(k)
        if e is None:
            return StarHead(q_BS=q_top, star_sigma=sigma_top)
        return StarHead(q_BS=e.q_BS if e.q_BS is not None else q_top,
                        star_sigma=e.star_sigma if e.star_sigma is not None else sigma_top, aem_frame=e.aem_frame)

    ids = star.heads
    unused = sorted(set(meta.star_heads) - set(ids))
    warnings = [f"{meta.file_name}: star_heads {', '.join(map(str, unused))}: no usable star sample of "
                "such a head"] if unused else []
    if star.head is None:
        ref = entry(0)
        return {}, ref.q_BS, ref.star_sigma, warnings
    heads = {k: entry(k) for k in ids}
    ref = heads[min(ids)]
    return heads, ref.q_BS, ref.star_sigma, warnings


_META_KEYS = ("q_BG", "q_BS", "gyro_arw", "gyro_rrw", "star_sigma", "star_latency_s", "epoch", "gyro_axes_B",
              "star_heads")


def _column(x, name: str, n: int | None, width: int | None, two_d: bool = False) -> np.ndarray:
    """``x`` as an array of shape (n,) or (n, width) (``two_d``: (n, any) when ``width`` is
    None), else a one-line error naming the shape."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{name}: expected numbers ({exc})") from None
    rows = "n" if n is None else str(n)
    want = f"({rows},)" if width is None and not two_d else f"({rows}, {width or 'N'})"
    ok = a.ndim == (1 if width is None and not two_d else 2) and (width is None or a.shape[1] == width) \
        and (n is None or a.shape[0] == n)
    if not ok:
        raise DatasetError(f"{name}: expected shape {want}, got {a.shape}")
    return a


def dataset_from_arrays(t_gyro, t_star, q_IS, *, omega_G=None, dtheta_G=None, gyro_valid=None,
                        star_valid=None, meta=None, truth=None, source="(arrays)", channel_valid=None,
                        head=None, **meta_keys) -> Dataset:
    """A validated :class:`Dataset` from arrays, checked exactly as :func:`read_dataset`
    checks files (see :meth:`Dataset.from_arrays` for the parameters).

    ``(n, 3)`` gyro arrays without ``gyro_axes_B`` (keyword or in ``meta``) are a triad's
    ``wx, wy, wz`` columns; otherwise the N channels are ``w1 … wN`` (``dth…``)."""
    if (omega_G is None) == (dtheta_G is None):
        raise DatasetError("gyro: expected exactly one of omega_G (rates, rad/s) or dtheta_G (increments, rad)")
    t_g = _column(t_gyro, "t_gyro", None, None)
    name, value = ("dtheta_G", dtheta_G) if dtheta_G is not None else ("omega_G", omega_G)
    wide = np.ndim(value) == 2 and np.shape(value)[1] > 3
    x = _column(value, name, len(t_g), None if wide else 3, two_d=True)
    n_ch = x.shape[1]
    axes = meta_keys.get("gyro_axes_B")
    if axes is None and meta is not None:
        axes = meta.get("gyro_axes_B")
    unit = axes is not None or n_ch != 3 or channel_valid is not None
    if unit:
        cols = numbered_columns("dth" if dtheta_G is not None else "w", n_ch)
    else:
        cols = INCREMENT_COLUMNS if dtheta_G is not None else RATE_COLUMNS
    t_s = _column(t_star, "t_star", None, None)
    q = _column(q_IS, "q_IS", len(t_s), 4)
    if len(t_g) == 0 or len(t_s) == 0:
        empty = "gyro" if len(t_g) == 0 else "star"
        raise DatasetError(f"{empty}: no samples, expected at least one row")
    gyro_cols = {"t": t_g, **{c: x[:, i] for i, c in enumerate(cols)}}
    if channel_valid is not None:
        cv = _column(channel_valid, "channel_valid", len(t_g), n_ch)
        gyro_cols.update({c: cv[:, i] for i, c in enumerate(channel_valid_columns(n_ch))})
    star_cols = {"t": t_s, **{c: q[:, i] for i, c in enumerate(QUAT_COLUMNS)}}
    if head is not None:
        star_cols[HEAD] = _column(head, "head", len(t_s), None)
    gyro_tab = array_table("gyro", gyro_cols, gyro_valid)
    star_tab = array_table("star", star_cols, star_valid)
    return _assemble(gyro_tab, star_tab, _meta_from(meta, meta_keys), truth=truth, source=source)


def _meta_from(meta, keys: dict) -> Meta:
    """The meta keys validated by the ``meta.json`` rules (messages name ``meta``)."""
    unknown = sorted(set(keys) - set(_META_KEYS))
    if unknown:
        raise TypeError(f"unexpected keyword argument(s) {', '.join(unknown)}; meta keys are {', '.join(_META_KEYS)}")
    raw = dict(meta or {})
    for k, v in keys.items():
        if v is None:
            continue
        if raw.get(k) is not None:
            raise DatasetError(f"meta: key {k!r} given twice (as a keyword and in meta)")
        raw[k] = v
    if not raw:
        return Meta()

    def plain(v):
        return np.asarray(v).tolist() if isinstance(v, np.ndarray | np.generic) else v

    try:
        text = json.dumps({k: plain(v) for k, v in raw.items()}, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"meta: not expressible as meta.json ({exc})") from None
    with tempfile.TemporaryDirectory() as tmp:  # the one set of meta.json rules, on these values
        path = Path(tmp) / "meta"
        path.write_text(text, encoding="utf-8")
        return read_meta(path)
