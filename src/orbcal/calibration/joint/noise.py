"""Noise levels from the data, for datasets whose ``meta.json`` does not state them.

- Gyro angle random walk σ_v: from the second differences of the rate samples (or of the
  increments' mean rates). White rate noise of σ_v √(1/Δt) per sample gives
  ``var(Δ²ω) = 6 σ_v²/Δt``; the true motion (piecewise-linear or slow) adds almost
  nothing, and the median absolute deviation ignores the kinks.
- Star-tracker σ per axis: before any gyro correction, from the second differences of the
  star attitudes (provisional); after the calibration, from the lag-1 autocovariance of
  the gyro-compensated attitude increments ``δ_k = log(D̂_k⁻¹ ⊗ q_{k−1}⁻¹ ⊗ q_k)``, which is
  an MA(1) process: ``cov(δ_{k−1}, δ_k) = −σ_n² (+ σ_v² Δt_g/4 for a rate gyro, whose
  trapezoidal integration shares the sample at the star time)``.
- A Gauss-Markov bias (``meta.json`` ``gyro_bias_instability`` σ rad/s and
  ``gyro_bias_instability_tau_s`` τ_c s, both > 0) is taken as stated; the stated ``gyro_rrw``
  then holds its short-term equivalent ``2σ²/τ_c``, and only the rest walks
  (:func:`remaining_rrw`).
- Rate random walk σ_u: from the growth over long lags τ of the second difference of the
  compensated residual, ``var = 6σ_n² + 2σ_v² τ + (2/3) σ_u² τ³``; a rough estimate (few
  independent long lags), used only when it is significant (> 3 of its σ).
"""

from dataclasses import dataclass, field

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.quaternion import qconj, qmul, quat_log
from orbcal.calibration.joint.status import REJECTED
from orbcal.errors import DatasetError
from orbcal.estimation.robust import robust_sigma as _robust_sigma

__all__ = ["SensorNoise", "sensor_noise", "gauss_markov_from_meta", "per_channel", "check_gauss_markov_meta",
           "gauss_markov_per_gyro", "remaining_rrw", "arw_from_gyro",
           "star_sigma_from_star", "star_sigma_from_residuals",
           "rrw_from_residuals"]


@dataclass(frozen=True)
class SensorNoise:
    """The noise levels an estimator uses: ``arw`` σ_v (rad/√s), ``rrw`` σ_u (rad/s^1.5),
    ``star_sigma`` (3,) rad about S x, y, z, and ``source`` (``"spec"`` or ``"estimated"``
    per level, and any fit record)."""

    arw: float
    rrw: float
    star_sigma: np.ndarray
    source: dict = field(default_factory=dict)
    gm_sigma: float = 0.0
    gm_tau: float = 0.0

    @property
    def gauss_markov(self):
        """Whether the bias has a stated Gauss-Markov term (``gm_sigma`` rad/s, ``gm_tau`` s)."""
        return self.gm_sigma > 0.0 and self.gm_tau > 0.0

    @property
    def n_states(self):
        """The joint filters' state size: 21 with a Gauss-Markov bias, 18 with a random walk, else 15."""
        return 21 if self.gauss_markov else (18 if self.rrw > 0 else 15)

    def as_dict(self):
        d = {"gyro_arw": self.arw, "gyro_rrw": self.rrw, "star_sigma": np.asarray(self.star_sigma).tolist(),
             "source": dict(self.source)}
        if self.gauss_markov:
            d["gyro_bias_instability"] = self.gm_sigma
            d["gyro_bias_instability_tau_s"] = self.gm_tau
        return d


def gauss_markov_from_meta(meta):
    """``(σ, τ_c)`` of a Gauss-Markov bias stated in ``meta.json`` (``gyro_bias_instability``
    rad/s, ``gyro_bias_instability_tau_s`` s, both > 0), else None."""
    meta = meta or {}
    try:
        s = float(meta.get("gyro_bias_instability") or 0.0)
        tau = float(meta.get("gyro_bias_instability_tau_s") or 0.0)
    except (TypeError, ValueError):
        raise DatasetError("meta.json: gyro_bias_instability and gyro_bias_instability_tau_s must be numbers") \
            from None
    if not (np.isfinite(s) and np.isfinite(tau)) or s < 0 or tau < 0:
        raise DatasetError(f"meta.json: gyro_bias_instability ({s}) and gyro_bias_instability_tau_s ({tau}) "
                           "must be finite and >= 0")
    return (s, tau) if s > 0 and tau > 0 else None


