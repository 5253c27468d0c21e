"""The simulator kernel's records at ``t = 0`` for a run (:func:`kernel_records`) and the gyro
rows from which each failed channel reads NaN (:func:`fail_rows`); :mod:`orbcal.sim.simulator`
runs the kernel on them and re-exports both."""

import numpy as np

from orbcal.attitude.quaternion import dcm_from_quat
from orbcal.errors import ScenarioError
from orbcal.estimation.mekf import WORK_SHAPE
from orbcal.guidance.segments import SegmentTable
from orbcal.scenario.builder import SimParams
from orbcal.sim.records import NEVER, Control, Dynamics, Guidance, GyroModel, LoopState, Onboard, Outputs, StarModel

__all__ = ["kernel_records", "fail_rows"]


def _f64(a):
    return np.ascontiguousarray(a, dtype=float)


def fail_rows(params: SimParams, n_gyro: int) -> np.ndarray:
    """The first gyro row (n_ax,) int64 at which each channel reads NaN: the first sample
    after its ``failure_time_s`` (``NEVER`` for a channel that does not fail)."""
    rows = np.full(params.n_ax, NEVER, dtype=np.int64)
    if params.failure_time is not None:
        t_gyro = np.arange(n_gyro) * (params.n_g * params.dt)
        for i, t in enumerate(params.failure_time):
            if np.isfinite(t):
                rows[i] = np.searchsorted(t_gyro, t, side="right")
    return rows


def _reset_after(params: SimParams) -> int:
    """The default re-acquisition count (``simulator.OnboardCorrection``)."""
    from orbcal.estimation.onboard import RESET_AFTER

    return RESET_AFTER if params.single_axis or len(params.head_ids) > 1 else 0


def _heads_covariance(params: SimParams, q_BS_heads):
    """Each head's attitude covariance in B, ``C_BS_k diag(σ_k²) C_S_kB`` (n_h, 3, 3) rad², and
    its fusion weight ``R_B⁻¹`` (the identity for every head when a head's σ is 0)."""
    R_B = np.array([dcm_from_quat(q) @ np.diag(sig**2) @ dcm_from_quat(q).T
                    for q, sig in zip(q_BS_heads, params.star_sigma_heads, strict=True)])
    if np.all(params.star_sigma_heads > 0):
        W_B = np.linalg.inv(R_B)
        W_B = 0.5 * (W_B + W_B.transpose(0, 2, 1))
    else:
        W_B = np.broadcast_to(np.eye(3), R_B.shape)
    return R_B, W_B


