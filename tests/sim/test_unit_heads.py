"""Simulated N-gyro units, several tracker heads and the tracker latency (contract v2).

The proof, with the noise off, read back from the files the simulator writes: every channel
of every row is ``w_i = m_i · ω_S + b_i`` (``ω_S`` the true rate in the reference head's
actual frame, from truth.csv and truth.json) and every star row of head k is
``q_IB ⊗ q_BS_k_actual`` at its time tag minus the latency, to 1e-12."""

import json
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pyarrow.csv as pa_csv
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from orbcal.calibration.gyro_unit import per_gyro_errors
from orbcal.cli.app import app
from orbcal.errors import ScenarioError
from orbcal.guidance.segments import build_segments
from orbcal.scenario import build_params, load_scenario, scenario_from_dict
from orbcal.scenario.builder import manoeuvre_list
from orbcal.sim.output import write_simulation
from orbcal.sim.simulator import simulate
from orbcal.telemetry.reader import read_dataset

ROOT = Path(__file__).resolve().parents[2]
SIX = ROOT / "examples" / "units" / "six_gyro.toml"


def _builtin(name):
    return tomllib.loads((resources.files("orbcal.scenario") / "builtin" / f"{name}.toml").read_bytes().decode())


def _quiet(d):
    """The noise off: no white noise, bias wander, star noise or outliers."""
    g, st = d["gyro"], d["star_tracker"]
    for k in ("arw_deg_per_sqrt_h", "rrw_deg_per_h_per_sqrt_h", "bias_instability_deg_per_h", "quantization_rad",
              "quantization_rad_s"):
        g.pop(k, None)
    for k in ("noise_cross_arcsec", "noise_boresight_arcsec", "outlier_probability"):
        st.pop(k, None)
    for h in st.get("heads", []):
        h.pop("noise_cross_arcsec", None)
        h.pop("noise_boresight_arcsec", None)
    return d


def _csv(path):
    t = pa_csv.read_csv(path)
    return {c: np.asarray(t.column(c).to_numpy(zero_copy_only=False), float) for c in t.column_names}


def _qmul(a, b):  # Hamilton, scalar first (written out here: the oracle is independent of orbcal)
    a0, a1, a2, a3 = a.T
    b0, b1, b2, b3 = b.T
    return np.stack([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                     a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0], axis=-1)


def _proof(folder: Path, gyro_prefix="w"):
    """The contract's model, from the files alone; returns (gyro, star, truth json, meta json)."""
    truth, meta = (json.loads((folder / f).read_text()) for f in ("truth.json", "meta.json"))
    g, st, tr = _csv(folder / "gyro.csv"), _csv(folder / "star.csv"), _csv(folder / "truth.csv")
    M, b = np.array(truth["gyro_matrix"]), np.array(truth["gyro_bias"])
    n = len(b)
    assert np.array_equal(g["t"], tr["t"])
    names = ["wx", "wy", "wz"] if "wx" in g else [f"{gyro_prefix}{i + 1}" for i in range(n)]
    w = np.column_stack([g[c] for c in names])
    C_SB = Rotation.from_quat(truth["q_BS_actual"], scalar_first=True).inv().as_matrix()
    w_S = np.column_stack([tr["wx"], tr["wy"], tr["wz"]]) @ C_SB.T
    if gyro_prefix == "w":
        expect = w_S @ M.T + b
        ok = np.isfinite(w)
        assert np.max(np.abs((w - expect)[ok])) < 1e-12
    # star rows: q_IB at tag − latency, times the head's actual mounting
    lat = truth.get("star_latency_s", 0.0)
    q_IB = np.column_stack([tr[f"q{i}"] for i in range(4)])
    heads = st.get("head", np.zeros(len(st["t"])))
    for h in np.unique(heads):
        rows = (heads == h) & (st["valid"] == 1)
        q_BS = truth["star_heads"][str(int(h))]["q_BS_actual"] if "star_heads" in truth else truth["q_BS_actual"]
        k = np.rint((st["t"][rows] - lat) / 0.1).astype(int)  # the truth row of each measurement instant
        assert np.max(np.abs(tr["t"][k] - (st["t"][rows] - lat))) < 1e-9
        q = _qmul(q_IB[k], np.tile(q_BS, (len(k), 1)))
        q_meas = np.column_stack([st[f"q{i}"] for i in range(4)])[rows]
        assert np.max(np.abs(q_meas - q)) < 1e-12
    return g, st, truth, meta


