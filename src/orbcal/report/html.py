"""The self-contained HTML report: one file, figures embedded as base64 PNG, CSS inline.

>>> write_report(out, dataset=ds, results={"batch": r}, headline_method="batch")   # doctest: +SKIP
PosixPath('out/report.html')

The page loads nothing from elsewhere (no http, no files beside it). Its only script is a
self-check run on load that writes into ``<body>``'s data attributes how many images
decoded (``data-images-ok`` of ``data-images-total``) and how many tables show
(``data-tables-shown`` of ``data-tables-total``); the page reads the same without it.
Each figure is also written as a PNG into ``out_dir/figures/``.
"""

import base64
import html
import importlib.resources
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from orbcal import __version__
from orbcal.report import extract
from orbcal.report._plot import png_bytes
from orbcal.report.figures import (
    fig_bias_convergence,
    fig_misalignment_convergence,
    fig_normalised_errors,
    fig_scale_factor,
)
from orbcal.report.figures_loop import fig_attitude_error, fig_rate, rate_limits
from orbcal.report.tables import (
    Table,
    closed_loop_table,
    data_table,
    parameter_tables,
    scenario_table,
    sensor_table,
    warnings_list,
)

__all__ = ["write_report", "render_report", "build_figures", "ReportFigure", "FIGURE_FILES", "UNIT_FIGURE_FILES",
           "NOISE_FIGURE_FILES"]

FIGURE_FILES = {
    "fig1": "fig1_bias.png", "fig2": "fig2_scale_factor.png", "fig3": "fig3_rate_uncompensated.png",
    "fig4": "fig4_rate_compensated.png", "attitude": "fig5_attitude_error.png",
    "normalised": "fig6_normalised_error.png", "misalignment": "fig7_misalignment.png",
}
# a unit of N gyros or several heads adds these (drawn only then)
UNIT_FIGURE_FILES = {"parity": "fig8_parity.png", "heads": "fig9_head_usage.png"}
# drawn only when the gyro noise was identified from the data (meta.json silent): noise.json given
NOISE_FIGURE_FILES = {"allan": "fig10_allan.png"}

_SELF_CHECK = """<script>
window.addEventListener("load", function () {
  var imgs = document.images, ok = 0, i;
  for (i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; } }
  var tables = document.querySelectorAll("table.data"), shown = 0;
  for (i = 0; i < tables.length; i++) {
    var t = tables[i];
    if (t.offsetHeight > 0 && t.tBodies.length && t.tBodies[0].rows.length > 0) { shown++; }
  }
  var d = document.body.dataset;
  d.imagesTotal = imgs.length; d.imagesOk = ok;
  d.tablesTotal = tables.length; d.tablesShown = shown;
  d.selfCheck = "done";
});
</script>"""


@dataclass
class ReportFigure:
    """One figure of the report: its key (:data:`FIGURE_FILES`), section, caption, PNG, or
    ``png=None`` and ``skipped`` the reason it is not drawn."""

    key: str
    section: str
    title: str
    caption: str
    png: bytes | None = None
    skipped: str = ""

    @property
    def filename(self) -> str:
        return {**FIGURE_FILES, **UNIT_FIGURE_FILES, **NOISE_FIGURE_FILES}[self.key]


def _cap(key, title, section, caption, make, skip):
    if make is None:
        return ReportFigure(key, section, title, caption, skipped=skip)
    return ReportFigure(key, section, title, caption, png=png_bytes(make()))


def _unit_figures(results):
    """The parity residual and the heads' usage, when a result's diagnostics carry them (a unit
    of N > 3 gyros, several heads: the batch); nothing for a triad with one head."""
    from orbcal.report.figures_unit import fig_head_usage, fig_parity

    out = []
    for r in (results or {}).values():
        d = r.diagnostics or {}
        if "parity" in d:
            par = d["parity"]
            out.append(_cap("parity", "Parity residual against time", "calibration",
                            "The part of the N gyro measurements no rotation explains, Vᵀ(ω* − b) with the calibrated "
                            "M and b, against the ±3σ its ARW gives; red lines: the detected faults (dotted: a gyro "
                            "that stopped).",
                            lambda par=par, d=d: fig_parity(par["t"], par["p"], par["sigma"], d.get("faults", ())),
                            ""))
        if "star_head" in d and len(d.get("head_ids", ())) > 1:
            out.append(_cap("heads", "Star-tracker heads: usage against time", "calibration",
                            "Star samples of each head used by the estimate (and not used: gated, outside the gyro "
                            "span) per minute.",
                            lambda d=d: fig_head_usage(d["star_time"], d["star_head"], d["star_status"], d["head_ids"]),
                            ""))
        if out:
            return out
    return out


