"""``orbcal noise``: identify the gyro noise (Allan deviation and its IEEE 952 terms)."""

import json
from pathlib import Path
from typing import Annotated

import typer

from orbcal.cli._common import console, guarded, progress_bar

__all__ = ["noise_command"]


@guarded
def noise_command(
    dataset: Annotated[Path, typer.Argument(help="the telemetry dataset folder")],
    out: Annotated[Path, typer.Option("--out", help="the folder for noise.json and allan.png")] = Path("out/noise"),
    no_star: Annotated[bool, typer.Option("--no-star", help="analyse the raw gyro only (no gyro minus "
                                          "star-derived rate)")] = False,
    diff_tau_min: Annotated[float | None, typer.Option("--diff-tau-min", help="smallest τ (s) fitted for gyro "
                                                       "minus star (default: 5 star intervals)")] = None,
):
    """Overlapping Allan deviation of the gyro and of gyro minus star-derived rate, with χ²
    intervals, and a weighted fit of quantisation, ARW, bias instability, RRW and rate ramp."""
    from orbcal.errors import DatasetError
    from orbcal.provenance import provenance
    from orbcal.report._plot import png_bytes
    from orbcal.report.figures_noise import fig_allan
    from orbcal.sensors.noise_dataset import TERM_KEYS, identify_noise, noise_report
    from orbcal.telemetry.reader import read_dataset

    if diff_tau_min is not None and not diff_tau_min > 0:
        raise DatasetError(f"--diff-tau-min: must be a number > 0 s, got {diff_tau_min}")
    with progress_bar(f"reading {dataset.name}") as update:  # bars on a terminal only (as calibrate)
        ds = read_dataset(dataset, load_truth=False, progress=update)
    try:
        result = identify_noise(ds, diff_tau_min=diff_tau_min, use_star=not no_star, progress=progress_bar)
    except DatasetError as e:
        raise DatasetError(f"{dataset}: {e}") from None
    doc = {**provenance(command="noise", dataset=str(dataset)), **noise_report(result)}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "noise.json").write_text(json.dumps(doc, indent=2, allow_nan=False))
    (out / "allan.png").write_bytes(png_bytes(fig_allan(result, title=f"orbcal noise: {dataset}")))
    for w in ds.warnings:
        console.print(f"warning: {w}", markup=False)
    for name, why in result.skipped.items():
        console.print(f"note: {name.replace('_', ' ')} not analysed: {why}", markup=False)
    comb = doc["sources"][result.selected]["combined"]
    parts = []
    for key in ("N", "B", "K"):
        name, _, unit, _ = TERM_KEYS[key]
        t = comb[name]["datasheet"]
        parts.append(f"{name} {t['value']:.4g} ± {t['sigma']:.2g} {unit}" if t["value"] is not None
                     else f"{name} < {t['upper_bound']:.3g} {unit}")
    console.print(f"noise from {result.selected.replace('_', ' ')}: {'; '.join(parts)}", markup=False)
    console.print(f"wrote {out / 'noise.json'} and {out / 'allan.png'}", markup=False)
