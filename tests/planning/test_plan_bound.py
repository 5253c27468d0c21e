"""The bound of a plan against references.md: the worked bound, the single-turn closed form and
its rate scaling, observability (column j of M needs a turn about axis j; a constant-rate turn
confounds bias and scale factor), the contract's δK/δΨ mapping, and the outage prediction."""

import numpy as np
import pytest
from _plan_cases import paper_variant, worked_bound_sensors

from orbcal.dynamics.orbit import orbit_position_unit
from orbcal.planning import PlanSettings, calibration_sequence, scenario_with_plan
from orbcal.planning.evaluate import evaluate_plan, orbit_position_series
from orbcal.scenario import build_params, load_scenario
from orbcal.sim.simulator import simulate
from orbcal.units import ARCSEC, DEG, DEG_PER_H, DEG_PER_SQRT_H, PPM


@pytest.fixture(scope="module")
def worked():
    """references.md's worked bound: 120 s holds, ±360° at 1 °/s about three axes, ~3000 s."""
    _, p = worked_bound_sensors()
    plan = calibration_sequence(p, PlanSettings(rate_cap=1.0 * DEG, accel_cap=0.1 * DEG, initial_hold_s=120.0))
    return p, plan, evaluate_plan(plan.manoeuvres, p)


def test_the_default_plan_meets_the_worked_bound(worked):
    """MEMS: bias 0.18 °/h, scale factor 93 ppm, misalignment 19″ for a 3000 s plan at 1 °/s."""
    p, plan, ev = worked
    assert plan.duration_s == pytest.approx(3000, rel=0.05)
    assert ev["noise"]["gyro_rrw"] == 0.0
    assert np.all(np.abs(ev["sigma_bias_deg_h"] / 0.18 - 1) < 0.25)
    assert np.all(np.abs(ev["sigma_bias_rad_s"] / 8.7e-7 - 1) < 0.25)
    assert np.all(np.abs(ev["sigma_scale_ppm"] / 93 - 1) < 0.15)
    off = ~np.eye(3, dtype=bool)
    assert np.all(np.abs(ev["sigma_misalignment_arcsec"][off] / 19 - 1) < 0.15)
    assert ev["not_determined"] == [] and ev["undetermined_columns"] == []


def test_the_default_paper_plan_is_in_the_ballpark_of_the_worked_bound():
    """The generated default plan with the paper's own sensors (40″ about the boresight, bias
    instability as RRW, 2.7 °/s): within a factor 2 of the worked bound, and within 25 % of it
    once scaled by the ARW law σ ∝ 1/√ω for δK and δΨ."""
    p = build_params(load_scenario("paper"))
    plan = calibration_sequence(p)
    ev = evaluate_plan(plan.manoeuvres, p)
    rate = plan.rates[0] / DEG
    off = ~np.eye(3, dtype=bool)
    for got, ref in ((ev["sigma_bias_deg_h"], 0.18), (ev["sigma_scale_ppm"], 93.0),
                     (ev["sigma_misalignment_arcsec"][off], 19.0)):
        assert np.all((got / ref > 0.5) & (got / ref < 2.0))
    assert np.all(np.abs(ev["sigma_scale_ppm"] / (93.0 / np.sqrt(rate)) - 1) < 0.25)
    assert np.all(np.abs(ev["sigma_misalignment_arcsec"][off] / (19.0 / np.sqrt(rate)) - 1) < 0.25)


def test_three_degrees_per_second_meets_the_worked_bound():
    """At 3 °/s: 54 ppm, 11″ (references.md)."""
    _, p = worked_bound_sensors(max_rate_deg_s=5.0)
    plan = calibration_sequence(p, PlanSettings(rate_cap=3.0 * DEG, accel_cap=0.1 * DEG, initial_hold_s=120.0))
    assert all(m["rate_deg_s"] == 3.0 for m in plan.manoeuvres[1:])
    ev = evaluate_plan(plan.manoeuvres, p)
    assert np.all(np.abs(ev["sigma_scale_ppm"] / 54 - 1) < 0.15)
    off = ~np.eye(3, dtype=bool)
    assert np.all(np.abs(ev["sigma_misalignment_arcsec"][off] / 11 - 1) < 0.15)


