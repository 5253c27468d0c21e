"""``orbcal calibrate``: telemetry to ``calibration.json`` and its report (one dataset, or many on Dask)."""

import json
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from orbcal.cli._common import console, guarded, progress_bar
from orbcal.cli.tables import print_calibration_table
from orbcal.errors import DatasetError, OrbcalInputError

__all__ = ["calibrate_command"]


@guarded
def calibrate_command(
    datasets: Annotated[list[Path], typer.Argument(
        help="the telemetry dataset folder (the contract's format), or an import mapping .toml (imported into "
             "OUT/dataset first); several folders are calibrated each as one task on Dask into OUT/<name>/, "
             "with OUT/trend.parquet and a trend figure")],
    out: Annotated[Path, typer.Option("--out", help="the folder for calibration.json and the report")],
    method: Annotated[str, typer.Option(
        help="the headline method: batch (default), paper, ekf or any registered method")] = "batch",
    compare: Annotated[bool, typer.Option(help="also run the other methods, under per_method")] = True,
    report: Annotated[bool, typer.Option(help="write report.html and figures/")] = True,
    checks: Annotated[bool, typer.Option(
        help="check units, axes, quaternion conventions and the time offset against the star tracker first, "
             "and stop naming the mistake (docs/checks.md)")] = True,
    scheduler: Annotated[str | None, typer.Option(
        help="several datasets: a running Dask scheduler (tcp://HOST:PORT); default a local cluster")] = None,
    workers: Annotated[int | None, typer.Option(
        help="several datasets: local worker processes (default: the machine's cores)")] = None,
    estimate_latency: Annotated[bool, typer.Option(
        "--estimate-latency", help="also estimate the star tracker's latency τ (meta.json star_latency_s is "
                                   "its prior; the batch estimates it)")] = False,
):
    """Estimate the gyro's bias, scale factors and misalignment with their 1σ."""
    if len(datasets) > 1:
        _calibrate_many(datasets, out, method, scheduler, workers)
        return
    _calibrate_one(datasets[0], out, method, compare, report, checks, estimate_latency)


def _calibrate_many(datasets, out, method, scheduler, workers):
    from orbcal.montecarlo.fleet import calibrate_many

    if any(p.suffix.lower() == ".toml" for p in datasets):
        raise OrbcalInputError("several datasets: give dataset folders (import each mapping with orbcal import)")
    outcome = calibrate_many(datasets, out, scheduler=scheduler, workers=workers, method=method)
    for name, reason in outcome.failed:
        console.print(f"warning: {name}: {reason}", markup=False, soft_wrap=True)
    n_ok = len(datasets) - len(outcome.failed)
    console.print(f"calibrated {n_ok} of {len(datasets)} datasets ({method}); wrote {outcome.trend_path} and "
                  f"{outcome.figure_path}", markup=False, soft_wrap=True)
    if n_ok == 0:
        raise DatasetError(f"no dataset could be calibrated (first: {outcome.failed[0][0]}: {outcome.failed[0][1]})")


NOISE_SPAN_S = 6 * 3600.0  # a longer record's noise is identified from its first 6 h (the likelihood's cost)


def _identified_noise(ds):
    """The gyro's noise identified from the data where ``meta.json`` is silent (the star σ
    stays with the estimators' residual fit): ``(dataset, note or None, noise.json document
    or None)``; the document's Allan figure goes into the report."""
    spec = ds.spec
    if spec.gyro_arw is not None and spec.gyro_rrw is not None:
        return ds, None, None
    from orbcal.sensors.noise_dataset import noise_spec_from_dataset

    try:
        found, noise_doc = noise_spec_from_dataset(ds, max_span_s=NOISE_SPAN_S, progress=progress_bar)  # on a tty
    except (DatasetError, ValueError, ArithmeticError) as exc:
        return ds, f"noise identification not possible ({exc}); the estimators estimate the levels", None
    new, said = {}, []
    if spec.gyro_arw is None and found.gyro_arw is not None:
        new["gyro_arw"] = float(found.gyro_arw)
        said.append(f"gyro_arw = {found.gyro_arw:.4g} rad/s/√Hz")
    if spec.gyro_rrw is None and found.gyro_rrw is not None:
        new["gyro_rrw"] = float(found.gyro_rrw)
        said.append(f"gyro_rrw = {found.gyro_rrw:.4g} rad/s²/√Hz")
    if not said:
        return ds, None, noise_doc
    first = (f" of the first {NOISE_SPAN_S / 3600:g} h" if "span_used_s" in noise_doc else "")
    note = ("meta.json states no " + " or ".join(k for k in ("gyro_arw", "gyro_rrw") if k in new)
            + f": identified from the data{first} by the Allan deviation and the Gauss-Markov likelihood "
            "(orbcal noise, docs/noise.md): " + ", ".join(said))
    return replace(ds, spec=replace(spec, **new)), note, noise_doc


