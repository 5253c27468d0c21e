"""Many datasets at once: each calibrated as one Dask task, and the trend over their epochs.

>>> calibrate_many(["pass_001", "pass_002"], "out/fleet")   # doctest: +SKIP

Writes ``out_dir/<dataset name>/calibration.json`` (the document ``orbcal calibrate`` writes
for the one method), ``out_dir/trend.parquet`` (one row a dataset, in the order of the true
instants of their epochs: its ``epoch`` from ``meta.json`` as written, ``epoch_utc`` that
epoch read on the dataset's ``time_system`` and given in UTC, ``status``, and every
parameter ``p`` of :data:`~orbcal.montecarlo.runs.PARAMETERS` with ``sigma_p``, SI) and
``out_dir/trend.png`` (bias, scale factor and misalignment against the epoch with ±1σ
bands). A dataset that cannot be read or calibrated is a row with its reason in ``status``;
the others go on.
Workers read the datasets (their paths must be visible to them); the client writes.
"""

import math
import os
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from orbcal.errors import OrbcalInputError
from orbcal.montecarlo.runs import PARAMETERS, failure_reason, parameter_values, tune_allocator
from orbcal.telemetry.timescales import SCALES, epoch_instant, format_instant

__all__ = ["FleetOutcome", "calibrate_many", "calibrate_path", "fig_trend", "trend_schema"]


@dataclass
class FleetOutcome:
    """What :func:`calibrate_many` wrote: the trend table, its files, the failures ``(name, reason)``."""

    out_dir: Path
    trend: pa.Table
    trend_path: Path
    figure_path: Path
    failed: list = field(default_factory=list)


def trend_schema(unit_columns=()) -> pa.Schema:
    """The trend table's columns: the dataset, its epoch and status, the triad's 12 parameters
    and σ (:data:`~orbcal.montecarlo.runs.PARAMETERS`), then any unit's (:func:`unit_values`);
    a row has NaN where its hardware has no such parameter."""
    cols = [("dataset", pa.string()), ("path", pa.string()), ("epoch", pa.string()),
            ("epoch_utc", pa.timestamp("us", tz="UTC")), ("method", pa.string()), ("status", pa.string())]
    cols += [c for p in PARAMETERS + tuple(unit_columns) for c in ((p, pa.float64()), (f"sigma_{p}", pa.float64()))]
    return pa.schema(cols)


_FIXED = ("dataset", "path", "epoch", "epoch_utc", "method", "status")


def _unit_columns(rows):
    """The unit parameters the rows hold, in a stable order: per gyro, heads, then τ."""
    names = {k for r in rows for k in r if not k.startswith("sigma_")} - set(PARAMETERS) - set(_FIXED)

    def key(n):
        kind, _, rest = n.partition("_")
        order = {"b": 0, "dk": 1, "axis": 2, "alpha": 3, "tau": 4}[kind]
        first = rest.split("_")[0]
        return (order, int(first) if first.isdigit() else 0, rest)
    return sorted(names, key=key)


def calibrate_path(path: str, method: str) -> dict:
    """One task: read the dataset at ``path``, calibrate with ``method``; never raises.

    Returns ``{"status", "epoch", "time_system", "document", "value", "sigma"}`` (``epoch``
    and ``time_system`` as ``meta.json`` gives them, the latter upper-case, "UTC" when not
    given; ``document`` the ``calibration.json`` dict without provenance; None values on failure).
    """
    import warnings

    import orbcal
    from orbcal.calibration.io import calibration_document
    from orbcal.calibration.run import data_block

    tune_allocator()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reader's and estimators' warnings are in the document
        try:
            ds = orbcal.read_dataset(path)
            r = orbcal.calibrate(ds, method=method)
            doc = calibration_document({method: r}, method, data_block(ds, r))
            doc["warnings"] = list(ds.warnings) + list(doc.get("warnings", []))
            if r.triad:
                value, P = parameter_values(r)
                sigma = np.sqrt(np.clip(np.diag(P), 0.0, None))
                value = dict(zip(PARAMETERS, value.tolist(), strict=True))
                sigma = dict(zip(PARAMETERS, sigma.tolist(), strict=True))
            else:
                value, sigma = unit_values(doc)
            return {"status": "ok", "epoch": ds.epoch, "time_system": _time_system(ds.meta), "document": doc,
                    "value": value, "sigma": sigma}
        except Exception as exc:  # noqa: BLE001 - one bad dataset is its row, the others go on
            return _failed(failure_reason(exc))