def kernel_records(params: SimParams, segs: SegmentTable, corr, knowledge: int, noise):
    """The kernel's records for a run: ``(LoopState, (Dynamics, Guidance, Control, Onboard,
    GyroModel, StarModel), Outputs)``, its state at ``t = 0`` (:mod:`orbcal.sim.records`).

    ``corr`` the :class:`~orbcal.sim.simulator.OnboardCorrection`; ``noise`` is
    ``simulator._noise``'s draw, whose arrays fix the numbers of samples.
    """
    p = params
    gyro_noise, rw_steps, gm_phi, gm_noise, gm0, star_noise = noise
    n_gyro, n_star = gyro_noise.shape[0], star_noise.shape[0]
    nw, nm = p.W.shape[1], p.delta.shape[0]
    y = np.zeros(7 + nw + 2 * nm)
    y[0:4] = p.q_IB0
    y[4:7] = p.omega_B0
    y[7:7 + nw] = p.h0
    st = LoopState(y=y, T_ext=np.zeros(3), T_c=np.zeros(3), counters=np.zeros(5, dtype=np.int64))
    dyn = Dynamics(I_B=_f64(p.I_B), Ainv=_f64(p.Ainv), W=_f64(p.W), Wpinv=_f64(p.Wpinv), delta=_f64(p.delta),
                   K_modes=_f64(p.K_modes), C_modes=_f64(p.C_modes), tau_max=float(p.tau_max),
                   h_max=float(p.h_max), gg_on=bool(p.gg_on), u0=float(p.u0), n_orb=float(p.n_orb),
                   raan=float(p.raan), inc=float(p.inc))
    gd = Guidance(t0=_f64(segs.t0), T=_f64(segs.T), q0=_f64(segs.q0), axis=_f64(segs.axis),
                  angle=_f64(segs.angle), rate_max=_f64(segs.rate_max), accel=_f64(segs.accel))
    ctl = Control(Kp=_f64(p.Kp), Kd=_f64(p.Kd))
    C_BS = dcm_from_quat(p.q_BS)
    # the filter's white noise in B after the correction: M⁻¹ scales it by about 1 (N gyros:
    # the least-squares M⁺ of the live channels, :mod:`orbcal.sim.onboard`)
    M_corr = np.asarray(corr.M, float)
    M_inv = np.linalg.inv(M_corr) if M_corr.shape == (3, 3) and not p.single_axis else np.linalg.pinv(M_corr)
    G2B = _f64(C_BS @ M_inv)
    q_BS_heads = p.q_BS_heads if corr.q_BS_heads is None else np.asarray(corr.q_BS_heads, float)
    if q_BS_heads.shape != p.q_BS_heads.shape:
        raise ScenarioError(f"OnboardCorrection.q_BS_heads: expected shape {p.q_BS_heads.shape}, "
                            f"got {q_BS_heads.shape}")
    R_B, W_B = _heads_covariance(p, q_BS_heads)
    ob = Onboard(
        knowledge=int(knowledge), G2B=G2B, M_B=_f64(M_corr @ C_BS.T), b_c=_f64(corr.b),
        q_BS=_f64(q_BS_heads), I_inv=_f64(np.linalg.inv(p.I_B)),
        sigma_v=float(np.mean(p.arw) if corr.sigma_v is None else corr.sigma_v),
        sigma_u=float(np.mean(p.equivalent_rrw) if corr.sigma_u is None else corr.sigma_u),
        R_B=_f64(R_B), W_B=_f64(W_B), gate=float(corr.gate), rate_gain=float(corr.rate_gain),
        bias_var0=float(corr.bias_sigma0**2),
        latency=float(p.latency_stated_s if corr.latency_s is None else corr.latency_s),
        reset_after=int(_reset_after(p) if corr.reset_after is None else corr.reset_after),
        q_IB=_f64(p.q_IB0).copy(), omega_B=np.zeros(3), omega_B_prev=np.zeros(3),
        P=np.diag([corr.attitude_sigma0**2] * 3 + [corr.bias_sigma0**2] * 3), b_B=np.zeros(3),
        work=np.zeros(WORK_SHAPE), live=np.ones(p.n_ax, dtype=np.int64), G2B_live=G2B.copy(),
        gyro_ok=np.ones(1, dtype=np.int64), n_rejected=np.zeros(1, dtype=np.int64),
    )
    gy = GyroModel(
        n_g=int(p.n_g), increments=bool(p.increments), M0=_f64(p.M0), M_amp=_f64(p.M_amp), w_M=float(p.w_M),
        phase_M=float(p.phase_M), C_SB=_f64(dcm_from_quat(p.q_BS_actual).T), noise=_f64(gyro_noise),
        rw_steps=_f64(rw_steps), gm_phi=float(gm_phi), gm_noise=_f64(gm_noise), quant=float(p.quant),
        sat=float(p.sat), single_axis=bool(p.single_axis), fail_row=fail_rows(p, n_gyro), bias=_f64(p.b0).copy(),
        gm=_f64(gm0).copy(),
        acc_q=np.array([1.0, 0.0, 0.0, 0.0]), m_prev=np.zeros(p.n_ax), quant_res=np.zeros(p.n_ax),
        acc_ax=np.zeros(p.n_ax),
    )
    sr = StarModel(n_s=int(p.n_s), q_BS_act=_f64(p.q_BS_heads_actual), noise=_f64(star_noise), sun_I=_f64(p.sun_I),
                   cos_sun_excl=_f64(p.cos_sun_heads), cos_earth_excl=_f64(p.cos_earth_heads),
                   max_rate=float(p.max_rate), latency=float(p.latency_s))
    return st, (dyn, gd, ctl, ob, gy, sr), Outputs.zeros(n_gyro, n_star, nw, p.n_ax, len(p.head_ids))
