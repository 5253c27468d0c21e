"""Conventions checked before anything is estimated: the gyro held against the star tracker.

A calibrator fed the wrong convention does not fail: it converges to confident nonsense
(a gyro in deg/s read as rad/s gives δK ≈ −56). So before estimating, the gyro's integrated
rotation over short spans is held against the star tracker's rotation over the same spans:

    Θ_G,k = ∫ ω*_G dt  over (t_i, t_j]       θ_S,k = log(conj(q_IS,i) ⊗ q_IS,j)

and the linear fit ``Θ_G,k ≈ A θ_S,k + b Δt_k`` (12 free numbers: ``A`` absorbs any
mounting and scale). With the contract's conventions ``A ≈ M ≈ C_GS`` to a few parts per
thousand. What this module names:

- **time offset** between the streams: the cross-correlation of the rate magnitudes (as
  kalibr's prior does: magnitudes are blind to frames and units), refined by the fit's
  residual; a star stream whose time tags are ``τ`` late is fixed by ``star_latency_s = τ``;
- **quaternion order and direction**: the fit's residual for the quaternions as given, read
  scalar-last, conjugated (``q_SI``), or both; a reading that fits far better is named;
- **units**: the scale ``s`` of ``A C_SG`` (its mean singular value) against the factors of
  the usual mistakes (deg/s, deg/h or arcsec/s given as rad/s, ...);
- **axes**: ``A C_SG / s`` against the signed permutations (swapped or flipped axes), or a
  rotation of more than ``MOUNTING_LIMIT_RAD`` from the nominal mounting.

Too little motion to check (holds only, or fewer than three rotation axes for the axes
check) is said in ``notes``, not guessed. See docs/checks.md.
"""

import itertools
from dataclasses import dataclass, field

import numpy as np

from orbcal.attitude.quaternion import qconj, qmul, quat_log
from orbcal.calibration import _checks_fit as _f
from orbcal.calibration._checks_fit import MAX_GRID, MAX_LAG_S, MAX_SPANS  # noqa: F401 (the limits, as before)
from orbcal.errors import DatasetError
from orbcal.telemetry.dataset import Dataset

__all__ = ["ConventionError", "Finding", "ConventionCheck", "check_conventions", "require_conventions",
           "gyro_angle", "UNIT_FACTORS"]

SPAN_S = 5.0  # length (s) of the spans the rotations are compared over
TIME_OFFSET_LIMIT_S = 0.1  # a larger offset between the streams is named
SCALE_LIMIT = 0.1  # |s − 1| beyond this is no scale-factor error but a unit mistake
MOUNTING_LIMIT_RAD = np.deg2rad(3.0)  # a larger rotation from the nominal mounting is named
FIT_RATIO = 3.0  # another quaternion reading must fit this much better to be named
FIT_LIMIT = 0.05  # ... and the given reading's relative residual must exceed this

#: scale of the given numbers over rad/s (or rad): the unit they look like
UNIT_FACTORS = (
    (np.rad2deg(1.0), "deg/s (deg for increments)", 'unit = "deg/s" (or "deg")'),
    (np.rad2deg(1.0) * 3600.0, "deg/h or arcsec/s (arcsec for increments)", 'unit = "deg/h" (or "arcsec/s", "arcsec")'),
    (3600.0, "deg/h read as deg/s", 'unit = "deg/h"'),
    (1.0 / 3600.0, "deg/s read as deg/h", 'unit = "deg/s"'),
    (np.deg2rad(1.0), "rad/s read as deg/s", 'unit = "rad/s"'),
    (1e3, "mrad/s", "a conversion to rad/s"),
    (1e6, "µrad/s", "a conversion to rad/s"),
)


class ConventionError(DatasetError):
    """The data contradict a convention (units, axes, quaternions, timing): one line naming it."""


@dataclass(frozen=True)
class Finding:
    """One convention mistake: ``kind`` (``time_offset``, ``quaternion``, ``unit``, ``axes``,
    ``mounting``) and a one-sentence ``message`` that names the key that fixes it."""

    kind: str
    message: str


@dataclass(frozen=True)
class ConventionCheck:
    """What the first pass found.

    Attributes
    ----------
    findings : tuple of Finding
        The mistakes, most fundamental first; empty when the data agree with the conventions.
    notes : tuple of str
        What could not be checked, and why.
    time_offset_s, time_offset_sigma_s : float or None
        How late the star time tags are against the gyro (s), and its 1σ; None when not checkable.
    reading : str
        The quaternion reading that fits best (``"as given"``, ``"scalar-last"``, ...).
    scale : float or None
        Mean singular value of ``A C_SG`` (1 for rad/s).
    C_fit : ndarray, shape (3, 3), or None
        ``A C_SG / scale``, the nearest rotation (polar factor).
    residual_ratio : float or None
        RMS fit residual over RMS gyro rotation, for the best reading.
    """

    findings: tuple = ()
    notes: tuple = ()
    time_offset_s: float | None = None
    time_offset_sigma_s: float | None = None
    reading: str = "as given"
    scale: float | None = None
    C_fit: np.ndarray | None = field(default=None, repr=False)
    residual_ratio: float | None = None

    @property
    def ok(self) -> bool:
        return not self.findings


