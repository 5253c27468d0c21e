"""The calibration sequence: axes, rates within the wheel and sensor limits, and what the
simulator does when it flies the plan."""

import numpy as np
import pytest
from _plan_cases import paper_variant

from orbcal.attitude.quaternion import dcm_from_quat, quat_exp
from orbcal.errors import OrbcalInputError
from orbcal.planning import PlanSettings, calibration_sequence, scenario_with_plan
from orbcal.planning.limits import STAR_MARGIN, WHEEL_MARGIN
from orbcal.scenario import build_params, load_scenario
from orbcal.sim.simulator import simulate
from orbcal.units import DEG


def _turns(plan):
    return [m for m in plan.manoeuvres if m["type"] == "rotate"]


def test_default_plan_is_an_initial_hold_then_plus_minus_360_about_x_y_and_the_boresight():
    sc = load_scenario("paper")
    plan = calibration_sequence(build_params(sc))
    m = plan.manoeuvres
    assert m[0]["type"] == "hold" and m[0]["duration_s"] == 300.0
    turns = _turns(plan)
    assert [t["angle_deg"] for t in turns] == [360.0, -360.0] * 3
    axes = [tuple(t["axis_B"]) for t in turns]
    assert axes == [(1.0, 0.0, 0.0)] * 2 + [(0.0, 1.0, 0.0)] * 2 + [(0.0, 0.0, 1.0)] * 2
    assert all(t["hold_after_s"] == 120.0 for t in turns)
    # the paper's star tracker stops tracking above 3 °/s: 90 % of it is flown
    assert all(t["rate_deg_s"] == pytest.approx(2.7) for t in turns)
    assert [a.limited_by for a in plan.axes] == ["star tracker"] * 3
    # duration: 300 s + 6 turns of 360°/2.7 °/s plus the ramps + 6 holds of 120 s
    ramps = sum(2.7 / t["accel_deg_s2"] for t in turns)  # trapezoid: Φ/ω + ω/α per turn
    assert plan.duration_s == pytest.approx(300 + 6 * 360 / 2.7 + ramps + 6 * 120, abs=1e-6)


def test_repeat_and_user_caps():
    p = build_params(load_scenario("paper"))
    plan = calibration_sequence(p, PlanSettings(rate_cap=1.0 * DEG, accel_cap=0.1 * DEG, repeat=2, hold_s=60.0,
                                                initial_hold_s=150.0))
    turns = _turns(plan)
    assert len(turns) == 12
    assert all(t["rate_deg_s"] == 1.0 and t["accel_deg_s2"] == 0.1 and t["hold_after_s"] == 60.0 for t in turns)
    assert plan.manoeuvres[0]["duration_s"] == 150.0
    assert [a.limited_by for a in plan.axes] == ["user"] * 3
    for bad in (PlanSettings(repeat=0), PlanSettings(hold_s=-1.0), PlanSettings(rate_cap=-1.0)):
        with pytest.raises(OrbcalInputError):
            calibration_sequence(p, bad)


def test_wheel_limited_rates_follow_the_momentum_and_torque_envelope():
    """Orthogonal wheels (W = I, W⁺ = I): each wheel holds a component of I_B ω, so the rate
    limit about e is margin·h_max / max_j |(I_B e)_j|; and the acceleration likewise."""
    sc, p = paper_variant(wheels={"layout": "orthogonal", "max_momentum_N_m_s": 0.08, "max_torque_N_m": 0.01})
    plan = calibration_sequence(p)
    I_B = p.I_B
    for lim, w, a in zip(plan.axes, plan.rates, plan.accels, strict=True):
        kappa = np.max(np.abs(I_B @ lim.axis_B))
        assert lim.limited_by == "wheels"
        assert lim.rate_max == pytest.approx(WHEEL_MARGIN * 0.08 / kappa, rel=1e-12)
        assert lim.accel_max == pytest.approx(WHEEL_MARGIN * 0.01 / kappa, rel=1e-12)
        assert w <= lim.rate_max and w > lim.rate_max - 0.01 * DEG  # rounded down to 0.01 °/s
        assert a <= lim.accel_max and a > lim.accel_max - 0.001 * DEG