def _calibrate_one(dataset, out, method, compare, report, checks, estimate_latency=False):
    from orbcal.calibration.io import calibration_document, write_calibration
    from orbcal.calibration.run import (
        available_methods,
        crlb_block,
        data_block,
        method_settings,
        run_methods,
        unusable_reason,
    )
    from orbcal.provenance import provenance
    from orbcal.telemetry.reader import read_dataset

    methods = available_methods()
    if method not in methods:
        raise OrbcalInputError(f"--method: expected one of {', '.join(methods)}, got {method!r}")
    if dataset.suffix.lower() == ".toml" and not dataset.is_dir():  # an import mapping: import, then calibrate
        from orbcal.api import import_to_folder

        folder = import_to_folder(dataset, Path(out) / "dataset")
        console.print(f"imported {dataset} -> {folder}", markup=False, soft_wrap=True)
        ds = read_dataset(folder)
    else:
        with progress_bar(f"reading {dataset.name}") as update:  # a bar on a terminal only (as simulate)
            ds = read_dataset(dataset, progress=update)
    for w in ds.warnings:
        console.print(f"warning: {w}", markup=False, soft_wrap=True)
    if checks:
        from orbcal.calibration.checks import require_conventions

        for note in require_conventions(ds).notes:
            console.print(f"note: {note}", markup=False, soft_wrap=True)
    ds, noise_note, noise_doc = _identified_noise(ds)
    if noise_note:
        console.print(f"note: {noise_note}", markup=False, soft_wrap=True)
    order = [method] + ([m for m in methods if m != method] if compare else [])
    settings = method_settings(estimate_latency)
    with progress_bar("batch: passes over the data", enabled="batch" in order) as update:
        if "batch" in order:
            settings["batch"] = {**settings.get("batch", {}), "progress": update}
        results = run_methods(ds, order, progress=lambda name: console.print(f"calibrating: {name}", markup=False),
                              settings=settings)
    why = unusable_reason(results[method], ds)
    if why:
        raise DatasetError(f"{ds.source or dataset}: no calibration written: {why}")
    for name in [m for m in results if m != method]:
        other = unusable_reason(results[name], ds)
        if other:
            console.print(f"warning: left out of per_method: {other}", markup=False, soft_wrap=True)
            del results[name]
    head = results[method]
    prov = provenance(command="calibrate", dataset=str(dataset), methods=list(results))
    doc = calibration_document(results, method, data_block(ds, head), provenance=prov)
    if noise_note:
        doc["noise_identification"] = noise_note
    bound = crlb_block(ds, head)
    if bound:
        doc["crlb"] = bound
    path = write_calibration(Path(out) / "calibration.json", doc)
    for name, r in results.items():
        for w in r.warnings:
            console.print(f"warning ({name}): {w}", markup=False, soft_wrap=True)
    print_calibration_table(console, results, ds.truth, headline=method)
    if report:
        from orbcal.report.html import write_report

        write_report(out, dataset=ds, results=results, headline_method=method, provenance=prov,
                     noise=noise_doc)
    (Path(out) / "run.json").write_text(json.dumps(prov, indent=2))
    console.print(f"wrote {path}" + (f" and {Path(out) / 'report.html'}" if report else ""), markup=False,
                  soft_wrap=True)
