"""``orbcal plan`` in-process (a local typer app registering the command) and once as a real
subprocess: the files it writes, --evaluate, --optimise, and bad input."""

import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from orbcal.cli.plan import plan_command
from orbcal.planning import PlanSettings, calibration_sequence
from orbcal.planning.evaluate import evaluate_plan
from orbcal.scenario import build_params, load_scenario, manoeuvre_list, scenario_from_dict
from orbcal.sim.simulator import simulate

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
app.command("plan")(plan_command)


@app.callback()
def _root():
    """orbcal (test app)."""


runner = CliRunner()


def _plan(*args):
    return runner.invoke(app, ["plan", *args])


def test_the_fragment_merges_into_the_scenario_and_simulates(tmp_path):
    out = tmp_path / "plan.toml"
    res = _plan("--out", str(out), "--hold-s", "20", "--initial-hold-s", "30")
    assert res.exit_code == 0, res.output
    assert "predicted 1σ" in res.output and "Pittelkau" in res.output
    doc = tomllib.loads(out.read_text())
    assert set(doc) == {"calibration_plan", "manoeuvres"}
    assert doc["calibration_plan"]["duration_s"] == pytest.approx(
        calibration_sequence(build_params(load_scenario("paper")),
                             PlanSettings(hold_s=20.0, initial_hold_s=30.0)).duration_s)
    # merge: the scenario with its [[manoeuvres]] replaced by the fragment's
    base = load_scenario("paper").model_dump(exclude_unset=True, exclude_none=True)
    base["manoeuvres"] = doc["manoeuvres"]
    params = build_params(scenario_from_dict(base))
    r = simulate(params, duration=60.0, seed=1)  # the initial hold and the start of the first turn
    assert r.t_gyro[-1] == pytest.approx(60.0)
    assert np.abs(r.omega_B[r.t_gyro < 25.0]).max() < 1e-4  # holding
    assert r.omega_B[-1, 0] > 0.02  # turning about +x


def test_full_writes_a_complete_scenario_that_simulate_runs(tmp_path):
    out = tmp_path / "full.toml"
    res = _plan("--out", str(out), "--full", "--rate-deg-s", "1.5")
    assert res.exit_code == 0, res.output
    sc = load_scenario(out)
    paper = load_scenario("paper")
    assert sc.gyro == paper.gyro and sc.star_tracker == paper.star_tracker and sc.wheels == paper.wheels
    assert sc.simulation.duration_s is None
    assert sc.calibration_plan["rates_deg_s"] == [1.5, 1.5, 1.5]
    assert len(sc.manoeuvres) == 7
    r = simulate(build_params(sc), duration=20.0)
    assert r.t_gyro[-1] == pytest.approx(20.0)


def test_evaluate_prints_the_bound_of_a_plan_and_writes_it_as_json(tmp_path):
    out = tmp_path / "plan.toml"
    assert _plan("--out", str(out)).exit_code == 0
    js = tmp_path / "bound.json"
    res = _plan("--evaluate", str(out), "--json", str(js))
    assert res.exit_code == 0, res.output
    for word in ("bias °/h", "bias rad/s", "δK ppm", "″", "predicted lost to the Sun/Earth"):
        assert word in res.output  # outages counted by default: the σ of what will be flown
    doc = json.loads(js.read_text())
    params = build_params(load_scenario("paper"))
    ev = evaluate_plan(manoeuvre_list(load_scenario(out)), params, outages=True)
    assert doc["duration_s"] == pytest.approx(ev["duration_s"])
    assert np.allclose(doc["sigma_scale_ppm"], ev["sigma_scale_ppm"])
    assert doc["sensors"] == "scenario paper"
    ideal = _plan("--evaluate", str(out), "--no-outages", "--json", str(tmp_path / "ideal.json"))
    assert "exclusion outages are ignored" in ideal.output  # every sample a fix, said
    ideal_doc = json.loads((tmp_path / "ideal.json").read_text())
    assert ideal_doc["outages_included"] is False and doc["outages_included"] is True
    assert np.all(np.asarray(ideal_doc["sigma_scale_ppm"]) <= np.asarray(doc["sigma_scale_ppm"]) * (1 + 1e-9))


