"""The onboard attitude-and-bias filter on a telemetry dataset (``orbcal filter``).

The gyro is corrected with a calibration (``ω_S = M⁻¹(ω*_G − b)``), rotated into the body
frame with the nominal mounting (``ω_B = C_BS ω_S``), and fused with the star tracker
(``q_IB = q_IS ⊗ conj(q_BS)``) by the MEKF of :mod:`orbcal.estimation.mekf`. The filter's
bias state is the *residual* bias of the corrected gyro, in B. See ``docs/filter.md``.
"""

from pathlib import Path

import numpy as np

from orbcal.attitude.quaternion import dcm_from_quat, qconj, qmul, quat_exp, quat_log
from orbcal.errors import DatasetError
from orbcal.estimation.mekf import run_mekf
from orbcal.estimation.robust import robust_sigma as _robust_sigma
from orbcal.sensors.correction import correct_rates, correct_unit

__all__ = [
    "filter_dataset", "write_filter_output", "write_filter_aem", "FILTER_COLUMNS",
    "DEFAULT_GATE", "RESET_AFTER", "DEFAULT_SIGMA_U", "DEFAULT_BIAS_SIGMA", "BIAS_SIGMA_FLOOR",
]

RESET_AFTER = 10  # consecutive gated-out star samples after which the filter re-acquires
DEFAULT_GATE = 30.66  # χ²(3) exceeded with probability 1e-6: NIS above it is an outlier
DEFAULT_SIGMA_U = 1e-8  # rad/s^1.5 (0.12 °/h/√h) when meta.json has no gyro_rrw
DEFAULT_BIAS_SIGMA = 1e-3  # rad/s (≈ 200 °/h), prior σ of the bias without a calibration
BIAS_SIGMA_FLOOR = 1e-7  # rad/s, lower bound on the prior σ of the residual bias
STAR_SIGMA_FLOOR = 5e-7  # rad (0.1″), lower bound on an estimated star-tracker σ

FILTER_COLUMNS = ("t", "q0", "q1", "q2", "q3", "wx", "wy", "wz", "bx", "by", "bz",
                  "sig_thx", "sig_thy", "sig_thz", "sig_bx", "sig_by", "sig_bz")


def _is_unit(ds, calib):
    """Whether the gyro is corrected as a unit of single-axis gyros (N ≠ 3, axes given, or an N×3 calibration)."""
    return (ds.n_gyros != 3 or getattr(ds, "gyro_axes_B", None) is not None
            or (calib is not None and np.shape(calib.M) != (3, 3)))


def _corrected_gyro(ds, calib):
    """``(t, ω_B, M⁺, C_BS, n_left_out)``: the gyro corrected by the calibration, in B (rad/s);
    ``M⁺`` (3, N) maps the channels to S (``M⁻¹`` for a triad). A unit of N gyros: the
    least-squares rate of the channels present in each row
    (:func:`~orbcal.sensors.correction.correct_unit`); the ``n_left_out`` rows where they do not
    give three axes are left out."""
    t_g, omega_G = ds.gyro.rates()
    t_g = np.asarray(t_g, dtype=float)
    omega_G = np.asarray(omega_G, dtype=float)
    C_BS = dcm_from_quat(ds.q_BS)
    if _is_unit(ds, calib):
        N = ds.n_gyros
        M = np.asarray(ds.nominal_M if calib is None else calib.M, float)
        b = np.zeros(N) if calib is None else np.asarray(calib.bias_G, float)
        if M.shape != (N, 3) or b.shape != (N,):
            raise DatasetError(f"calibration: gyro_matrix {M.shape} and gyro_bias {b.shape} do not fit the "
                               f"dataset's {N} gyro channels")
        if not np.all(np.isfinite(M)) or np.linalg.matrix_rank(M) < 3:
            raise DatasetError("calibration: the gyro_matrix's rows do not span three axes")
        omega_S = correct_unit(np.where(ds.gyro.rates_ok(), omega_G, np.nan), b, M)
        keep = np.isfinite(omega_S).all(axis=1)
        return (t_g[keep], np.ascontiguousarray(omega_S[keep] @ C_BS.T), np.linalg.pinv(M), C_BS,
                int(np.count_nonzero(~keep)))
    if calib is None:
        M, b_G = ds.C_GS, np.zeros(3)
    else:
        M, b_G = np.asarray(calib.M, float), np.asarray(calib.bias_G, float)
    if not np.all(np.isfinite(M)) or abs(np.linalg.det(M)) < 1e-6:
        raise ValueError("The calibration's gyro_matrix is not invertible")
    M_inv = np.linalg.inv(M)
    omega_B = correct_rates(omega_G, b_G, C_BS @ M_inv)  # ω_B = C_BS M⁻¹ (ω*_G − b)
    return t_g, np.ascontiguousarray(omega_B), M_inv, C_BS, 0


