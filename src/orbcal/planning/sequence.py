"""The calibration manoeuvre sequence: holds and ±360° turns, as scenario ``[[manoeuvres]]``.

The default plan (``docs/planning.md``):

1. an initial hold of ``10 T_s`` (``T_s`` the zero-drift observer's 2 % settling time,
   :data:`orbcal.calibration.paper.prepare.DEFAULT_SETTLING_S` = 30 s, so 300 s): ``2 T_s``
   for its transient to decay (the steady-state rule of
   :mod:`orbcal.calibration.paper.zero_drift`) and eight more for the first zero-drift
   average (three batch means of ``2.5 T_s``);
2. for each of two axes orthogonal to the star-tracker boresight, then for the boresight
   itself: +360°, hold, −360°, hold. The reversal separates the bias from the scale factor
   (``references.md``: a constant-rate turn alone confounds them); a rotation about axis j
   makes only column j of ``M`` observable, so the boresight turn is what determines the
   boresight column;
3. when the scenario declares a star-tracker latency (``latency_steps``, default: then), a
   +90°, −90° reversal (no hold between) at the same rate after each axis's ±360° pair: τ
   shows only where the rate changes (a constant-rate turn cannot tell it from a rotation
   about the rate axis, ``docs/planning.md``); the reversal doubles the rate changes about the
   axis at a quarter of the time of another ±360° pair;
4. all of it ``repeat`` times (the initial hold once).

Rates and accelerations are the largest the wheels and sensors allow
(:mod:`orbcal.planning.limits`), rounded down to 0.01 °/s and 0.001 °/s².
"""

import math
from dataclasses import dataclass

import numpy as np

from orbcal.calibration.paper.prepare import DEFAULT_SETTLING_S
from orbcal.errors import OrbcalInputError
from orbcal.guidance.segments import build_segments
from orbcal.planning.limits import AxisLimits, axis_limits, boresight_B, calibration_axes
from orbcal.planning.unit import declares_latency
from orbcal.scenario import manoeuvre_list, scenario_from_dict
from orbcal.units import DEG

__all__ = ["PlanSettings", "Plan", "calibration_sequence", "default_initial_hold_s", "plan_segments",
           "scenario_with_plan", "DEFAULT_HOLD_S"]

DEFAULT_HOLD_S = 120.0  # 4 T_s: the observer's 2 T_s transient after a turn, then a steady stretch
AXIS_ROLES = ("⊥ boresight", "⊥ boresight", "boresight")


def default_initial_hold_s(settling_time_s=DEFAULT_SETTLING_S):
    """``10 T_s`` (s): the observer's transient (2 T_s) and three batch means (module docstring)."""
    return 10.0 * settling_time_s


@dataclass(frozen=True)
class PlanSettings:
    """What shapes a plan (SI). ``None`` means: the default of :func:`calibration_sequence`.

    boresight_B : boresight in B (default ``C_BS e_z`` of the nominal ``q_BS``).
    rate_cap, accel_cap : user caps (rad/s, rad/s²) on top of the wheel and sensor limits.
    rate_fraction : the fraction of each axis's admissible rate that is flown (0, 1].
    hold_s : the hold after each turn (s). initial_hold_s : the first hold (s).
    repeat : how many times the turn blocks are flown.
    boresight_turn : include the ±360° pair about the boresight.
    latency_steps : add the ±90° reversal after each axis's turns (rate changes for the
        latency); ``None``: when the scenario declares a latency.
    """

    boresight_B: tuple | None = None
    rate_cap: float | None = None
    accel_cap: float | None = None
    rate_fraction: float = 1.0
    hold_s: float = DEFAULT_HOLD_S
    initial_hold_s: float | None = None
    repeat: int = 1
    boresight_turn: bool = True
    latency_steps: bool | None = None


@dataclass
class Plan:
    """A calibration sequence.

    Attributes
    ----------
    manoeuvres : list of dict
        Scenario ``[[manoeuvres]]`` entries (the TOML keys of ``docs/scenario.md``).
    axes : list of AxisLimits
        The limits of each turn axis flown (in order: a1, a2[, boresight]).
    rates : list of float
        The rate flown about each axis (rad/s), ``accels`` the acceleration (rad/s²).
    boresight_B : ndarray, shape (3,)
    duration_s : float
    settings : PlanSettings
    latency_steps : bool
        The ±90° reversals are in the plan.
    """

    manoeuvres: list
    axes: list
    rates: list
    accels: list
    boresight_B: np.ndarray
    duration_s: float
    settings: PlanSettings
    latency_steps: bool = False


def _round_down(x, step):
    return max(step, math.floor(x / step + 1e-9) * step)