def per_channel(v, N, name):
    """``v`` (one number or N, >= 0) as an (N,) array, None for None; else a one-line DatasetError naming ``name``."""
    if v is None:
        return None
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim > 1 or (a.ndim == 1 and a.size != N):
        got = v.tolist() if isinstance(v, np.ndarray) else v
        raise DatasetError(f"{name} must be one number or a list of {N} (one per gyro), got {got!r}")
    a = np.broadcast_to(a, (N,)).copy()
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise DatasetError(f"{name} must be >= 0 per gyro, got {a}")
    return a


def check_gauss_markov_meta(meta, N):
    """Raise a one-line :class:`DatasetError` naming the key unless ``meta.json``'s Gauss-Markov bias
    (``gyro_bias_instability``: one number or N, ``gyro_bias_instability_tau_s``: one number) has
    that shape; its values are checked by ``gauss_markov_per_gyro``, which reads it (``UnitModel.gm_sigma``)."""
    meta = meta or {}
    for key, n_ok in (("gyro_bias_instability", (1, N)), ("gyro_bias_instability_tau_s", (1,))):
        v = meta.get(key)
        if v is None:
            continue
        try:
            a = np.asarray(v, float)
        except (TypeError, ValueError):
            a = None
        if a is None or a.ndim > 1 or a.size not in n_ok or (a.ndim == 1 and len(n_ok) == 1):
            want = "one number" + (f" or a list of {N} (one per gyro)" if len(n_ok) > 1 else "")
            got = v.tolist() if isinstance(v, np.ndarray) else v
            raise DatasetError(f"meta.json: {key} must be {want}, got {got!r}")


def gauss_markov_per_gyro(meta, N):
    """``(σ (N,) rad/s, τ_c s)`` of a Gauss-Markov bias stated in ``meta.json``
    (``gyro_bias_instability``: one value or N, ``gyro_bias_instability_tau_s``), else ``(None, 0)``."""
    meta = meta or {}
    check_gauss_markov_meta(meta, N)
    s, tau = meta.get("gyro_bias_instability"), meta.get("gyro_bias_instability_tau_s")
    if s is None or tau is None:
        return None, 0.0
    s = per_channel(s, N, "gyro_bias_instability")
    tau = float(tau)
    if not np.isfinite(tau) or tau < 0:
        raise DatasetError(f"meta.json: gyro_bias_instability_tau_s must be finite and >= 0, got {tau}")
    return (s, tau) if tau > 0 and np.any(s > 0) else (None, 0.0)


def remaining_rrw(rrw, gm_sigma, gm_tau):
    """The random walk left beside a Gauss-Markov term: ``sqrt(max(σ_u² − 2σ²/τ_c, 0))`` (``meta.json``'s
    ``gyro_rrw`` holds the GM's short-term equivalent ``2σ²/τ_c`` in it); 0 below 1e-9 of σ_u²."""
    rem = rrw * rrw - 2.0 * gm_sigma * gm_sigma / gm_tau
    return float(np.sqrt(rem)) if rem > 1e-9 * rrw * rrw else 0.0


