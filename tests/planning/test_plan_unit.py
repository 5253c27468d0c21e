"""Planning for a unit of N gyros and several tracker heads (the redundant built-in scenario)."""

import dataclasses

import numpy as np
import pytest

from orbcal.attitude.quaternion import dcm_from_quat
from orbcal.errors import OrbcalInputError
from orbcal.planning.evaluate import evaluate_plan
from orbcal.planning.optimise import Requirement, SearchGrid, optimise_plan
from orbcal.planning.unit import evaluate_unit_plan, is_unit
from orbcal.scenario import build_params, load_scenario
from orbcal.scenario.builder import manoeuvre_list
from orbcal.units import ARCSEC, DEG_PER_H, PPM


@pytest.fixture(scope="module")
def redundant():
    sc = load_scenario("redundant")  # a built-in: an error in it fails the tests, never skips them
    return sc, build_params(sc)


def test_the_failed_gyro_is_said_undetermined_and_the_bound_matches_the_flown_data(redundant):
    sc, p = redundant
    assert is_unit(p)
    ev = evaluate_unit_plan(manoeuvre_list(sc), p, estimate_latency=True)
    # gyro 2 fails at 2160 s, before the turns about body z: its z component is left to the prior
    assert ev["not_determined"] == ["M[1,2]"] and ev["channels_not_determined"] == [2]
    assert any(n.startswith("gyro 2's scale factor and axis error u are not determined by this plan (it fails")
               for n in ev["notes"])
    # axis error v of gyro 2 (v = −x for the row h_2 in the y-z plane) does not touch m_2's z: determined
    assert ev["scale_not_determined"].tolist() == [False, True, False, False]
    assert ev["axis_error_not_determined"][1].tolist() == [True, False]
    assert np.isinf(ev["sigma_axis_error_rad"][1, 0]) and np.isfinite(ev["sigma_axis_error_rad"][1, 1])
    # the batch's σ on the simulated run (tests/calibration/test_joint_redundant.py) sits on this bound
    assert ev["sigma_latency_s"] == pytest.approx(1.43e-3, rel=0.05)
    # without the ±90° pairs at 2 °/s (the paper's sequence alone) the latency's bound is 2.04 ms
    paper_only = [m for m in manoeuvre_list(sc) if "2 deg/s" not in m.label]
    assert len(paper_only) == len(manoeuvre_list(sc)) - 4
    ev0 = evaluate_unit_plan(paper_only, p, estimate_latency=True)
    assert ev0["sigma_latency_s"] == pytest.approx(2.04e-3, rel=0.05)
    assert ev["sigma_scale_ppm"][0] < 150 and ev["sigma_axis_error_arcsec"][0].max() < 30
    with pytest.raises(OrbcalInputError, match="evaluate_unit_plan"):
        evaluate_plan(manoeuvre_list(sc), p)


def test_the_latency_needs_rate_changes(redundant):
    _, p = redundant
    one_turn = [{"type": "rotate", "axis_B": [1.0, 0, 0], "angle_deg": 1440.0, "rate_deg_s": 1.0,
                 "accel_deg_s2": 0.1}]
    reversals = [{"type": "rotate", "axis_B": [1.0, 0, 0], "angle_deg": s * 360.0, "rate_deg_s": 1.0,
                  "accel_deg_s2": 0.1} for s in (1, -1, 1, -1)]
    s_one = evaluate_unit_plan(one_turn, p, estimate_latency=True)["sigma_latency_s"]
    s_rev = evaluate_unit_plan(reversals, p, estimate_latency=True)["sigma_latency_s"]
    assert s_rev < s_one / 2  # the same angle and rate: 4x the rate changes, more than half the σ gone


def test_optimise_a_unit_plan(redundant):
    _, p = redundant
    req = Requirement(bias_rad_s=1 * DEG_PER_H, scale=300 * PPM, misalignment_rad=60 * ARCSEC)
    res = optimise_plan(p, req, grid=SearchGrid(rate_fractions=(1.0,), holds_s=(60.0,), initial_holds_s=(60.0, 300.0),
                                                repeats=(1, 2)))
    assert res.feasible and res.ratio <= 1.0
    assert all(name.split("_")[0] in ("b", "δk", "axis") for name in res.limiting)


@pytest.mark.parametrize(("axis", "rate_deg_s", "accel_deg_s2"),
                         [(0, 1.0, 0.1), (1, 2.0, 0.1), (2, 1.0, 0.2), (0, 0.5, 0.05)])