def _noise_figure(noise):
    """The Allan deviation of the noise identification the calibration used (``noise.json``)."""
    from orbcal.report.figures_noise import fig_allan_document

    spec = noise.get("spec", {})
    source = noise["selected"].replace("_", " ")
    used = ", ".join(f"{k} = {spec[k]:.4g} {spec['units'][k]}" for k in ("gyro_arw", "gyro_rrw")
                     if spec.get(k) is not None)
    return _cap("allan", "Allan deviation of the gyro noise identified from the data", "calibration",
                "meta.json states no gyro_arw or gyro_rrw, so the calibration assumed what the data show "
                f"(orbcal noise, docs/noise.md; from {source}: {used or 'nothing resolved'}). "
                "Log-log overlapping Allan deviation per gyro axis with its 68 % χ² band, the IEEE 952 fit and the "
                "maximum-likelihood Gauss-Markov + white model.",
                lambda: fig_allan_document(noise), "")


def build_figures(*, dataset, results, closed_loop_runs=None, noise=None):
    """Every figure the inputs allow, rendered (list of :class:`ReportFigure`); ``noise`` the
    ``noise.json`` document when the calibration identified the gyro noise from the data."""
    truth = dataset.truth
    figs = []
    bh = extract.bias_history(results)
    figs.append(_cap(
        "fig1", "Fig. 1 — zero-drift estimate against time", "calibration",
        "The observer's drift estimate Δω̂ (eq. 6) per gyro axis. In motion it also absorbs the scale and "
        "misalignment terms E ω, so only the shaded steady-state part (rest, transients excluded) is averaged; "
        "the black line is that average with its ±1σ band" + (", the red dashed line the true bias." if truth
                                                              else "."),
        None if bh is None else lambda: fig_bias_convergence(
            bh["t"], bh["b_hat_G"], steady_windows=bh["steady_windows"],
            truth_b_G=None if truth is None else truth.gyro_bias, estimate_b_G=bh["estimate_b_G"],
            estimate_sigma=bh["estimate_sigma"]),
        "Fig. 1 not drawn: no observer bias history (diagnostics key 'bias_history') among the results "
        "(the paper's method was not run)."))
    sf = extract.scale_factor_turns(results)
    figs.append(_cap(
        "fig2", "Fig. 2 — scale-factor error per manoeuvre", "calibration",
        "Each point is one single-axis turn's estimate of δK along its axis (±1σ from star-tracker and gyro "
        "noise and the bias uncertainty), drawn under its gyro axis; the black line is the least-squares δK "
        "over all turns with its ±1σ band" + (", the red dashed line the truth." if truth else "."),
        None if sf is None else lambda: fig_scale_factor(
            sf["t"], sf["estimate"], sf["sigma"], sf["axis"], about_gyro_axis=sf["about_gyro_axis"],
            final=sf["final"], final_sigma=sf["final_sigma"],
            truth=None if truth is None else truth.scale_factor_error),
        "Fig. 2 not drawn: no per-manoeuvre scale-factor estimates (diagnostics key 'turns') among the "
        "results (the paper's method was not run, or the data hold no turn)."))
    mh = extract.misalignment_history(results)
    figs.append(_cap(
        "misalignment", "Misalignment estimate of the geometric method", "calibration",
        "The recursive least-squares estimate of each off-diagonal element of δΨ as the rate windows come in "
        "(star-tracker rate against the bias- and scale-compensated gyro rate); the black line is the reported "
        "δΨ with its ±1σ band" + (", the red dashed line the truth." if truth else "."),
        None if mh is None else lambda: fig_misalignment_convergence(
            mh["t"], mh["E_hist"], final=mh["final"], final_sigma=mh["final_sigma"],
            truth=None if truth is None else truth.misalignment),
        "Misalignment history not drawn: no recursive least-squares history (diagnostics key 'rls_history') "
        "among the results (the geometric method was not run)."))
    figs += _unit_figures(results)
    if noise is not None:
        figs.append(_noise_figure(noise))
    ne = extract.normalised_errors(extract.with_steps(results), truth)
    figs.append(_cap(
        "normalised", "Normalised estimation errors", "calibration",
        "(estimate − truth)/σ per parameter and method: a consistent estimator scatters inside ±3 "
        "(the inner band is ±1). Beyond ±8 a triangle at the limit carries the value; parameters a method "
        "does not determine are not drawn.",
        None if ne is None else lambda: fig_normalised_errors(*ne),
        "Normalised errors not drawn: the dataset carries no truth."))
    if closed_loop_runs:
        series = {k: extract.loop_series(v) for k, v in closed_loop_runs.items()}
        lim = rate_limits(series.values())
        for key, run, fig_no in (("fig3", "uncompensated", 3), ("fig4", "compensated", 4)):
            s = series.get(run)
            what = ("raw gyro in the loop, star-tracker attitude propagated with it" if run == "uncompensated"
                    else "calibration applied, onboard Kalman filter")
            title = f"Fig. {fig_no} — angular rate in slew and hold, {run} ({what})"
            figs.append(_cap(
                key, title, "closed_loop",
                "Top: true rate in B (solid) and command (dashed), °/s; middle: rate minus command; bottom: "
                "the hold, zoomed. Both Figs. 3 and 4 share their axis limits.",
                None if s is None else (lambda s=s, short=f"Fig. {fig_no} — angular rate in slew and hold, {run}":
                                        fig_rate(s["t"], s["omega_B"], s["omega_R_B"], t_hold=s["t_hold"],
                                                 limits=lim, title=short)),
                f"Fig. {fig_no} not drawn: no {run} run."))
        t_hold = next(iter(series.values()))["t_hold"]
        figs.append(_cap(
            "attitude", "Attitude errors of both runs", "closed_loop",
            "Pointing error (true body frame as the star tracker realises it, against the command), the onboard "
            "knowledge error and the rate error, log scale; the shaded hold is where the metrics are taken.",
            lambda: fig_attitude_error(series, t_hold=t_hold), ""))
    return figs