def sensor_noise(ds, gyro, q_meas, spec=None):
    """The levels stated in ``spec`` (default ``ds.spec``), the others estimated from the
    gyro (:class:`~orbcal.calibration.joint.inputs.GyroInput`) and the star samples
    ``q_meas`` (N, 4) (provisional star σ; an unstated RRW is 0 until the residuals show it)."""
    spec = ds.spec if spec is None else spec
    source = {}
    arw = spec.gyro_arw
    if arw is None:
        t, w = gyro.rates()
        arw = arw_from_gyro(t, w)
        source["gyro_arw"] = "estimated"
    else:
        source["gyro_arw"] = "spec"
    rrw = spec.gyro_rrw
    source["gyro_rrw"] = "spec" if rrw is not None else "estimated"
    rrw = 0.0 if rrw is None else rrw
    sig = spec.star_sigma
    if sig is None:
        sig = star_sigma_from_star(q_meas)
        source["star_sigma"] = "estimated"
    else:
        source["star_sigma"] = "spec"
    if arw is None or sig is None:
        raise DatasetError(f"{ds.source or 'dataset'}: too few samples to estimate the noise levels")
    sig = np.asarray(sig, float)
    if sig.shape != (3,) or not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise DatasetError(f"{ds.source or 'dataset'}: star_sigma must be 3 positive values (rad), got {sig}")
    if not (np.isfinite(arw) and arw >= 0 and np.isfinite(rrw) and rrw >= 0):
        raise DatasetError(f"{ds.source or 'dataset'}: gyro_arw and gyro_rrw must be >= 0, got {arw}, {rrw}")
    gm = gauss_markov_from_meta(getattr(ds, "meta", None))
    if gm is not None:  # the stated RRW holds the GM's short-term equivalent: only the rest walks
        source["gyro_bias_instability"] = "spec"
        return SensorNoise(float(arw), remaining_rrw(rrw, *gm), sig, source, gm[0], gm[1])
    return SensorNoise(float(arw), float(rrw), sig, source)


def arw_from_gyro(t_g, w_G):
    """σ_v (rad/√s) from rate samples ``w_G`` (N, 3) at times ``t_g`` (N,)."""
    if len(t_g) < 10:
        return None
    d2 = w_G[2:] - 2.0 * w_G[1:-1] + w_G[:-2]
    dt = float(np.median(np.diff(t_g)))
    s = _robust_sigma(d2)  # per axis
    return float(np.sqrt(np.mean(s * s) * dt / 6.0))


def star_sigma_from_star(q_IS):
    """Provisional σ per S axis (rad) from star-only second differences (N, 4)."""
    if len(q_IS) < 10:
        return None
    r = quat_log(qmul(qconj(q_IS[:-1]), q_IS[1:]))
    d = r[1:] - r[:-1]
    return _robust_sigma(d) / np.sqrt(6.0)


@jit
def _chain(q_pred, q_post, idx, out):
    """Cumulative gyro-only attitude ``Π_m`` along the processed star samples ``idx``."""
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = 1.0, 0.0, 0.0, 0.0
    for m in range(1, idx.shape[0]):
        a = q_post[idx[m - 1]]
        b = q_pred[idx[m]]
        # D = conj(a) ⊗ b ; Π_m = Π_{m−1} ⊗ D
        d0 = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
        d1 = a[0] * b[1] - a[1] * b[0] - a[2] * b[3] + a[3] * b[2]
        d2 = a[0] * b[2] + a[1] * b[3] - a[2] * b[0] - a[3] * b[1]
        d3 = a[0] * b[3] - a[1] * b[2] + a[2] * b[1] - a[3] * b[0]
        p = out[m - 1]
        out[m, 0] = p[0] * d0 - p[1] * d1 - p[2] * d2 - p[3] * d3
        out[m, 1] = p[0] * d1 + p[1] * d0 + p[2] * d3 - p[3] * d2
        out[m, 2] = p[0] * d2 - p[1] * d3 + p[2] * d0 + p[3] * d1
        out[m, 3] = p[0] * d3 + p[1] * d2 - p[2] * d1 + p[3] * d0
        nrm = np.sqrt(out[m, 0] ** 2 + out[m, 1] ** 2 + out[m, 2] ** 2 + out[m, 3] ** 2)
        for k in range(4):
            out[m, k] /= nrm