def _check_settings(s: PlanSettings):
    if not 0 < s.rate_fraction <= 1:
        raise OrbcalInputError(f"rate fraction: expected 0 < f <= 1, got {s.rate_fraction}")
    if not s.hold_s >= 0:
        raise OrbcalInputError(f"--hold-s: expected >= 0 s, got {s.hold_s}")
    if s.initial_hold_s is not None and not s.initial_hold_s > 0:
        raise OrbcalInputError(f"--initial-hold-s: expected > 0 s, got {s.initial_hold_s}")
    if int(s.repeat) != s.repeat or s.repeat < 1:
        raise OrbcalInputError(f"--repeat: expected a whole number >= 1, got {s.repeat}")
    for name, v in (("--rate-deg-s", s.rate_cap), ("--accel-deg-s2", s.accel_cap)):
        if v is not None and not v > 0:
            raise OrbcalInputError(f"{name}: expected > 0, got {v / DEG}")


def _axis_label(a):
    return "[" + ", ".join(f"{x:.3g}" for x in a) + "]"


def calibration_sequence(params, settings: PlanSettings | None = None) -> Plan:
    """The calibration plan for the spacecraft and sensors of ``params`` (module docstring).

    Parameters
    ----------
    params : SimParams
        From :func:`orbcal.scenario.build_params`.
    settings : PlanSettings, optional

    Returns
    -------
    Plan
    """
    s = settings or PlanSettings()
    _check_settings(s)
    b_B = boresight_B(params, s.boresight_B)
    axes = calibration_axes(b_B)
    if not s.boresight_turn:
        axes = axes[:2]
    limits: list[AxisLimits] = [axis_limits(params, a, rate_cap=s.rate_cap, accel_cap=s.accel_cap) for a in axes]
    rates, accels = [], []
    for lim in limits:
        rates.append(_round_down(s.rate_fraction * lim.rate_max / DEG, 0.01) * DEG)
        accels.append(_round_down(lim.accel_max / DEG, 0.001) * DEG)
    h0 = default_initial_hold_s() if s.initial_hold_s is None else float(s.initial_hold_s)
    man = [{"type": "hold", "duration_s": h0, "label": "initial hold: the zero-drift observer settles"}]
    steps = declares_latency(params) if s.latency_steps is None else bool(s.latency_steps)
    for r in range(int(s.repeat)):
        for k, (lim, w, acc) in enumerate(zip(limits, rates, accels, strict=True)):
            role = AXIS_ROLES[k]
            passes = f" (pass {r + 1})" if s.repeat > 1 else ""
            turns = [(360.0, s.hold_s, s.hold_s, "")]
            if steps:  # a reversal without a hold between: the rate changes by 2ω in one ramp
                turns.append((90.0, 0.0, s.hold_s, ", reversal: rate changes for the latency"))
            for angle, hold_plus, hold_minus, why in turns:
                for sign, hold in ((1.0, hold_plus), (-1.0, hold_minus)):
                    man.append({
                        "type": "rotate", "axis_B": [float(x) for x in lim.axis_B], "angle_deg": angle * sign,
                        "rate_deg_s": round(w / DEG, 6), "accel_deg_s2": round(acc / DEG, 6),
                        "hold_after_s": float(hold),
                        "label": f"{'+' if sign > 0 else '-'}{angle:g} about {_axis_label(lim.axis_B)} ({role}{why})"
                                 + passes,
                    })
    segs = plan_segments(man)
    duration = build_segments(segs, np.array([1.0, 0, 0, 0])).t_end
    return Plan(manoeuvres=man, axes=limits, rates=rates, accels=accels, boresight_B=b_B, duration_s=duration,
                settings=s, latency_steps=steps)



def plan_segments(manoeuvres):
    """Scenario ``[[manoeuvres]]`` dicts (TOML keys) to guidance segments (SI), validated."""
    return manoeuvre_list(scenario_from_dict({"manoeuvres": list(manoeuvres)}, "plan"))


def scenario_with_plan(scenario, manoeuvres, info=None):
    """A copy of ``scenario`` that flies ``manoeuvres`` (once: its ``simulation.duration_s`` is
    dropped), as the TOML document (dict) and as a validated :class:`Scenario`.

    ``info`` goes to the scenario's ``[calibration_plan]`` table (informational).
    """
    doc = scenario.model_dump(exclude_unset=True, exclude_none=True)
    doc.pop("manoeuvres", None)
    doc.pop("calibration_plan", None)
    sim = doc.get("simulation", {})
    sim.pop("duration_s", None)
    if sim:
        doc["simulation"] = sim
    doc["name"] = f"{scenario.name}-plan"
    if info:
        doc["calibration_plan"] = info
    doc["manoeuvres"] = list(manoeuvres)
    return doc, scenario_from_dict(doc, "planned scenario")
