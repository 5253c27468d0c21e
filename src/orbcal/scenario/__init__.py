"""Scenarios: the TOML schema, the loader (files and built-ins) and the SI builder."""

from orbcal.scenario.builder import SimParams, build_params, manoeuvre_list
from orbcal.scenario.loader import builtin_names, load_scenario, scenario_from_dict
from orbcal.scenario.schema import Scenario

__all__ = ["Scenario", "SimParams", "build_params", "builtin_names", "load_scenario", "manoeuvre_list",
           "scenario_from_dict"]