def _lag_differences(t_s, q_meas, idx, Pi, status, lag, max_pairs=20_000):
    """Second differences of the compensated residual over ``lag`` processed samples
    ``idx`` (gyro chain ``Pi``): ``X = r(m+L, m+2L) − r(m, m+L)`` (K, 3), lag time ``τ`` (K,)."""
    if idx.size <= 2 * lag:
        return None
    good = status[idx] != REJECTED
    m = np.flatnonzero(good[: -2 * lag] & good[lag:-lag] & good[2 * lag:])
    if m.size > max_pairs:
        m = m[:: int(np.ceil(m.size / max_pairs))]
    if m.size < 20:
        return None

    def resid(a, b):
        star_rel = qmul(qconj(q_meas[idx[a]]), q_meas[idx[b]])
        gyro_rel = qmul(qconj(Pi[a]), Pi[b])
        return quat_log(qmul(qconj(gyro_rel), star_rel))

    X = resid(m + lag, m + 2 * lag) - resid(m, m + lag)
    return X, 0.5 * (t_s[idx[m + 2 * lag]] - t_s[idx[m]])


def _trim(r):
    s = _robust_sigma(r)
    return np.all(np.abs(r - np.median(r, axis=0)) < 8.0 * s + 1e-300, axis=1)


def star_sigma_from_residuals(t_s, q_meas, q_pred, q_post, status, arw, dt_gyro, rate_gyro):
    """σ per S axis (rad) from the lag-1 autocovariance of the compensated increments."""
    idx = np.flatnonzero(status >= 1)
    if idx.size < 20:
        return None
    Pi = np.empty((idx.size, 4))
    _chain(q_pred, q_post, idx, Pi)
    d = quat_log(qmul(qconj(qmul(qconj(Pi[:-1]), Pi[1:])), qmul(qconj(q_meas[idx[:-1]]), q_meas[idx[1:]])))
    good = status[idx] != REJECTED
    ok = good[:-1] & good[1:]
    ok = ok[:-1] & ok[1:]  # consecutive pairs (δ_{k−1}, δ_k), all three samples good
    d0, d1 = d[:-1][ok], d[1:][ok]
    keep = _trim(d0) & _trim(d1)
    d0, d1 = d0[keep] - d0[keep].mean(axis=0), d1[keep] - d1[keep].mean(axis=0)
    var = -np.mean(d0 * d1, axis=0)
    if rate_gyro and arw:
        var = var + arw * arw * dt_gyro / 4.0
    floor = 1e-3 * np.sqrt(np.mean(d0 * d0, axis=0) / 2.0)
    return np.maximum(np.sqrt(np.maximum(var, 0.0)), floor)


def rrw_from_residuals(t_s, q_meas, q_pred, q_post, status, star_sigma, arw, span):
    """``(σ_u, σ_u², σ of σ_u²)`` from the growth of the residual's second differences over
    long lags: ``var X(τ) = 6σ_n² + 2σ_v² τ + (2/3) σ_u² τ³`` (a constant bias error and its
    realisation-dependent offset cancel in X). σ_u is 0 unless σ_u² > 3 of its σ."""
    idx = np.flatnonzero(status >= 1)
    if idx.size < 100 or span <= 0:
        return 0.0, 0.0, np.inf
    dts = float(np.median(np.diff(t_s[idx])))
    Pi = np.empty((idx.size, 4))
    _chain(q_pred, q_post, idx, Pi)
    xs, ys, ws = [], [], []
    lag = 1
    while 2 * lag * dts <= span / 3.0:
        res = _lag_differences(t_s, q_meas, idx, Pi, status, lag)
        this_lag, lag = lag, 2 * lag
        if res is None:
            continue
        X, tau = res
        X = X[_trim(X)]
        n = X.shape[0]
        if n < 20:
            continue
        t1 = float(np.mean(tau))
        n_eff = max(2.0, min(n, span / (2.0 * t1)) if this_lag > 1 else n)
        for a in range(3):
            m2 = float(np.mean(X[:, a] ** 2))
            xs.append(2.0 / 3.0 * float(np.mean(tau**3)))
            ys.append(m2 - 6.0 * star_sigma[a] ** 2 - 2.0 * arw * arw * t1)
            ws.append(1.0 / (m2 * np.sqrt(2.0 / n_eff)))
    if not xs:
        return 0.0, 0.0, np.inf
    x, y, w = np.array(xs), np.array(ys), np.array(ws)
    info = np.sum((w * x) ** 2)
    q = np.sum(w * w * x * y) / info
    sq = 1.0 / np.sqrt(info)
    return (float(np.sqrt(q)) if q > 3.0 * sq else 0.0), float(q), float(sq)
