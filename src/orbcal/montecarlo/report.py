"""``report.html`` of a campaign: self-contained (figures as base64 PNG, the house CSS inline).

Figures (matplotlib objects, no pyplot): per method the error histogram of each parameter
with ±σ (the mean reported σ) and the normal density it implies; |error| against σ; rms z
per parameter and method with its 95 % band for the number of runs; the NEES with its χ²
interval; with the closed loop, the pointing-gain distribution. Tables: the summary, the
worst runs and the failures with their seeds (``--replay RUN`` reruns one). Display units
as the calibration report: bias °/h, δK ppm, δΨ arcsec.
"""

import base64
import html
import importlib.resources
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.stats import chi2

from orbcal.montecarlo.runs import PARAMETERS, POINTING_GAIN
from orbcal.montecarlo.summary import NEES_DOF, columns_of
from orbcal.report._plot import png_bytes
from orbcal.report.tables import Table
from orbcal.units import ARCSEC, DEG_PER_H, PPM

__all__ = ["write_campaign_report", "render_campaign_report", "campaign_figures", "display_unit"]

METHOD_COLORS = {"batch": "tab:blue", "paper": "tab:orange", "ekf": "tab:green"}


def new_figure(nrows, ncols, *, width, height, **adjust):
    """A figure and its axes array (2-D) with a fixed layout: constrained layout costs more
    than the drawing for these small-multiple grids."""
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    fig.subplots_adjust(**{"left": 0.08, "right": 0.98, "bottom": 0.12, "top": 0.9, "wspace": 0.3, "hspace": 0.45,
                           **adjust})
    return fig, axes


def display_unit(p: str):
    """``(scale SI per display unit, unit label)`` of parameter ``p``."""
    if p.startswith("b_"):
        return DEG_PER_H, "°/h"
    if p.startswith(("dK_", "dk_")):  # the triad's δK, a unit gyro's scale-factor error
        return PPM, "ppm"
    return ARCSEC, "arcsec"


def _label(p):
    head, axes = p.split("_", 1)
    return {"b": "b", "dK": "δK", "dPsi": "δΨ"}[head] + "_" + axes


def _color(m, k):
    return METHOD_COLORS.get(m, f"C{k + 3}")


def _ok(c, m):
    return (c["method"] == m) & (c["status"] == "ok")


def fig_error_histograms(c, m):
    """Histogram of estimate − truth per parameter, ±mean σ dashed, N(0, σ̄) dotted."""
    fig, axes = new_figure(4, 3, width=10.0, height=10.0, bottom=0.04, top=0.93)
    ok = _ok(c, m)
    for k, p in enumerate(PARAMETERS):
        ax = axes.flat[k]
        scale, unit = display_unit(p)
        e, s = c[f"err_{p}"][ok] / scale, c[f"sigma_{p}"][ok] / scale
        fin = np.isfinite(e) & np.isfinite(s)
        e, s = e[fin], s[fin]
        if e.size:
            counts, edges, _ = ax.hist(e, bins=max(5, min(40, int(np.sqrt(e.size)) * 2)), color=_color(m, 0),
                                       alpha=0.6)
            sm = float(s.mean())
            for x in (-sm, sm):
                ax.axvline(x, color="k", ls="--", lw=1)
            if sm > 0:
                xs = np.linspace(min(edges[0], -3 * sm), max(edges[-1], 3 * sm), 200)
                width = edges[1] - edges[0]
                ax.plot(xs, e.size * width * np.exp(-0.5 * (xs / sm) ** 2) / (sm * np.sqrt(2 * np.pi)), "k:", lw=1)
        ax.set_title(f"{_label(p)} ({unit})", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"{m}: estimate − truth per run; dashed ±σ (mean reported), dotted N(0, σ)", fontsize=10)
    return fig


def fig_error_vs_sigma(c, methods):
    """|estimate − truth| against the reported σ per parameter group, with |e| = σ and 3σ."""
    groups = [("bias b", "b_"), ("scale factor δK", "dK_"), ("misalignment δΨ", "dPsi_")]
    fig, axes = new_figure(1, 3, width=11.0, height=3.8)
    for g, (title, prefix) in enumerate(groups):
        ax = axes[0, g]
        lo, hi = np.inf, 0.0
        for k, m in enumerate(methods):
            ok = _ok(c, m)
            es, ss = [], []
            for p in PARAMETERS:
                if p.startswith(prefix):
                    scale, unit = display_unit(p)
                    es.append(np.abs(c[f"err_{p}"][ok]) / scale)
                    ss.append(c[f"sigma_{p}"][ok] / scale)
            e, s = np.concatenate(es), np.concatenate(ss)
            fin = np.isfinite(e) & np.isfinite(s) & (s > 0) & (e > 0)
            if fin.any():
                ax.scatter(s[fin], e[fin], s=8, alpha=0.6, color=_color(m, k), label=m)
                lo, hi = min(lo, s[fin].min(), e[fin].min()), max(hi, s[fin].max(), e[fin].max())
        if hi > 0 and np.isfinite(lo):
            xs = np.array([lo, hi])
            ax.plot(xs, xs, "k--", lw=1, label="|e| = σ")
            ax.plot(xs, 3 * xs, "k:", lw=1, label="|e| = 3σ")
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlabel(f"reported σ ({unit})")
        ax.set_ylabel(f"|estimate − truth| ({unit})")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7)
    return fig


