"""The time-offset search and the span fits of :mod:`orbcal.calibration.checks` (its docstring
has the equations): the gyro's integrated rotation over spans of star samples, the
cross-correlation of the rate magnitudes for a coarse offset, the linear fit
``Θ_G ≈ A θ_S + b Δt (+ δ Δω_G)`` and the golden-section refinement of the offset on its residual."""

from dataclasses import dataclass

import numpy as np

from orbcal.attitude.quaternion import qconj, qmul, quat_log

__all__ = ["MAX_SPANS", "MAX_LAG_S", "MAX_GRID", "Fit", "interp_columns", "spans", "readings", "magnitude_lag",
           "rate_at", "fit", "shifted", "rss", "refine_lag"]

MAX_SPANS = 40_000  # spans used at most (evenly thinned beyond)
MAX_LAG_S = 5.0  # the time offsets searched
MAX_GRID = 100_000  # star intervals used at most for the coarse (magnitude) offset


def interp_columns(t, t_src, y_T):
    """``y`` at ``t`` by linear interpolation; ``y_T`` is ``y`` (N, 3) stored by columns (3, N),
    contiguous, so that ``np.interp`` copies nothing (a week of 10 Hz gyro is 6 M rows)."""
    t = np.clip(t, t_src[0], t_src[-1])
    k = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, t_src.size - 2)  # O(m log n), not O(n)
    w = (t - t_src[k]) / (t_src[k + 1] - t_src[k])
    return np.column_stack([y_T[c, k] + w * (y_T[c, k + 1] - y_T[c, k]) for c in range(3)])


def spans(t_s, t_g, span_s):
    """Index pairs ``(i, j)`` of star samples about ``span_s`` apart, inside the gyro
    coverage and without a gap."""
    inside = np.flatnonzero((t_s >= t_g[0]) & (t_s <= t_g[-1]))
    if inside.size < 3:
        return np.empty(0, int), np.empty(0, int)
    dt = float(np.median(np.diff(t_s[inside])))
    step = max(1, int(round(span_s / dt)))
    idx = inside[::step]
    i, j = idx[:-1], idx[1:]
    keep = (t_s[j] - t_s[i]) <= 1.5 * step * dt
    i, j = i[keep], j[keep]
    if i.size > MAX_SPANS:
        sel = np.linspace(0, i.size - 1, MAX_SPANS).astype(int)
        i, j = i[sel], j[sel]
    return i, j


def readings(q):
    """The quaternion readings tried: as given, scalar-last, conjugated, both."""
    last = np.roll(q, 1, axis=1)  # [q1, q2, q3, q0] read as scalar-first → true [q0, q1, q2, q3]
    return {"as given": q, "scalar-last": last, "conjugated (q_SI)": qconj(q),
            "scalar-last and conjugated": qconj(last)}


def magnitude_lag(t_s, q, t_g, cum):
    """Lag (s) that best aligns the star rate magnitude with the gyro's (the star tags late
    by the lag), from the cross-correlation on a uniform grid, with parabolic refinement."""
    h = float(np.median(np.diff(t_s)))
    th = quat_log(qmul(qconj(q[:-1]), q[1:]))
    dts = np.diff(t_s)
    ok = dts <= 1.5 * h
    t_mid = 0.5 * (t_s[1:] + t_s[:-1])[ok]
    m_star = np.linalg.norm(th[ok], axis=1) / dts[ok]
    lo, hi = max(t_g[0], t_mid[0]) + MAX_LAG_S, min(t_g[-1], t_mid[-1]) - MAX_LAG_S
    if hi - lo < 20.0 * MAX_LAG_S:
        return None
    grid = np.arange(lo, hi, h)
    if grid.size > MAX_GRID:  # a long record: the first MAX_GRID samples suffice for a coarse lag
        grid = grid[:MAX_GRID]
    near = np.abs(t_mid[np.clip(np.searchsorted(t_mid, grid), 0, t_mid.size - 1)] - grid) <= 2 * h
    s = np.where(near, np.interp(grid, t_mid, m_star), np.nan)
    L = int(MAX_LAG_S / h)
    lags = np.arange(-L, L + 1)
    # the gyro's magnitude once, on the grid extended by the lags; each lag is a slice of it
    ext = grid[0] + h * np.arange(-L, grid.size + L)
    g_ext = np.linalg.norm(interp_columns(ext + 0.5 * h, t_g, cum) - interp_columns(ext - 0.5 * h, t_g, cum),
                           axis=1) / h
    m = np.isfinite(s)
    s0 = s[m] - np.mean(s[m])
    corr = np.full(lags.size, -np.inf)
    for n, lag in enumerate(lags):
        g = g_ext[L - lag:L - lag + grid.size][m]  # star at t shows the gyro at t − lag
        gm = g - np.mean(g)
        den = np.sqrt(np.sum(s0**2) * np.sum(gm**2))
        corr[n] = np.sum(s0 * gm) / den if den > 0 else -np.inf
    k = int(np.argmax(corr))
    if not np.isfinite(corr[k]) or corr[k] < 0.5:
        return None
    frac = 0.0
    if 0 < k < lags.size - 1:
        c0, c1, c2 = corr[k - 1], corr[k], corr[k + 1]
        den = c0 - 2 * c1 + c2
        frac = 0.5 * (c0 - c2) / den if den < 0 else 0.0
    return float((lags[k] + frac) * h)