def test_tilted_star_tracker_turns_about_two_axes_orthogonal_to_its_boresight_and_about_it():
    q_BS = quat_exp(np.array([0.3, -0.5, 0.2]))
    sc, p = paper_variant(star_tracker={"q_BS": q_BS.tolist()})
    plan = calibration_sequence(p)
    b_B = dcm_from_quat(q_BS)[:, 2]
    A = np.array([lim.axis_B for lim in plan.axes])
    assert np.allclose(A @ A.T, np.eye(3), atol=1e-12)
    assert np.allclose(A[2], b_B, atol=1e-12)
    assert abs(A[0] @ b_B) < 1e-12 and abs(A[1] @ b_B) < 1e-12
    # an explicit boresight overrides the mounting
    plan2 = calibration_sequence(p, PlanSettings(boresight_B=(0.0, 0.0, 2.0)))
    assert np.allclose([lim.axis_B for lim in plan2.axes], np.eye(3))
    with pytest.raises(OrbcalInputError):
        calibration_sequence(p, PlanSettings(boresight_B=(0.0, 0.0, 0.0)))


def test_no_boresight_turn_drops_the_third_axis():
    plan = calibration_sequence(build_params(load_scenario("paper")), PlanSettings(boresight_turn=False))
    assert {tuple(t["axis_B"]) for t in _turns(plan)} == {(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)}


@pytest.fixture(scope="module")
def flown_plan():
    """The paper spacecraft flying a short version of its default plan (closed loop, truth)."""
    sc = load_scenario("paper")
    plan = calibration_sequence(build_params(sc), PlanSettings(hold_s=20.0, initial_hold_s=30.0))
    _, sc_plan = scenario_with_plan(sc, plan.manoeuvres)
    return plan, simulate(build_params(sc_plan), seed=3)


def test_the_simulated_plan_turns_360_degrees_about_the_intended_axes(flown_plan):
    plan, r = flown_plan
    segs = r.segments
    expected = [(np.asarray(t["axis_B"]), np.sign(t["angle_deg"])) for t in _turns(plan)]
    got = []
    for k in range(len(segs)):
        if segs.kinds[k] != "rotate":
            continue
        # the turn and the hold after it (the controller finishes tracking there)
        m = (r.t_gyro >= segs.t0[k] - 5.0) & (r.t_gyro <= segs.t0[k] + segs.T[k] + 15.0)
        got.append(np.trapezoid(r.omega_B[m], r.t_gyro[m], axis=0))
    assert len(got) == len(expected) == 6
    for th, (e, s) in zip(got, expected, strict=True):
        # the body rate integrates to ±360° about e (single-axis turn), the rest < 0.1°
        assert th @ e == pytest.approx(s * 2 * np.pi, abs=0.1 * DEG)
        assert np.linalg.norm(th - (th @ e) * e) < 0.1 * DEG


def test_the_simulated_plan_stays_inside_the_wheel_envelope(flown_plan):
    plan, r = flown_plan
    p = r.params
    h_max_seen = np.abs(r.h_wheels).max()
    assert h_max_seen < p.h_max  # never saturated
    # the allocated wheel torques (−W⁺ T_c) never reach the clip
    tau = np.abs(r.torque_B @ p.Wpinv.T).max()
    assert tau < p.tau_max
    # and the body rate stays below the star tracker's limit, so it keeps its fixes
    assert np.linalg.norm(r.omega_B, axis=1).max() < p.max_rate
    assert np.linalg.norm(r.omega_B, axis=1).max() == pytest.approx(STAR_MARGIN * p.max_rate, rel=0.02)