def test_the_latency_bound_follows_the_ramp_closed_form(redundant, axis, rate_deg_s, accel_deg_s2):
    """σ_τ² ≈ σ_ω² / Σ α|Δω| (docs/batch.md): across a ramp the tracker-minus-gyro residual moves by
    −Δω τ while the gyro's angle error walks by σ_ω √(|Δω|/α); the star noise only adds a little."""
    _, p = redundant
    p = dataclasses.replace(p, failure_time=None)
    e = np.eye(3)[axis]
    plan = [{"type": "hold", "duration_s": 120.0}] + [
        {"type": "rotate", "axis_B": e.tolist(), "angle_deg": s * 360.0, "rate_deg_s": rate_deg_s,
         "accel_deg_s2": accel_deg_s2, "hold_after_s": 120.0} for s in (1, -1)]
    s_tau = evaluate_unit_plan(plan, p, estimate_latency=True)["sigma_latency_s"]
    H = np.asarray(p.nominal_M, float)  # rows in S; the head's nominal q_BS is the identity here
    W = np.diag(np.broadcast_to(np.asarray(p.arw, float), (H.shape[0],)) ** -2.0)
    e_S = e @ dcm_from_quat(p.q_BS)
    var_w = e_S @ np.linalg.inv(H.T @ W @ H) @ e_S  # the least-squares rate's noise density along the axis
    changes = 4 * np.radians(accel_deg_s2) * np.radians(rate_deg_s)  # two turns: a start and a stop each
    ratio = s_tau / np.sqrt(var_w / changes)
    assert 1.0 <= ratio <= 1.06, ratio


def _truth_bound(sc, seed=1):
    """The bound computed independently: ``unit_bound`` on the simulated (closed-loop) dataset along
    its true rates and true ``M``, with the per-gyro σ propagated from its covariance."""
    import orbcal
    from orbcal.calibration.joint.unit_bound import unit_bound
    from orbcal.calibration.result import per_gyro_errors

    ds = orbcal.simulate(sc, seed=seed)
    T = ds.truth
    w_B = np.column_stack([np.interp(ds.gyro.t, T.t, T.omega_B[:, k]) for k in range(3)])
    b = unit_bound(ds, T.gyro_matrix, w_B @ dcm_from_quat(T.q_BS_actual), estimate_latency=True)
    N = T.gyro_matrix.shape[0]
    cov_M = np.where(np.isfinite(b.cov), b.cov, 0.0)[N:4 * N, N:4 * N]
    _, _, s_sk, s_ax = per_gyro_errors(T.gyro_matrix, ds.nominal_M, cov_M)
    und_M = b.undetermined[N:4 * N].reshape(N, 3).any(axis=1)
    s_sk[und_M], s_ax[und_M] = np.inf, np.inf
    return ds, b, s_sk, s_ax


def test_the_generated_plan_is_on_the_bound_of_its_simulated_flight(redundant):
    """``orbcal plan`` for the redundant unit (latency declared: the ±90° pairs at half rate are in),
    flown closed loop: the plan's bound (outages predicted per head) against ``unit_bound`` on the
    simulated truth, per gyro, per head and for τ."""
    from orbcal.planning import calibration_sequence, scenario_with_plan

    sc, p = redundant
    plan = calibration_sequence(p)
    assert plan.latency_steps
    ev = evaluate_unit_plan(plan.manoeuvres, p, outages=True)
    _, flown = scenario_with_plan(sc, plan.manoeuvres)
    ds, b, s_sk, s_ax = _truth_bound(flown)
    assert ev["star_samples"] == pytest.approx(ds.star.t.size, rel=0.005)  # the exclusions, predicted per head
    assert ev["not_determined"] == [n for n, u in zip(b.names, b.undetermined, strict=True) if u] == []
    np.testing.assert_allclose(ev["sigma_bias_rad_s"], b.sigma[:4], rtol=0.03)
    np.testing.assert_allclose(ev["sigma_scale"], s_sk, rtol=0.03)
    np.testing.assert_allclose(ev["sigma_axis_error_rad"], s_ax, rtol=0.03)
    np.testing.assert_allclose(ev["sigma_alignment_rad"][2], [b.sigma_of(f"alpha_2_{a}") for a in "xyz"], rtol=0.03)
    assert ev["sigma_latency_s"] == pytest.approx(b.sigma_of("tau"), rel=0.03)


