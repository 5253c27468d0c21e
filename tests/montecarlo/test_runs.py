"""One run: a pure function of (campaign, index); its rows, NEES and failures."""

import math
import tomllib

import numpy as np
import pytest
from scipy.stats import kstest

from orbcal.attitude import dcm_from_quat, quat_exp
from orbcal.calibration.result import CalibrationResult
from orbcal.montecarlo import COLUMNS, campaign_spec, run_one, run_seed
from orbcal.montecarlo.runs import parameter_errors
from orbcal.scenario import scenario_from_dict
from orbcal.telemetry.dataset import Truth

from .conftest import DURATION, SCENARIO


def test_run_seed_is_the_spawned_child():
    children = np.random.SeedSequence(11).spawn(7)
    for i in (0, 3, 6):
        assert run_seed(11, i) == int(children[i].generate_state(1, np.uint64)[0] >> np.uint64(1))
    assert len({run_seed(11, i) for i in range(100)}) == 100
    assert all(0 <= run_seed(11, i) < 2**63 for i in range(100))


def _same(a, b):
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def test_a_run_is_a_pure_function_of_campaign_and_index(spec, warm):
    a, b = run_one(spec, 1), run_one(spec, 1)
    assert [tuple(r) for r in a] == [COLUMNS] * 2
    assert [r["method"] for r in a] == ["batch", "ekf"]
    for ra, rb in zip(a, b, strict=True):
        assert all(_same(ra[c], rb[c]) for c in COLUMNS if c != "wall_s")
        assert ra["status"] == "ok" and ra["seed"] == run_seed(11, 1)
    # another run draws another satellite
    c = run_one(spec, 2)
    assert c[0]["err_b_x"] != a[0]["err_b_x"]
    # the row of run 0 is the warm-up's
    assert all(_same(warm[0][k], run_one(spec, 0)[0][k]) for k in COLUMNS if k != "wall_s")


def test_nees_and_sigma_against_the_matrix_space_oracle():
    """Errors drawn from the stated covariance of [b, vec M] with a tilted mounting: the
    (b, δK, δΨ) NEES equals the [b, vec M] one and is χ²(12); σ equal the result's own."""
    rng = np.random.default_rng(5)
    C_GS = dcm_from_quat(quat_exp(np.array([0.3, -0.2, 0.5])))
    A = rng.standard_normal((12, 12)) * np.r_[[1e-6] * 3, [1e-4] * 9]
    P = A @ A.T + np.diag(np.r_[[1e-13] * 3, [1e-9] * 9])
    L = np.linalg.cholesky(P)
    M_true = (np.eye(3) + np.array([[-2e-3, 1e-3, 0], [0, 3e-3, -1e-3], [2e-3, 0, 1e-3]])) @ C_GS
    b_true = np.array([1e-4, -2e-4, 5e-5])
    E_true = M_true @ C_GS.T - np.eye(3)
    truth = Truth(gyro_bias=b_true, gyro_matrix=M_true, scale_factor_error=-np.diag(E_true),
                  misalignment=E_true - np.diag(np.diag(E_true)), q_BS_actual=np.array([1.0, 0, 0, 0]))
    nees = []
    for _ in range(400):
        e = L @ rng.standard_normal(12)
        r = CalibrationResult("x", b_true + e[:3], M_true + e[3:].reshape(3, 3), P, C_GS)
        err, sigma, n = parameter_errors(r, truth)
        oracle = float(e @ np.linalg.solve(P, e))
        assert n == pytest.approx(oracle, rel=1e-7)
        off = ~np.eye(3, dtype=bool)
        assert np.allclose(sigma, np.r_[r.bias_sigma, r.scale_factor_error_sigma, r.misalignment_sigma[off]],
                           rtol=1e-10)
        assert np.allclose(err, np.r_[r.bias_G - b_true, r.scale_factor_error - truth.scale_factor_error,
                                      (r.misalignment - truth.misalignment)[off]], rtol=0, atol=1e-15)
        nees.append(n)
    assert kstest(nees, "chi2", args=(12,)).pvalue > 1e-3


