"""calibrate_many on gyro units: per-gyro trend columns (every unit dataset failed before with a
broadcast ValueError: the trend took the triad's 12 parameters of every result)."""

import json

import numpy as np
import pyarrow.parquet as pq

from orbcal.montecarlo import PARAMETERS, calibrate_many
from orbcal.scenario import build_params, load_scenario
from orbcal.sim.output import write_simulation
from orbcal.sim.simulator import simulate


def test_a_fleet_of_units_and_a_triad_gets_one_trend(tmp_path):
    paths = []
    for name, scenario, seed in (("unit_a", "redundant", 1), ("unit_b", "redundant", 2), ("triad", "paper", 1)):
        res = simulate(build_params(load_scenario(scenario)), seed=seed, duration=600.0)
        paths.append(write_simulation(res, tmp_path / "data" / name))
    out = tmp_path / "fleet"
    res = calibrate_many(paths, out, workers=1, method="batch")
    assert res.failed == []
    t = pq.read_table(out / "trend.parquet")
    rows = {r["dataset"]: r for r in t.to_pylist()}
    for name in ("unit_a", "unit_b"):
        doc = json.loads((out / name / "calibration.json").read_text())
        r = rows[name]
        assert [r[f"b_{i}"] for i in range(1, 5)] == doc["gyro_bias"]
        assert [r[f"sigma_dk_{i}"] for i in range(1, 5)] == doc["scale_factor_error_sigma"]
        assert [[r[f"axis_{i}_u"], r[f"axis_{i}_v"]] for i in range(1, 5)] == doc["axis_error"]
        assert [r[f"alpha_2_{c}"] for c in "xyz"] == doc["star_heads"]["2"]["relative_alignment_error"]
        assert all(np.isnan(r[p]) for p in PARAMETERS)  # a unit has no triad δK, δΨ
    tri = json.loads((out / "triad" / "calibration.json").read_text())
    assert [rows["triad"][p] for p in ("b_x", "b_y", "b_z")] == tri["gyro_bias"]
    assert np.isnan(rows["triad"]["b_1"])  # and a triad no per-gyro columns
    assert (out / "trend.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
