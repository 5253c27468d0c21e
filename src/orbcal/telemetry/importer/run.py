"""``orbcal import``: a mapping and the user's files -> a contract dataset folder.

Units are converted once, here: rates to rad/s, increments and angles to rad, the specs to
rad/s/√Hz (ARW), rad/s²/√Hz (RRW) and rad (star σ); times to SI seconds since the epoch.
"""

import math
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

from orbcal import __version__
from orbcal.errors import ImportMappingError
from orbcal.telemetry.importer.channels import angle_increments, instants_from_long
from orbcal.telemetry.importer.mapping import ANGLE_UNITS, RATE_UNITS, LoadedMapping, load_mapping
from orbcal.telemetry.importer.streams import Clock, StreamRows, read_stream
from orbcal.telemetry.importer.write import write_import
from orbcal.telemetry.timescales import format_instant, parse_instant
from orbcal.units import ARCSEC, DEG_PER_H_PER_SQRT_H, DEG_PER_SQRT_H

__all__ = ["ImportReport", "import_dataset", "import_mapping"]


@dataclass
class ImportReport:
    """What an import did: the files written, the counts (also in ``meta.json`` ``import``)
    and a printable summary (``lines``)."""

    out: Path
    written: list
    counts: dict
    lines: list = field(default_factory=list)


def _unit(v) -> list:
    a = np.asarray(v, float)
    return (a / np.linalg.norm(a, axis=-1, keepdims=True)).tolist()


def _files_block(s: StreamRows) -> list:
    return [{"path": f.path, "rows": f.rows, "invalid_rows": f.invalid, "other_rows": f.other,
             "rows_without_time": f.no_time} for f in s.files]


def _gyro(lm: LoadedMapping, clock: Clock):
    g = lm.mapping.gyro
    n = len(g.channels)
    if g.layout == "wide":
        s = read_stream(g, "gyro", lm.base, clock, [str(c) for c in g.channels], "gyro.channels",
                        None, None, "gyro.channels", "channel")
        r = s.rows
        t, values = r.t, r.values
        present = r.valid[:, None] & np.isfinite(values)
        found = list(g.channels)
    else:
        s = read_stream(g, "gyro", lm.base, clock, [g.value_column], "gyro.value_column",
                        g.channel_column, list(g.channels), "gyro.channel_column", "channel")
        missing = [str(g.channels[i]) for i in range(n) if i not in s.keys_found]
        if missing:
            names = ", ".join(Path(f.path).name for f in s.files)
            raise ImportMappingError(f"key gyro.channels: channel {missing[0]} has no row in {names} "
                                     f"(column {g.channel_column!r})")
        r = s.rows
        t, values, present = instants_from_long(r.t, r.key, r.values[:, 0], r.valid, n, g.instant_tolerance_s)
        found = [g.channels[i] for i in sorted(s.keys_found)]
    wraps = resets = np.zeros(n, np.int64)
    if g.quantity == "angle":
        inc = angle_increments(values, present, g.angle_wrap, g.angle_max_step)
        values, present, wraps, resets = inc.dtheta * ANGLE_UNITS[g.unit], inc.ok, inc.wraps, inc.resets
    else:
        scale = RATE_UNITS[g.unit] if g.quantity == "rate" else ANGLE_UNITS[g.unit]
        values = values * scale
    values = np.where(present, values, np.nan)
    prefix = "w" if g.quantity == "rate" else "dth"
    cols = {"t": t}
    meta = {}
    if g.axes_B is not None:
        names = [f"{prefix}{i + 1}" for i in range(n)]
        meta["gyro_axes_B"] = _unit(g.axes_B)
        cols.update(zip(names, values.T, strict=True))
        if not present.all():
            cols.update({f"valid{i + 1}": present[:, i].astype(np.int8) for i in range(n)})
    else:
        cols.update(zip([prefix + a for a in "xyz"], values.T, strict=True))
        meta["q_BG"] = _unit(g.q_BG if g.q_BG is not None else [1.0, 0.0, 0.0, 0.0])
        if not present.all():
            cols["valid"] = present.all(axis=1).astype(np.int8)
    if g.arw_deg_per_sqrt_h is not None:
        meta["gyro_arw"] = g.arw_deg_per_sqrt_h * DEG_PER_SQRT_H
    if g.rrw_deg_per_h_per_sqrt_h is not None:
        meta["gyro_rrw"] = g.rrw_deg_per_h_per_sqrt_h * DEG_PER_H_PER_SQRT_H
    counts = {"files": _files_block(s), "duplicates_removed": s.joined.duplicates,
              "duplicates_differing": s.joined.conflicting, "samples": int(len(t)),
              "channels": [str(c) for c in found], "missing_channel_samples": int((~present).sum()),
              "wraps": wraps.tolist(), "resets": resets.tolist(), "quantity": g.quantity, "unit": g.unit}
    return cols, meta, counts, s.notes


def _sigma(cross, bore) -> list | None:
    return None if cross is None else [cross * ARCSEC, cross * ARCSEC, bore * ARCSEC]


