"""The closed-loop figures: the paper's Figs. 3 and 4 (angular rate in slew and hold) and the
attitude errors of both runs.

Figs. 3 and 4 are drawn with the same axis limits (:func:`rate_limits` over both runs) so
that the two runs compare at a glance. Inputs are explicit arrays (SI); the adapter from a
:class:`~orbcal.sim.simulator.SimResult` is :func:`orbcal.report.extract.loop_series`.
"""

import numpy as np

from orbcal.report._plot import AXIS_COLORS, AXIS_NAMES, RUN_COLORS, decimate, mark_time, new_figure
from orbcal.units import ARCSEC, DEG

__all__ = ["rate_limits", "fig_rate", "fig_attitude_error"]

_MARGIN = 1.08


def _sym(x):
    m = float(np.nanmax(np.abs(x))) if np.size(x) and np.isfinite(x).any() else 1.0
    m = m if m > 0 else 1.0
    return (-_MARGIN * m, _MARGIN * m)


def _span(x):
    x = np.asarray(x, float)
    lo, hi = (float(np.nanmin(x)), float(np.nanmax(x))) if x.size and np.isfinite(x).any() else (0.0, 1.0)
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = 0.06 * (hi - lo) if hi > lo else 1.0
    return (lo - pad, hi + pad)


def rate_limits(runs):
    """Common axis limits of :func:`fig_rate` for several runs.

    Parameters
    ----------
    runs : iterable of mapping
        Each with ``t`` (N,) s, ``omega_B`` and ``omega_R_B`` (N, 3) rad/s, ``t_hold`` (s).

    Returns
    -------
    dict
        ``t`` (s), ``rate`` (°/s), ``error`` and ``hold_error`` (arcsec/s): ``(low, high)``.
    """
    runs = list(runs)
    t = np.concatenate([np.asarray(r["t"], float) for r in runs])
    w = np.concatenate([np.asarray(r["omega_B"], float) for r in runs] +
                       [np.asarray(r["omega_R_B"], float) for r in runs])
    err, hold = [], []
    for r in runs:
        e = np.asarray(r["omega_B"], float) - np.asarray(r["omega_R_B"], float)
        err.append(e)
        th = r.get("t_hold")
        hold.append(e[np.asarray(r["t"]) >= th] if th is not None else e)
    return {"t": (float(t.min()), float(t.max())), "rate": _span(w / DEG),
            "error": _sym(np.concatenate(err) / ARCSEC), "hold_error": _sym(np.concatenate(hold) / ARCSEC)}


def fig_rate(t, omega_B, omega_R_B, *, t_hold=None, limits=None, title=None):
    """Figs. 3/4: angular rate in slew and hold, its error against the command, and the hold.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times (s).
    omega_B : ndarray, shape (N, 3)
        True angular rate of B, resolved in B (rad/s).
    omega_R_B : ndarray, shape (N, 3)
        Commanded rate, resolved in B (rad/s).
    t_hold : float, optional
        Start of the final hold (s): marked, and the third panel shows ``t >= t_hold``.
    limits : dict, optional
        From :func:`rate_limits` (shared by the runs compared); default: this run's own.
    """
    t = np.asarray(t, float)
    w = np.asarray(omega_B, float)
    wr = np.asarray(omega_R_B, float)
    if w.shape != (len(t), 3) or wr.shape != (len(t), 3):
        raise ValueError(f"omega_B, omega_R_B: expected shape ({len(t)}, 3), got {w.shape}, {wr.shape}")
    lim = limits or rate_limits([{"t": t, "omega_B": w, "omega_R_B": wr, "t_hold": t_hold}])
    e = (w - wr) / ARCSEC
    fig, axes = new_figure(3, 1, height=8.0)
    a0, a1, a2 = axes[:, 0]
    for i in range(3):
        c = AXIS_COLORS[i]
        td, yd = decimate(t, w[:, i] / DEG)
        a0.plot(td, yd, color=c, lw=0.9, label=f"ω_{AXIS_NAMES[i]}")
        td, yd = decimate(t, wr[:, i] / DEG)
        a0.plot(td, yd, color=c, lw=0.8, ls="--", alpha=0.8)
        td, yd = decimate(t, e[:, i])
        a1.plot(td, yd, color=c, lw=0.6, label=f"δω_{AXIS_NAMES[i]}")
        if t_hold is not None:
            h = t >= t_hold
            td, yd = decimate(t[h], e[h, i])
            a2.plot(td, yd, color=c, lw=0.6, label=f"δω_{AXIS_NAMES[i]}")
    a0.plot([], [], color="0.3", ls="--", lw=0.8, label="commanded")
    for ax in (a0, a1):
        mark_time(ax, t_hold, label="hold starts" if ax is a0 else None)
        ax.set_xlim(*lim["t"])
    a0.set_ylim(*lim["rate"])
    a1.set_ylim(*lim["error"])
    a0.set_ylabel("rate in B (°/s)")
    a1.set_ylabel("rate − command\n(arcsec/s = °/h)")
    a0.legend(loc="upper right", fontsize=8, ncol=5)
    a1.legend(loc="upper right", fontsize=8, ncol=3)
    if t_hold is not None:
        a2.set_xlim(t_hold, lim["t"][1])
        a2.set_ylim(*lim["hold_error"])
        a2.set_title("the hold, zoomed", fontsize=9)
    else:
        a2.set_visible(False)
    a2.set_ylabel("rate − command\n(arcsec/s = °/h)")
    a2.set_xlabel("time (s)")
    for ax in (a0, a1, a2):
        ax.grid(True, alpha=0.3)
    fig.suptitle(title or "Angular rate during the slew and the hold")
    return fig


def fig_attitude_error(series, *, t_hold=None, title=None):
    """Pointing, knowledge and rate errors of several runs against time (log scale).

    Parameters
    ----------
    series : mapping of str to mapping
        Per run (e.g. ``"uncompensated"``, ``"compensated"``): ``t`` (N,) s;
        ``pointing_error_rad`` (N,) the angle between the body frame and the command;
        optional ``knowledge_error_rad`` (N,) the onboard estimate's error and
        ``rate_error_rad_s`` (N,) the norm of rate minus command.
    t_hold : float, optional
        Start of the final hold (s), marked; the hold is shaded.
    """
    keys = [("pointing_error_rad", "pointing error\n(arcsec)", ARCSEC),
            ("knowledge_error_rad", "knowledge error\n(onboard − true, arcsec)", ARCSEC),
            ("rate_error_rad_s", "rate error\n(arcsec/s)", ARCSEC)]
    keys = [k for k in keys if any(k[0] in s for s in series.values())]
    fig, axes = new_figure(len(keys), 1, sharex=True, height=0.8 + 2.4 * len(keys))
    t_end = max(float(np.max(s["t"])) for s in series.values())
    for ax, (key, label, unit) in zip(axes[:, 0], keys, strict=True):
        for name, s in series.items():
            if key not in s:
                continue
            y = np.asarray(s[key], float) / unit
            y = np.where(y > 0, y, np.nan)  # log scale: an exact zero is not drawn
            td, yd = decimate(np.asarray(s["t"], float), y)
            ax.plot(td, yd, lw=0.7, color=RUN_COLORS.get(name), label=name)
        if t_hold is not None:
            ax.axvspan(t_hold, t_end, color="0.9", lw=0, zorder=0,
                       label="hold (metrics)" if ax is axes[0, 0] else None)
            mark_time(ax, t_hold)
        ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.25)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", fontsize=8, ncol=3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title or "Attitude errors without and with compensation")
    return fig
