"""``orbcal simulate``: a scenario (file or built-in) to a telemetry dataset with truth."""

import math
import time
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from orbcal.cli._common import console, guarded, progress_bar
from orbcal.errors import OrbcalInputError

__all__ = ["simulate_command"]


class Format(StrEnum):
    csv = "csv"
    parquet = "parquet"


@guarded
def simulate_command(
    scenario: Annotated[str, typer.Argument(help="a scenario .toml file or a built-in name (paper, fog)")],
    out: Annotated[Path, typer.Option("--out", help="the dataset folder to write")],
    fmt: Annotated[Format, typer.Option("--format", help="file format of the tables")] = Format.csv,
    seed: Annotated[int | None, typer.Option(help="noise seed (default: the scenario's)")] = None,
    duration: Annotated[float | None, typer.Option(help="s; repeat the manoeuvre sequence until then")] = None,
):
    """Simulate the satellite and write the contract's dataset (gyro, star, meta, truth)."""
    from orbcal.scenario import build_params, load_scenario
    from orbcal.sim.output import write_simulation
    from orbcal.sim.simulator import simulate

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise OrbcalInputError(f"--duration: must be a finite number > 0 s, got {duration}")
    params = build_params(load_scenario(scenario))
    t0 = time.perf_counter()
    with progress_bar("simulating") as update:
        result = simulate(params, seed=seed, duration=duration, progress=update)
    t1 = time.perf_counter()
    write_simulation(result, out, fmt=fmt.value)
    t2 = time.perf_counter()
    valid = int(result.star_valid.sum())
    console.print(f"simulated {params.scenario.name!r} (seed {result.seed}): {result.t_gyro[-1]:.0f} s, "
                  f"{len(result.t_gyro)} gyro samples at {params.gyro_hz:g} Hz, "
                  f"{len(result.t_star)} star samples at {params.star_hz:g} Hz ({valid} valid) "
                  f"in {t1 - t0:.2f} s; wrote {out} ({fmt.value}) in {t2 - t1:.2f} s")
