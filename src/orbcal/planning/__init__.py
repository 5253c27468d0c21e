"""Calibration manoeuvre planning: the sequence, its Cramér-Rao bound, and the search for
the shortest plan that meets a requirement (``orbcal plan``, ``docs/planning.md``)."""

from orbcal.planning.limits import AxisLimits, axis_limits, boresight_B, calibration_axes
from orbcal.planning.sequence import Plan, PlanSettings, calibration_sequence, plan_segments, scenario_with_plan

__all__ = ["AxisLimits", "Plan", "PlanSettings", "axis_limits", "boresight_B", "calibration_axes",
           "calibration_sequence", "plan_segments", "scenario_with_plan"]