def unit_values(doc):
    """``(value, sigma)`` dicts of a unit's ``calibration.json`` document: per gyro i (from 1)
    ``b_i`` (rad/s), ``dk_i``, ``axis_i_u``, ``axis_i_v`` (rad), each further head's
    ``alpha_<id>_x|y|z`` (rad) and, when estimated, ``tau`` (s). None σ (not determined) is NaN."""
    value, sigma = {}, {}

    def put(name, v, s):
        value[name] = float(v)
        sigma[name] = math.nan if s is None else float(s)

    for i, (b, sb) in enumerate(zip(doc["gyro_bias"], doc["gyro_bias_sigma"], strict=True), start=1):
        put(f"b_{i}", b, sb)
    for i, (k, sk) in enumerate(zip(doc["scale_factor_error"], doc["scale_factor_error_sigma"], strict=True), start=1):
        put(f"dk_{i}", k, sk)
    for i, (a, sa) in enumerate(zip(doc["axis_error"], doc["axis_error_sigma"], strict=True), start=1):
        for c, v, sv in zip("uv", a, sa, strict=True):
            put(f"axis_{i}_{c}", v, sv)
    for h, e in (doc.get("star_heads") or {}).items():
        for c, v, sv in zip("xyz", e["relative_alignment_error"], e["relative_alignment_error_sigma"], strict=True):
            put(f"alpha_{h}_{c}", v, sv)
    if doc.get("star_latency_s") is not None:
        put("tau", doc["star_latency_s"], doc.get("star_latency_s_sigma"))
    return value, sigma


def _failed(status: str) -> dict:
    return {"status": status, "epoch": None, "time_system": None, "document": None, "value": None, "sigma": None}


def _time_system(meta) -> str:
    """``meta.json``'s ``time_system`` (the reader has validated it), upper-case; "UTC" when absent."""
    value = (meta or {}).get("time_system")
    return "UTC" if value is None else str(value).strip().upper()


def _epoch_utc(epoch, time_system="UTC"):
    """The UTC instant of ``epoch`` (ISO 8601 on ``time_system``), a timezone-aware datetime
    to the microsecond; None when there is no epoch, it does not read on that scale, or the
    scale is none of :data:`~orbcal.telemetry.timescales.SCALES`.

    The conversion is :mod:`orbcal.telemetry.timescales` (leap seconds from ERFA). An instant
    inside a UTC leap second (``23:59:60.x``), which a datetime cannot hold, is given as
    ``23:59:59.999999`` of that day (the order of instants is kept, not strictly).
    """
    if not epoch:
        return None
    scale = "UTC" if time_system is None else str(time_system).strip().upper()
    if scale not in SCALES:
        return None
    try:
        tag = format_instant(epoch_instant(str(epoch), scale), "UTC", ndp=6)
    except ValueError:
        return None
    day, clock = tag.split("T")
    if clock.startswith("23:59:60"):
        clock = "23:59:59.999999"
    return datetime.fromisoformat(f"{day}T{clock}").replace(tzinfo=UTC)


def _names(paths):
    names = {}
    for p in paths:
        name = Path(p).resolve().stem if Path(p).suffix.lower() == ".toml" else Path(p).resolve().name
        if name in names:
            raise OrbcalInputError(f"{p}: a second dataset named {name!r} (the first is {names[name]}); "
                                   "each dataset's results go to DIR/<dataset name>/")
        names[name] = p
    return list(names)


