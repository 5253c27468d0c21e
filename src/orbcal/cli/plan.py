"""``orbcal plan``: write the calibration manoeuvre plan, evaluate a plan's Cramér-Rao bound,
or search for the shortest plan that meets a requirement (``docs/planning.md``)."""

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from orbcal.cli._common import EXIT_BAD_INPUT, console, err_console, guarded
from orbcal.errors import OrbcalInputError
from orbcal.units import ARCSEC, DEG, DEG_PER_H, DEG_PER_SQRT_H, PPM

__all__ = ["plan_command"]

_AX = "xyz"


def _vector(text, name):
    try:
        v = [float(x) for x in text.replace(" ", "").split(",")]
    except ValueError:
        v = []
    if len(v) != 3:
        raise OrbcalInputError(f"{name}: expected three numbers x,y,z, got {text!r}")
    return tuple(v)


def _fmt(x, spec):
    return format(x, spec) if math.isfinite(x) else "not determined"


def _axis(a):
    return "[" + ", ".join(f"{x:.4g}" for x in np.where(np.abs(a) < 5e-5, 0.0, a)) + "]"


def _print_plan(plan):
    console.print(f"calibration plan: {plan.duration_s:.0f} s ({plan.duration_s / 60:.1f} min), star-tracker "
                  f"boresight in B {_axis(plan.boresight_B)}", markup=False)
    tab = Table()
    for c in ("turns about", "axis_B", "°/s", "°/s²", "rate limited by", "wheels allow °/s"):
        tab.add_column(c, justify="right" if "°" in c else "left")
    names = ("⊥ boresight 1", "⊥ boresight 2", "boresight")
    for k, (lim, w, a) in enumerate(zip(plan.axes, plan.rates, plan.accels, strict=True)):
        tab.add_row(names[k], _axis(lim.axis_B), f"{w / DEG:.2f}", f"{a / DEG:.3f}", lim.limited_by,
                    f"{lim.rate_wheels / DEG:.2f}")
    console.print(tab)
    s = plan.settings
    console.print(f"initial hold {plan.manoeuvres[0]['duration_s']:.0f} s, hold after each turn {s.hold_s:.0f} s, "
                  f"turn blocks flown {s.repeat}x", markup=False)
    if plan.latency_steps:
        console.print("after each axis's ±360° pair a +90°, −90° reversal: rate changes that show the star "
                      "tracker's latency (a constant-rate turn cannot tell it from a misalignment about the rate "
                      "axis)", markup=False, soft_wrap=True)


def _print_bound(ev, title, requirement=None):
    nz = ev["noise"]
    st = np.asarray(nz["star_sigma"]) / ARCSEC
    console.print(f"{title}: {ev['duration_s']:.0f} s; gyro ARW {nz['gyro_arw'] / DEG_PER_SQRT_H:.4g} °/√h at "
                  f"{nz['gyro_hz']:g} Hz, RRW {nz['gyro_rrw']:.3g} rad/s^1.5, star tracker "
                  f"{st[0]:g}/{st[1]:g}/{st[2]:g}″ (x/y/boresight) at {nz['star_hz']:g} Hz")
    tab = Table(title="predicted 1σ (Cramér-Rao bound)")
    for c in ("axis", "bias °/h", "bias rad/s", "δK ppm", "δΨ_i,x ″", "δΨ_i,y ″", "δΨ_i,z ″"):
        tab.add_column(c, justify="right")
    mis = ev["sigma_misalignment_arcsec"]
    for i in range(3):
        row = [_AX[i], _fmt(ev["sigma_bias_deg_h"][i], ".3g"), _fmt(ev["sigma_bias_rad_s"][i], ".2e"),
               _fmt(ev["sigma_scale_ppm"][i], ".3g")]
        row += ["—" if i == j else _fmt(mis[i, j], ".3g") for j in range(3)]
        tab.add_row(*row)
    console.print(tab)
    _print_requirement(requirement, unit=False)
    if ev["not_determined"]:
        console.print("[bold]not determined by this plan[/bold] (bound near the planning prior): "
                      + ", ".join(ev["not_determined"]))
    for note in ev["notes"]:
        console.print(f"note: {note}", soft_wrap=True, markup=False)


def _print_requirement(req, unit):
    if req is None:
        return
    parts = []
    if req.bias_rad_s is not None:
        parts.append(f"bias {req.bias_rad_s / DEG_PER_H:g} °/h")
    if req.scale is not None:
        parts.append(f"{'δk' if unit else 'δK'} {req.scale / PPM:g} ppm")
    if req.misalignment_rad is not None:
        parts.append(f"{'axis error' if unit else 'δΨ'} {req.misalignment_rad / ARCSEC:g}″")
    if req.latency_s is not None:
        parts.append(f"latency {req.latency_s * 1e3:g} ms")
    console.print("required 1σ: " + ", ".join(parts))