def gyro_angle(ds: Dataset):
    """``(t, Θ)``: the gyro's integrated rotation ``∫ ω*_G dt`` (rad, G, shape (N, 3)) at the
    gyro times (trapezoid for rates; the sum of the bridged increments otherwise)."""
    g = ds.gyro
    t = np.asarray(g.t, float)
    cum = np.zeros((t.size, 3))
    if g.kind == "rate":
        w = np.asarray(g.omega_G, float)
        cum[1:] = np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)
    else:
        cum[1:] = np.cumsum(g.interval_rates() * np.diff(t)[:, None], axis=0)
    return t, cum


def _nearest_rotation(A, C_SG):
    """``(scale, C)``: the mean singular value of ``A C_SG`` and its polar (orthogonal) factor."""
    U, sv, Vt = np.linalg.svd(A @ C_SG)
    return float(np.mean(sv)), U @ Vt


def _signed_permutations():
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            P[range(3), perm] = signs
            yield P


def _describe_axes(P):
    names = "xyz"
    parts = []
    for r in range(3):
        c = int(np.flatnonzero(P[r])[0])
        if r != c or P[r, c] < 0:
            parts.append(f"gyro {names[r]} reads {'+' if P[r, c] > 0 else '-'}{names[c]}")
    return ", ".join(parts)


def _unit_finding(scale, kind, source):
    what = "rates" if kind == "rate" else "increments"
    for f, unit, key in UNIT_FACTORS:
        if abs(np.log(scale / f)) < 0.05:
            return Finding("unit", f"{source}: the gyro {what} are {scale:.4g} times the star tracker's: they look "
                                   f"like {unit}, not rad/s (rad); convert them to SI, or set {key} in the import "
                                   "mapping")
    return Finding("unit", f"{source}: the gyro {what} are {scale:.4g} times the star tracker's (expected 1 within "
                           f"{SCALE_LIMIT:g}): check their unit (rad/s, rad) and the sample times")


def _is_unit(ds) -> bool:
    from orbcal.calibration.joint.unit import is_plain_triad

    return not is_plain_triad(ds)


