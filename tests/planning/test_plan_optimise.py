"""The least-time search: against a brute force over a small grid, feasible and infeasible
requirements, and the limits of the chosen plan."""

import numpy as np
import pytest

from orbcal.errors import OrbcalInputError
from orbcal.planning import PlanSettings, calibration_sequence
from orbcal.planning.evaluate import evaluate_plan
from orbcal.planning.optimise import Requirement, SearchGrid, optimise_plan, requirement_ratio
from orbcal.scenario import build_params, load_scenario
from orbcal.units import ARCSEC, DEG_PER_H, PPM

SMALL = SearchGrid(rate_fractions=(1.0, 0.5), holds_s=(30.0, 120.0), initial_holds_s=(60.0, 600.0),
                   repeats=(1, 2, 3))


@pytest.fixture(scope="module")
def paper():
    return build_params(load_scenario("paper"))


def _brute_force(params, req, grid):
    best = None
    for f in grid.rate_fractions:
        for h in grid.holds_s:
            for h0 in grid.initial_holds_s:
                for n in grid.repeats:
                    plan = calibration_sequence(params, PlanSettings(rate_fraction=f, hold_s=h, initial_hold_s=h0,
                                                                     repeat=n))
                    r, _ = requirement_ratio(evaluate_plan(plan.manoeuvres, params), req)
                    if r <= 1.0 and (best is None or plan.duration_s < best.duration_s):
                        best = plan
    return best


@pytest.mark.parametrize("req", [
    Requirement(bias_rad_s=0.3 * DEG_PER_H, scale=70 * PPM, misalignment_rad=15 * ARCSEC),
    Requirement(scale=45 * PPM),
    Requirement(bias_rad_s=0.15 * DEG_PER_H, misalignment_rad=12 * ARCSEC),
], ids=["all", "scale", "bias+mis"])
def test_the_search_finds_the_shortest_plan_a_brute_force_finds(paper, req):
    res = optimise_plan(paper, req, grid=SMALL)
    best = _brute_force(paper, req, SMALL)
    assert res.feasible and best is not None
    assert res.plan.duration_s == pytest.approx(best.duration_s)
    assert res.ratio <= 1.0
    assert res.evaluated < SMALL.size
    # the numbers the result reports are the plan's own bound
    assert requirement_ratio(evaluate_plan(res.plan.manoeuvres, paper), req)[0] == pytest.approx(res.ratio)


def test_a_feasible_requirement_is_met_on_the_default_grid(paper):
    req = Requirement(bias_rad_s=0.2 * DEG_PER_H, scale=50 * PPM, misalignment_rad=10 * ARCSEC)
    res = optimise_plan(paper, req)
    assert res.feasible and res.ratio <= 1.0
    ev = res.evaluation
    assert (ev["sigma_bias_deg_h"] <= 0.2).all() and (ev["sigma_scale_ppm"] <= 50).all()
    assert (ev["sigma_misalignment_arcsec"][~np.eye(3, dtype=bool)] <= 10).all()
    for lim, w in zip(res.plan.axes, res.plan.rates, strict=True):
        assert w <= lim.rate_max
    assert res.plan.settings.boresight_turn


def test_an_infeasible_requirement_is_reported_with_the_best_found(paper):
    req = Requirement(bias_rad_s=0.01 * DEG_PER_H, scale=5 * PPM, misalignment_rad=1 * ARCSEC)
    res = optimise_plan(paper, req)
    assert not res.feasible
    assert res.ratio > 1.0 and res.limiting
    assert "no plan on the grid meets the requirement" in res.reason
    assert res.evaluated == len(SearchGrid().rate_fractions) * len(SearchGrid().holds_s)  # the tops only


def test_a_requirement_needs_a_positive_value():
    with pytest.raises(OrbcalInputError):
        Requirement()
    with pytest.raises(OrbcalInputError):
        Requirement(scale=-1.0)