def _single_axis_plan(rate_deg_s, reversal=True, hold_s=120.0):
    turn = {"type": "rotate", "axis_B": [1.0, 0, 0], "angle_deg": 360.0, "rate_deg_s": rate_deg_s,
            "accel_deg_s2": 1.0, "hold_after_s": hold_s}
    plan = [{"type": "hold", "duration_s": hold_s}, turn]
    return plan + [dict(turn, angle_deg=-360.0)] if reversal else plan


@pytest.mark.parametrize("rate_deg_s", [0.25, 1.0, 3.0])
@pytest.mark.parametrize("reversal", [True, False])
def test_scale_factor_bound_follows_the_closed_form(rate_deg_s, reversal):
    """One turn: σ_s² ≈ 12 σ_n² Δt / (Φ² T) + σ_v² / (Φ ω) + σ_b² / ω² (references.md), with σ_b
    the plan's own bias bound. A +360°/−360° pair halves the first two terms and cancels the
    bias term (the reversal separates bias from scale factor)."""
    _, p = worked_bound_sensors()
    ev = evaluate_plan(_single_axis_plan(rate_deg_s, reversal), p)
    w, Phi = rate_deg_s * DEG, 2 * np.pi
    T = Phi / w
    s_n, dt, s_v = 5 * ARCSEC, 1 / 5.0, 0.15 * DEG_PER_SQRT_H  # cross-axis noise: a turn about S x
    turn = 12 * s_n**2 * dt / (Phi**2 * T) + s_v**2 / (Phi * w)
    s_b = ev["sigma_bias_rad_s"][0]
    expected = np.sqrt(turn / 2) if reversal else np.sqrt(turn + s_b**2 / w**2)
    assert ev["sigma_scale"][0] == pytest.approx(expected, rel=0.03)
    if not reversal:  # and the bias term matters: without it the form is off by > 10 %
        assert ev["sigma_scale"][0] > 1.1 * np.sqrt(turn)


def test_scale_factor_variance_scales_as_one_over_rate():
    """The ARW term dominates: σ_s² ∝ 1/ω, so 1 °/s → 3 °/s gains √3 (93 → 54 ppm in references.md)."""
    _, p = worked_bound_sensors()
    s1 = evaluate_plan(_single_axis_plan(1.0), p)["sigma_scale"][0]
    s3 = evaluate_plan(_single_axis_plan(3.0), p)["sigma_scale"][0]
    assert (s1 / s3) ** 2 == pytest.approx(3.0, rel=0.03)
    # the whole three-axis plan as well (references.md: 93 → 54 ppm)
    r = [evaluate_plan(calibration_sequence(p, PlanSettings(rate_cap=w * DEG, accel_cap=0.1 * DEG)).manoeuvres,
                       p)["sigma_scale"] for w in (1.0, 3.0)]
    assert np.all((r[0] / r[1]) ** 2 == pytest.approx(3.0, rel=0.15))


def test_a_plan_without_the_boresight_turn_leaves_column_z_undetermined():
    p = build_params(load_scenario("paper"))
    ev = evaluate_plan(calibration_sequence(p, PlanSettings(boresight_turn=False)).manoeuvres, p)
    assert ev["undetermined_columns"] == ["z"]
    assert sorted(ev["not_determined"]) == sorted(["δK_z", "δΨ_xz", "δΨ_yz"])
    assert np.isinf(ev["sigma_scale"][2]) and np.isinf(ev["sigma_misalignment_rad"][[0, 1], 2]).all()
    assert np.all(np.isfinite(ev["sigma_bias_rad_s"])) and np.all(ev["sigma_scale_ppm"][:2] < 100)
    assert any("column z of M is not determined" in n and "boresight" in n for n in ev["notes"])
    assert any("Pittelkau" in n for n in ev["notes"])