@pytest.mark.parametrize("knowledge", ["truth", "sensors", "kalman"])
def test_redundant_noise_off_every_row_is_the_model(tmp_path, knowledge):
    """Also with the onboard software in the loop (it sees the failed channel's NaN): the
    written rows are the sensor models of whatever motion the loop flew."""
    d = _quiet(_builtin("redundant"))
    d["gyro"]["failure_time_s"] = {2: 60.0}
    d["simulation"]["duration_s"] = 150.0
    d["control"]["knowledge"] = knowledge
    res = simulate(build_params(scenario_from_dict(d)), seed=4)
    folder = write_simulation(res, tmp_path / "d")
    g, st, truth, meta = _proof(folder)
    # gyro 2 fails at 60 s: NaN and valid2 = 0 after it, the other channels go on
    after = g["t"] > 60.0
    assert np.isnan(g["w2"][after]).all() and np.isfinite(g["w2"][~after]).all()
    np.testing.assert_array_equal(g["valid2"], (~after).astype(float))
    assert np.isfinite(np.column_stack([g["w1"], g["w3"], g["w4"]])).all() and "valid1" not in g
    # two heads at every instant, tags 50 ms after the measurement instants
    assert set(np.unique(st["head"])) == {1.0, 2.0}
    np.testing.assert_allclose(st["t"][::2], np.arange(len(st["t"]) // 2) * 0.2 + 0.05, rtol=0, atol=1e-12)
    assert truth["star_latency_s"] == meta["star_latency_s"] == 0.05 and "misalignment" not in truth
    # the read dataset: every head, the failed channel masked, S = head 1's frame
    ds = read_dataset(folder)
    assert ds.n_gyros == 4 and ds.reference_head == 1 and ds.star.heads == (1, 2)
    assert not ds.gyro.channel_ok[after, 1].any() and ds.gyro.channel_ok[:, [0, 2, 3]].all()
    np.testing.assert_allclose(ds.star.t[::2], np.arange(len(ds.star.t) // 2) * 0.2, rtol=0, atol=1e-12)
    dk, ae = per_gyro_errors(np.array(truth["gyro_matrix"]), ds.nominal_M)
    np.testing.assert_allclose(dk, truth["scale_factor_error"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(ae, truth["axis_error"], rtol=0, atol=1e-15)
    # the configured errors, up to the reference head's mounting error (3e-4 rad) and second order
    np.testing.assert_allclose(dk, d["gyro"]["scale_factor_error"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(ae, d["gyro"]["axis_error_rad"], rtol=0, atol=4e-4)
    # head 2's relative alignment error, from the mounting errors with scipy
    r1 = Rotation.from_quat(d["star_tracker"]["heads"][0]["q_BS"], scalar_first=True)
    r2 = Rotation.from_quat(d["star_tracker"]["heads"][1]["q_BS"], scalar_first=True)
    e1, e2 = (Rotation.from_rotvec(h["mounting_error_rad"]) for h in d["star_tracker"]["heads"])
    expect = ((r1.inv() * r2).inv() * ((r1 * e1).inv() * (r2 * e2))).as_rotvec()
    np.testing.assert_allclose(truth["star_heads"]["2"]["relative_alignment_error"], expect, rtol=0, atol=1e-12)
    # the dataset in memory is the dataset read from the files
    mem = res.to_dataset()
    np.testing.assert_array_equal(mem.gyro.omega_G, ds.gyro.omega_G)
    np.testing.assert_array_equal(mem.gyro.channel_ok, ds.gyro.channel_ok)
    for f in ("t", "q_IS", "head"):
        np.testing.assert_array_equal(getattr(mem.star, f), getattr(ds.star, f))
    np.testing.assert_array_equal(mem.nominal_M, ds.nominal_M)
    assert mem.star_heads.keys() == ds.star_heads.keys() and mem.truth.star_latency_s == ds.truth.star_latency_s


def test_redundant_builtin_as_briefed():
    p = build_params(load_scenario("redundant"))
    A = p.axes_B
    assert A.shape == (4, 3)
    np.testing.assert_allclose(np.degrees(np.arccos(A[:, 2])), 54.74, atol=1e-9)  # half-angle about body z
    b1, b2 = (Rotation.from_quat(q, scalar_first=True).apply([0, 0, 1]) for q in p.q_BS_heads)
    assert np.degrees(np.arccos(b1 @ b2)) == pytest.approx(90.0, abs=1e-9)
    assert p.latency_s == 0.05 and p.head_ids == (1, 2)
    # gyro 2 fails half-way through the sequence (its length is the manoeuvre list's: others edit it)
    t_end = build_segments(manoeuvre_list(p.scenario), p.q_IB0).t_end
    assert np.isfinite(p.failure_time).sum() == 1 and np.isfinite(p.failure_time[1])
    assert np.nanmin(p.failure_time) == pytest.approx(t_end / 2, abs=1)


def test_six_gyro_example_runs_and_reads(tmp_path):
    res = CliRunner().invoke(app, ["simulate", str(SIX), "--out", str(tmp_path / "d"), "--duration", "120"])
    assert res.exit_code == 0, res.output
    ds = read_dataset(tmp_path / "d")
    assert ds.n_gyros == 6 and ds.gyro.kind == "increment" and ds.gyro.channel_ok is None
    assert (tmp_path / "d" / "gyro.csv").read_text().splitlines()[0] == "t,dth1,dth2,dth3,dth4,dth5,dth6"
    np.testing.assert_array_equal(ds.spec.gyro_arw, build_params(load_scenario(SIX)).arw)
    assert ds.truth.axis_error.shape == (6, 2) and ds.star_latency_s == 0.1


def test_six_gyro_noise_off_rates_and_increments(tmp_path):
    d = _quiet(tomllib.loads(SIX.read_text()))
    d["simulation"]["duration_s"] = 150.0
    d["gyro"]["output"] = "rate"
    _proof(write_simulation(simulate(build_params(scenario_from_dict(d))), tmp_path / "rate"))
    d["gyro"]["output"] = "increment"
    g, _, truth, _ = _proof(write_simulation(simulate(build_params(scenario_from_dict(d))), tmp_path / "inc"),
                            gyro_prefix="dth")
    # each gyro integrates its own axis: an increment is the trapezoid of the model's rates over
    # its interval, to the 0.1 s trapezoid's error (the dynamics step is 0.01 s)
    tr = _csv(tmp_path / "inc" / "truth.csv")
    C_SB = Rotation.from_quat(truth["q_BS_actual"], scalar_first=True).inv().as_matrix()
    w = np.column_stack([tr["wx"], tr["wy"], tr["wz"]]) @ C_SB.T @ np.array(truth["gyro_matrix"]).T \
        + np.array(truth["gyro_bias"])
    dth = np.column_stack([g[f"dth{i + 1}"] for i in range(6)])
    trap = 0.5 * (w[1:] + w[:-1]) * 0.1
    assert np.all(dth[0] == 0.0) and np.max(np.abs(dth[1:] - trap)) < 2e-6
    assert np.max(np.abs(dth[1:].sum(axis=0) - trap.sum(axis=0))) < 2e-6


def test_latency_on_a_triad(tmp_path):
    d = _quiet(_builtin("paper"))
    d["simulation"]["duration_s"] = 60.0
    d["star_tracker"]["latency_s"] = 0.03
    d["star_tracker"]["latency_stated_s"] = 0.0  # the user does not know it
    folder = write_simulation(simulate(build_params(scenario_from_dict(d))), tmp_path / "d")
    truth, meta = (json.loads((folder / f).read_text()) for f in ("truth.json", "meta.json"))
    assert meta["star_latency_s"] == 0.0 and truth["star_latency_s"] == 0.03 and "misalignment" in truth
    _proof(folder)
    ds = read_dataset(folder)
    assert ds.star.head is None and ds.star_heads == {} and ds.gyro_axes_B is None
    np.testing.assert_allclose(ds.star.t, np.arange(len(ds.star.t)) * 0.2 + 0.03, rtol=0, atol=1e-12)


@pytest.mark.parametrize("change, fragments", [
    (lambda d: d["gyro"].update(bias_rad_s=[0.0] * 3), ["key gyro", "bias_rad_s: expected 4 values"]),
    (lambda d: d["gyro"].update(misalignment_rad=[[0, 1e-3, 0], [0, 0, 0], [0, 0, 0]]),
     ["key gyro", "misalignment_rad", "axis_error_rad"]),
    (lambda d: d["gyro"].update(failure_time_s={5: 1.0}), ["failure_time_s: gyro 5 is not one of 1"]),
    (lambda d: d["gyro"].update(axis_error_rad=[[0.0, 0.0]] * 3), ["axis_error_rad: expected 4 rows"]),
    (lambda d: d["gyro"].update(arw_deg_per_sqrt_h=[0.1, 0.1]), ["arw_deg_per_sqrt_h"]),
    (lambda d: d["star_tracker"]["heads"][1].update(id=1), ["key star_tracker", "head id 1 is given twice"]),
    (lambda d: d["star_tracker"].update(latency_s=-0.1), ["key star_tracker.latency_s"]),
    (lambda d: d["star_tracker"]["heads"][0].update(fov=3), ["star_tracker.heads.0.fov", "unknown key"]),
])
def test_unit_and_head_keys_rejected_naming_the_key(change, fragments):
    d = _builtin("redundant")
    change(d)
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(d, "r.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("r.toml: key ")
    for f in fragments:
        assert f in msg, msg


def test_triad_keys_keep_their_rules():
    d = _builtin("paper")
    d["gyro"]["bias_rad_s"] = [0.0] * 4
    with pytest.raises(ScenarioError, match="bias_rad_s: expected 3 values .*N values need axes_B"):
        scenario_from_dict(d)
    d = _builtin("paper")
    d["gyro"]["failure_time_s"] = {1: 5.0}
    with pytest.raises(ScenarioError, match="failure_time_s: is for a unit of single-axis gyros"):
        scenario_from_dict(d)


JIT_SCRIPT = """
import json, sys
from orbcal.scenario import build_params, scenario_from_dict
from orbcal.sim.simulator import simulate
d = json.loads(sys.argv[1])
r = simulate(build_params(scenario_from_dict(d)), seed=2, knowledge="sensors")
print(json.dumps({"gyro": r.gyro[-3:].tolist(), "q": r.q_IS_heads[-2:].tolist(), "y": r.q_IB[-1].tolist(),
                  "est": r.q_IB_est[-1].tolist()}))
"""


@pytest.mark.parametrize("output", ["rate", "increment"])
def test_unit_and_heads_same_with_and_without_the_jit(output):
    import os
    import subprocess
    import sys

    d = {"gyro": {"axes_B": [[1, 0, 1], [0, 1, 1], [-1, 0, 1], [0, -1, 1]], "output": output,
                  "arw_deg_per_sqrt_h": [0.1, 0.2, 0.1, 0.1], "bias_instability_deg_per_h": 0.5,
                  "axis_error_rad": [[1e-3, 0], [0, 1e-3], [0, 0], [-1e-3, 1e-3]], "failure_time_s": {3: 1.0}},
         "star_tracker": {"noise_cross_arcsec": 5.0, "noise_boresight_arcsec": 40.0, "latency_s": 0.02,
                          "heads": [{}, {"q_BS": [0.5, 0.5, 0.5, 0.5], "noise_cross_arcsec": 8.0}]},
         "manoeuvres": [{"type": "rotate", "axis_B": [0, 1, 0], "angle_deg": 5.0, "rate_deg_s": 1.0,
                         "accel_deg_s2": 0.5, "hold_after_s": 2.0}]}
    out = []
    for disable in ("0", "1"):
        env = dict(os.environ, NUMBA_DISABLE_JIT=disable)
        run = subprocess.run([sys.executable, "-c", JIT_SCRIPT, json.dumps(d)], capture_output=True, text=True,
                             env=env, check=True)
        out.append(json.loads(run.stdout.replace("NaN", "null")))
    for k in out[0]:
        a = np.array(out[0][k], dtype=float)
        b = np.array(out[1][k], dtype=float)
        assert np.allclose(a, b, rtol=0, atol=1e-13, equal_nan=True), k
    assert np.isnan(np.array(out[0]["gyro"], dtype=float)[:, 2]).all()  # gyro 3 failed at 1 s


def test_dispersions_draw_per_gyro_and_per_head_keys():
    from orbcal.scenario.dispersions import apply_dispersions

    d = _builtin("redundant")
    d["dispersions"] = {"gyro.bias_rad_s": {"normal": [0.0, 1e-4]}, "gyro.axis_error_rad": {"normal": [0.0, 1e-3]},
                        "star_tracker.heads.1.mounting_error_rad": {"normal": [0.0, 1e-4]},
                        "gyro.arw_deg_per_sqrt_h": {"uniform": [0.1, 0.2]}}
    drawn, draws = apply_dispersions(scenario_from_dict(d), np.random.default_rng(5))
    assert np.shape(draws["gyro.bias_rad_s"]) == (4,) and np.shape(draws["gyro.axis_error_rad"]) == (4, 2)
    assert np.all(np.asarray(draws["gyro.axis_error_rad"]) != 0.0)  # every component: no diagonal rule here
    assert drawn.star_tracker.heads[1].mounting_error_rad == draws["star_tracker.heads.1.mounting_error_rad"]
    assert drawn.gyro.failure_time_s == {int(k): v for k, v in d["gyro"]["failure_time_s"].items()}  # not dispersed
    p = build_params(drawn)
    assert p.n_ax == 4 and np.array_equal(p.b0, draws["gyro.bias_rad_s"])