def _not_determined_unit(ev):
    """What a unit's plan leaves undetermined, by name (the rule's parameter names in brackets)."""
    from orbcal.planning.unit import gyro_rows

    names = ev["not_determined"]
    out = []
    rows = {r["gyro"]: r for r in gyro_rows(ev)}
    for i in ev["channels_not_determined"]:
        own = [n for n in names if n == f"b_{i}" or n.startswith(f"M[{i - 1},")]
        out.append(f"gyro {i} {rows[i]['not_determined'] or 'row'} ({', '.join(own)})")
    for h in ev["heads_not_determined"]:
        own = [n for n in names if n.startswith(f"alpha_{h}_")]
        out.append(f"head {h} relative alignment ({', '.join(own)})")
    if "tau" in names:
        out.append("latency τ (tau)")
    return out


def _print_unit_bound(ev, title, requirement=None):
    from orbcal.planning.unit import gyro_rows

    nz = ev["noise"]
    arw = sorted({round(a / DEG_PER_SQRT_H, 6) for a in nz["gyro_arw"]})
    st = np.asarray(nz["star_sigma"]) / ARCSEC
    heads = ", ".join(f"{r[0]:g}/{r[1]:g}/{r[2]:g}″" for r in st)
    console.print(f"{title}: {ev['duration_s']:.0f} s; {len(ev['sigma_bias_rad_s'])} gyros, ARW "
                  f"{'/'.join(f'{a:.4g}' for a in arw)} °/√h at {nz['gyro_hz']:g} Hz; {len(st)} tracker head(s) "
                  f"{heads} (x/y/boresight) at {nz['star_hz']:g} Hz", markup=False)
    tab = Table(title="predicted 1σ per gyro (Cramér-Rao bound)")
    for c in ("gyro", "axis_B", "bias °/h", "bias rad/s", "δk ppm", "axis error u ″", "axis error v ″", "fails at s"):
        tab.add_column(c, justify="left" if c == "axis_B" else "right")
    for r in gyro_rows(ev):
        ax = r["axis_error_arcsec"]
        tab.add_row(str(r["gyro"]), _axis(np.asarray(r["axis_B"])), _fmt(_num(r["bias_deg_h"]), ".3g"),
                    _fmt(_num(r["bias_rad_s"]), ".2e"), _fmt(_num(r["scale_factor_ppm"]), ".3g"),
                    _fmt(_num(ax[0]), ".3g"), _fmt(_num(ax[1]), ".3g"),
                    "—" if r["failure_time_s"] is None else f"{r['failure_time_s']:g}")
    console.print(tab)
    if ev["sigma_alignment_arcsec"]:
        ht = Table(title="head alignment 1σ")
        for c in ("head", "x ″", "y ″", "z ″"):
            ht.add_column(c, justify="right")
        for h, v in ev["sigma_alignment_arcsec"].items():
            ht.add_row(str(h), *(_fmt(float(x), ".3g") for x in v))
        console.print(ht)
    if ev["latency_estimated"]:
        s_tau = ev["sigma_latency_s"]
        console.print(f"latency τ (stated {ev['latency_stated_s'] * 1e3:g} ms): 1σ "
                      + (f"{s_tau * 1e3:.3g} ms" if math.isfinite(s_tau) else "not determined"), markup=False)
    _print_requirement(requirement, unit=True)
    nd = _not_determined_unit(ev)
    if nd:
        console.print("[bold]not determined by this plan[/bold] (bound near the planning prior): " + "; ".join(nd))
    for note in ev["notes"]:
        console.print(f"note: {note}", soft_wrap=True, markup=False)


def _num(x):
    return float("inf") if x is None else float(x)


def _show(ev, title, requirement=None):
    if "sigma_axis_error_rad" in ev:
        _print_unit_bound(ev, title, requirement)
    else:
        _print_bound(ev, title, requirement)


def _json_extra(ev):
    """A unit's evaluation as tables: ``gyros`` (per gyro), ``star_heads``, ``latency_ms``."""
    from orbcal.planning.unit import gyro_rows

    if "sigma_axis_error_rad" not in ev:
        return {}
    extra = {"gyros": gyro_rows(ev),
             "star_heads": {str(h): {"relative_alignment_arcsec": [float(x) if math.isfinite(x) else None for x in v]}
                            for h, v in ev["sigma_alignment_arcsec"].items()}}
    if ev["latency_estimated"]:
        s_tau = ev["sigma_latency_s"]
        extra["latency_ms"] = s_tau * 1e3 if math.isfinite(s_tau) else None
    return extra