def test_column_z_follows_the_star_tracker_axes_through_a_rotated_gyro():
    """Gyro mounted 90° about B x: G y measures S z. Without the boresight turn the
    undetermined parameters are then δK_y and the column y of E = M C_GSᵀ − I."""
    c = np.cos(np.pi / 4)
    _, p = paper_variant(gyro={"q_BG": [c, c, 0.0, 0.0]})
    ev = evaluate_plan(calibration_sequence(p, PlanSettings(boresight_turn=False)).manoeuvres, p)
    assert ev["undetermined_columns"] == ["z"]
    assert sorted(ev["not_determined"]) == sorted(["δK_y", "δΨ_xy", "δΨ_zy"])
    assert np.isfinite(ev["sigma_scale"][[0, 2]]).all()


def test_a_constant_rate_turn_alone_confounds_bias_and_scale_factor():
    """720° at constant rate (instant ramps), no hold: b_x and δK_x are nearly indistinguishable;
    a reversal or holds separate them."""
    p = build_params(load_scenario("paper"))
    steady = [{"type": "rotate", "axis_B": [1.0, 0, 0], "angle_deg": 720.0, "rate_deg_s": 1.0,
               "accel_deg_s2": 100.0}]
    reversal = [{"type": "rotate", "axis_B": [1.0, 0, 0], "angle_deg": 360.0, "rate_deg_s": 1.0,
                 "accel_deg_s2": 100.0},
                {"type": "rotate", "axis_B": [1.0, 0, 0], "angle_deg": -360.0, "rate_deg_s": 1.0,
                 "accel_deg_s2": 100.0}]
    holds = [{"type": "hold", "duration_s": 120.0}] + [dict(steady[0], hold_after_s=120.0)]
    ev_s, ev_r, ev_h = (evaluate_plan(m, p, rrw=0.0) for m in (steady, reversal, holds))
    assert "δK_x" in ev_s["not_determined"]
    assert ev_s["sigma_scale"][0] > 100 * ev_r["sigma_scale"][0]
    assert ev_s["sigma_bias_rad_s"][0] > 100 * ev_r["sigma_bias_rad_s"][0]
    assert ev_s["sigma_scale"][0] > 100 * ev_h["sigma_scale"][0]
    assert "δK_x" not in ev_r["not_determined"] and "δK_x" not in ev_h["not_determined"]
    assert ev_r["sigma_scale"][0] < 150 * PPM and ev_r["sigma_bias_rad_s"][0] < 1.0 * DEG_PER_H


def test_evaluating_on_a_1_hz_gyro_grid_changes_the_bound_by_less_than_5_percent():
    p = build_params(load_scenario("paper"))
    man = calibration_sequence(p).manoeuvres
    a = evaluate_plan(man, p)
    b = evaluate_plan(man, p, gyro_hz=1.0)
    assert b["gyro_samples"] < a["gyro_samples"] / 9
    assert np.all(np.abs(b["sigma_contract"] / a["sigma_contract"] - 1) < 0.05)


def test_orbit_positions_match_the_simulator_kernel():
    p = build_params(load_scenario("paper"))
    t = np.linspace(0.0, 7000.0, 13)
    ref = np.empty((t.size, 3))
    for k, tk in enumerate(t):
        orbit_position_unit(tk, p.u0, p.n_orb, p.raan, p.inc, ref[k])
    assert np.allclose(orbit_position_series(t, p), ref, atol=1e-14)


def test_predicted_star_outages_match_the_simulation():
    """The Sun/Earth exclusions along the commanded attitude against the simulator's own fixes."""
    sc = load_scenario("paper")
    p = build_params(sc)
    plan = calibration_sequence(p, PlanSettings(hold_s=20.0, initial_hold_s=30.0))
    ev = evaluate_plan(plan.manoeuvres, p)
    _, sc_plan = scenario_with_plan(sc, plan.manoeuvres)
    r = simulate(build_params(sc_plan), seed=2)
    lost_sim = int((r.star_valid == 0).sum())
    assert len(r.t_star) == ev["star_samples"]
    assert lost_sim > 0.05 * len(r.t_star)  # the paper's geometry does lose fixes in the x and y turns
    assert abs(ev["star_fixes_lost"] - lost_sim) <= 0.005 * len(r.t_star)
    with_outages = evaluate_plan(plan.manoeuvres, p, outages=True)
    assert with_outages["star_samples"] == ev["star_samples"] - ev["star_fixes_lost"]
    assert np.all(with_outages["sigma_contract"] >= ev["sigma_contract"] * (1 - 1e-9))