def _spec(extra, methods=("batch", "ekf")):
    data = tomllib.loads(SCENARIO)
    data["dispersions"] = extra
    return campaign_spec(scenario_from_dict(data), seed=3, methods=list(methods), duration=DURATION)


def test_a_failing_run_is_a_row_with_its_reason(warm):
    spec = _spec({"gyro.arw_deg_per_sqrt_h": {"normal": [0.0, 0.2]}})
    rows = [r for i in range(6) for r in run_one(spec, i)]
    bad = [r for r in rows if r["status"] != "ok"]
    good = [r for r in rows if r["status"] == "ok"]
    assert bad and good
    for r in bad:
        assert r["status"].startswith("ScenarioError: run ") and "gyro.arw_deg_per_sqrt_h" in r["status"]
        assert "\n" not in r["status"]
        assert math.isnan(r["nees"]) and math.isnan(r["err_b_x"]) and math.isnan(r["sigma_dPsi_zy"])
    assert all(math.isfinite(r["nees"]) for r in good)


def test_a_failing_method_fails_its_row_only(warm, monkeypatch):
    import orbcal.montecarlo.runs as runs

    real = runs.calibrate_dataset

    def flaky(ds, method):
        if method == "ekf":
            raise RuntimeError("boom\nsecond line")
        return real(ds, method)

    monkeypatch.setattr(runs, "calibrate_dataset", flaky)
    rows = run_one(_spec({}), 0)
    assert [r["status"] for r in rows] == ["ok", "RuntimeError: boom"]


def test_closed_loop_rows_carry_the_pointing_gain(warm):
    from orbcal.montecarlo.runs import simulate_run
    from orbcal.montecarlo.store import runs_schema
    from orbcal.sim.closed_loop import run_closed_loop

    data = tomllib.loads(SCENARIO)
    spec = campaign_spec(scenario_from_dict(data), seed=3, methods=["batch"], duration=DURATION, closed_loop=True)
    (row,) = run_one(spec, 0)
    assert tuple(row) == COLUMNS + ("pointing_gain",) == tuple(runs_schema(True).names)
    # the demo's experiment, flown with this run's calibration: uncompensated / compensated RMS
    _, _, params, noise_seed, ds = simulate_run(spec, 0)
    from orbcal.montecarlo.runs import calibrate_dataset

    cl, _ = run_closed_loop(params, calibrate_dataset(ds, "batch"), seed=noise_seed)
    ratio = cl["uncompensated"]["pointing_error_rms_rad"] / cl["compensated"]["pointing_error_rms_rad"]
    assert row["pointing_gain"] == ratio and ratio > 0


def test_part_files_are_whole_or_absent(tmp_path):
    from orbcal.montecarlo.store import read_runs, remove_temporaries, write_part

    rows = [{c: (0 if c in ("run", "seed") else "ok" if c == "status" else "batch" if c == "method" else 0.5)
             for c in COLUMNS}]
    d = tmp_path / "runs.parquet"
    write_part(d, rows, False)
    (d / ".part-0-x.parquet.tmp").write_bytes(b"PAR1 half a file")  # a writer killed mid-write
    assert read_runs(d).num_rows == 1
    assert remove_temporaries(d) == 1 and not list(d.glob(".*"))
    write_part(d, rows, False)  # the same run twice (parts copied together by hand): counted once
    assert read_runs(d).num_rows == 1


def test_a_campaign_of_a_gyro_unit_is_refused_up_front():
    """A unit of single-axis gyros (``gyro.axes_B``): runs.parquet holds a triad's 12 parameters, so
    every run's row was a failure reason (a broadcast ValueError) after hours of simulation; the
    campaign is now refused before any run, naming the key (exit 2 on the command line)."""
    from orbcal.errors import OrbcalInputError
    from orbcal.scenario import load_scenario

    with pytest.raises(OrbcalInputError, match=r"gyro\.axes_B") as err:
        campaign_spec(load_scenario("redundant"), seed=1, methods=["batch"])
    assert "\n" not in str(err.value) and "orbcal calibrate DATASET DATASET" in str(err.value)