def _rate_noise(level, M_inv):
    """The largest σ of ``M⁺ n`` for channel noise ``level`` (one number or one per channel):
    ``level ‖M⁻¹‖₂`` for one level (a triad's: the noise through the correction)."""
    lv = np.broadcast_to(np.asarray(level, float), (M_inv.shape[1],))
    return float(np.sqrt(np.max(np.linalg.eigvalsh(M_inv @ np.diag(lv**2) @ M_inv.T))))


def _several_heads(ds, calib, t_g, omega_B, sigma_v, dt_g):
    """``(q_IB per star sample, R_B per sample (m, 3, 3), the reference head's σ, {id: σ})``:
    each sample through its head's mounting, ``q_BS_k ⊗ exp(α_k)`` with the calibration's
    relative alignment ``α_k`` when it has one, and its head's σ: stated (the head's, else the
    top-level ``star_sigma``), or estimated from that head's samples as for one head."""
    ids = ds.star.head_ids()
    t_s, q_IS = np.asarray(ds.star.t, float), np.asarray(ds.star.q_IS, float)
    aligned = {} if calib is None else (calib.star_heads or {})
    q_IB, R_j, sigmas = np.empty_like(q_IS), np.empty((t_s.size, 3, 3)), {}
    for h in ds.head_ids:
        head, rows = ds.head(h), np.flatnonzero(ids == h)
        alpha = aligned.get(str(h), {}).get("relative_alignment_error")
        q_BS = np.asarray(head.q_BS, float)
        q_BS = q_BS if alpha is None else qmul(q_BS, quat_exp(np.asarray(alpha, float)))
        C_BS = dcm_from_quat(q_BS)
        s = head.star_sigma if head.star_sigma is not None else ds.spec.star_sigma
        if s is None:
            inside = rows[(t_s[rows] >= t_g[0]) & (t_s[rows] <= t_g[-1])]
            if inside.size < 4:
                raise DatasetError(f"{ds.source or 'dataset'}: no star_sigma in meta.json for head {h} and too few "
                                   "of its samples to estimate it")
            r = _star_residuals(t_g, omega_B, t_s[inside], q_IS[inside], C_BS)
            s = _estimate_star_sigma(r, np.diff(t_s[inside]), sigma_v, dt_g)
        sigmas[h] = np.asarray(s, float).reshape(3)
        q_IB[rows] = qmul(q_IS[rows], qconj(q_BS))
        R_j[rows] = C_BS @ np.diag(sigmas[h] ** 2) @ C_BS.T
    return q_IB, R_j, sigmas[ds.reference_head], sigmas


def _estimate_sigma_v(t_g, omega_B):
    """Angle random walk (rad/√s) from the sample-to-sample scatter of the rate.

    For white rate noise of ``σ_v/√Δt`` per sample, consecutive differences have
    ``σ = σ_v √(2/Δt)``; the MAD ignores manoeuvre steps. The largest axis is returned.
    """
    dt = float(np.median(np.diff(t_g)))
    s = _robust_sigma(np.diff(omega_B, axis=0))
    return float(np.max(s) * np.sqrt(dt / 2.0))