def _img(f: ReportFigure) -> str:
    e = html.escape
    if f.png is None:
        return f'<p class="skip" id="{e(f.key)}">{e(f.skipped)}</p>'
    b64 = base64.b64encode(f.png).decode("ascii")
    return (f'<figure id="{e(f.key)}"><img src="data:image/png;base64,{b64}" alt="{e(f.title)}">'
            f"<figcaption><b>{e(f.title)}.</b> {e(f.caption)}</figcaption></figure>")


def _css() -> str:
    return importlib.resources.files("orbcal.report").joinpath("report.css").read_text(encoding="utf-8")


def _provenance(provenance, dataset):
    p = dict(provenance or {})
    if "orbcal_version" not in p:
        p["orbcal_version"] = __version__
    if "git_revision" not in p:
        from orbcal.provenance import git_revision

        p["git_revision"] = git_revision()
    p.setdefault("dataset", dataset.source or "(in memory)")
    p.setdefault("created_utc", datetime.now(UTC).isoformat(timespec="seconds"))
    return p


def _prov_value(v) -> str:
    if isinstance(v, list | tuple):
        return ", ".join(str(x) for x in v)
    if isinstance(v, dict):
        return "; ".join(f"{k} = {_prov_value(x)}" for k, x in v.items())
    return str(v)


def render_report(*, dataset, results, headline_method, scenario=None, closed_loop=None, closed_loop_runs=None,
                  provenance=None, figures=None, noise=None) -> str:
    """The report's HTML text (see :func:`write_report`); ``figures`` from :func:`build_figures`."""
    e = html.escape
    figures = build_figures(dataset=dataset, results=results, closed_loop_runs=closed_loop_runs, noise=noise) \
        if figures is None else figures
    by_section = {}
    for f in figures:
        by_section.setdefault(f.section, []).append(f)
    prov = _provenance(provenance, dataset)
    name = dataset.source or prov.get("dataset", "")
    parts = [f"<h1>orbcal calibration report</h1><p>{e(str(name))}</p>"]
    sections = [("provenance", "Provenance"), ("specs", "Scenario and sensors"), ("data", "Data"),
                ("results", "Calibration results"), ("figures", "Figures of the calibration")]
    if closed_loop is not None or closed_loop_runs:
        sections.append(("closed-loop", "Closed-loop experiment"))
    sections.append(("warnings", "Warnings"))
    parts.append("<nav><ol>" + "".join(f'<li><a href="#{k}">{e(t)}</a></li>' for k, t in sections) + "</ol></nav>")
    titles = dict(sections)

    parts.append(f'<h2 id="provenance">{titles["provenance"]}</h2><dl class="prov">')
    parts += [f"<dt>{e(str(k))}</dt><dd>{e(_prov_value(v))}</dd>" for k, v in prov.items()]
    parts.append("</dl>")

    parts.append(f'<h2 id="specs">{titles["specs"]}</h2>')
    parts.append('<div class="kv">' + sensor_table(dataset).to_html() + "</div>")
    if scenario is not None:
        sc = scenario_table(scenario)
        half = (len(sc.rows) + 1) // 2
        left = Table(sc.title, sc.columns, sc.rows[:half], key=sc.key)
        right = Table(sc.title + " (continued)", sc.columns, sc.rows[half:])
        parts.append('<details open><summary>Scenario (resolved)</summary><div class="kv two">'
                     + left.to_html() + right.to_html() + f'</div><p class="note">{e(sc.note)}</p></details>')

    parts.append(f'<h2 id="data">{titles["data"]}</h2><div class="kv">' + data_table(dataset, results).to_html()
                 + "</div>")

    parts.append(f'<h2 id="results">{titles["results"]}</h2>')
    flat = extract.with_steps(results)
    steps = "".join(f" Steps of {m}: {', '.join(r.steps)}." for m, r in results.items() if r.steps)
    if headline_method in results:
        parts.append(f"<p>Headline estimate (the top-level values of calibration.json): "
                     f"<b>{e(headline_method)}</b>. Methods run: {e(', '.join(results))}.{e(steps)}</p>")
    elif results:
        parts.append(f"<p>Methods run: {e(', '.join(results))}.{e(steps)}</p>")
    else:
        parts.append('<p class="skip">No calibration result was given.</p>')
    if results:
        for tab in parameter_tables(flat, dataset.truth, headline_method=headline_method):
            parts.append('<div class="scroll">' + tab.to_html() + "</div>")

    parts.append(f'<h2 id="figures">{titles["figures"]}</h2>')
    parts += [_img(f) for f in by_section.get("calibration", [])]

    if "closed-loop" in titles:
        parts.append(f'<h2 id="closed-loop">{titles["closed-loop"]}</h2>')
        if closed_loop is not None:
            parts.append(closed_loop_table(closed_loop).to_html())
        parts += [_img(f) for f in by_section.get("closed_loop", [])]
        if not closed_loop_runs:
            parts.append('<p class="skip">Figs. 3 and 4 not drawn: the runs\' time histories were not given.</p>')

    parts.append(f'<h2 id="warnings">{titles["warnings"]}</h2>')
    warns = warnings_list(dataset, flat)
    if warns:
        parts.append('<ul class="warnings">' + "".join(
            f'<li>{e(msg)} <span class="src">[{e(", ".join(src))}]</span></li>' for msg, src in warns) + "</ul>")
    else:
        parts.append("<p>None.</p>")

    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>orbcal report — {e(str(name))}</title><style>{_css()}</style>{_SELF_CHECK}</head>"
            "<body>\n" + "\n".join(parts) + "\n</body></html>\n")