def test_a_declared_latency_adds_rate_steps(redundant):
    from orbcal.planning import PlanSettings, calibration_sequence

    _, p = redundant
    plan = calibration_sequence(p)
    turns = [m for m in plan.manoeuvres if m["type"] == "rotate"]
    steps = [m for m in turns if abs(m["angle_deg"]) == 90.0]
    assert plan.latency_steps and len(turns) == 12 and len(steps) == 6
    for k in range(3):  # after each axis's ±360° pair a +90°, −90° reversal: same axis, rate and ramps, no hold
        block = turns[4 * k:4 * k + 4]
        assert [m["angle_deg"] for m in block] == [360.0, -360.0, 90.0, -90.0]
        assert all(m[key] == block[0][key] for m in block for key in ("axis_B", "rate_deg_s", "accel_deg_s2"))
        assert [m["hold_after_s"] for m in block] == [120.0, 120.0, 0.0, 120.0]
    no_lat = dataclasses.replace(p, latency_s=0.0, latency_stated_s=0.0)
    assert not calibration_sequence(no_lat).latency_steps
    assert len(calibration_sequence(no_lat).manoeuvres) == 7
    off = calibration_sequence(p, PlanSettings(latency_steps=False))
    assert not off.latency_steps and len(off.manoeuvres) == 7
    # the reversal changes the rate by 2ω in one ramp of twice the length: Σ α|Δω| doubles about each
    # axis, so σ_τ shrinks by about the closed form's 1/√2 (the ramps' gyro noise; the star noise adds a little)
    s_on = evaluate_unit_plan(plan.manoeuvres, p)["sigma_latency_s"]
    s_off = evaluate_unit_plan(off.manoeuvres, p)["sigma_latency_s"]
    assert 1 / np.sqrt(2) - 0.01 < s_on / s_off < 0.76


def test_a_plan_without_rate_changes_leaves_the_latency_undetermined_by_name(redundant):
    from orbcal.planning.unit import LATENCY_NOTE

    _, p = redundant
    ev = evaluate_unit_plan([{"type": "hold", "duration_s": 600.0}], p)
    assert ev["latency_estimated"] and not ev["latency_determined"]
    assert "tau" in ev["not_determined"] and not np.isfinite(ev["sigma_latency_s"])
    assert LATENCY_NOTE in ev["notes"]
    assert ev["channels_not_determined"] == [1, 2, 3, 4]  # no rotation: every row stays at the prior
    assert np.isfinite(ev["sigma_bias_rad_s"]).all()  # the hold still determines the biases
    no_lat = dataclasses.replace(p, latency_s=0.0, latency_stated_s=0.0)
    ev0 = evaluate_unit_plan([{"type": "hold", "duration_s": 600.0}], no_lat)
    assert ev0["sigma_latency_s"] is None and "tau" not in ev0["names"]


def test_the_triad_through_the_unit_bound_is_the_triad_bound():
    """A triad with a declared latency is planned with the unit bound: without the latency it gives
    the triad bound's numbers (crlb_from_trajectory, an independent implementation): b and δK per
    axis, and each gyro's axis-error angles are two of the δΨ (gyro x: u = z, v = −y)."""
    from orbcal.planning import PlanSettings, calibration_sequence

    p = build_params(load_scenario("paper"))
    plan = calibration_sequence(p, PlanSettings(hold_s=30.0, initial_hold_s=60.0))
    tri = evaluate_plan(plan.manoeuvres, p)
    # the triad's plan bound takes the bias instability as its equivalent random walk; the unit's
    # models it as the estimators do (Gauss-Markov, 1-2 % lower here): compared with the same walk
    uni = evaluate_unit_plan(plan.manoeuvres, p, rrw=p.equivalent_rrw)
    assert uni["sigma_latency_s"] is None
    np.testing.assert_allclose(uni["sigma_bias_rad_s"], tri["sigma_bias_rad_s"], rtol=2e-3)
    np.testing.assert_allclose(uni["sigma_scale"], tri["sigma_scale"], rtol=2e-3)
    mis = tri["sigma_misalignment_rad"]
    expect = [[mis[0, 2], mis[0, 1]], [mis[1, 2], mis[1, 0]], [mis[2, 1], mis[2, 0]]]
    np.testing.assert_allclose(uni["sigma_axis_error_rad"], expect, rtol=5e-3)
    lat = evaluate_unit_plan(plan.manoeuvres, dataclasses.replace(p, latency_s=0.05, latency_stated_s=0.05))
    assert 0 < lat["sigma_latency_s"] < 5e-3
    assert any(n.startswith("a triad with a latency") for n in lat["notes"])


def test_optimise_with_a_latency_requirement(redundant):
    _, p = redundant
    grid = SearchGrid(rate_fractions=(1.0,), holds_s=(60.0,), initial_holds_s=(60.0, 300.0), repeats=(1, 2))
    res = optimise_plan(p, Requirement(latency_s=1e-3, bias_rad_s=1 * DEG_PER_H), grid=grid)
    assert res.feasible and res.plan.latency_steps
    assert res.evaluation["sigma_latency_s"] <= 1e-3
    assert any("plans for the healthy unit" in n for n in res.evaluation["notes"])  # gyro 2's failure left out
    tight = optimise_plan(p, Requirement(latency_s=1e-5), grid=grid)
    assert not tight.feasible and tight.limiting == ["tau"]
    no_lat = dataclasses.replace(p, latency_s=0.0, latency_stated_s=0.0)
    with pytest.raises(OrbcalInputError, match="--require-latency: the scenario declares no"):
        optimise_plan(no_lat, Requirement(latency_s=1e-3), grid=grid)