def calibrate_many(dataset_paths, out_dir, *, scheduler=None, workers=None, method="batch") -> FleetOutcome:
    """Calibrate every dataset as one Dask task; write the results and the trend.

    Parameters
    ----------
    dataset_paths : iterable of str or Path
        Dataset folders (the contract's layout) or import mappings (``.toml``); their names
        must differ.
    out_dir : str or Path
        ``<name>/calibration.json`` for each, ``trend.parquet``, ``trend.png``.
    scheduler : str, optional
        A running Dask scheduler (``tcp://HOST:PORT`` or a scheduler file); default a
        LocalCluster of ``workers`` processes (default: this machine's cores, at most one a dataset).
    method : str
        ``batch`` (default), ``paper`` or ``ekf``.
    """
    from distributed import as_completed

    from orbcal.calibration.io import write_calibration
    from orbcal.calibration.run import available_methods
    from orbcal.montecarlo.campaign import _close, local_cores, open_client
    from orbcal.provenance import provenance

    paths = [str(p) for p in dataset_paths]
    if not paths:
        raise OrbcalInputError("no dataset given")
    if method not in available_methods():
        raise OrbcalInputError(f"--method: expected one of {', '.join(available_methods())}, got {method!r}")
    for p in paths:
        if not (Path(p).is_dir() or Path(p).suffix.lower() == ".toml" and Path(p).is_file()):
            raise OrbcalInputError(f"{p}: no such dataset folder (or import mapping)")
    names = _names(paths)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_workers = workers if workers is not None else min(local_cores(), len(paths))
    client, cluster = open_client(scheduler, n_workers)
    results = {}
    try:
        futures = [client.submit(calibrate_path, os.path.abspath(p), method, key=f"orbcal-calibrate-{k}-{n}",
                                 pure=False) for k, (p, n) in enumerate(zip(paths, names, strict=True))]
        name_of = {f.key: n for f, n in zip(futures, names, strict=True)}
        for f in as_completed(futures):
            try:
                res = f.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker: that dataset's reason
                res = _failed(failure_reason(exc))
            name = name_of[f.key]
            results[name] = res
            if res["document"] is not None:
                doc = res["document"]
                doc["provenance"] = provenance(command="calibrate", dataset=str(paths[names.index(name)]),
                                               methods=[method])
                write_calibration(out / name / "calibration.json", doc)
    finally:
        _close(client, cluster)
    rows = []
    for name, p in zip(names, paths, strict=True):
        r = results[name]
        row = {"dataset": name, "path": str(p), "epoch": r["epoch"],
               "epoch_utc": _epoch_utc(r["epoch"], r.get("time_system")), "method": method, "status": r["status"]}
        for q in PARAMETERS + tuple(k for k in (r["value"] or {}) if k not in PARAMETERS):
            row[q] = (r["value"] or {}).get(q, math.nan)
            row[f"sigma_{q}"] = (r["sigma"] or {}).get(q, math.nan)
        rows.append(row)
    rows.sort(key=lambda r: (r["epoch_utc"] is None, r["epoch_utc"] or datetime.min.replace(tzinfo=UTC)))
    extra = _unit_columns(rows)
    for row in rows:  # NaN where a row's hardware has no such parameter (as for a failed dataset)
        for q in extra:
            row.setdefault(q, math.nan)
            row.setdefault(f"sigma_{q}", math.nan)
    table = pa.Table.from_pylist(rows, schema=trend_schema(extra))
    trend_path = out / "trend.parquet"
    tmp = out / ".trend.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, trend_path)
    from orbcal.report._plot import png_bytes

    fig_path = out / "trend.png"
    fig_path.write_bytes(png_bytes(fig_trend(table)))
    failed = [(r["dataset"], r["status"]) for r in rows if r["status"] != "ok"]
    return FleetOutcome(out, table, trend_path, fig_path, failed)


def fig_trend(table: pa.Table):
    """Bias (°/h), scale-factor error (ppm) and misalignment (arcsec) against the epoch, ±1σ bands.

    Datasets that failed are left out; the x axis is the epoch (UTC) when every other
    dataset has one, else the dataset's order.
    """
    from orbcal.montecarlo.report import display_unit
    from orbcal.report._plot import new_figure

    ok = np.array([s == "ok" for s in table.column("status").to_pylist()], bool)
    epochs = table.column("epoch_utc").to_pylist()
    names = table.column("dataset").to_pylist()
    use_time = bool(ok.any()) and all(e is not None for e, k in zip(epochs, ok, strict=True) if k)
    x_all = np.array([None if e is None else np.datetime64(e.replace(tzinfo=None), "us") for e in epochs],
                     dtype="datetime64[us]") if use_time else np.arange(len(names))
    fig, axes = new_figure(3, 1, width=9.0, height=9.0, sharex=True)
    groups = [("zero drift b", ("b_",)), ("scale-factor error δK", ("dK_", "dk_")),
              ("misalignment δΨ / axis error", ("dPsi_", "axis_"))]
    shown = [c for c in table.column_names if not c.startswith("sigma_") and c not in _FIXED
             and not np.all(np.isnan(table.column(c).to_numpy()[ok]))]  # a unit's rows: no triad columns
    for g, (title, prefixes) in enumerate(groups):
        ax = axes[g, 0]
        scale, unit = display_unit(prefixes[0])
        for k, p in enumerate(q for q in shown if q.startswith(prefixes)):
            scale, unit = display_unit(p)
            v = table.column(p).to_numpy()[ok] / scale
            s = table.column(f"sigma_{p}").to_numpy()[ok] / scale
            x = x_all[ok]
            ax.plot(x, v, "o-", ms=3, lw=1, color=f"C{k}", label=p.split("_", 1)[1])
            ax.fill_between(x, v - s, v + s, color=f"C{k}", alpha=0.2, lw=0)
        ax.set_ylabel(f"{title} ({unit})")
        ax.legend(fontsize=7, ncol=6)
    axes[-1, 0].set_xlabel("epoch (UTC)" if use_time else "dataset")
    if not use_time:
        axes[-1, 0].set_xticks(np.arange(len(names)), names, rotation=30, fontsize=7)
    fig.suptitle("Calibration trend (±1σ bands)", fontsize=10)
    return fig
