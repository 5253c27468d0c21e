"""The shortest plan on a grid that meets a required 1σ per parameter, by the Cramér-Rao bound.

The plan's shape is fixed (:mod:`orbcal.planning.sequence`: an initial hold, then ±360°
about two axes orthogonal to the boresight and about the boresight, each turn followed by a
hold, the turn blocks repeated); the search chooses, on the grid of :class:`SearchGrid`,

- the rate, as a fraction of each axis's admissible rate (wheels, star tracker, gyro),
- the hold after each turn,
- the initial hold (the cheapest way to buy bias information: no wheel momentum),
- the number of repetitions of the turn blocks.

A unit of N gyros, several heads or a declared latency (:func:`~orbcal.planning.unit.uses_unit_bound`)
is evaluated with the general unit's bound, the latency estimated when the scenario declares
one; such plans carry the ±90° reversals (``PlanSettings.latency_steps``).

The search assumes that more data never worsens the bound: a longer initial hold or one
more repetition can only add information, so for each (rate, hold) pair the candidates
that meet the requirement form an up-set in (initial hold, repetitions). First, the
largest candidate of each pair is evaluated: if none meets the requirement no candidate
does, and the best of them (the smallest worst ratio σ/required) is reported. Otherwise
each pair's frontier is walked as a staircase (repetitions up, initial hold down; at most
``len(repeats) + len(initial_holds)`` bounds a pair), skipping candidates no shorter than the
best found so far; the shortest passing candidate is the least-time plan on the grid.
"""

import time
from dataclasses import dataclass, field, replace

import numpy as np

from orbcal.errors import OrbcalInputError
from orbcal.planning.evaluate import evaluate_plan
from orbcal.planning.sequence import Plan, PlanSettings, calibration_sequence
from orbcal.planning.unit import declares_latency, evaluate_unit_plan, uses_unit_bound

__all__ = ["Requirement", "SearchGrid", "OptimiseResult", "optimise_plan", "requirement_ratio"]


@dataclass(frozen=True)
class Requirement:
    """Required 1σ (SI); ``None``: no requirement on that group.

    bias_rad_s : every axis of ``b``. scale : every ``δK``. misalignment_rad : every ``δΨ``
    (for a unit: both axis-error angles of every gyro). latency_s : the latency τ (s; only
    when the scenario declares one).
    """

    bias_rad_s: float | None = None
    scale: float | None = None
    misalignment_rad: float | None = None
    latency_s: float | None = None

    def __post_init__(self):
        vals = (self.bias_rad_s, self.scale, self.misalignment_rad, self.latency_s)
        if all(v is None for v in vals):
            raise OrbcalInputError("--optimise: give at least one of --require-bias, --require-scale, --require-mis, "
                                   "--require-latency")
        for name, v in zip(("--require-bias", "--require-scale", "--require-mis", "--require-latency"), vals,
                           strict=True):
            if v is not None and not v > 0:
                raise OrbcalInputError(f"{name}: expected a positive 1σ, got {v}")


@dataclass(frozen=True)
class SearchGrid:
    """The candidate values (documented in ``docs/planning.md``)."""

    rate_fractions: tuple = (1.0, 0.5)
    holds_s: tuple = (30.0, 60.0, 120.0)
    initial_holds_s: tuple = (60.0, 300.0, 900.0, 1800.0, 3600.0)
    repeats: tuple = (1, 2, 3, 4, 5, 6)

    @property
    def size(self):
        return len(self.rate_fractions) * len(self.holds_s) * len(self.initial_holds_s) * len(self.repeats)


@dataclass
class OptimiseResult:
    """The search's answer.

    feasible : a grid plan meets the requirement; ``plan``/``evaluation`` are then the
        shortest, else the best found (smallest worst ratio).
    ratio : the worst σ/required over the required parameters of ``plan`` (<= 1: met).
    limiting : the parameter names at that worst ratio.
    evaluated, candidates : bounds computed, grid size. elapsed_s : wall time.
    """

    feasible: bool
    plan: Plan
    evaluation: dict
    ratio: float
    limiting: list
    evaluated: int
    candidates: int
    elapsed_s: float
    reason: str = ""
    trace: list = field(default_factory=list)


def requirement_ratio(ev: dict, req: Requirement):
    """Worst ``σ / required`` of an evaluation over the required parameters, and which. For a
    unit of N gyros (:func:`~orbcal.planning.unit.evaluate_unit_plan`) per gyro: ``b_i``,
    ``δk_i`` and both axis-error angles against the misalignment requirement."""
    ratios = {}
    if req.latency_s is not None:
        if ev.get("sigma_latency_s") is None:
            raise OrbcalInputError("--require-latency: the scenario declares no star-tracker latency "
                                   "(star_tracker.latency_s), so none is estimated")
        ratios["tau"] = ev["sigma_latency_s"] / req.latency_s
    if "sigma_axis_error_rad" in ev:
        for i in range(len(ev["sigma_bias_rad_s"])):
            if req.bias_rad_s is not None:
                ratios[f"b_{i + 1}"] = ev["sigma_bias_rad_s"][i] / req.bias_rad_s
            if req.scale is not None:
                ratios[f"δk_{i + 1}"] = ev["sigma_scale"][i] / req.scale
            if req.misalignment_rad is not None:
                for a, name in enumerate("uv"):
                    ratios[f"axis_{i + 1}{name}"] = ev["sigma_axis_error_rad"][i, a] / req.misalignment_rad
        worst = max(ratios.values())
        return float(worst), [k for k, v in ratios.items() if v >= worst * (1 - 1e-9)]
    ax = "xyz"
    for i in range(3):
        if req.bias_rad_s is not None:
            ratios[f"b_{ax[i]}"] = ev["sigma_bias_rad_s"][i] / req.bias_rad_s
        if req.scale is not None:
            ratios[f"δK_{ax[i]}"] = ev["sigma_scale"][i] / req.scale
        if req.misalignment_rad is not None:
            for j in range(3):
                if i != j:
                    ratios[f"δΨ_{ax[i]}{ax[j]}"] = ev["sigma_misalignment_rad"][i, j] / req.misalignment_rad
    worst = max(ratios.values())
    return float(worst), [k for k, v in ratios.items() if v >= worst * (1 - 1e-9)]