def write_report(out_dir, *, dataset, results, headline_method, scenario=None, closed_loop=None,
                 closed_loop_runs=None, provenance=None, noise=None) -> Path:
    """Write ``out_dir/report.html`` (self-contained) and ``out_dir/figures/*.png``.

    A figure file of :data:`FIGURE_FILES` that this report does not draw is removed, so the
    folder never shows a figure of an earlier run.

    Parameters
    ----------
    out_dir : str or Path
        Created if missing.
    dataset : Dataset
        The calibration data (its ``truth``, when present, is drawn and tabulated).
    results : mapping of str to CalibrationResult
        Every method run, by its registry name (``"batch"``, ``"paper"``, ``"ekf"``, any
        registered method); each method's sub-steps (``result.steps``) are tabulated after
        it as ``"<method>.<step>"`` and searched for the figures' diagnostics
        (:mod:`orbcal.report.extract`).
    headline_method : str
        The method whose values are the top level of ``calibration.json``.
    scenario : Scenario or dict, optional
        The resolved scenario, tabulated.
    closed_loop : dict, optional
        The contract's ``closed_loop.json`` content (:func:`orbcal.sim.closed_loop.run_closed_loop`).
    closed_loop_runs : mapping of str to SimResult, optional
        ``{"uncompensated": ..., "compensated": ...}`` for Figs. 3, 4 and the attitude errors.
    provenance : dict, optional
        Shown as given; ``orbcal_version``, ``git_revision``, ``dataset`` and ``created_utc``
        are filled in when missing.
    noise : dict, optional
        The ``noise.json`` document (:func:`orbcal.sensors.noise_dataset.noise_spec_from_dataset`)
        when the gyro noise was identified from the data: its Allan figure is drawn.

    Returns
    -------
    Path
        ``out_dir/report.html``.
    """
    out = Path(out_dir)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figures = build_figures(dataset=dataset, results=results, closed_loop_runs=closed_loop_runs, noise=noise)
    for f in figures:
        if f.png is not None:
            (fig_dir / f.filename).write_bytes(f.png)
    drawn = {f.filename for f in figures if f.png is not None}
    # a figure of an earlier report in the same folder
    every = set(FIGURE_FILES.values()) | set(UNIT_FIGURE_FILES.values()) | set(NOISE_FIGURE_FILES.values())
    for name in every - drawn:
        (fig_dir / name).unlink(missing_ok=True)
    text = render_report(dataset=dataset, results=results, headline_method=headline_method, scenario=scenario,
                         closed_loop=closed_loop, closed_loop_runs=closed_loop_runs, provenance=provenance,
                         figures=figures)
    path = out / "report.html"
    path.write_text(text, encoding="utf-8")
    return path
