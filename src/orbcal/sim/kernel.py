"""The closed-loop simulation kernel: dynamics, guidance, control, sensors, one time loop.

Everything inside one numba function so that the loop runs at about a microsecond per
dynamics step. Random numbers are drawn beforehand (``orbcal.sim.simulator``) and passed
in, so a scenario and seed give identical output with or without the JIT.

Timing: at each dynamics step ``k`` (``t_k = k dt``) the sensors due at ``t_k`` sample the
state at ``t_k``; the controller runs at every gyro sample on the onboard knowledge of that
instant (zero latency) and its torque is held until the next, as is the gravity-gradient
torque (computed at the gyro samples: it changes on the orbit's time scale); the wheel
limits are checked at every step; then one RK4 step.
"""


import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import (
    coning_increment_into,
    qconj_into,
    qmul_into,
    qpropagate_inplace,
    rotate_inv_into,
)
from orbcal.control.pd import cross_into, momentum_into, pd_torque_into
from orbcal.dynamics.orbit import gravity_gradient_into, orbit_position_unit
from orbcal.dynamics.rigid_flex import rk4_step
from orbcal.dynamics.wheels import allocate_into
from orbcal.estimation.mekf import mekf_propagate, mekf_update
from orbcal.guidance.segments import reference_eval
from orbcal.sensors.gyro import bias_step, gyro_matrix_into, increment_sample_into, rate_sample_into
from orbcal.sensors.star_tracker import star_fix_valid, star_sample_into

__all__ = ["simulate_kernel", "initial_float_state", "KNOWLEDGE_TRUTH", "KNOWLEDGE_SENSORS", "KNOWLEDGE_KALMAN",
           "FS_SIZE"]

KNOWLEDGE_TRUTH = 0
KNOWLEDGE_SENSORS = 1  # star tracker, propagated with the (corrected) gyro between samples
KNOWLEDGE_KALMAN = 2  # the onboard MEKF (attitude + residual bias) on the corrected gyro


@jit
def _matvec(A, v, out):
    for i in range(3):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]


# layout of the persistent float state carried between chunks (``fs``)
FS_BIAS, FS_GM, FS_ACCQ, FS_MPREV, FS_QEST, FS_WEST, FS_WPREV, FS_TC, FS_QRES = (
    0, 3, 6, 10, 13, 17, 20, 23, 26)
FS_SIZE = 29
# persistent integer state (``istate``): segment, gyro index, star index, estimate available
IS_SEG, IS_IG, IS_JS, IS_HAVE = 0, 1, 2, 3


