"""``orbcal simulate`` end to end: files, determinism, the contract check, bad scenarios."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from orbcal.cli.app import app

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
SHORT = """
name = "short"
[simulation]
dt_s = 0.01
[gyro]
arw_deg_per_sqrt_h = 0.15
bias_rad_s = [1e-4, 2e-4, -1.5e-4]
scale_factor_error = [-0.005, -0.002, -0.004]
[star_tracker]
noise_cross_arcsec = 5.0
noise_boresight_arcsec = 40.0
[[manoeuvres]]
type = "hold"
duration_s = 20.0
[[manoeuvres]]
type = "rotate"
axis_B = [1.0, 0.0, 0.0]
angle_deg = 30.0
rate_deg_s = 2.0
accel_deg_s2 = 0.5
hold_after_s = 10.0
"""

runner = CliRunner()


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _builtin_text(name):
    from importlib import resources

    return (resources.files("orbcal.scenario") / "builtin" / f"{name}.toml").read_text()


def test_simulate_writes_the_contract_files(tmp_path):
    sc = _write(tmp_path, SHORT)
    res = runner.invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "d"), "--seed", "4"])
    assert res.exit_code == 0, res.output
    names = {p.name for p in (tmp_path / "d").iterdir()}
    assert {"gyro.csv", "star.csv", "meta.json", "truth.json", "truth.csv", "run.json", "scenario.json"} <= names
    truth = json.loads((tmp_path / "d" / "truth.json").read_text())
    assert truth["method"] == "truth" and len(truth["q_BS_actual"]) == 4
    run = json.loads((tmp_path / "d" / "run.json").read_text())
    assert run["seed"] == 4 and run["orbcal_version"]


def test_same_scenario_and_seed_give_identical_files(tmp_path):
    sc = _write(tmp_path, SHORT)
    for name in ("a", "b"):
        args = ["simulate", str(sc), "--out", str(tmp_path / name), "--format", "parquet"]
        assert runner.invoke(app, args).exit_code == 0
    for f in ("gyro.parquet", "star.parquet", "truth.parquet", "truth.json", "meta.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_duration_repeats_the_sequence(tmp_path):
    sc = _write(tmp_path, SHORT)
    res = runner.invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "d"), "--duration", "200"])
    assert res.exit_code == 0, res.output
    t = np.loadtxt(tmp_path / "d" / "gyro.csv", delimiter=",", skiprows=1, usecols=0)
    assert t[-1] == pytest.approx(200.0)


@pytest.mark.skipif(not (SHARED / "tools" / "check_dataset.py").exists(), reason="shared/tools absent")
@pytest.mark.parametrize("knowledge", ["truth", "kalman"])
def test_paper_dataset_passes_the_independent_contract_check(tmp_path, knowledge):
    """With the onboard filter flying the satellite too (``control.knowledge``): the rows are
    the sensor models of the motion flown. (The shared tool checks a triad's dataset only.)"""
    sc = _write(tmp_path, _builtin_text("paper").replace('knowledge = "truth"', f'knowledge = "{knowledge}"'))
    res = runner.invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "d")])
    assert res.exit_code == 0, res.output
    out = subprocess.run([sys.executable, str(SHARED / "tools" / "check_dataset.py"), str(tmp_path / "d")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "conforms" in out.stdout


@pytest.mark.parametrize("patch, key", [
    ("[gyro]\nbogus = 1\n", "gyro.bogus"),
    ('[gyro]\narw_deg_per_sqrt_h = "high"\n', "gyro.arw_deg_per_sqrt_h"),
    ("[gyro]\narw_deg_per_sqrt_h = -1.0\n", "gyro.arw_deg_per_sqrt_h"),
    ("[gyro]\nrate_hz = 0.0\n", "gyro.rate_hz"),
    ("[star_tracker]\nnoise_cross_arcsec = -5.0\n", "star_tracker.noise_cross_arcsec"),
    ("[gyro]\nbias_rad_s = [1.0, 2.0]\n", "gyro.bias_rad_s"),
    ("[gyro]\nrate_hz = 7.0\n", "gyro.rate_hz"),
    ("[[manoeuvres]]\ntype = \"spin\"\n", "manoeuvres.0.type"),
    # inf passed the range checks and ended in an OverflowError or an endless loop (exit 1 or a hang)
    ("[[manoeuvres]]\ntype = \"hold\"\nduration_s = inf\n", "manoeuvres.0.duration_s"),
    ("[simulation]\nduration_s = inf\n[[manoeuvres]]\ntype = \"hold\"\nduration_s = 1.0\n", "simulation.duration_s"),
    ("[gyro]\narw_deg_per_sqrt_h = inf\n[[manoeuvres]]\ntype = \"hold\"\nduration_s = 1.0\n",
     "gyro.arw_deg_per_sqrt_h"),
    ("[gyro]\narw_deg_per_sqrt_h = 0.1\n", "nothing to simulate"),  # no manoeuvres: was a ValueError, exit 1
])
def test_bad_scenarios_exit_2_naming_the_key(tmp_path, patch, key):
    sc = _write(tmp_path, patch)
    res = runner.invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "d")])
    assert res.exit_code == 2
    msg = res.stderr.strip()
    assert key in msg and "\n" not in msg and "Traceback" not in msg


def test_not_toml_and_missing_file_exit_2(tmp_path):
    sc = _write(tmp_path, "this is [not toml")
    assert runner.invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "d")]).exit_code == 2
    assert runner.invoke(app, ["simulate", str(tmp_path / "none.toml"), "--out", str(tmp_path / "d")]).exit_code == 2
    assert runner.invoke(app, ["simulate", "no_such_builtin", "--out", str(tmp_path / "d")]).exit_code == 2
    assert runner.invoke(app, ["simulate", str(tmp_path), "--out", str(tmp_path / "d")]).exit_code == 2  # a folder


@pytest.mark.parametrize("duration", ["nan", "inf", "0"])
def test_duration_not_finite_and_positive_exits_2(tmp_path, duration):
    # --duration nan passed "duration <= 0" and looped for ever repeating the manoeuvres
    res = runner.invoke(app, ["simulate", "paper", "--out", str(tmp_path / "d"), "--duration", duration])
    assert res.exit_code == 2 and "--duration" in res.stderr


def test_simulate_as_a_real_subprocess(tmp_path):
    sc = _write(tmp_path, SHORT)
    exe = Path(sys.executable).with_name("orbcal")
    out = subprocess.run([str(exe), "simulate", str(sc), "--out", str(tmp_path / "d")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "simulated 'short'" in out.stdout
    bad = subprocess.run([str(exe), "simulate", str(sc) + ".missing.toml", "--out", str(tmp_path / "e")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def test_an_out_path_that_cannot_be_written_exits_2(tmp_path):
    # --out naming a file: was FileExistsError, exit 1 ("internal error")
    (tmp_path / "f").write_text("")
    for out in (tmp_path / "f", tmp_path / "f" / "d"):
        res = runner.invoke(app, ["simulate", "paper", "--out", str(out), "--duration", "10"])
        assert res.exit_code == 2, res.output
        msg = res.stderr.strip()
        assert str(tmp_path / "f") in msg and "\n" not in msg and "Traceback" not in msg


def test_a_duration_beyond_memory_is_bad_input(tmp_path):
    res = runner.invoke(app, ["simulate", "paper", "--out", str(tmp_path / "d"), "--duration", "1e12"])
    assert res.exit_code == 2 and "GB in memory" in res.stderr