def optimise_plan(params, requirement: Requirement, *, base: PlanSettings | None = None,
                  grid: SearchGrid | None = None, outages=False, rrw=None) -> OptimiseResult:
    """The least-time plan on ``grid`` whose bound meets ``requirement`` (module docstring).

    Parameters
    ----------
    params : SimParams
        Spacecraft, wheels and sensors.
    requirement : Requirement
    base : PlanSettings, optional
        Boresight, user rate and acceleration caps; the grid sets ``rate_fraction``,
        ``hold_s``, ``initial_hold_s`` and ``repeat``. ``boresight_turn`` is always on;
        ``latency_steps`` as given (default: when the scenario declares a latency).
    grid : SearchGrid, optional
    outages, rrw : passed to :func:`~orbcal.planning.evaluate.evaluate_plan` (or
        :func:`~orbcal.planning.unit.evaluate_unit_plan`).

    Returns
    -------
    OptimiseResult
    """
    t_start = time.perf_counter()
    if requirement.latency_s is not None and not declares_latency(params):
        raise OrbcalInputError("--require-latency: the scenario declares no star-tracker latency "
                               "(star_tracker.latency_s), so none is estimated")
    notes = []
    fail = getattr(params, "failure_time", None)
    if fail is not None and np.isfinite(fail).any():
        # a failure at a fixed time would make a longer plan worse (the search's premise); plan for the unit
        gyros = ", ".join(f"{i + 1} ({fail[i]:g} s)" for i in np.flatnonzero(np.isfinite(fail)))
        notes.append(f"the search plans for the healthy unit: the scenario's failure of gyro(s) {gyros} is left out "
                     "(a failure at a fixed time makes a longer plan worse); --evaluate the plan to see it")
        params = replace(params, failure_time=None)
    base = replace(base or PlanSettings(), boresight_turn=True)
    grid = grid or SearchGrid()
    H0 = sorted(float(h) for h in grid.initial_holds_s)
    N = sorted(int(n) for n in grid.repeats)
    groups = [(f, h) for f in sorted(grid.rate_fractions, reverse=True) for h in sorted(grid.holds_s)]
    plans = {}
    for g in groups:
        for h0 in H0:
            for n in N:
                plans[g, h0, n] = calibration_sequence(
                    params, replace(base, rate_fraction=g[0], hold_s=g[1], initial_hold_s=h0, repeat=n))
    evaluated = {}
    trace = []

    def run(key):
        if key not in evaluated:
            plan = plans[key]
            if uses_unit_bound(params):  # N gyros, several heads or a latency: the general unit's bound
                ev = evaluate_unit_plan(plan.manoeuvres, params, rrw=rrw, outages=outages)
            else:
                ev = evaluate_plan(plan.manoeuvres, params, outages=outages, rrw=rrw)
            r, lim = requirement_ratio(ev, requirement)
            evaluated[key] = (r, lim, ev, plan)
            trace.append({"rate_fraction": key[0][0], "hold_s": key[0][1], "initial_hold_s": key[1],
                          "repeat": key[2], "duration_s": plan.duration_s, "ratio": r})
        return evaluated[key]

    def done(feasible, best, reason=""):
        r, lim, ev, plan = best
        ev["notes"] = notes + ev["notes"]
        return OptimiseResult(feasible, plan, ev, r, lim, len(evaluated), len(plans), time.perf_counter() - t_start,
                              reason, trace)

    # the largest candidate of each (rate, hold) group: if none passes, none on the grid does
    tops = {g: run((g, H0[-1], N[-1])) for g in groups}
    if all(v[0] > 1.0 for v in tops.values()):
        best = min(tops.values(), key=lambda v: v[0])
        return done(False, best, f"no plan on the grid meets the requirement: the best reaches {best[0]:.2f}x the "
                                 f"required σ of {', '.join(best[1])}")
    best_key, best_T = None, float("inf")
    for g in groups:
        if tops[g][0] > 1.0:
            continue
        # staircase along the frontier of the passing (initial hold, repeat) set
        i = len(H0) - 1
        for n in N:
            while i >= 0:
                key = (g, H0[i], n)
                if plans[key].duration_s >= best_T:  # cannot beat the best: try a shorter initial hold
                    i -= 1
                    continue
                if run(key)[0] > 1.0:
                    break
                best_key, best_T = key, plans[key].duration_s
                i -= 1
            if i < 0:
                break
    return done(True, evaluated[best_key])