def _star_residuals(t_g, omega_B, t_s, q_IS, C_BS):
    """``r_j = log(conj(q_IS,j) ⊗ q_IS,j+1) − C_SB ∫ω_B dt`` (rad, S), shape (K−1, 3).

    The consecutive star-tracker rotations against the gyro's: about ``n_{j+1} − n_j`` plus
    the gyro noise and residual bias over the interval.
    """
    theta_B = np.zeros_like(omega_B)
    theta_B[1:] = np.cumsum(0.5 * (omega_B[1:] + omega_B[:-1]) * np.diff(t_g)[:, None], axis=0)
    theta_s = np.stack([np.interp(t_s, t_g, theta_B[:, i]) for i in range(3)], axis=-1)
    d_gyro_S = np.diff(theta_s, axis=0) @ C_BS  # C_SB v = (v @ C_BS) row-wise
    d_star_S = quat_log(qmul(qconj(q_IS[:-1]), q_IS[1:]))
    return d_star_S - d_gyro_S


def _estimate_star_sigma(r_S, dt_s, sigma_v, dt_g):
    """Star-tracker σ per S axis (rad) from the residuals of :func:`_star_residuals`.

    ``Var r = 2 σ_n² + σ_v² (Δt_s − min(Δt_s, Δt_g)/2)``: the second term is the noise of
    the trapezoidal gyro integral over a star interval ``Δt_s`` (gyro interval ``Δt_g``).
    """
    use = dt_s <= 2.0 * np.median(dt_s)
    dts = float(np.median(dt_s[use]))
    var_gyro = sigma_v**2 * (dts - 0.5 * min(dts, dt_g))
    s2 = _robust_sigma(r_S[use]) ** 2 - var_gyro
    return np.sqrt(np.maximum(0.5 * s2, STAR_SIGMA_FLOOR**2))


def _pick_init(r_S, dt_s, star_sigma, sigma_v, n_try=20):
    """Index of the first star sample consistent with its next two (so not an outlier)."""
    n = min(n_try, len(r_S) - 1)
    if n < 1:
        return 0
    r = r_S[: n + 1] - np.median(r_S[: n + 1], axis=0)  # a raw bias is common to all
    thr = 6.0 * np.sqrt(2.0 * np.max(star_sigma) ** 2 + sigma_v**2 * dt_s[: n + 1]) + 1e-6
    good = np.linalg.norm(r, axis=1) < thr
    for j in range(n):
        if good[j] and good[j + 1]:
            return j
    return 0


