"""Planning for a unit of N gyros and several tracker heads (the redundant built-in scenario)."""

import dataclasses

import numpy as np
import pytest

from orbcal.attitude.quaternion import dcm_from_quat
from orbcal.errors import OrbcalInputError, ScenarioError
from orbcal.planning.evaluate import evaluate_plan
from orbcal.planning.optimise import Requirement, SearchGrid, optimise_plan
from orbcal.planning.unit import evaluate_unit_plan, is_unit
from orbcal.scenario import build_params, load_scenario
from orbcal.scenario.builder import manoeuvre_list
from orbcal.units import ARCSEC, DEG_PER_H, PPM


@pytest.fixture(scope="module")
def redundant():
    try:
        sc = load_scenario("redundant")
    except ScenarioError:
        pytest.skip("the redundant built-in scenario is not in this tree")
    return sc, build_params(sc)


def test_the_failed_gyro_is_said_undetermined_and_the_bound_matches_the_flown_data(redundant):
    sc, p = redundant
    assert is_unit(p)
    ev = evaluate_unit_plan(manoeuvre_list(sc), p, estimate_latency=True)
    # gyro 2 fails at 2160 s, before the turns about body z: its z component is left to the prior
    assert ev["not_determined"] == ["M[1,2]"] and ev["channels_not_determined"] == [2]
    assert any(n.startswith("gyro 2's axis error and scale factor are not determined") for n in ev["notes"])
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