def _star(lm: LoadedMapping, clock: Clock):
    st = lm.mapping.star
    ids = list(st.heads) if st.heads is not None else None
    s = read_stream(st, "star", lm.base, clock, list(st.quaternion.columns), "star.quaternion.columns",
                    st.head_column, ids, "star.head_column", "head")
    if ids is not None:
        missing = [h for h in ids if int(h) not in s.keys_found]
        if missing:
            names = ", ".join(Path(f.path).name for f in s.files)
            raise ImportMappingError(f"key star.heads.{missing[0]}: head {missing[0]} has no row in {names} "
                                     f"(column {st.head_column!r})")
    r = s.rows
    q = r.values
    if st.quaternion.order == "scalar_last":
        q = q[:, [3, 0, 1, 2]]
    if st.quaternion.gives == "q_SI":
        q = q * np.array([1.0, -1.0, -1.0, -1.0])
    cols = {"t": r.t, "q0": q[:, 0], "q1": q[:, 1], "q2": q[:, 2], "q3": q[:, 3], "valid": r.valid.astype(np.int8)}
    meta = {}
    sigma = _sigma(st.noise_cross_arcsec, st.noise_boresight_arcsec)
    if st.q_BS is not None or st.head_column is None:
        meta["q_BS"] = _unit(st.q_BS if st.q_BS is not None else [1.0, 0.0, 0.0, 0.0])
    if sigma is not None:
        meta["star_sigma"] = sigma
    heads = sorted(s.keys_found)
    if st.head_column is not None:
        cols["head"] = r.key.astype(np.int64)
        block = {}
        for h in heads:
            spec = st.heads.get(str(h)) if st.heads is not None else None
            entry = {"q_BS": _unit(spec.q_BS if spec is not None else (st.q_BS or [1.0, 0.0, 0.0, 0.0]))}
            own = None if spec is None else _sigma(spec.noise_cross_arcsec, spec.noise_boresight_arcsec)
            if own is not None:
                entry["star_sigma"] = own
            block[str(h)] = entry
        meta["star_heads"] = block
    per_head = {str(h): int((r.key == h).sum()) for h in heads} if st.head_column is not None else {}
    counts = {"files": _files_block(s), "duplicates_removed": s.joined.duplicates,
              "duplicates_differing": s.joined.conflicting, "samples": int(len(r.t)),
              "invalid_samples": int((~r.valid).sum()), "heads": [str(h) for h in heads] or ["0"],
              "samples_per_head": per_head}
    return cols, meta, counts, s.notes


def _summary(counts: dict) -> list[str]:
    lines = []
    for kind in ("gyro", "star"):
        c = counts[kind]
        for f in c["files"]:
            other = "channels" if kind == "gyro" else "heads"
            extra = f", {f['other_rows']} of other {other}" if f["other_rows"] else ""
            extra += f", {f['rows_without_time']} without a usable time" if f["rows_without_time"] else ""
            lines.append(f"{kind}: {Path(f['path']).name}: {f['rows']} rows read, {f['invalid_rows']} invalid{extra}")
        dup = f"{c['duplicates_removed']} duplicate(s) removed"
        if c["duplicates_differing"]:
            dup += f" ({c['duplicates_differing']} with different values)"
        if kind == "gyro":
            lines.append(f"gyro: {dup}; {c['samples']} samples; channels {', '.join(c['channels'])}; "
                         f"{c['missing_channel_samples']} missing channel samples; wraps {sum(c['wraps'])}, "
                         f"resets {sum(c['resets'])}")
        else:
            per = ", ".join(f"{h}: {n}" for h, n in c["samples_per_head"].items())
            lines.append(f"star: {dup}; {c['samples']} samples ({c['invalid_samples']} invalid); heads "
                         f"{', '.join(c['heads'])}" + (f" ({per})" if per else ""))
    return lines


def import_dataset(lm: LoadedMapping, out, fmt: str = "parquet") -> ImportReport:
    """Import the files a loaded mapping names into the dataset folder ``out``.

    Raises
    ------
    ImportMappingError
        One line: the mapping file, the key, the data file and its line or row.
    """
    tm = lm.mapping.time
    try:
        epoch = parse_instant(tm.epoch, tm.time_system)
        if epoch is None:
            raise ImportMappingError(f"key time.epoch: {tm.epoch!r} is no ISO 8601 time on {tm.time_system}")
        clock = Clock(epoch, tm.time_system)
        gcols, gmeta, gcounts, gnotes = _gyro(lm, clock)
        scols, smeta, scounts, snotes = _star(lm, clock)
    except ImportMappingError as err:
        raise ImportMappingError(f"{lm.path.name}: {err}") from None
    counts = {"mapping": str(lm.path), "orbcal_version": __version__, "gyro": gcounts, "star": scounts}
    notes = sorted(set(gnotes) | set(snotes))
    if notes:
        counts["notes"] = notes
    meta = {"epoch": _plain_epoch(tm.epoch, epoch, tm.time_system), "time_system": tm.time_system, **gmeta,
            **smeta, "import": counts}
    for v in ("gyro_arw", "gyro_rrw"):
        if v in meta and not math.isfinite(meta[v]):
            raise ImportMappingError(f"{lm.path.name}: key gyro: {v} is not finite")
    written = write_import(out, gcols, scols, meta, fmt)
    return ImportReport(Path(out), written, counts, _summary(counts) + [f"note: {n}" for n in notes])


def import_mapping(mapping_path, out, fmt: str = "parquet", data_dir=None) -> ImportReport:
    """Load a mapping file and import (see :func:`import_dataset`).

    Parameters
    ----------
    mapping_path : str or Path
        The TOML mapping.
    out : str or Path
        The dataset folder to write.
    fmt : ``"parquet"`` (default) or ``"csv"``
    data_dir : str or Path, optional
        Resolve the mapping's file globs here instead of in the mapping's folder.
    """
    return import_dataset(load_mapping(mapping_path, data_dir), out, fmt)


def _plain_epoch(text: str, epoch, scale: str) -> str:
    """The epoch for ``meta.json``: as the mapping wrote it when it is plain ISO 8601 (what the
    dataset reader and a ``star.aem`` take), else its calendar form (a day-of-year date,
    ``2023-152T00:00:00``, becomes ``2023-06-01T00:00:00.000000000``)."""
    try:
        datetime.fromisoformat(text)
    except ValueError:
        return format_instant(epoch, scale)
    return text
