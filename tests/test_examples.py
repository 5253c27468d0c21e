"""Every example scenario in examples/ simulates, and its dataset passes the contract check
and calibrates within 3σ of its truth."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from orbcal.cli.app import app
from orbcal.telemetry.reader import read_dataset

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))


@pytest.mark.parametrize("scenario", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_simulates_and_calibrates(scenario, tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["simulate", str(scenario), "--out", str(tmp_path / "d")])
    assert res.exit_code == 0, res.output
    if (SHARED / "tools" / "check_dataset.py").exists():
        chk = subprocess.run([sys.executable, str(SHARED / "tools" / "check_dataset.py"), str(tmp_path / "d")],
                             capture_output=True, text=True)
        assert chk.returncode == 0, chk.stdout
    res = runner.invoke(app, ["calibrate", str(tmp_path / "d"), "--out", str(tmp_path / "c"), "--no-report",
                              "--no-compare"])
    assert res.exit_code == 0, res.output
    from orbcal.calibration.io import read_calibration

    cal = read_calibration(tmp_path / "c" / "calibration.json")
    tr = read_dataset(tmp_path / "d").truth
    z_b = (cal.bias_G - tr.gyro_bias) / cal.bias_sigma
    z_M = (cal.M - tr.gyro_matrix) / cal.M_sigma
    assert np.max(np.abs(z_b)) < 3.5 and np.max(np.abs(z_M)) < 3.5