def fig_rms_z(summary):
    """rms z per parameter and method; 1 for honest σ, with the 95 % band for n runs."""
    methods = list(summary["per_method"])
    fig, axes = new_figure(1, 1, width=10.0, height=3.8)
    ax = axes[0, 0]
    x = np.arange(len(PARAMETERS))
    w = 0.8 / max(1, len(methods))
    for k, m in enumerate(methods):
        z = [summary["per_method"][m]["parameters"][p]["rms_z"] for p in PARAMETERS]
        ax.bar(x + (k - (len(methods) - 1) / 2) * w, [np.nan if v is None else v for v in z], w,
               color=_color(m, k), label=m)
    n = max((summary["per_method"][m]["runs_ok"] for m in methods), default=0)
    if n > 0:
        lo, hi = np.sqrt(chi2.ppf([0.025, 0.975], n) / n)
        ax.axhspan(lo, hi, color="0.85", zorder=0, label=f"95 % band of an honest σ ({n} runs)")
    ax.axhline(1.0, color="k", lw=1)
    ax.set_xticks(x, [_label(p) for p in PARAMETERS], fontsize=8)
    ax.set_ylabel("rms(error / σ)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    return fig


def fig_nees(c, summary):
    """Per-run NEES histograms against the χ²(12) density; the mean NEES and its interval."""
    methods = list(summary["per_method"])
    fig, axes = new_figure(1, 2, width=11.0, height=3.8)
    ax = axes[0, 0]
    allv = []
    for k, m in enumerate(methods):
        v = c["nees"][_ok(c, m)]
        v = v[np.isfinite(v)]
        allv.append(v)
        if v.size:
            ax.hist(np.log10(np.clip(v, 1e-3, None)), bins=30, histtype="step", color=_color(m, k), lw=1.5,
                    density=True, label=m)
    xs = np.linspace(-1, max(3.0, max((np.log10(v.max()) for v in allv if v.size), default=3.0)), 300)
    ax.plot(xs, chi2.pdf(10**xs, NEES_DOF) * 10**xs * np.log(10), "k--", lw=1, label="χ²(12)")
    ax.set_xlabel("log10 NEES (12 parameters)")
    ax.set_ylabel("density")
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    for k, m in enumerate(methods):
        s = summary["per_method"][m]
        if s["nees_mean"] is None:
            continue
        lo, hi = s["nees_interval_95"]
        ax.fill_between([k - 0.3, k + 0.3], lo, hi, color="0.8")
        ax.plot([k], [s["nees_mean"]], "o", color=_color(m, k))
    ax.axhline(NEES_DOF, color="k", lw=1)
    ax.set_xticks(range(len(methods)), methods)
    ax.set_yscale("log")
    ax.set_ylabel("mean NEES (grey: 95 % interval)")
    return fig


def fig_pointing_gain(c, methods):
    """Distribution of the pointing gain (uncompensated / compensated pointing RMS)."""
    fig, axes = new_figure(1, 1, width=8.0, height=3.6)
    ax = axes[0, 0]
    for k, m in enumerate(methods):
        g = c[POINTING_GAIN][_ok(c, m)]
        g = g[np.isfinite(g) & (g > 0)]
        if g.size:
            ax.hist(np.log10(g), bins=30, histtype="step", lw=1.5, color=_color(m, k), label=f"{m} (median "
                    f"{np.median(g):.3g})")
    ax.axvline(0.0, color="k", lw=1)
    ax.set_xlabel("log10 pointing gain (uncompensated / compensated pointing RMS over the hold)")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    return fig


def campaign_figures(table, summary, runs):
    """``[(key, title, caption, png bytes)]`` of the campaign's figures."""
    c = columns_of(table, runs)
    methods = list(summary["per_method"])
    figs = []
    for m in methods:
        figs.append((f"hist-{m}", f"Errors of {m}", "Estimate − truth per run for each parameter, with ±σ "
                     "(the mean σ the method reports) and the normal density that σ implies.",
                     fig_error_histograms(c, m)))
    figs.append(("err-sigma", "Error against σ", "|estimate − truth| against the reported σ, one point a "
                 "parameter of a run; honest σ put two points in three below the dashed line.",
                 fig_error_vs_sigma(c, methods)))
    figs.append(("rms-z", "rms z", "sqrt(mean((error/σ)²)) per parameter and method: 1 when the σ are honest; "
                 "the band is where it falls 95 % of the time for honest σ and this many runs.", fig_rms_z(summary)))
    figs.append(("nees", "NEES", "e^T P^-1 e over the 12 parameters with the full covariance: χ²(12) for an honest "
                 "estimator; right, the mean of the runs against its 95 % interval.", fig_nees(c, summary)))
    if summary.get("closed_loop"):
        figs.append(("gain", "Pointing gain", "Closed-loop slew and hold flown with the raw gyro and with each "
                     "method's calibration: the ratio of the pointing RMS over the hold.",
                     fig_pointing_gain(c, methods)))
    return [(k, t, cap, png_bytes(f)) for k, t, cap, f in figs]


def _fmt(v, scale=1.0, digits=3):
    return "—" if v is None else f"{v / scale:.{digits}g}"


def _tables(summary):
    out = []
    for m, s in summary["per_method"].items():
        rows = []
        for p in PARAMETERS:
            q = s["parameters"][p]
            scale, unit = display_unit(p)
            rows.append([f"{_label(p)} ({unit})", _fmt(q["mean_error"], scale), _fmt(q["std_error"], scale),
                         _fmt(q["mean_sigma"], scale), _fmt(q["rms_z"])])
        lo, hi = s["nees_interval_95"]
        note = (f"runs ok {s['runs_ok']}, failed {s['runs_failed']}; NEES mean {_fmt(s['nees_mean'])} "
                f"(95 % interval [{_fmt(lo)}, {_fmt(hi)}]"
                + ("" if s["nees_inside"] is None else (": inside" if s["nees_inside"] else ": OUTSIDE")) + ")")
        if s.get("pointing_gain"):
            g = s["pointing_gain"]
            note += f"; pointing gain median {_fmt(g['median'])} (5–95 %: {_fmt(g['p05'])} – {_fmt(g['p95'])})"
        out.append(Table(f"{m}", ["parameter", "mean error", "std error", "mean σ", "rms z"], rows, note=note,
                         key=f"summary-{m}"))
    return out


def _worst_table(summary, runs):
    rows = []
    for m, s in summary["per_method"].items():
        for w in s["worst_runs"]:
            rows.append([m, str(w["run"]), str(w["seed"]), _fmt(w["nees"]), f"--replay {w['run']}"])
    for f in summary["failures"]:
        rows.append([f["method"], str(f["run"]), str(f["seed"]), f["status"], f"--replay {f['run']}"])
    return Table("The worst runs by NEES, and the failed runs", ["method", "run", "seed", "NEES or status",
                                                                   "rerun alone"], rows, key="worst")


def render_campaign_report(table, summary, spec, runs, figures=None) -> str:
    """The report's HTML text."""
    e = html.escape
    figures = campaign_figures(table, summary, runs) if figures is None else figures
    css = importlib.resources.files("orbcal.report").joinpath("report.css").read_text(encoding="utf-8")
    parts = [f"<h1>orbcal Monte Carlo campaign</h1><p>scenario {e(str(summary['scenario']))}, campaign seed "
             f"{summary['campaign_seed']}, {runs} runs ({summary['runs_ok']} ok, {summary['runs_failed']} failed, "
             f"{summary['runs_missing']} missing), methods {e(', '.join(summary['methods']))}, duration "
             f"{e(str(summary['duration_s'] or 'the scenario'))} s"
             + (", with the closed loop" if summary.get("closed_loop") else "") + ".</p>"]
    disp = spec.scenario.get("dispersions") or {}
    if disp:
        rows = [[k, ", ".join(f"{n} = {v}" for n, v in d.items() if v is not None)] for k, d in disp.items()]
        parts.append(Table("Dispersions", ["key", "distribution"], rows, key="dispersions").to_html())
    parts.append('<h2 id="summary">Summary per method</h2><p class="note">mean error: the estimator\'s bias; '
                 "std error: its scatter; mean σ: what it reports; rms z: 1 for honest σ.</p>")
    parts += ['<div class="scroll">' + t.to_html() + "</div>" for t in _tables(summary)]
    parts.append('<h2 id="figures">Figures</h2>')
    for key, title, cap, png in figures:
        b64 = base64.b64encode(png).decode("ascii")
        parts.append(f'<figure id="{e(key)}"><img src="data:image/png;base64,{b64}" alt="{e(title)}">'
                     f"<figcaption><b>{e(title)}.</b> {e(cap)}</figcaption></figure>")
    parts.append('<h2 id="worst">Worst runs</h2><div class="scroll">' + _worst_table(summary, runs).to_html()
                 + "</div>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>orbcal Monte Carlo — {e(str(summary['scenario']))}</title><style>{css}</style></head>"
            "<body>\n" + "\n".join(parts) + "\n</body></html>\n")


def write_campaign_report(out_dir, table, summary, spec, runs) -> Path:
    """Write ``out_dir/report.html``; returns its path."""
    path = Path(out_dir) / "report.html"
    tmp = path.with_name(".report.html.tmp")
    tmp.write_text(render_campaign_report(table, summary, spec, runs), encoding="utf-8")
    tmp.replace(path)
    return path