@jit
def simulate_kernel(
    dt, k_start, k_end, n_steps, y, fs, istate,
    # dynamics
    I_B, Ainv, W, Wpinv, delta, Kmode, Cmode, tau_max, h_max, gg_on, u0, n_orb, raan, inc,
    # guidance
    s_t0, s_T, s_q0, s_axis, s_angle, s_rate, s_accel,
    # control
    Kp, Kd, knowledge, G2B, b_c, C_BS_nom, q_BS_nom,
    # onboard Kalman filter (knowledge 2): state carried between chunks
    P_f, b_f, f_work, f_sigma_v, f_sigma_u, f_R_B, f_gate, f_nis, f_rate_gain, I_inv,
    # gyro
    n_g, M0, M_amp, w_M, phase_M, C_SB_act, b0, gyro_noise, rw_steps, gm_phi, gm_noise,
    quant, sat, increments,
    # star tracker
    n_s, q_BS_act, star_noise, sun_I, cos_sun_excl, cos_earth_excl, max_rate,
    # outputs (gyro-rate)
    gyro_out, truth_q, truth_w, bias_out, M_out, ref_q, ref_w, est_q, est_w, torque_out, h_out,
    # outputs (star-rate)
    star_q, star_valid,
):
    """Steps ``k_start .. k_end-1`` (of ``n_steps``) of ``dt`` from state ``y``; fill outputs.

    ``y``, ``fs`` and ``istate`` carry the state between calls (chunks, for progress):
    initialise ``fs`` with :func:`initial_float_state` and ``istate`` with zeros.
    """
    nw = W.shape[1]
    nm = delta.shape[0]
    ns = y.shape[0]
    k1 = np.zeros(ns)
    k2 = np.zeros(ns)
    k3 = np.zeros(ns)
    k4 = np.zeros(ns)
    ytmp = np.zeros(ns)
    T_ext = np.zeros(3)
    tau = np.zeros(nw)
    r_I = np.zeros(3)
    r_B = np.zeros(3)
    q_IR = np.zeros(4)
    w_R = np.zeros(3)
    dw_R = np.zeros(3)
    w_RB = np.zeros(3)
    ctrl_work = np.zeros((5, 4))
    w_S = np.zeros(3)
    Mt = np.zeros((3, 3))
    m_meas = np.zeros(3)
    phi = np.zeros(3)
    tmp3 = np.zeros(3)
    tmp3b = np.zeros(3)
    q_IS = np.zeros(4)
    q_tmp = np.zeros(4)
    bias = fs[FS_BIAS:FS_BIAS + 3]
    gm = fs[FS_GM:FS_GM + 3]
    acc_q = fs[FS_ACCQ:FS_ACCQ + 4]
    m_prev = fs[FS_MPREV:FS_MPREV + 3]
    q_est = fs[FS_QEST:FS_QEST + 4]
    w_est = fs[FS_WEST:FS_WEST + 3]
    w_est_prev = fs[FS_WPREV:FS_WPREV + 3]
    T_c = fs[FS_TC:FS_TC + 3]
    quant_res = fs[FS_QRES:FS_QRES + 3]
    seg = istate[IS_SEG]
    dt_g = n_g * dt
    n_gyro = gyro_out.shape[0]
    n_star = star_q.shape[0]
    ig = istate[IS_IG]
    js = istate[IS_JS]
    have_est = istate[IS_HAVE] == 1 or knowledge == KNOWLEDGE_TRUTH

    for k in range(k_start, k_end):
        t = k * dt
        w_B = y[4:7]
        if increments:
            # integrate the noise-free measured rate M ω_S + b over the step (trapezoid + coning)
            gyro_matrix_into(M0, M_amp, w_M, phase_M, t, Mt)
            _matvec(C_SB_act, w_B, w_S)
            _matvec(Mt, w_S, m_meas)
            for i in range(3):
                m_meas[i] += bias[i] + gm[i]
            if k > 0:
                coning_increment_into(m_prev, m_meas, dt, phi)
                qpropagate_inplace(acc_q, phi)
            for i in range(3):
                m_prev[i] = m_meas[i]

        gyro_due = k % n_g == 0 and ig < n_gyro
        star_due = k % n_s == 0 and js < n_star
        if gyro_due or star_due:
            # orbit position (star-tracker exclusion; gravity gradient held to the next sample)
            orbit_position_unit(t, u0, n_orb, raan, inc, r_I)
            if gg_on and gyro_due:
                rotate_inv_into(y[0:4], r_I, r_B)
                gravity_gradient_into(r_B, I_B, n_orb, T_ext)

        if gyro_due:
            # ---- gyro sample: ω*_G = M ω_S + b + noise (eqs. 1, 3) ----
            gyro_matrix_into(M0, M_amp, w_M, phase_M, t, Mt)
            if ig > 0:
                bias_step(bias, gm, rw_steps[ig], gm_phi, gm_noise[ig])
            for i in range(3):
                bias_out[ig, i] = bias[i] + gm[i]
                for j in range(3):
                    M_out[ig, i * 3 + j] = Mt[i, j]
            if increments:
                if ig == 0:
                    for i in range(3):
                        gyro_out[ig, i] = 0.0
                    acc_q[0] = 1.0
                    acc_q[1] = 0.0
                    acc_q[2] = 0.0
                    acc_q[3] = 0.0
                else:
                    increment_sample_into(acc_q, gyro_noise[ig], quant, quant_res, gyro_out[ig])
            else:
                rate_sample_into(Mt, C_SB_act, w_B, bias, gm, gyro_noise[ig], quant, sat, gyro_out[ig])
            for i in range(4):
                truth_q[ig, i] = y[i]
            for i in range(3):
                truth_w[ig, i] = w_B[i]
            # ---- onboard knowledge: the corrected gyro rate in B, C_BS M⁻¹ (ω* − b) ----
            if knowledge != KNOWLEDGE_TRUTH:
                for i in range(3):
                    tmp3[i] = (gyro_out[ig, i] / dt_g if increments else gyro_out[ig, i]) - b_c[i]
                _matvec(G2B, tmp3, m_meas)
                # a rate sample holds until the next; an increment covers (t − Δt, t]
                src = m_meas if increments else w_est_prev
                if knowledge == KNOWLEDGE_SENSORS:
                    if ig > 0 and have_est:
                        for i in range(3):
                            phi[i] = src[i] * dt_g
                        qpropagate_inplace(q_est, phi)
                    for i in range(3):
                        w_est[i] = m_meas[i]
                else:  # KNOWLEDGE_KALMAN
                    if ig > 0 and have_est:
                        mekf_propagate(q_est, b_f, P_f, src, dt_g, f_sigma_v, f_sigma_u, f_work)
                    if ig == 0 or f_rate_gain >= 1.0:
                        for i in range(3):
                            w_est[i] = m_meas[i] - b_f[i]
                    else:
                        # rate filter: predict with the torque model I ω̇ = T_c − ω × H (the
                        # torque held since the last sample), correct with the calibrated gyro
                        momentum_into(I_B, W, y[7:7 + nw], w_est, tmp3b)
                        cross_into(w_est, tmp3b, tmp3)
                        for i in range(3):
                            tmp3b[i] = T_c[i] - tmp3[i]
                        _matvec(I_inv, tmp3b, tmp3)
                        for i in range(3):
                            wp = w_est[i] + dt_g * tmp3[i]
                            w_est[i] = wp + f_rate_gain * (m_meas[i] - b_f[i] - wp)
                for i in range(3):
                    w_est_prev[i] = m_meas[i]

        if star_due:
            # ---- star tracker: q_IS = q_IB ⊗ q_BS_actual ⊗ exp(δξ) (eqs. 2, 4) ----
            star_sample_into(y[0:4], q_BS_act, star_noise[js], q_IS)
            for i in range(4):
                star_q[js, i] = q_IS[i]
            ok = star_fix_valid(q_IS, w_B, sun_I, r_I, cos_sun_excl, cos_earth_excl, max_rate)
            star_valid[js] = 1 if ok else 0
            if ok and knowledge != KNOWLEDGE_TRUTH:
                qconj_into(q_BS_nom, q_tmp)
                qmul_into(star_q[js], q_tmp, q_IS)  # the measured q_IB = q_IS ⊗ conj(q_BS nominal)
                if knowledge == KNOWLEDGE_KALMAN and have_est:
                    for i in range(3):
                        tmp3[i] = b_f[i]
                    accepted, nis = mekf_update(q_est, b_f, P_f, q_IS, f_R_B, f_gate, f_work)
                    f_nis[js] = nis if accepted else -nis
                    for i in range(3):
                        w_est[i] -= b_f[i] - tmp3[i]  # the rate follows the new bias estimate
                else:  # the star tracker's attitude replaces the propagated one (or starts the filter)
                    for i in range(4):
                        q_est[i] = q_IS[i]
                    have_est = True
            js += 1

        if gyro_due:
            # ---- control: quaternion-feedback PD with feed-forward ----
            seg = reference_eval(t, seg, s_t0, s_T, s_q0, s_axis, s_angle, s_rate, s_accel, q_IR, w_R, dw_R)
            if knowledge == KNOWLEDGE_TRUTH:
                for i in range(4):
                    q_est[i] = y[i]
                for i in range(3):
                    w_est[i] = w_B[i]
            pd_torque_into(q_IR, w_R, dw_R, q_est, w_est, I_B, W, y[7:7 + nw], Kp, Kd, T_c, w_RB, ctrl_work)
            for i in range(4):
                ref_q[ig, i] = q_IR[i]
                est_q[ig, i] = q_est[i]
            for i in range(3):
                ref_w[ig, i] = w_RB[i]
                est_w[ig, i] = w_est[i]
                torque_out[ig, i] = T_c[i]
            for j in range(nw):
                h_out[ig, j] = y[7 + j]
            ig += 1

        if k >= n_steps:
            break
        # ---- wheels (limits checked every step), external torque held ----
        allocate_into(T_c, Wpinv, y[7:7 + nw], tau_max, h_max, tau)
        rk4_step(y, dt, T_ext, tau, I_B, Ainv, W, delta, Kmode, Cmode, nw, nm, k1, k2, k3, k4, ytmp)
    istate[IS_SEG] = seg
    istate[IS_IG] = ig
    istate[IS_JS] = js
    istate[IS_HAVE] = 1 if have_est else 0
    return ig, js


def initial_float_state(b0, q_IB0):
    """The persistent float state at ``t = 0``: bias ``b0``, estimate at ``q_IB0``."""
    fs = np.zeros(FS_SIZE)
    fs[FS_BIAS:FS_BIAS + 3] = b0
    fs[FS_ACCQ] = 1.0
    fs[FS_QEST:FS_QEST + 4] = q_IB0
    return fs
