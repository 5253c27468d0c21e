"""The report's tables: truth vs estimate ± 1σ, closed-loop metrics, specs, data, warnings.

A :class:`Table` is plain data (title, column heads, rows of :class:`Cell`) with an HTML
and a text rendering, so the CLI can print what the report shows. Values arrive in SI
and are only converted for display: bias in °/h (and rad/s), ``δK`` in ppm, ``δΨ`` in
arcsec (and rad), pointing errors in arcsec, rate errors in arcsec/s (= °/h).
"""

import html
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from orbcal.report.extract import (
    PARAMETERS,
    UNIT_UNDETERMINED_SIGMA,
    determined,
    is_unit_result,
    parameter_values,
    truth_values,
    unit_parameters,
    unit_truth,
)
from orbcal.units import ARCSEC, DEG_PER_H, DEG_PER_H_PER_SQRT_H, DEG_PER_SQRT_H, PPM

__all__ = ["Cell", "Table", "Z_FLAG", "fmt_pm", "fmt_value", "parameter_tables", "unit_parameter_tables",
           "closed_loop_table",
           "sensor_table", "scenario_table", "data_table", "warnings_list"]

Z_FLAG = 3.0  # |estimate − truth| / σ above this is highlighted

# group -> (title, display unit name, display scale (SI per unit), SI unit shown below or None)
_GROUPS = {
    "bias": ("Zero drift b (gyro frame G)", "°/h", DEG_PER_H, "rad/s"),
    "scale": ("Scale-factor error δK", "ppm", PPM, None),
    "misalignment": ("Misalignment δΨ (off-diagonal of E = M C_SG − I, row·column)", "arcsec", ARCSEC, "rad"),
}


@dataclass
class Cell:
    """One table cell: main ``text``, smaller ``lines`` below it, a CSS class (``bad``: |z| > 3,
    ``nd``: not determined, ``truth``, ``head``)."""

    text: str
    lines: tuple = ()
    cls: str = ""


@dataclass
class Table:
    """A titled table; ``rows`` are lists of :class:`Cell` (or str), the first cell the row head."""

    title: str
    columns: list
    rows: list = field(default_factory=list)
    note: str = ""
    key: str = ""

    def to_html(self) -> str:
        """``<table>`` with a caption; every value escaped."""
        e = html.escape
        out = [f'<table class="data" id="{e(self.key)}">' if self.key else '<table class="data">',
               f"<caption>{e(self.title)}</caption>", "<thead><tr>"]
        out += [f"<th>{e(c)}</th>" for c in self.columns]
        out.append("</tr></thead><tbody>")
        for row in self.rows:
            out.append("<tr>")
            for k, c in enumerate(row):
                c = c if isinstance(c, Cell) else Cell(str(c))
                tag = "th" if k == 0 else "td"
                cls = f' class="{e(c.cls)}"' if c.cls else ""
                sub = "".join(f'<br><span class="sub">{e(s)}</span>' for s in c.lines if s)
                out.append(f"<{tag}{cls}>{e(c.text)}{sub}</{tag}>")
            out.append("</tr>")
        out.append("</tbody></table>")
        if self.note:
            out.append(f'<p class="note">{e(self.note)}</p>')
        return "".join(out)

    def to_text(self) -> str:
        """A plain-text rendering (main text only, ``!`` after a highlighted cell)."""
        cells = [[c if isinstance(c, Cell) else Cell(str(c)) for c in r] for r in self.rows]
        grid = [list(self.columns)] + [[c.text + (" !" if c.cls == "bad" else "") for c in r] for r in cells]
        n = max(len(r) for r in grid)
        grid = [r + [""] * (n - len(r)) for r in grid]
        w = [max(len(r[i]) for r in grid) for i in range(n)]
        lines = [self.title] + ["  ".join(s.ljust(w[i]) for i, s in enumerate(r)).rstrip() for r in grid]
        lines.insert(2, "  ".join("-" * x for x in w))
        return "\n".join(lines + ([self.note] if self.note else []))


def _decimals(sigma):
    if not (np.isfinite(sigma) and sigma > 0):
        return None
    return int(min(10, max(0, 1 - math.floor(math.log10(sigma)))))


def fmt_pm(value, sigma):
    """``"value ± sigma"`` with σ to two significant digits and the value to the same place."""
    d = _decimals(sigma)
    if d is None:
        return f"{value:.4g}"
    return f"{value:.{d}f} ± {sigma:.{d}f}"


def fmt_value(value, sigma=None):
    """A lone value, to the decimal place of ``sigma`` if given, else four significant digits."""
    d = None if sigma is None else _decimals(sigma)
    return f"{value:.4g}" if d is None else f"{value:.{d}f}"


