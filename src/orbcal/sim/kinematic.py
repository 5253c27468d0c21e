"""Open-loop kinematic telemetry: the commanded eigen-axis profile *is* the true motion.

No dynamics, no controller: the true attitude is the analytic reference of a
:class:`~orbcal.guidance.segments.SegmentTable`, and the sensors see it through the
contract's models (``ω*_G = M ω_S + b + noise``; ``q_IS = q_IB ⊗ q_BS_actual ⊗ exp(δξ)``).
For estimator tests with an exactly known truth; the closed-loop simulator is
:mod:`orbcal.sim.simulator`.
"""

import numpy as np

from orbcal.attitude.quaternion import dcm_from_quat, qmul, quat_exp, sign_continuous
from orbcal.guidance.segments import SegmentTable, build_segments, reference_series
from orbcal.telemetry.dataset import Dataset, GyroStream, SensorSpec, StarStream, Truth

__all__ = ["kinematic_dataset", "contract_truth"]


def contract_truth(M, C_GS):
    """``(δK, δΨ)`` of the contract from ``M`` and the nominal ``C_GS``: ``E = M C_SG − I``."""
    E = np.asarray(M, float) @ np.asarray(C_GS, float).T - np.eye(3)
    return -np.diag(E).copy(), E - np.diag(np.diag(E))


def kinematic_dataset(segments, *, rng, q_IB0=(1.0, 0, 0, 0), b_G=(0, 0, 0), M=None,
                      q_BG=(1.0, 0, 0, 0), q_BS=(1.0, 0, 0, 0), q_BS_actual=None,
                      gyro_hz=10.0, star_hz=5.0, arw=0.0, rrw=0.0, star_sigma=(0, 0, 0),
                      output="rate", state_spec=True) -> Dataset:
    """A :class:`Dataset` (with :class:`Truth`) from a manoeuvre list or a segment table.

    Parameters
    ----------
    segments : SegmentTable or list of Manoeuvre
    rng : numpy.random.Generator
    M : ndarray (3, 3), optional
        Gyro matrix; default the nominal ``C_GS`` (no errors).
    q_BS_actual : the true star-tracker mounting; default the nominal ``q_BS``.
    arw : rad/√s; rrw : rad/s^1.5; star_sigma : rad (x, y, boresight), 1σ.
    output : ``"rate"`` or ``"increment"``.
    state_spec : write the noise specs into ``Dataset.spec`` (else leave them unknown).
    """
    q_BG = np.asarray(q_BG, float)
    q_BS = np.asarray(q_BS, float)
    q_BS_act = q_BS if q_BS_actual is None else np.asarray(q_BS_actual, float)
    C_GS = dcm_from_quat(q_BG).T @ dcm_from_quat(q_BS)
    M = C_GS if M is None else np.asarray(M, float)
    table = segments if isinstance(segments, SegmentTable) else build_segments(segments, q_IB0)
    T = table.t_end
    t_g = np.arange(0.0, T + 1e-9, 1.0 / gyro_hz)
    t_s = np.arange(0.0, T + 1e-9, 1.0 / star_hz)
    C_SB = dcm_from_quat(q_BS_act).T
    b0 = np.asarray(b_G, float)
    walk = np.zeros((t_g.size, 3))
    if rrw > 0:
        steps = rng.standard_normal((t_g.size, 3)) * rrw * np.sqrt(1.0 / gyro_hz)
        steps[0] = 0.0
        walk = np.cumsum(steps, axis=0)
    b_t = b0 + walk - walk.mean(axis=0)  # truth holds the mean bias
    sig_n = np.asarray(star_sigma, float)
    if output == "rate":
        _, w_B, _ = reference_series(table, t_g)
        w_S = w_B @ C_SB.T
        omega_G = w_S @ M.T + b_t + rng.standard_normal((t_g.size, 3)) * arw * np.sqrt(gyro_hz)
        gyro = GyroStream(t=t_g, omega_G=omega_G)
    else:
        # exact increments of a single-axis profile: rotation vector of the body motion
        # over each interval, mapped by M (first order in the errors), plus bias and ARW
        q_g, _, _ = reference_series(table, t_g)
        from orbcal.attitude.quaternion import qconj, quat_log
        dth_B = np.zeros((t_g.size, 3))
        dth_B[1:] = quat_log(qmul(qconj(q_g[:-1]), q_g[1:]))
        dth_G = dth_B @ C_SB.T @ M.T
        dth_G[1:] += b_t[1:] / gyro_hz + rng.standard_normal((t_g.size - 1, 3)) * arw * np.sqrt(1.0 / gyro_hz)
        gyro = GyroStream(t=t_g, dtheta_G=dth_G)
    q_IB_s, _, _ = reference_series(table, t_s)
    noise = rng.standard_normal((t_s.size, 3)) * sig_n
    q_IS = qmul(qmul(q_IB_s, q_BS_act), quat_exp(noise))
    q_tr, w_tr, _ = reference_series(table, t_g)
    dK, dPsi = contract_truth(M, C_GS)
    truth = Truth(gyro_bias=b0.copy(), gyro_matrix=M.copy(), scale_factor_error=dK,
                  misalignment=dPsi, q_BS_actual=q_BS_act.copy(), t=t_g, q_IB=q_tr, omega_B=w_tr,
                  raw={"history": {"bx": b_t[:, 0], "by": b_t[:, 1], "bz": b_t[:, 2]}})
    spec = SensorSpec(gyro_arw=arw, gyro_rrw=rrw, star_sigma=sig_n.copy()) if state_spec else SensorSpec()
    return Dataset(gyro=gyro, star=StarStream(t=t_s, q_IS=sign_continuous(q_IS)), q_BG=q_BG,
                   q_BS=q_BS, spec=spec, truth=truth, source="kinematic")
