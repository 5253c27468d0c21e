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


def trend_schema() -> pa.Schema:
    cols = [("dataset", pa.string()), ("path", pa.string()), ("epoch", pa.string()),
            ("epoch_utc", pa.timestamp("us", tz="UTC")), ("method", pa.string()), ("status", pa.string())]
    cols += [c for p in PARAMETERS for c in ((p, pa.float64()), (f"sigma_{p}", pa.float64()))]
    return pa.schema(cols)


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
            value, P = parameter_values(r)
            sigma = np.sqrt(np.clip(np.diag(P), 0.0, None))
            return {"status": "ok", "epoch": ds.epoch, "time_system": _time_system(ds.meta), "document": doc,
                    "value": value.tolist(), "sigma": sigma.tolist()}
        except Exception as exc:  # noqa: BLE001 - one bad dataset is its row, the others go on
            return _failed(failure_reason(exc))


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
        for k, q in enumerate(PARAMETERS):
            row[q] = math.nan if r["value"] is None else r["value"][k]
            row[f"sigma_{q}"] = math.nan if r["sigma"] is None else r["sigma"][k]
        rows.append(row)
    rows.sort(key=lambda r: (r["epoch_utc"] is None, r["epoch_utc"] or datetime.min.replace(tzinfo=UTC)))
    table = pa.Table.from_pylist(rows, schema=trend_schema())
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
    groups = [("zero drift b", "b_"), ("scale-factor error δK", "dK_"), ("misalignment δΨ", "dPsi_")]
    for g, (title, prefix) in enumerate(groups):
        ax = axes[g, 0]
        for k, p in enumerate(q for q in PARAMETERS if q.startswith(prefix)):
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
