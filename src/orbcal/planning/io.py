"""Plan files: the scenario fragment or the complete scenario ``orbcal plan`` writes, and the
plan or scenario ``orbcal plan --evaluate`` reads.

A *fragment* holds ``[calibration_plan]`` (informational: how the plan was made and its
predicted 1σ) and ``[[manoeuvres]]`` only; merged into a scenario (its ``[[manoeuvres]]``
replaced) it is flown by ``orbcal simulate``. A *full* plan is the given scenario with its
manoeuvres replaced by the plan's (and its ``simulation.duration_s`` dropped, so that the
plan is flown once): ``orbcal simulate plan.toml`` runs it directly.
"""

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from orbcal.errors import ScenarioError
from orbcal.planning.sequence import Plan, scenario_with_plan
from orbcal.provenance import provenance
from orbcal.scenario import load_scenario
from orbcal.units import DEG

__all__ = ["plan_info", "plan_document", "dumps_plan", "write_plan", "read_plan_file", "FRAGMENT_KEYS"]

FRAGMENT_KEYS = {"name", "description", "manoeuvres", "calibration_plan", "simulation"}


def _finite_or_str(x):
    """4 significant digits, or ``"not determined"`` for an infinite bound."""
    x = float(x)
    return float(f"{x:.4g}") if math.isfinite(x) else "not determined"


def plan_info(plan: Plan, scenario_name: str, evaluation: dict | None = None, **extra) -> dict:
    """The ``[calibration_plan]`` table: provenance, the settings, the axes and the bound."""
    s = plan.settings
    info = provenance(generator="orbcal plan", scenario=scenario_name)
    info.update({
        "duration_s": round(plan.duration_s, 3),
        "boresight_B": [float(x) for x in plan.boresight_B],
        "axes_B": [[float(x) for x in a.axis_B] for a in plan.axes],
        "rates_deg_s": [round(w / DEG, 6) for w in plan.rates],
        "accels_deg_s2": [round(a / DEG, 6) for a in plan.accels],
        "rate_limited_by": [a.limited_by for a in plan.axes],
        "hold_s": float(s.hold_s),
        "initial_hold_s": float(plan.manoeuvres[0]["duration_s"]),
        "repeat": int(s.repeat),
        "boresight_turn": bool(s.boresight_turn),
    })
    if plan.latency_steps:
        info["latency_steps"] = True
    if evaluation is not None and "sigma_axis_error_rad" in evaluation:
        info["predicted_sigma"] = _unit_sigma(evaluation)
        if evaluation["not_determined"]:
            info["not_determined"] = list(evaluation["not_determined"])
    elif evaluation is not None:
        ev = evaluation
        mis = ev["sigma_misalignment_arcsec"]
        info["predicted_sigma"] = {
            "bias_deg_h": [_finite_or_str(x) for x in ev["sigma_bias_deg_h"]],
            "scale_factor_ppm": [_finite_or_str(x) for x in ev["sigma_scale_ppm"]],
            "misalignment_arcsec": [[_finite_or_str(mis[i, j]) if i != j else 0.0 for j in range(3)]
                                    for i in range(3)],
            "star_exclusions_included": bool(ev["outages_included"]),
        }
        if ev["not_determined"]:
            info["not_determined"] = list(ev["not_determined"])
    info.update(extra)
    return info


def _unit_sigma(ev):
    """``predicted_sigma`` of a unit's evaluation: per gyro and per further head, and τ."""
    out = {
        "bias_deg_h": [_finite_or_str(x) for x in ev["sigma_bias_deg_h"]],
        "scale_factor_ppm": [_finite_or_str(x) for x in ev["sigma_scale_ppm"]],
        "axis_error_arcsec": [[_finite_or_str(x) for x in row] for row in ev["sigma_axis_error_arcsec"]],
        "star_exclusions_included": bool(ev["outages_included"]),
    }
    if ev["sigma_alignment_arcsec"]:
        out["relative_alignment_arcsec"] = {str(h): [_finite_or_str(x) for x in v]
                                            for h, v in ev["sigma_alignment_arcsec"].items()}
    if ev["sigma_latency_s"] is not None:
        out["latency_ms"] = _finite_or_str(1e3 * ev["sigma_latency_s"])
    return out


def plan_document(plan: Plan, info: dict, scenario=None) -> dict:
    """The TOML document: a fragment, or with ``scenario`` the complete scenario variant."""
    if scenario is None:
        return {"calibration_plan": info, "manoeuvres": list(plan.manoeuvres)}
    doc, _ = scenario_with_plan(scenario, plan.manoeuvres, info)
    return doc


def _clean(x):
    """TOML has no null: drop ``None`` values (recursively); numpy scalars to Python; keys as text
    (``failure_time_s = { 2 = 2160.0 }``: TOML's keys are strings, the scenario reads them back)."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items() if v is not None}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x if v is not None]
    if isinstance(x, np.generic):
        return x.item()
    return x


_ITEM = r"(?:[-+]?[0-9][0-9_.eE+-]*|[-+]?inf|nan|true|false|\[[^\[\]\n]*\])"
_ARRAY = re.compile(r"\[\n(?:[ ]*" + _ITEM + r",\n)+[ ]*\]")


def _compact_arrays(text):
    """tomli_w writes one array element a line; put arrays of numbers (and of such arrays) on one line."""
    while True:
        new = _ARRAY.sub(lambda m: "[" + ", ".join(x.strip().rstrip(",") for x in m.group(0).split("\n")[1:-1]) + "]",
                         text)
        if new == text:
            return text
        text = new


def dumps_plan(doc: dict) -> str:
    """``doc`` as TOML text, arrays of numbers on one line (checked to read back identical)."""
    doc = _clean(doc)
    text = tomli_w.dumps(doc)
    compact = _compact_arrays(text)
    return compact if tomllib.loads(compact) == tomllib.loads(text) else text


def write_plan(path, doc: dict) -> Path:
    """Write ``doc`` as TOML to ``path`` (parent folders created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps_plan(doc), encoding="utf-8")
    return path


def read_plan_file(path):
    """A plan fragment or scenario file (or a built-in scenario's name): ``(Scenario, is_full)``.

    ``is_full`` is true when the file has keys beyond a fragment's (spacecraft, sensors, ...).
    Raises :class:`ScenarioError` naming the file or key.
    """
    p = Path(path)
    sc = load_scenario(path)  # a file, or a built-in name
    if not sc.manoeuvres:
        raise ScenarioError(f"{p.name}: no [[manoeuvres]] to evaluate")
    if not p.exists():
        return sc, True
    data = tomllib.loads(p.read_text(encoding="utf-8"))
    return sc, bool(set(data) - FRAGMENT_KEYS)