def filter_dataset(ds, calib=None, *, sigma_v=None, sigma_u=None, gate=DEFAULT_GATE):
    """Run the onboard MEKF on a dataset with a calibration applied.

    Parameters
    ----------
    ds : orbcal.telemetry.dataset.Dataset
        Rate or increment gyro (increments are used as the mean rate of each interval,
        ``ds.gyro.rates()``) and star-tracker attitudes ``q_IS`` at their measurement
        instants ``ds.star.t`` (the reader has removed ``star_latency_s`` from the tags).
    calib : orbcal.calibration.result.CalibrationResult or None
        ``b`` and ``M`` to correct the gyro; None uses the nominal ``M = C_GS``, ``b = 0``.
    sigma_v : float, optional
        Angle random walk in the filter (rad/√s). Default: ``spec.gyro_arw ‖M⁻¹‖₂``, or,
        without a spec, estimated from the rate's sample-to-sample scatter.
    sigma_u : float, optional
        Rate random walk (rad/s^1.5). Default: ``spec.gyro_rrw ‖M⁻¹‖₂`` or
        :data:`DEFAULT_SIGMA_U`.
    gate : float, optional
        NIS threshold for star samples (:data:`DEFAULT_GATE`; 0 disables).

    Returns
    -------
    dict
        At the N gyro times from the initialisation on: ``t`` (N,) s; ``q_IB`` (N, 4);
        ``omega_B`` (N, 3) rad/s, the corrected gyro minus the estimated residual bias;
        ``b_B`` (N, 3) rad/s, the residual bias in B; ``sigma_theta_B`` (N, 3) rad;
        ``sigma_b_B`` (N, 3) rad/s. Per star sample: ``t_star`` (K,) s (latency removed),
        ``nis`` (K,) (NaN: not processed), ``accepted`` (K,) bool. And the settings used:
        ``sigma_v``, ``sigma_u``, ``star_sigma_S`` (3,) rad, ``gate``, ``i_star_init``,
        and ``rejected_star_samples`` (stars in the gyro span that were not used).

    Notes
    -----
    Initialisation: the first star sample that agrees with its next two (through the
    gyro) gives ``q_IB`` with ``P_θθ = R_B``; the bias starts at zero with the prior σ of
    the calibration's ``b`` (floored at :data:`BIAS_SIGMA_FLOOR`), or
    :data:`DEFAULT_BIAS_SIGMA` without a calibration. Without ``spec.star_sigma`` the
    star-tracker σ per axis of S is estimated from the star-to-star rotations against
    the gyro's.
    """
    t_g, omega_B, M_inv, C_BS, rateless = _corrected_gyro(ds, calib)
    if len(t_g) < 2:
        raise DatasetError(f"{ds.source or 'dataset'}: fewer than 2 gyro samples")
    t_s = np.asarray(ds.star.t, dtype=float)  # measurement instants (latency removed by the reader)
    q_IS = np.asarray(ds.star.q_IS, dtype=float)
    in_span = np.flatnonzero((t_s >= t_g[0]) & (t_s <= t_g[-1]))
    if len(in_span) == 0:
        raise DatasetError(f"{ds.source or 'dataset'}: no star sample inside the gyro time span")
    spec = ds.spec
    if sigma_v is None:
        sigma_v = _rate_noise(spec.gyro_arw, M_inv) if spec.gyro_arw is not None else _estimate_sigma_v(t_g, omega_B)
    if sigma_u is None:
        sigma_u = _rate_noise(spec.gyro_rrw, M_inv) if spec.gyro_rrw is not None else DEFAULT_SIGMA_U
    sigma_v, sigma_u = float(sigma_v), float(sigma_u)

    i0, i1 = in_span[0], in_span[-1] + 1
    dt_s = np.diff(t_s[i0:i1])
    dt_g = float(np.median(np.diff(t_g)))
    if len(ds.head_ids) > 1:  # each head's mounting (its calibrated alignment) and σ
        q_IB_meas, R_j, star_sigma, sigma_heads = _several_heads(ds, calib, t_g, omega_B, sigma_v, dt_g)
        r_B = _star_residuals(t_g, omega_B, t_s[i0:i1], q_IB_meas[i0:i1], np.eye(3))
        j0 = i0 + _pick_init(r_B, dt_s, np.max(list(sigma_heads.values()), axis=0), sigma_v)
        R_B = R_j[j0]
    else:
        r_S = _star_residuals(t_g, omega_B, t_s[i0:i1], q_IS[i0:i1], C_BS)
        if spec.star_sigma is not None:
            star_sigma = np.asarray(spec.star_sigma, dtype=float).reshape(3)
        elif len(r_S) >= 3:
            star_sigma = _estimate_star_sigma(r_S, dt_s, sigma_v, dt_g)
        else:
            raise DatasetError(f"{ds.source or 'dataset'}: no star_sigma in meta.json and too few "
                               "star samples to estimate it")
        R_B = C_BS @ np.diag(star_sigma**2) @ C_BS.T  # R_B = C_BS diag(σ²) C_SB
        R_j, sigma_heads = None, None
        j0 = i0 + _pick_init(r_S, dt_s, star_sigma, sigma_v)
        q_IB_meas = qmul(q_IS, qconj(ds.q_BS))  # q_IB = q_IS ⊗ q_SB
    k0 = int(np.searchsorted(t_g, t_s[j0], side="right") - 1)
    # back from the star time to the gyro time k0 with the gyro's rate
    q0 = qmul(q_IB_meas[j0], quat_exp(-omega_B[k0] * (t_s[j0] - t_g[k0])))
    P0 = np.zeros((6, 6))
    P0[:3, :3] = R_B
    if calib is None:
        P0[3:, 3:] = DEFAULT_BIAS_SIGMA**2 * np.eye(3)
    else:
        T = C_BS @ M_inv  # residual bias in B = C_BS M⁻¹ δb_G
        n_b = M_inv.shape[1]
        P0[3:, 3:] = T @ np.asarray(calib.covariance, float)[:n_b, :n_b] @ T.T
        P0[3:, 3:] += BIAS_SIGMA_FLOOR**2 * np.eye(3)

    m = len(t_s)
    use = np.arange(j0 + 1, m)
    K = len(use)
    q_o, b_o, sig_o, nis_u, acc_u, _, reset_u = run_mekf(
        np.ascontiguousarray(t_g[k0:]), np.ascontiguousarray(omega_B[k0:]),
        np.ascontiguousarray(t_s[use]), np.ascontiguousarray(q_IB_meas[use]),
        np.ascontiguousarray(np.broadcast_to(R_B, (K, 3, 3)) if R_j is None else R_j[use]),
        sigma_v, sigma_u, np.ascontiguousarray(q0), np.zeros(3), P0, float(gate), True, RESET_AFTER)
    nis = np.full(m, np.nan)
    accepted = np.zeros(m, dtype=bool)
    nis[use] = nis_u
    accepted[use] = acc_u
    accepted[j0] = True  # used to initialise
    in_mask = np.zeros(m, dtype=bool)
    in_mask[in_span] = True
    return {
        "t": t_g[k0:].copy(),
        "q_IB": q_o,
        "omega_B": omega_B[k0:] - b_o,
        "b_B": b_o,
        "sigma_theta_B": sig_o[:, :3].copy(),
        "sigma_b_B": sig_o[:, 3:].copy(),
        "t_star": t_s,
        "nis": nis,
        "accepted": accepted,
        "rejected_star_samples": int(np.count_nonzero(in_mask & ~accepted)),
        "gyro_rows_without_rate": int(rateless),
        "resets": int(np.count_nonzero(reset_u)),
        "sigma_v": sigma_v,
        "sigma_u": sigma_u,
        "star_sigma_S": star_sigma,
        "star_sigma_heads": sigma_heads,
        "gate": float(gate),
        "i_star_init": int(j0),
    }


