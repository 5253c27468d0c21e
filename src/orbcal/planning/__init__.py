"""Calibration manoeuvre planning: the sequence, its Cramér-Rao bound, and the search for
the shortest plan that meets a requirement (``orbcal plan``, ``docs/planning.md``)."""

from orbcal.planning.evaluate import evaluate_plan, predicted_star_fixes
from orbcal.planning.io import plan_document, plan_info, read_plan_file, write_plan
from orbcal.planning.limits import AxisLimits, axis_limits, boresight_B, calibration_axes
from orbcal.planning.optimise import OptimiseResult, Requirement, SearchGrid, optimise_plan
from orbcal.planning.sequence import Plan, PlanSettings, calibration_sequence, plan_segments, scenario_with_plan

__all__ = ["AxisLimits", "OptimiseResult", "Plan", "PlanSettings", "Requirement", "SearchGrid", "axis_limits",
           "boresight_B", "calibration_axes", "calibration_sequence", "evaluate_plan", "optimise_plan",
           "plan_document", "plan_info", "plan_segments", "predicted_star_fixes", "read_plan_file",
           "scenario_with_plan", "write_plan"]
