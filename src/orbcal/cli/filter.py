"""``orbcal filter``: the onboard Kalman filter on telemetry, with a calibration applied."""

import json
from pathlib import Path
from typing import Annotated

import typer

from orbcal.cli._common import console, guarded

__all__ = ["filter_command"]


@guarded
def filter_command(
    dataset: Annotated[Path, typer.Argument(help="the telemetry dataset folder")],
    calibration: Annotated[Path | None, typer.Option("--calibration", help="a calibration.json to apply "
                                                      "(default: none, the raw gyro)")] = None,
    out: Annotated[Path, typer.Option("--out", help="the folder to write filter.csv into")] = Path("out/filter"),
    method: Annotated[str | None, typer.Option(help="use this method of the calibration's per_method")] = None,
    aem: Annotated[Path | None, typer.Option("--aem", help="also write the estimated q_IB as a CCSDS AEM 2.0 "
                                             "KVN message to this file (the dataset's epoch and time_system; "
                                             "without an epoch t = 0 is 2000-01-01T12:00:00)")] = None,
):
    """Run the attitude-and-bias MEKF; write the estimated attitude, rate and bias with their σ."""
    import numpy as np

    from orbcal.calibration.io import read_calibration
    from orbcal.estimation.onboard import filter_dataset, write_filter_aem, write_filter_output
    from orbcal.provenance import provenance
    from orbcal.telemetry.reader import read_dataset
    from orbcal.units import ARCSEC, DEG_PER_H

    ds = read_dataset(dataset, load_truth=False)
    cal = read_calibration(calibration, method) if calibration is not None else None
    res = filter_dataset(ds, cal)
    path = write_filter_output(res, out)
    run = provenance(command="filter", dataset=str(dataset), calibration=str(calibration) if calibration else None)
    (Path(out) / "run.json").write_text(json.dumps(run, indent=2))
    for w in ds.warnings:
        console.print(f"warning: {w}", markup=False)
    if res["gyro_rows_without_rate"]:
        console.print(f"warning: {res['gyro_rows_without_rate']} gyro rows left out: their live gyros do not span "
                      "three axes", markup=False)
    if aem is not None:
        from orbcal.telemetry.aem import DEFAULT_EPOCH

        time_system = str((ds.meta or {}).get("time_system") or "UTC").upper()
        if ds.epoch is None:
            console.print(f"note: meta.json has no epoch: the AEM takes t = 0 as {DEFAULT_EPOCH} {time_system}",
                          markup=False)
        aem_path = write_filter_aem(res, aem, epoch=ds.epoch, time_system=time_system)
        console.print(f"wrote {aem_path} (CCSDS AEM 2.0, q_IB, {len(res['t'])} lines)", markup=False)
    sig = np.asarray(res["sigma_theta_B"])[-1]
    sb = np.asarray(res["sigma_b_B"])[-1]
    console.print(f"filtered {len(res['t'])} gyro samples, {len(res['t_star'])} star samples "
                  f"({int(res['rejected_star_samples'])} rejected, {res['resets']} re-acquisitions); final attitude σ "
                  f"{np.array2string(sig / ARCSEC, precision=1)} arcsec, bias σ "
                  f"{np.array2string(sb / DEG_PER_H, precision=3)} deg/h; wrote {path}",
                  markup=False)