def write_filter_output(result, out_dir):
    """Write ``out_dir/filter.csv`` (columns :data:`FILTER_COLUMNS`, SI) and return its path."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = np.column_stack([result["t"], result["q_IB"], result["omega_B"], result["b_B"],
                            result["sigma_theta_B"], result["sigma_b_B"]])
    table = pa.table({name: cols[:, i] for i, name in enumerate(FILTER_COLUMNS)})
    path = out / "filter.csv"
    pacsv.write_csv(table, path)
    return path


def write_filter_aem(result, path, *, epoch=None, time_system="UTC", object_name="SATELLITE",
                     object_id="UNKNOWN"):
    """Write the estimated ``q_IB`` as a CCSDS AEM 2.0 KVN message; return its path.

    Parameters
    ----------
    result : dict
        :func:`filter_dataset`'s result: ``t`` (N,) s and ``q_IB`` (N, 4) scalar first.
    path : str or Path
    epoch : str, optional
        ``t = 0`` (ISO 8601 on ``time_system``), the dataset's ``meta.json`` ``epoch``.
        Without one, :data:`orbcal.telemetry.aem.DEFAULT_EPOCH` (``2000-01-01T12:00:00``)
        is assumed and a COMMENT in the message says so.
    time_system : {"UTC", "TAI", "TT", "GPS"}
        The dataset's ``meta.json`` ``time_system``: the message's ``TIME_SYSTEM``.

    Notes
    -----
    ``REF_FRAME_A = EME2000`` (the contract's I), ``REF_FRAME_B = SC_BODY_1`` (B); the data
    lines hold ``Q1 Q2 Q3 QC`` of ``q_IB`` with ``QC >= 0`` (docs/aem.md).
    """
    from orbcal.telemetry.aem import write_aem

    return write_aem(path, np.asarray(result["t"], float), np.asarray(result["q_IB"], float), epoch=epoch,
                     time_system=time_system, object_name=object_name, object_id=object_id,
                     ref_frame_a="EME2000", ref_frame_b="SC_BODY_1",
                     comments=("q_IB estimated by the orbcal onboard MEKF (orbcal filter)",))