def rate_at(t, t_g, cum, half=0.25):
    """Gyro rate (rad/s, G) at ``t``, averaged over ``±half`` s, from the integrated angle."""
    return (interp_columns(t + half, t_g, cum) - interp_columns(t - half, t_g, cum)) / (2.0 * half)


@dataclass(frozen=True)
class Fit:
    A: np.ndarray  # (3, 3): Θ_G ≈ A θ_S + b Δt + δ Δω_G
    b: np.ndarray  # (3,)
    delta: float  # s, how much later the star tags are than this fit assumed
    delta_sigma: float
    ratio: float  # RMS residual / RMS Θ_G


def fit(Theta_G, theta_S, dt, d_omega=None):
    """Least squares ``Θ_G ≈ A θ_S + b Δt (+ δ Δω_G)`` over all spans and axes at once."""
    K = theta_S.shape[0]
    if d_omega is None:  # the three axes share the regressors: one K x 4 solve
        X = np.column_stack([theta_S, dt])
        coef, *_ = np.linalg.lstsq(X, Theta_G, rcond=None)
        res = Theta_G - X @ coef
        ratio = float(np.sqrt(np.mean(res**2)) / max(np.sqrt(np.mean(Theta_G**2)), 1e-300))
        return Fit(coef[:3].T, coef[3], 0.0, float("inf"), ratio)
    n = 13
    D = np.zeros((3 * K, n))
    for r in range(3):
        D[r::3, 3 * r:3 * r + 3] = theta_S
        D[r::3, 9 + r] = dt
        D[r::3, 12] = d_omega[:, r]
    y = Theta_G.ravel()
    coef, *_ = np.linalg.lstsq(D, y, rcond=None)
    res = y - D @ coef
    ratio = float(np.sqrt(np.mean(res**2)) / max(np.sqrt(np.mean(y**2)), 1e-300))
    delta, delta_sigma = 0.0, float("inf")
    s2 = float(res @ res) / max(res.size - n, 1)
    try:
        cov = np.linalg.inv(D.T @ D) * s2
        delta, delta_sigma = float(coef[12]), float(np.sqrt(max(cov[12, 12], 0.0)))
    except np.linalg.LinAlgError:
        pass
    return Fit(coef[:9].reshape(3, 3), coef[9:12], delta, delta_sigma, ratio)


def shifted(lag, t_s, i, j, t_g, cum, rates=False):
    """Gyro rotations over the spans (and, with ``rates``, the rate change across them), with
    the star times taken ``lag`` s earlier (their tags ``lag`` late)."""
    ti, tj = t_s[i] - lag, t_s[j] - lag
    Th = interp_columns(tj, t_g, cum) - interp_columns(ti, t_g, cum)
    return Th, (rate_at(tj, t_g, cum) - rate_at(ti, t_g, cum)) if rates else None


def rss(lag, th, t_s, i, j, t_g, cum, dt):
    Theta, _ = shifted(lag, t_s, i, j, t_g, cum)
    f = fit(Theta, th, dt)
    return f.ratio**2 * float(np.sum(Theta**2)), Theta.size - 12


def refine_lag(lag0, th, t_s, i, j, t_g, cum, dt, half_width=0.5):
    """Least-squares offset (s) within ``lag0 ± half_width`` by golden section on the fit's
    residual sum of squares, and its 1σ from the curvature (``σ² = s² / (½ RSS'')``)."""
    a, b = lag0 - half_width, lag0 + half_width
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = (rss(x, th, t_s, i, j, t_g, cum, dt)[0] for x in (c, d))
    while b - a > 1e-4:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = rss(c, th, t_s, i, j, t_g, cum, dt)[0]
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = rss(d, th, t_s, i, j, t_g, cum, dt)[0]
    lag = 0.5 * (a + b)
    h = 0.05
    (r0, dof), (rm, _), (rp, _) = (rss(x, th, t_s, i, j, t_g, cum, dt) for x in (lag, lag - h, lag + h))
    curv = (rp - 2.0 * r0 + rm) / h**2
    sigma = float(np.sqrt(2.0 * (r0 / max(dof, 1)) / curv)) if curv > 0 else float("inf")
    return float(lag), sigma
