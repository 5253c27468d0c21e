"""A gyro unit's parity outputs and its jumping channels left out, for the unit batch and the unit EKF.

For N > 3 the calibrated ``M`` and ``b`` give the parity residual of every gyro sample and its
fault detection (:mod:`~orbcal.calibration.joint.parity`): :func:`parity_outputs` is what a
result carries of them (the faults, and the residual decimated to at most 20,000 rows for the
report). A parity fault isolated to one channel (N ≥ 5) is a jump the estimate must not absorb:
:func:`fit_leaving_out` refits with that channel missing from :data:`WINDOW_BEFORE_S` before its
detection on, while an isolated fault remains and more than four channels would be left, and
:func:`note_left_out` writes the detections and what was left out into the result.
:func:`rateless`: the spans where the live gyros no longer span three axes (two of a pyramid
failed): no three-axis rate carries the attitude there, so their star samples are not used
(the estimators skip them; before, they thrashed on them: thousands of samples "rejected as
outliers" and the attitude restarted again and again).
"""

from dataclasses import replace

import numpy as np

from orbcal.calibration.joint.parity import detect_faults, parity_residual
from orbcal.calibration.joint.unit import gives_rate, unique_rows

__all__ = ["parity_outputs", "isolated_jumps", "mask_channel", "fit_leaving_out", "note_left_out", "rateless",
           "rateless_warning", "WINDOW_BEFORE_S", "PARITY_ROWS"]

WINDOW_BEFORE_S = 1.0  # a jump detected at t is left out from t − this (the test window's length)
PARITY_ROWS = 20000  # the parity residual kept for the report: at most this many rows


def _rate_times(um):
    """The instants of ``um.data``'s rows (s): the samples of a rate gyro, the interval midpoints of increments."""
    return um.t_g if um.kind == "rate" else 0.5 * (um.t_g[1:] + um.t_g[:-1])


def _channel_sigma(um):
    """Each channel's rate noise per sample (rad/s), from its ARW and the median sample interval."""
    return um.arw / np.sqrt(float(np.median(np.diff(um.t_g))))


def parity_outputs(um, M, b):
    """``(faults, parity)`` of the unit ``um`` (a :class:`~orbcal.calibration.joint.unit.UnitModel`)
    at the calibrated ``M`` (N, 3) and ``b`` (N,) rad/s: the detected faults (a list of
    :class:`~orbcal.calibration.joint.parity.GyroFault`) and the residual ``{"t", "p", "sigma",
    "normalised_rms"}`` (at most :data:`PARITY_ROWS` rows), or ``([], None)`` for N ≤ 3."""
    if um.N <= 3:
        return [], None
    t_r, cs = _rate_times(um), _channel_sigma(um)
    faults = detect_faults(t_r, um.data, M, b, um.ok, cs)
    pr = parity_residual(t_r, um.data, M, b, um.ok, cs)
    step = max(1, t_r.size // PARITY_ROWS)
    parity = {"t": t_r[::step], "p": pr.p[::step], "sigma": pr.sigma.tolist(),
              "normalised_rms": pr.normalised_rms.tolist()}
    return faults, parity


def isolated_jumps(um, M, b, left_out):
    """``[(fault, t_from)]``: the parity faults isolated to one channel not yet in ``left_out``
    (``[(channel, t)]``), each with the time it is left out from (s)."""
    t_r = _rate_times(um)
    done = {ch for ch, _ in left_out}
    return [(f, max(float(t_r[0]), f.t - WINDOW_BEFORE_S))
            for f in detect_faults(t_r, um.data, M, b, um.ok, _channel_sigma(um))
            if f.kind == "parity" and f.channel >= 0 and f.channel not in done]


def mask_channel(um, ch, t0):
    """``um`` with channel ``ch`` missing from ``t0`` (s) on."""
    ok = um.ok.copy()
    ok[_rate_times(um) >= t0, ch] = False
    patterns, pat = unique_rows(ok[:-1] & ok[1:] if um.kind == "rate" else ok)
    return replace(um, ok=ok, data=np.ascontiguousarray(np.where(ok, um.data, 0.0)), pat=pat, patterns=patterns,
                   masks=unique_rows(ok))


def fit_leaving_out(um, fit, M, b):
    """Refit while an isolated parity fault remains: ``fit(um)`` returns ``(M, b, state)`` of a
    fit of ``um``; ``M``, ``b`` those of the fit already made. Returns ``(um, state or None,
    jumps, left_out)``: the unit with the left-out channels masked, the last refit's ``state``
    (None: none was needed), the faults that were isolated and ``[(channel, t_from)]``."""
    jumps, left_out, state = [], [], None
    while um.N - len(left_out) > 4:
        new = isolated_jumps(um, M, b, left_out)
        if not new:
            break
        for f, t0 in new:  # a channel that jumped stops contributing from its detection on
            um = mask_channel(um, f.channel, t0)
            left_out.append((f.channel, t0))
            jumps.append(f)
        M, b, state = fit(um)
    return um, state, jumps, left_out


def note_left_out(out, jumps, left_out, method):
    """Write the isolated ``jumps`` and the ``left_out`` channels into the result ``out``: its
    faults (the masked channels' "stopped" detections replaced by the jumps that masked them),
    warnings and ``diagnostics["left_out"]``."""
    out.diagnostics["left_out"] = [{"channel": ch, "t": t0} for ch, t0 in left_out]
    if not jumps:
        return out
    masked = {ch for ch, _ in left_out}
    keep = [f for f in out.diagnostics["faults"] if not (f["kind"] == "stopped" and f["channel"] in masked)]
    out.diagnostics["faults"] = sorted([f.__dict__ | {"candidates": list(f.candidates)} for f in jumps] + keep,
                                       key=lambda f: f["t"])
    out.warnings = [w for w in out.warnings
                    if not any(w.startswith(f"parity: gyro {ch + 1} stopped") for ch in masked)]
    out.warnings += [f.describe() for f in jumps]
    for ch, t0 in left_out:
        out.warnings.append(f"{method}: gyro {ch + 1} left out of the estimate from t = {t0:.3f} s on (a parity "
                            "fault isolated it)")
    return out


def rateless(um):
    """``(mask, spans)``: the star samples of ``um`` whose instant lies in a gyro interval whose
    live channels do not span three axes (their nominal axes of rank < 3), and those spans
    ``[(t_from, t_to, live channel numbers from 1)]``."""
    full = np.array([gives_rate(um.H[p]) for p in um.patterns], bool)
    bad = ~full[um.pat]
    if not bad.any():
        return np.zeros(um.t_s.size, bool), []
    i = np.clip(np.searchsorted(um.t_g, um.t_s, side="right") - 1, 0, bad.size - 1)
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    spans = [(float(um.t_g[a]), float(um.t_g[e]), [int(c) + 1 for c in np.flatnonzero(um.patterns[um.pat[a]])])
             for a, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)]
    return bad[i], spans


def rateless_warning(spans, n):
    """The one warning of :func:`rateless`'s ``spans`` and its ``n`` star samples, or None."""
    if not spans:
        return None
    where = "; ".join(f"t = {a:.3f}-{b:.3f} s (live gyros: {', '.join(map(str, c)) or 'none'})" for a, b, c in spans)
    return (f"gyro unit: the live gyros do not span three axes in {where}: no rate carries the attitude there; "
            f"its {n} star samples not used")
