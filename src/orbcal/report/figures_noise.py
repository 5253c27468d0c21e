"""The noise-identification figure: Allan deviations with their χ² bands and fitted terms.

Input: a :class:`orbcal.sensors.noise_dataset.NoiseIdentification`; the lines are its fits
evaluated at the measured τ (no fitting here).
"""

import numpy as np
from matplotlib.ticker import NullLocator

from orbcal.report._plot import AXIS_COLORS, AXIS_NAMES, new_figure
from orbcal.units import DEG_PER_H

__all__ = ["fig_allan", "fig_allan_document"]

_TERM_STYLE = {"Q": ("quantisation / white phase", "tab:purple"), "N": ("ARW", "tab:blue"),
               "B": ("bias instability", "tab:green"), "K": ("RRW", "tab:red"), "R": ("rate ramp", "tab:brown")}
_TITLES = {"gyro": "gyro", "gyro_minus_star": "gyro − star-derived rate"}


def fig_allan(result, *, title=None):
    """Log-log overlapping Allan deviation (°/h) of each source and axis.

    One row a source (the raw gyro; gyro minus star-derived rate), one column an axis of G:
    the measured deviation with its 68 % χ² band, the per-axis IEEE fit (solid black) and
    its resolved terms (dashed), the Gauss-Markov Allan fit (dotted), the maximum-likelihood
    Gauss-Markov + white model of the three axes (dash-dot, :mod:`orbcal.sensors.noise_ml`;
    its σ the headline), and the τ range fitted.

    Parameters
    ----------
    result : NoiseIdentification
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = list(result.sources)
    fig, axes = new_figure(len(names), 3, width=12.0, height=0.8 + 3.0 * len(names))
    for r, name in enumerate(names):
        src = result.sources[name]
        for i in range(3):
            ax = axes[r, i]
            c = src.curves[i]
            ax.fill_between(c.tau, c.lo / DEG_PER_H, c.hi / DEG_PER_H, color=AXIS_COLORS[i], alpha=0.25,
                            linewidth=0, label="68 % χ² interval")
            ax.loglog(c.tau, c.adev / DEG_PER_H, "o-", color=AXIS_COLORS[i], ms=3, lw=1, label="measured")
            fit = src.per_axis[i]
            tau = fit.tau[0]
            ax.loglog(tau, np.sqrt(fit.avar_model[0]) / DEG_PER_H, "-", color="black", lw=1.2, label="IEEE fit")
            for key, (label, color) in _TERM_STYLE.items():
                t = fit.terms.get(key)
                if t is not None and t.resolved:
                    ax.loglog(tau, np.sqrt(fit.term_avar(0, key)) / DEG_PER_H, "--", color=color, lw=1,
                              label=label)
            gm = src.gm_per_axis[i]
            ax.loglog(gm.tau[0], np.sqrt(gm.avar_model[0]) / DEG_PER_H, ":", color="gray", lw=1.5,
                      label=f"Gauss-Markov Allan fit (τc {gm.gm_tau:.0f} s)")
            ml = getattr(src, "ml_joint", None)
            if ml is not None:
                what = (f"σ {ml.sigma.value / DEG_PER_H:.3g} °/h" if ml.resolved
                        else f"σ < {ml.sigma.upper / DEG_PER_H:.3g} °/h")
                ax.loglog(c.tau, np.sqrt(ml.avar(c.tau, axis=i)) / DEG_PER_H, "-.", color="tab:orange", lw=1.2,
                          label=f"ML Gauss-Markov + white ({what}, τc {ml.tau_c:.0f} s)")
            ax.axvspan(fit.tau_range[0], fit.tau_range[1], color="0.92", zorder=-10)
            sel = " (selected)" if name == result.selected else ""
            _dress(ax, f"{_TITLES.get(name, name)}{sel}, {AXIS_NAMES[i]}", i, "upper right")
    if title:
        fig.suptitle(title)
    return fig


def _dress(ax, title, i, legend_loc):
    """Title, τ axis, grid, the y label on the first panel, legend."""
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("τ (s)")
    ax.grid(True, which="major", lw=0.3)
    ax.xaxis.set_minor_locator(NullLocator())  # log minor ticks cost seconds to lay out
    ax.yaxis.set_minor_locator(NullLocator())
    if i == 0:
        ax.set_ylabel("Allan deviation (°/h)")
    ax.legend(fontsize=6, loc=legend_loc)


def fig_allan_document(doc, *, title=None):
    """The Allan deviation (°/h) of the source a calibration's noise identification selected,
    drawn from its ``noise.json`` document alone (:func:`orbcal.sensors.noise_dataset.noise_report`).

    One panel an axis of G: the measured deviation with its 68 % χ² band, the per-axis IEEE
    fit (solid black) and the maximum-likelihood Gauss-Markov + white model of the three
    axes (dash-dot), whose σ and τ_c the legend gives.

    Parameters
    ----------
    doc : dict
        The ``noise.json`` document.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    name = doc["selected"]
    src = doc["sources"][name]
    gm = src["combined"]["bias_instability_gauss_markov"]
    sig = gm["sigma"]["datasheet"]
    what = (f"σ {sig['value']:.3g} ± {sig['sigma']:.2g} °/h" if sig["value"] is not None
            else f"σ < {sig['upper_bound']:.3g} °/h")
    fig, axes = new_figure(1, 3, width=12.0, height=3.6)
    for i, axis in enumerate(("x", "y", "z")):
        ax = axes[0, i]
        c = src["allan"][axis]
        tau = np.asarray(c["tau_s"])
        ax.fill_between(tau, np.asarray(c["adev_lo68"]) / DEG_PER_H, np.asarray(c["adev_hi68"]) / DEG_PER_H,
                        color=AXIS_COLORS[i], alpha=0.25, linewidth=0, label="68 % χ² interval")
        ax.loglog(tau, np.asarray(c["adev"]) / DEG_PER_H, "o-", color=AXIS_COLORS[i], ms=3, lw=1, label="measured")
        if "ieee_fit" in c:
            ax.loglog(c["ieee_fit"]["tau_s"], np.asarray(c["ieee_fit"]["adev"]) / DEG_PER_H, "-", color="black",
                      lw=1.2, label="IEEE 952 fit")
        if "gauss_markov_ml_adev" in c:
            ax.loglog(tau, np.asarray(c["gauss_markov_ml_adev"]) / DEG_PER_H, "-.", color="tab:orange", lw=1.2,
                      label=f"ML Gauss-Markov + white ({what}, τc {gm['tau_c_s']:.0f} s)")
        _dress(ax, f"{_TITLES.get(name, name)}, {AXIS_NAMES[i]}", i, "lower left")
    if title:
        fig.suptitle(title)
    return fig
