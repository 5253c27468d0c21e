"""Shared helpers of the ``orbcal import`` tests: a simulated dataset, mappings as text,
and reading an imported folder back."""

import json
from pathlib import Path

import numpy as np
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
from typer.testing import CliRunner

from orbcal.cli.app import app

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared"
GRACEFO = SHARED / "data" / "gracefo_sample"
runner = CliRunner()


def simulated(output: str = "rate", duration: float = 60.0, seed: int = 7):
    """A short run of the built-in ``paper`` scenario (rate or increment gyro)."""
    from orbcal.scenario import build_params, load_scenario
    from orbcal.sim.simulator import simulate

    sc = load_scenario("paper")
    if output != sc.gyro.output:
        sc = sc.model_copy(update={"gyro": sc.gyro.model_copy(update={"output": output})})
    return simulate(build_params(sc), seed=seed, duration=duration)


def run_import(mapping: Path, out: Path, *extra: str):
    """``orbcal import`` in-process; -> the CliRunner result."""
    return runner.invoke(app, ["import", str(mapping), "--out", str(out), *extra])


def read_out(folder: Path) -> tuple[dict, dict, dict]:
    """(gyro columns, star columns, meta) of an imported folder, as numpy arrays."""
    def table(kind):
        for suffix, read in ((".parquet", pq.read_table), (".csv", pa_csv.read_csv)):
            p = folder / f"{kind}{suffix}"
            if p.exists():
                t = read(p)
                return {n: t.column(n).to_numpy() for n in t.column_names}
        raise FileNotFoundError(kind)
    return table("gyro"), table("star"), json.loads((folder / "meta.json").read_text())


def write_text(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def one_line_error(res) -> str:
    """The single stderr line of an exit-2 run (asserts there is exactly one, no traceback)."""
    out = res.output.strip()
    assert res.exit_code == 2, (res.exit_code, out)
    assert "Traceback" not in out and len(out.splitlines()) == 1, out
    return out


VALUE_KEYS = ("gyro_bias", "gyro_matrix", "scale_factor_error", "misalignment")


def calibration_difference(a: dict, b: dict) -> tuple[float, float]:
    """How far two ``calibration.json`` documents (or ``CalibrationResult.to_contract()``) are apart.

    Returns
    -------
    (float, float)
        The largest ``|a − b| / σ_a`` over every value of :data:`VALUE_KEYS` (σ the document's
        own 1σ; where ``σ_a = 0`` the values must be equal, else inf), and the largest
        ``|σ_a − σ_b| / σ_a`` (relative; σ = 0 on both sides counts 0).
    """
    est, sig = 0.0, 0.0
    for key in VALUE_KEYS:
        va, vb = np.asarray(a[key], float), np.asarray(b[key], float)
        sa, sb = np.asarray(a[f"{key}_sigma"], float), np.asarray(b[f"{key}_sigma"], float)
        assert va.shape == vb.shape == sa.shape == sb.shape, key
        d = np.abs(va - vb)
        pos = sa > 0
        if np.any(d[~pos] > 0) or np.any(sb[~pos] > 0):
            return np.inf, np.inf
        if pos.any():
            est = max(est, float(np.max(d[pos] / sa[pos])))
            sig = max(sig, float(np.max(np.abs(sa[pos] - sb[pos]) / sa[pos])))
    return est, sig