def _si_pm(value, sigma, unit):
    return f"{value:.4e} ± {sigma:.2e} {unit}" if np.isfinite(sigma) else f"{value:.4e} {unit}"


def parameter_tables(results, truth=None, *, headline_method=None):
    """Truth vs estimate ± 1σ, one table per parameter group (bias, δK, δΨ).

    Parameters
    ----------
    results : mapping of str to CalibrationResult
    truth : Truth, optional
        With it, a truth row and each estimate's ``z = (estimate − truth)/σ`` (highlighted
        when ``|z| > 3``).
    headline_method : str, optional
        Its row comes first (after the truth), marked in the row head. A method that
        determines no parameter of a group gets no row there, only a mention in the note.
    """
    units = {m: r for m, r in results.items() if is_unit_result(r)}
    if units:
        triads = {m: r for m, r in results.items() if m not in units}
        out = unit_parameter_tables(units, truth, headline_method=headline_method)
        if triads:
            out += parameter_tables(triads, None, headline_method=headline_method)
            out[-1].note += (" These methods calibrated the unit's least-squares three-axis rate (a virtual triad in "
                             "the reference head's frame), not the gyros one by one.")
        return out
    tv = truth_values(truth)
    order = ([headline_method] if headline_method in results else []) + [m for m in results if m != headline_method]
    vals = {m: parameter_values(results[m]) for m in order}
    tables = []
    for group, (title, unit, scale, si_unit) in _GROUPS.items():
        idx = [k for k, (g, _) in enumerate(PARAMETERS) if g == group]
        cols = ["method"] + [f"{PARAMETERS[k][1]} ({unit})" for k in idx]
        rows = []
        if tv is not None:
            rows.append([Cell("truth", cls="truth")] + [
                Cell(f"{tv[k] / scale:.6g}", (f"{tv[k]:.4e} {si_unit}",) if si_unit else (), "truth") for k in idx])
        skipped = []
        for m, (v, s) in vals.items():
            ok = determined(s)
            if not ok[idx].any():
                skipped.append(m)
                continue
            head = Cell(m + (" (headline)" if m == headline_method else ""), cls="head" if m == headline_method else "")
            row = [head]
            for k in idx:
                if not ok[k]:
                    row.append(Cell("not determined", (f"σ = {s[k] / scale:.3g}",), "nd"))
                    continue
                lines = [f"{_si_pm(v[k], s[k], si_unit)}"] if si_unit else []
                cls = ""
                if tv is not None and s[k] > 0:
                    z = (v[k] - tv[k]) / s[k]
                    lines.append(f"z = {z:+.2f}")
                    cls = "bad" if abs(z) > Z_FLAG else "ok"
                row.append(Cell(fmt_pm(v[k] / scale, s[k] / scale), tuple(lines), cls))
            rows.append(row)
        note = ("Estimate ± 1σ from each estimator; z = (estimate − truth)/σ, highlighted when |z| > 3. "
                if tv is not None else "Estimate ± 1σ from each estimator (no truth in this dataset). ")
        note += "\"not determined\": the method does not estimate this parameter or the data cannot tell it."
        if skipped:
            note += f" Not estimated by: {', '.join(skipped)}."
        tables.append(Table(title, cols, rows, note, key=f"table-{group}"))
    return tables


_UNIT_GROUPS = {
    "bias": ("Zero drift b_i per gyro", "°/h", DEG_PER_H, "rad/s"),
    "scale": ("Scale-factor error δk_i = 1 − |m_i| per gyro", "ppm", PPM, None),
    "axis": ("Axis error per gyro [u_i·m̂_i, v_i·m̂_i]", "arcsec", ARCSEC, "rad"),
    "alignment": ("Relative alignment of each further tracker head α_k", "arcsec", ARCSEC, "rad"),
    "latency": ("Star-tracker latency τ", "ms", 1e-3, "s"),
}