def check_conventions(ds: Dataset) -> ConventionCheck:
    """Hold the gyro against the star-derived rotations and name any convention mistake.

    Parameters
    ----------
    ds : Dataset
        Gyro rates or increments in G, star ``q_IS`` at the measurement instants. A unit of
        N single-axis gyros (or a triad with missing channels, or several heads) is checked
        on its least-squares three-axis rate and the reference head's samples.

    Returns
    -------
    ConventionCheck
        The findings (empty when the data agree) and what could not be checked.
    """
    gyro_name = "gyro"
    star_name = "star"
    unit_note = None
    if _is_unit(ds):  # N gyros, a missing channel or several heads: the unit's least-squares triad
        from orbcal.calibration.paper.combined import least_squares_triad

        ds, _ = least_squares_triad(ds)
        gyro_name = "gyro (the unit's least-squares three-axis rate)"
        unit_note = ("a gyro unit of single-axis gyros: checked on its least-squares three-axis rate in S and the "
                     "reference head's star samples")
    t_g, cum = gyro_angle(ds)
    cum = np.ascontiguousarray(cum.T)  # by columns, for np.interp (see _checks_fit.interp_columns)
    t_s = np.asarray(ds.star.t, float)
    q = np.asarray(ds.star.q_IS, float)
    i, j = _f.spans(t_s, t_g, SPAN_S)
    notes = [unit_note] if unit_note else []
    if i.size < 30:
        return ConventionCheck(notes=("conventions not checked: fewer than 30 star spans inside the gyro record",))
    theta_given = quat_log(qmul(qconj(q[i]), q[j]))
    dt = (t_s[j] - t_s[i])[:, None]
    sig = np.asarray(ds.spec.star_sigma, float) if ds.spec.star_sigma is not None else np.full(3, 2e-4)
    moving = np.linalg.norm(theta_given, axis=1) > 20.0 * np.sqrt(2.0) * float(np.max(sig))
    if moving.sum() < 30:
        return ConventionCheck(notes=("conventions not checked: the star tracker shows too little rotation "
                                      "(holds only)",))
    findings = []
    C_SG = ds.C_GS.T
    three_axes = np.linalg.eigvalsh(theta_given[moving].T @ theta_given[moving] / moving.sum())[0] \
        >= 100.0 * 2.0 * float(np.max(sig)) ** 2
    # time offset, coarse: the magnitudes (blind to frames, units and quaternion readings)
    lag = _f.magnitude_lag(t_s, q, t_g, cum)
    if lag is None:
        notes.append("time offset: the rate magnitudes do not correlate (too little rate change); from the fit only")
        lag = 0.0
    # quaternion reading: the fit's residual, and among the readings that fit about as well,
    # the one nearest the nominal mounting (a conjugate can pass for a reflected gyro)
    Theta, d_omega = _f.shifted(lag, t_s, i, j, t_g, cum, rates=True)
    fits, thetas = {}, {}
    for name, qq in _f.readings(q).items():
        thetas[name] = theta_given if name == "as given" else quat_log(qmul(qconj(qq[i]), qq[j]))
        fits[name] = _f.fit(Theta, thetas[name], dt[:, 0], d_omega)
    best_ratio = min(f.ratio for f in fits.values())
    close = [k for k in fits if fits[k].ratio <= 1.5 * best_ratio]
    if three_axes:
        reading = min(close, key=lambda k: (np.linalg.norm(_nearest_rotation(fits[k].A, C_SG)[1] - np.eye(3)),
                                            k != "as given"))
    else:
        reading = "as given" if "as given" in close else min(close, key=lambda k: fits[k].ratio)
    if reading != "as given":
        fix = {"scalar-last": 'order = "scalar_last" in the mapping, or reorder the columns to q0 (scalar), q1, q2, q3',
               "conjugated (q_SI)": 'gives = "q_SI" in the mapping, or negate q1, q2, q3 (the contract wants q_IS)',
               "scalar-last and conjugated": 'order = "scalar_last" and gives = "q_SI" in the mapping'}[reading]
        findings.append(Finding("quaternion", f"{star_name}: the star quaternions agree with the gyro only when read "
                                f"{reading}: set {fix}"))
    # time offset, fine: least squares in the offset itself (the fit refitted at each trial)
    th = thetas[reading]
    lag, lag_sigma = _f.refine_lag(lag, th, t_s, i, j, t_g, cum, dt[:, 0])
    Theta, _ = _f.shifted(lag, t_s, i, j, t_g, cum)
    fit = _f.fit(Theta, th, dt[:, 0])
    if abs(lag) > TIME_OFFSET_LIMIT_S and abs(lag) > 5.0 * lag_sigma:
        findings.append(Finding("time_offset", f"{star_name}: the star time tags are {abs(lag):.3g} s "
                                f"{'late' if lag > 0 else 'early'} against the gyro (± {lag_sigma:.2g} s, from the "
                                f"cross-correlation of the rate magnitudes and the rate changes): set "
                                f"star_latency_s = {lag:.3g} in meta.json (or the mapping)"))
    # units from the scale of A C_SG; axes from its rotation, when three axes are excited
    if three_axes:
        scale, C_fit = _nearest_rotation(fit.A, C_SG)
    else:
        notes.append("gyro axes not checked: the data rotate about fewer than three axes")
        scale = float(np.median(np.linalg.norm(Theta[moving], axis=1) / np.linalg.norm(th[moving], axis=1)))
        C_fit = None
    if abs(scale - 1.0) > SCALE_LIMIT:
        findings.append(_unit_finding(scale, ds.gyro.kind, gyro_name))
    if C_fit is not None:
        angle = float(np.arccos(np.clip(0.5 * (np.trace(C_fit) - 1.0), -1.0, 1.0)))
        if np.linalg.det(C_fit) < 0 or angle > MOUNTING_LIMIT_RAD:
            P = min(_signed_permutations(), key=lambda P: np.linalg.norm(C_fit - P))
            if np.linalg.norm(C_fit - P) < 0.2 and not np.allclose(P, np.eye(3)):
                proper = np.linalg.det(P) > 0
                findings.append(Finding("axes", f"{gyro_name}: the gyro axes are swapped or flipped against the "
                                        f"nominal mounting ({_describe_axes(P)}): "
                                        + ("fix q_BG in meta.json (or q_BG / axes_B in the mapping)" if proper else
                                           "reorder or negate the gyro columns (the mapping's channels); no "
                                           "mounting q_BG can do it (the change is a reflection)")))
            else:
                findings.append(Finding("mounting", f"{gyro_name}: the gyro axes are {np.rad2deg(angle):.3g}° from "
                                        "the nominal mounting C_GS = C_GB C_BS: check q_BG and q_BS in meta.json"))
    return ConventionCheck(findings=tuple(findings), notes=tuple(notes), time_offset_s=float(lag),
                           time_offset_sigma_s=float(lag_sigma), reading=reading, scale=scale, C_fit=C_fit,
                           residual_ratio=float(fit.ratio))


def require_conventions(ds: Dataset) -> ConventionCheck:
    """:func:`check_conventions`, raising :class:`ConventionError` (one line, every finding)
    when the data contradict a convention."""
    check = check_conventions(ds)
    if check.findings:
        where = ds.source or "dataset"
        raise ConventionError(f"{where}: " + "; ".join(f.message for f in check.findings)
                              + " (or pass --no-checks)")
    return check