def test_evaluate_a_full_scenario_uses_its_own_sensors_unless_told(tmp_path):
    res = _plan("--evaluate", "fog", "--json", str(tmp_path / "fog.json"))
    assert res.exit_code == 0, res.output
    fog = json.loads((tmp_path / "fog.json").read_text())
    res = _plan("--evaluate", "fog", "--scenario", "paper", "--json", str(tmp_path / "paper.json"))
    mems = json.loads((tmp_path / "paper.json").read_text())
    # the same manoeuvres; the fibre-optic gyro's bound is far smaller (references.md: ~1.5 ppm)
    assert fog["duration_s"] == mems["duration_s"]
    assert max(fog["sigma_scale_ppm"]) < 0.1 * min(mems["sigma_scale_ppm"])


def test_a_plan_without_the_boresight_turn_is_flagged(tmp_path):
    res = _plan("--out", str(tmp_path / "p.toml"), "--no-boresight-turn")
    assert res.exit_code == 0, res.output
    assert "not determined by this plan" in res.output and "δK_z" in res.output
    assert "column z of M is not determined" in res.output
    doc = tomllib.loads((tmp_path / "p.toml").read_text())
    assert sorted(doc["calibration_plan"]["not_determined"]) == sorted(["δK_z", "δΨ_xz", "δΨ_yz"])
    assert doc["calibration_plan"]["predicted_sigma"]["scale_factor_ppm"][2] == "not determined"


def test_optimise_writes_the_plan_that_meets_the_requirement(tmp_path):
    out = tmp_path / "opt.toml"
    res = _plan("--optimise", "--require-bias", "0.3", "--require-scale", "70", "--require-mis", "15",
                "--min-hold-s", "100", "--out", str(out))
    assert res.exit_code == 0, res.output
    assert "shortest plan meeting the requirement" in res.output
    info = tomllib.loads(out.read_text())["calibration_plan"]
    assert info["hold_s"] >= 100.0
    assert info["requirement"] == {"bias_deg_h": 0.3, "scale_factor_ppm": 70.0, "misalignment_arcsec": 15.0}
    assert max(info["predicted_sigma"]["scale_factor_ppm"]) <= 70.0


def test_optimise_an_infeasible_requirement_exits_2_with_one_line(tmp_path):
    out = tmp_path / "opt.toml"
    res = _plan("--optimise", "--require-scale", "1", "--out", str(out))
    assert res.exit_code == 2
    err = [ln for ln in res.output.splitlines() if ln.startswith("orbcal: error:")]
    assert len(err) == 1 and "no plan on the grid meets the requirement" in err[0]
    assert "best plan found" in res.output
    assert not out.exists()


@pytest.mark.parametrize("args, words", [
    (["--boresight-B", "1,2"], "--boresight-B"),
    (["--boresight-B", "0,0,0"], "--boresight-B"),
    (["--evaluate", "missing.toml"], "missing.toml"),
    (["--repeat", "0"], "--repeat"),
    (["--require-bias", "1"], "--optimise"),
    (["--optimise"], "--require"),
    (["--scenario", "nope"], "nope"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, args, words):
    res = _plan("--out", str(tmp_path / "x.toml"), *args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("orbcal: error:") and words in lines[0]


def test_as_a_real_subprocess(tmp_path):
    code = ("import sys, typer; from orbcal.cli.plan import plan_command; app = typer.Typer(); "
            "app.command()(plan_command); sys.argv = ['orbcal-plan'] + sys.argv[1:]; app()")
    out = tmp_path / "plan.toml"
    p = subprocess.run([sys.executable, "-c", code, "--out", str(out)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "wrote" in p.stdout and load_scenario(out).manoeuvres