def unit_parameter_tables(results, truth=None, *, headline_method=None):
    """Per-gyro tables (a unit of N gyros): bias, scale factor, axis error per gyro, the heads'
    relative alignment and the latency, truth vs estimate ± 1σ (as :func:`parameter_tables`)."""
    ut = unit_truth(truth) or {}
    order = ([headline_method] if headline_method in results else []) + [m for m in results if m != headline_method]
    params = {m: unit_parameters(results[m]) for m in order}
    tables = []
    for group, (title, unit, scale, si_unit) in _UNIT_GROUPS.items():
        labels = []
        for m in order:
            labels += [lab for g, lab, _, _ in params[m] if g == group and lab not in labels]
        if not labels:
            continue
        rows = []
        if ut:
            rows.append([Cell("truth", cls="truth")] + [
                Cell(f"{ut[lab] / scale:.6g}" if lab in ut else "—", cls="truth") for lab in labels])
        for m in order:
            vals = {lab: (v, s) for g, lab, v, s in params[m] if g == group}
            head = Cell(m + (" (headline)" if m == headline_method else ""), cls="head" if m == headline_method else "")
            row = [head]
            for lab in labels:
                if lab not in vals:
                    row.append(Cell("—"))
                    continue
                v, s = vals[lab]
                if not (np.isfinite(s) and s < UNIT_UNDETERMINED_SIGMA.get(lab[0], np.inf)):
                    row.append(Cell("not determined", (f"σ = {s / scale:.3g}",), "nd"))
                    continue
                lines = [_si_pm(v, s, si_unit)] if si_unit else []
                cls = ""
                if lab in ut and s > 0:
                    z = (v - ut[lab]) / s
                    lines.append(f"z = {z:+.2f}")
                    cls = "bad" if abs(z) > Z_FLAG else "ok"
                row.append(Cell(fmt_pm(v / scale, s / scale), tuple(lines), cls))
            rows.append(row)
        note = "Estimate ± 1σ from each estimator" + ("; z = (estimate − truth)/σ, highlighted when |z| > 3." if ut
                                                       else " (no truth in this dataset).")
        tables.append(Table(title, ["method"] + [f"{lab} ({unit})" for lab in labels], rows, note,
                            key=f"table-unit-{group}"))
    return tables


def closed_loop_table(closed_loop):
    """The contract's ``closed_loop.json`` as a table: both runs and the improvement."""
    u, c = closed_loop["uncompensated"], closed_loop["compensated"]
    imp = closed_loop.get("improvement", {})
    spec = [("pointing_error_rms_rad", "pointing error RMS (arcsec)", ARCSEC, "rad", "pointing"),
            ("pointing_error_max_rad", "pointing error max (arcsec)", ARCSEC, "rad", None),
            ("rate_error_rms_rad_s", "rate error RMS (arcsec/s = °/h)", ARCSEC, "rad/s", "rate"),
            ("settling_time_s", f"settling time into {float(u.get('settling_band_rad', 0)) / ARCSEC:.0f}″ (s)",
             1.0, None, None),
            ("pointing_error_abs_rms_rad", "pointing error RMS incl. star-tracker mounting error (arcsec)",
             ARCSEC, "rad", None)]
    rows = []
    for key, label, scale, si, ikey in spec:
        if key not in u or key not in c:
            continue
        cells = [Cell(label)]
        for d in (u, c):
            x = float(d[key])
            never = key == "settling_time_s" and d.get("settled") is False
            cells.append(Cell(f"{x / scale:.4g}" + (" (never)" if never else ""), (f"{x:.3e} {si}",) if si else ()))
        ok = imp.get(ikey) is not None
        cells.append(Cell(f"{float(imp[ikey]):.1f} ×", cls="head") if ok else Cell("—"))
        rows.append(cells)
    exp = closed_loop.get("experiment") or {}
    parts = [f"calibration applied: {closed_loop['calibration_method']}"] if "calibration_method" in closed_loop \
        else []
    if "seed" in closed_loop:
        parts.append(f"noise seed {closed_loop['seed']}")
    if exp:
        parts.append("experiment: " + ", ".join(f"{k} = {_fmt_any(v)}" for k, v in exp.items()))
    note = ("Truth against the commanded attitude and rate over the hold after the slew; improvement = "
            "uncompensated / compensated. " + "; ".join(parts))
    return Table("Closed-loop slew and hold: without and with compensation",
                 ["metric", "uncompensated", "compensated", "improvement"], rows, note, key="table-closed-loop")


def _fmt_any(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt_any(x) for x in v) + "]"
    return str(v)


def _median_hz(t):
    t = np.asarray(t, float)
    return 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else float("nan")


def _level(v, scale, unit, si_unit):
    """A stated noise level, one number or one per gyro (the same: one number), in ``unit``
    (``v / scale``) with its SI value (``si_unit``) under it."""
    a = np.atleast_1d(np.asarray(v, float))
    if a.size > 1 and np.all(a == a[0]):
        a = a[:1]
    per = " per gyro" if a.size > 1 else ""
    return Cell(", ".join(f"{x / scale:.4g}" for x in a) + f" {unit}{per}",
                (", ".join(f"{x:.4e}" for x in a) + f" {si_unit}",))