def _write_json(path, ev, extra=None):
    def conv(x):
        if isinstance(x, np.ndarray):
            return [conv(v) for v in x.tolist()] if x.ndim else conv(x.item())
        if isinstance(x, list):
            return [conv(v) for v in x]
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        if isinstance(x, float) and not math.isfinite(x):
            return None
        return x

    doc = {k: conv(v) for k, v in ev.items() if k != "cov"}
    doc.update(conv(_json_extra(ev)))
    doc.update(extra or {})
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=2, ensure_ascii=False), encoding="utf-8")


@guarded
def plan_command(
    scenario: Annotated[str | None, typer.Option(
        "--scenario", help="spacecraft and sensors: a scenario .toml or a built-in (default paper)")] = None,
    out: Annotated[Path, typer.Option("--out", help="the plan file to write")] = Path("plan.toml"),
    full: Annotated[bool, typer.Option(
        "--full", help="write a complete scenario (the --scenario with the plan's manoeuvres) instead of a "
                       "fragment")] = False,
    boresight_b: Annotated[str | None, typer.Option(
        "--boresight-B", help="star-tracker boresight in B, x,y,z (default C_BS e_z of the scenario's q_BS)")] = None,
    rate_deg_s: Annotated[float | None, typer.Option(help="cap on the turn rate (°/s)")] = None,
    accel_deg_s2: Annotated[float | None, typer.Option(help="cap on the angular acceleration (°/s²)")] = None,
    hold_s: Annotated[float, typer.Option(help="hold after each turn (s)")] = 120.0,
    initial_hold_s: Annotated[float | None, typer.Option(
        help="initial hold (s; default 10 settling times of the zero-drift observer, 300 s)")] = None,
    repeat: Annotated[int, typer.Option(help="fly the turn blocks this many times")] = 1,
    boresight_turn: Annotated[bool, typer.Option(
        "--boresight-turn/--no-boresight-turn", help="include the ±360° pair about the boresight")] = True,
    evaluate: Annotated[str | None, typer.Option(
        "--evaluate", help="print the bound of this plan fragment or scenario instead of planning")] = None,
    outages: Annotated[bool, typer.Option(
        "--outages/--no-outages", help="leave the star samples predicted lost to the Sun/Earth exclusions and "
        "the rate limit out of the bound (the default: the σ of what will be flown; --no-outages: every sample a "
        "fix)")] = True,
    optimise: Annotated[bool, typer.Option(
        "--optimise", help="search the shortest plan that meets the --require-* 1σ")] = False,
    require_bias: Annotated[float | None, typer.Option(help="required bias 1σ (°/h)")] = None,
    require_scale: Annotated[float | None, typer.Option(help="required scale-factor 1σ (ppm)")] = None,
    require_mis: Annotated[float | None, typer.Option(
        help="required misalignment 1σ (arcsec; for a unit of gyros: both axis-error angles)")] = None,
    require_latency: Annotated[float | None, typer.Option(
        help="required latency 1σ (ms; the scenario must declare a star-tracker latency)")] = None,
    latency_steps: Annotated[bool | None, typer.Option(
        "--latency-steps/--no-latency-steps",
        help="add a +90°, −90° reversal after each axis's turns (rate changes that show the latency; "
             "default: when the scenario declares a latency)")] = None,
    min_hold_s: Annotated[float, typer.Option(
        help="--optimise: shortest hold after a turn it may choose (s; 120 s suits the paper's methods)")] = 30.0,
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the numbers as JSON")] = None,
):
    """Write the calibration manoeuvre plan (a scenario fragment, or --full a scenario) and print
    its predicted 1σ; --evaluate prints the Cramér-Rao bound of a plan; --optimise searches the
    shortest plan that meets a requirement."""
    from orbcal.planning import PlanSettings, calibration_sequence
    from orbcal.planning.evaluate import evaluate_plan
    from orbcal.planning.io import plan_document, plan_info, read_plan_file, write_plan
    from orbcal.planning.optimise import Requirement, SearchGrid, optimise_plan
    from orbcal.planning.unit import evaluate_unit_plan, uses_unit_bound
    from orbcal.scenario import build_params, load_scenario, manoeuvre_list

    if evaluate is not None and optimise:
        raise OrbcalInputError("--evaluate and --optimise: give one of them")
    if not min_hold_s >= 0:
        raise OrbcalInputError(f"--min-hold-s: expected >= 0 s, got {min_hold_s}")
    if not optimise and any(v is not None for v in (require_bias, require_scale, require_mis, require_latency)):
        raise OrbcalInputError("--require-*: only with --optimise")

    if evaluate is not None:
        plan_sc, is_full = read_plan_file(evaluate)
        if scenario is None and is_full:
            sensor_sc, source = plan_sc, f"{evaluate} (its own sensors)"
        else:
            sensor_sc, source = load_scenario(scenario or "paper"), f"scenario {scenario or 'paper'}"
        params = build_params(sensor_sc)
        q_IB0 = plan_sc.spacecraft.q_IB0 if (is_full or "spacecraft" in plan_sc.model_fields_set) else None
        bound = evaluate_unit_plan if uses_unit_bound(params) else evaluate_plan
        ev = bound(manoeuvre_list(plan_sc), params, q_IB0=q_IB0, until=plan_sc.simulation.duration_s,
                   outages=outages)
        _show(ev, f"plan {evaluate} with the sensors of {source}")
        if json_out is not None:
            _write_json(json_out, ev, {"plan": str(evaluate), "sensors": source})
        return

    sc = load_scenario(scenario or "paper")
    params = build_params(sc)
    settings = PlanSettings(
        boresight_B=_vector(boresight_b, "--boresight-B") if boresight_b else None,
        rate_cap=rate_deg_s * DEG if rate_deg_s is not None else None,
        accel_cap=accel_deg_s2 * DEG if accel_deg_s2 is not None else None,
        hold_s=hold_s, initial_hold_s=initial_hold_s, repeat=repeat, boresight_turn=boresight_turn,
        latency_steps=latency_steps)
    extra = {}
    if optimise:
        req = Requirement(
            bias_rad_s=require_bias * DEG_PER_H if require_bias is not None else None,
            scale=require_scale * PPM if require_scale is not None else None,
            misalignment_rad=require_mis * ARCSEC if require_mis is not None else None,
            latency_s=require_latency * 1e-3 if require_latency is not None else None)
        grid = SearchGrid()
        holds = tuple(sorted({h for h in grid.holds_s if h >= min_hold_s} | {float(min_hold_s)}))
        res = optimise_plan(params, req, base=settings, grid=replace(grid, holds_s=holds), outages=outages)
        plan, ev = res.plan, res.evaluation
        st = plan.settings
        console.print(f"searched {res.evaluated} of {res.candidates} grid plans in {res.elapsed_s:.1f} s; "
                      f"{'shortest plan meeting the requirement' if res.feasible else 'best plan found'}: "
                      f"rate {st.rate_fraction:g} x the admissible, hold {st.hold_s:g} s, initial hold "
                      f"{st.initial_hold_s:g} s, {st.repeat} pass(es); worst σ/required {res.ratio:.2f} "
                      f"({', '.join(res.limiting)})")
        _print_plan(plan)
        _show(ev, "predicted", requirement=req)
        if json_out is not None:
            _write_json(json_out, ev, {"feasible": res.feasible, "ratio": res.ratio, "limiting": res.limiting,
                                       "evaluated": res.evaluated, "elapsed_s": res.elapsed_s})
        if not res.feasible:
            err_console.print(f"orbcal: error: {res.reason}; no plan written", markup=False, soft_wrap=True)
            raise typer.Exit(EXIT_BAD_INPUT)
        extra["requirement"] = {k: v for k, v in (("bias_deg_h", require_bias), ("scale_factor_ppm", require_scale),
                                                  ("misalignment_arcsec", require_mis),
                                                  ("latency_ms", require_latency)) if v is not None}
    else:
        plan = calibration_sequence(params, settings)
        bound = evaluate_unit_plan if uses_unit_bound(params) else evaluate_plan
        ev = bound(plan.manoeuvres, params, outages=outages)
        _print_plan(plan)
        _show(ev, "predicted")
        if json_out is not None:
            _write_json(json_out, ev)
    info = plan_info(plan, sc.name, ev, **extra)
    path = write_plan(out, plan_document(plan, info, scenario=sc if full else None))
    kind = (f"complete scenario ({sc.name} with the plan's manoeuvres): orbcal simulate {path} --out DIR"
            if full else "scenario fragment: replace a scenario's [[manoeuvres]] with its own, or use --full")
    console.print(f"wrote {path} ({kind})", soft_wrap=True, markup=False)