def sensor_table(dataset):
    """Sensor specs and mountings as the dataset states them (``meta.json``)."""
    sp = dataset.spec
    rows = [["gyro output", dataset.gyro.kind + (" (angle increments)" if dataset.gyro.kind == "increment" else "")],
            ["gyro sample rate (median)", f"{_median_hz(dataset.gyro.t):.4g} Hz"],
            ["star-tracker sample rate (median)", f"{_median_hz(dataset.star.t):.4g} Hz"]]
    rows.append(["gyro angle random walk",
                 _level(sp.gyro_arw, DEG_PER_SQRT_H, "°/√h", "rad/√s")
                 if sp.gyro_arw is not None else Cell("not stated: estimated from the data", cls="nd")])
    rows.append(["gyro rate random walk",
                 _level(sp.gyro_rrw, DEG_PER_H_PER_SQRT_H, "°/h/√h", "rad/s^1.5")
                 if sp.gyro_rrw is not None else Cell("not stated", cls="nd")])
    if sp.star_sigma is not None:
        s = np.asarray(sp.star_sigma, float)
        rows.append(["star-tracker noise 1σ (x, y, boresight z)",
                     Cell(", ".join(f"{x / ARCSEC:.4g}" for x in s) + " arcsec",
                          (", ".join(f"{x:.3e}" for x in s) + " rad",))])
    else:
        rows.append(["star-tracker noise 1σ", Cell("not stated: estimated from the data", cls="nd")])
    if getattr(dataset, "gyro_axes_B", None) is not None:  # a unit of N single-axis gyros
        rows += [[f"gyro {i + 1} sensing axis in B", _fmt_any(np.round(np.asarray(a, float), 9))]
                 for i, a in enumerate(dataset.gyro_axes_B)]
    else:
        rows.append(["nominal gyro mounting q_BG", _fmt_any(np.round(np.asarray(dataset.q_BG, float), 9))])
    rows += [["nominal star-tracker mounting q_BS", _fmt_any(np.round(np.asarray(dataset.q_BS, float), 9))],
             ["star-tracker latency", f"{dataset.star_latency_s:g} s"]]
    if dataset.epoch:
        rows.append(["epoch (t = 0)", dataset.epoch])
    return Table("Sensors (as the dataset states them)", ["item", "value"],
                 [[Cell(str(r[0]))] + [r[1] if isinstance(r[1], Cell) else Cell(str(r[1]))] for r in rows],
                 key="table-sensors")


def scenario_table(scenario):
    """The scenario (a :class:`~orbcal.scenario.Scenario` or its dict), flattened ``section.key``.

    Lists of tables (manoeuvres, flexible modes) are summarised by their count and labels.
    """
    d = scenario.model_dump() if hasattr(scenario, "model_dump") else dict(scenario)
    rows = []

    def walk(prefix, v):
        if isinstance(v, Mapping):
            for k, x in v.items():
                walk(f"{prefix}.{k}" if prefix else str(k), x)
        elif isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
            labels = [str(x.get("label") or x.get("type") or "") for x in v]
            rows.append([Cell(prefix), Cell(f"{len(v)} item(s)", tuple(s for s in labels if s))])
        elif v is not None and prefix != "description":
            rows.append([Cell(prefix), Cell(_fmt_any(v))])

    walk("", d)
    return Table(f"Scenario {d.get('name', '')}".strip(), ["key", "value"], rows,
                 note=str(d.get("description") or ""), key="table-scenario")


def data_table(dataset, results=None):
    """The ``data`` block of ``calibration.json``, and the outliers each method rejected."""
    s = dataset.data_summary()
    rows = [["gyro samples (used)", f"{s['gyro_samples']:d}"],
            ["star-tracker samples (used)", f"{s['star_samples']:d}"],
            ["common time span", f"{s['span_s']:.6g} s"],
            ["gyro samples rejected by the reader", f"{s['rejected_gyro_samples']:d}"],
            ["star samples rejected by the reader", f"{s['rejected_star_samples']:d}"]]
    for m, r in (results or {}).items():
        n = r.diagnostics.get("rejected_star_samples") if isinstance(r.diagnostics, Mapping) else None
        if isinstance(n, int | np.integer):
            rows.append([f"star samples rejected as outliers by {m}", f"{int(n):d}"])
    return Table("Data", ["item", "value"], [[Cell(a), Cell(b)] for a, b in rows],
                 note=f"source: {dataset.source}" if dataset.source else "", key="table-data")


def warnings_list(dataset, results=None):
    """``[(message, [sources])]``: the dataset's and every method's warnings, each once."""
    seen = {}
    for w in dataset.warnings:
        seen.setdefault(str(w), []).append("dataset")
    for m, r in (results or {}).items():
        for w in r.warnings:
            src = seen.setdefault(str(w), [])
            if m not in src:
                src.append(m)
    return list(seen.items())
