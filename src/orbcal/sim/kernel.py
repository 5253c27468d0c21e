"""The closed-loop simulation kernel: dynamics, guidance, control, sensors, one time loop.

Everything inside one numba function so that the loop runs at a few tenths of a microsecond
per dynamics step. Its inputs are a few typed records (:mod:`orbcal.sim.records`: dynamics,
guidance, control, onboard knowledge, gyro model, star model, outputs and the loop's state),
each field documented there once with its unit. Random numbers are drawn beforehand
(``orbcal.sim.simulator``) and passed in, so a scenario and seed give identical output with
or without the JIT.

Timing: at each dynamics step ``k`` (``t_k = k dt``) the sensors due at ``t_k`` sample the
state at ``t_k``; the onboard software runs at every gyro sample: it propagates its estimate
with the gyro row (its live channels, :mod:`orbcal.sim.onboard`), takes every star-tracker
fix delivered by then (a fix is delivered the tracker's latency after its measurement
instant), and the controller runs on that knowledge; its torque is held until the next
sample, as is the gravity-gradient torque (computed at the gyro samples: it changes on the
orbit's time scale); the wheel limits are checked at every step; then one RK4 step.
"""


import math

import numpy as np

from orbcal._jit import jit
from orbcal.attitude.kernels import (
    coning_increment_into,
    qpropagate_inplace,
    rotate_inv_into,
)
from orbcal.control.pd import pd_torque_into
from orbcal.dynamics.orbit import gravity_gradient_into, orbit_position_unit_cs
from orbcal.dynamics.rigid_flex import rk4_step
from orbcal.dynamics.wheels import wheel_command_into, wheel_limit_into
from orbcal.estimation.mekf import mekf_propagate
from orbcal.guidance.segments import reference_eval
from orbcal.sensors.gyro import (
    bias_step,
    gyro_matrix_into,
    increment_sample_into,
    rate_sample_into,
    unit_integrate_step,
    unit_sample_into,
)
from orbcal.sensors.star_tracker import star_fix_valid, star_sample_into
from orbcal.sim.onboard import live_rate_into, reopen_bias_into, take_fix, torque_model_rate_into
from orbcal.sim.records import (
    KNOWLEDGE_KALMAN,
    KNOWLEDGE_SENSORS,
    KNOWLEDGE_TRUTH,
    LS_FIX,
    LS_GYRO,
    LS_HAVE,
    LS_SEG,
    LS_STAR,
)

__all__ = ["simulate_kernel"]


@jit
def _matvec(A, v, out):
    """``out = A v`` for ``A`` (n, 3): the sum in the order ``A0 v0 + A1 v1 + A2 v2``."""
    for i in range(A.shape[0]):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]


@jit
def simulate_kernel(dt, k_start, k_end, n_steps, st, dyn, gd, ctl, ob, gy, sr, out):
    """Steps ``k_start .. k_end-1`` (of ``n_steps``) of ``dt`` (s); fill ``out``.

    Parameters
    ----------
    dt : float, s
        The dynamics step.
    k_start, k_end, n_steps : int
        The steps of this call (a chunk, for progress) and of the whole run.
    st : LoopState
        The loop's state, updated in place (the dynamics state, held torques, counters).
    dyn, gd, ctl, ob, gy, sr : Dynamics, Guidance, Control, Onboard, GyroModel, StarModel
        The parts of the closed loop (:mod:`orbcal.sim.records`); ``ob`` and ``gy`` carry
        their state, updated in place.
    out : Outputs
        Rows written: gyro-rate rows from ``st.counters[LS_GYRO]``, star-rate rows from
        ``st.counters[LS_STAR]``.

    Returns
    -------
    (int, int)
        The next gyro and star-tracker output rows.
    """
    # every field the loop uses, taken out of its record once: reading record fields inside
    # the loop measured 10-20 % slower per step
    y, T_ext, T_c, cnt = st.y, st.T_ext, st.T_c, st.counters
    I_B, Ainv, W, Wpinv, delta = dyn.I_B, dyn.Ainv, dyn.W, dyn.Wpinv, dyn.delta
    K_modes, C_modes, tau_max, h_max, gg_on = dyn.K_modes, dyn.C_modes, dyn.tau_max, dyn.h_max, dyn.gg_on
    orb_u0, n_orb, orb_raan, orb_inc = dyn.u0, dyn.n_orb, dyn.raan, dyn.inc
    seg_t0, seg_T, seg_q0, seg_axis = gd.t0, gd.T, gd.q0, gd.axis
    seg_angle, seg_rate_max, seg_accel = gd.angle, gd.rate_max, gd.accel
    Kp, Kd = ctl.Kp, ctl.Kd
    knowledge, f_G2B, f_M_B, f_b_c, f_q_BS, f_I_inv = ob.knowledge, ob.G2B, ob.M_B, ob.b_c, ob.q_BS, ob.I_inv
    f_sigma_v, f_sigma_u, f_R_B, f_W_B, f_gate = ob.sigma_v, ob.sigma_u, ob.R_B, ob.W_B, ob.gate
    f_rate_gain, f_bias_var0, f_latency, f_reset_after = ob.rate_gain, ob.bias_var0, ob.latency, ob.reset_after
    q_est, w_est, w_est_prev, P_f, b_f, f_work = ob.q_IB, ob.omega_B, ob.omega_B_prev, ob.P, ob.b_B, ob.work
    f_live, f_G2B_live, f_gyro_ok, f_n_rejected = ob.live, ob.G2B_live, ob.gyro_ok, ob.n_rejected
    n_g, increments, g_M0, g_M_amp, g_w_M, g_phase_M = gy.n_g, gy.increments, gy.M0, gy.M_amp, gy.w_M, gy.phase_M
    g_C_SB, g_noise, g_rw_steps, g_gm_phi, g_gm_noise = gy.C_SB, gy.noise, gy.rw_steps, gy.gm_phi, gy.gm_noise
    g_quant, g_sat, single_axis, g_fail_row = gy.quant, gy.sat, gy.single_axis, gy.fail_row
    bias, gm, acc_q, m_prev, quant_res, acc_ax = gy.bias, gy.gm, gy.acc_q, gy.m_prev, gy.quant_res, gy.acc_ax
    n_s, star_q_BS_act, star_noise, star_sun_I = sr.n_s, sr.q_BS_act, sr.noise, sr.sun_I
    star_cos_sun_excl, star_cos_earth_excl, star_max_rate = sr.cos_sun_excl, sr.cos_earth_excl, sr.max_rate
    star_latency = sr.latency
    o_gyro, o_q_IB, o_omega_B, o_bias, o_M = out.gyro, out.q_IB, out.omega_B, out.bias, out.M
    o_q_IR, o_omega_R_B, o_q_IB_est, o_omega_B_est = out.q_IR, out.omega_R_B, out.q_IB_est, out.omega_B_est
    o_torque_B, o_h_wheels = out.torque_B, out.h_wheels
    o_star_q, o_star_valid, o_filter_nis = out.star_q, out.star_valid, out.filter_nis

    nw = W.shape[1]
    nm = delta.shape[0]
    ns = y.shape[0]
    # scratch, allocated once per call
    k1 = np.zeros(ns)
    k2 = np.zeros(ns)
    k3 = np.zeros(ns)
    k4 = np.zeros(ns)
    ytmp = np.zeros(ns)
    tau = np.zeros(nw)
    tau_cmd = np.zeros(nw)
    r_I = np.zeros(3)
    r_B = np.zeros(3)
    q_IR = np.zeros(4)
    w_R = np.zeros(3)
    dw_R = np.zeros(3)
    w_RB = np.zeros(3)
    ctrl_work = np.zeros((5, 4))
    n_ax = g_M0.shape[0]
    n_h = star_q_BS_act.shape[0]
    w_S = np.zeros(3)
    Mt = np.zeros((n_ax, 3))
    m_meas = np.zeros(n_ax)  # the noise-free measured rate of each axis (increments)
    m_B = np.zeros(3)  # the onboard corrected rate in B
    w_fix = np.zeros(3)  # the rate a delivered fix is propagated with to the present
    g_corr = np.zeros(n_ax)
    G2B_old = np.zeros((3, n_ax))
    phi = np.zeros(3)
    tmp3 = np.zeros(3)
    tmp3b = np.zeros(3)
    q_meas = np.zeros((n_h, 4))  # the heads' measured body attitudes
    q_tmp = np.zeros(4)
    dt_g = n_g * dt
    n_gyro = o_gyro.shape[0]
    n_star = o_star_q.shape[0]
    seg = cnt[LS_SEG]
    ig = cnt[LS_GYRO]
    js = cnt[LS_STAR]
    jf = cnt[LS_FIX]
    # the onboard software believes a fix was measured at its tag minus the latency it assumes
    lag_err = star_latency - f_latency
    have_est = cnt[LS_HAVE] == 1 or knowledge == KNOWLEDGE_TRUTH
    # constant over the call: the orbit plane, the wheel command of the held torque
    cos_raan, sin_raan, cos_inc, sin_inc = math.cos(orb_raan), math.sin(orb_raan), math.cos(orb_inc), math.sin(orb_inc)
    wheel_command_into(T_c, Wpinv, tau_cmd)
    # phases of the sample clocks: a sensor is due when its phase is 0 (k % n == 0)
    pg = k_start % n_g
    ps = k_start % n_s

    for k in range(k_start, k_end):
        t = k * dt
        # views of the state (made at every step: faster than views made once, measured)
        q_IB = y[0:4]
        w_B = y[4:7]
        h_w = y[7:7 + nw]
        if increments and single_axis:
            # N single-axis gyros: each integrates the rate along its axis (trapezoid)
            unit_integrate_step(g_M0, g_M_amp, g_w_M, g_phase_M, t, g_C_SB, w_B, bias, gm, k > 0, dt, Mt, w_S,
                                m_meas, m_prev, acc_ax)
        elif increments:
            # integrate the noise-free measured rate M ω_S + b over the step (trapezoid + coning)
            gyro_matrix_into(g_M0, g_M_amp, g_w_M, g_phase_M, t, Mt)
            _matvec(g_C_SB, w_B, w_S)
            _matvec(Mt, w_S, m_meas)
            for i in range(3):
                m_meas[i] += bias[i] + gm[i]
            if k > 0:
                coning_increment_into(m_prev, m_meas, dt, phi)
                qpropagate_inplace(acc_q, phi)
            for i in range(3):
                m_prev[i] = m_meas[i]

        gyro_due = pg == 0 and ig < n_gyro
        star_due = ps == 0 and js < n_star
        pg += 1
        if pg == n_g:
            pg = 0
        ps += 1
        if ps == n_s:
            ps = 0
        if gyro_due or star_due:
            # orbit position (star-tracker exclusion; gravity gradient held to the next sample)
            orbit_position_unit_cs(t, orb_u0, n_orb, cos_raan, sin_raan, cos_inc, sin_inc, r_I)
            if gg_on and gyro_due:
                rotate_inv_into(q_IB, r_I, r_B)
                gravity_gradient_into(r_B, I_B, n_orb, T_ext)

        if gyro_due:
            # ---- gyro sample: ω*_G = M ω_S + b + noise (eqs. 1, 3) ----
            g_row = o_gyro[ig]
            if single_axis:  # N single-axis gyros (the triad below keeps its fixed loops: faster)
                unit_sample_into(ig, increments, g_M0, g_M_amp, g_w_M, g_phase_M, t, g_C_SB, w_B, bias, gm,
                                 g_rw_steps[ig], g_gm_phi, g_gm_noise[ig], g_noise[ig], g_quant, g_sat, acc_ax,
                                 quant_res, Mt, o_bias[ig], o_M[ig], g_row)
            else:
                gyro_matrix_into(g_M0, g_M_amp, g_w_M, g_phase_M, t, Mt)
                if ig > 0:
                    bias_step(bias, gm, g_rw_steps[ig], g_gm_phi, g_gm_noise[ig])
                for i in range(3):
                    o_bias[ig, i] = bias[i] + gm[i]
                    for j in range(3):
                        o_M[ig, i * 3 + j] = Mt[i, j]
                if increments:
                    if ig == 0:
                        for i in range(3):
                            g_row[i] = 0.0
                        acc_q[0] = 1.0
                        acc_q[1] = 0.0
                        acc_q[2] = 0.0
                        acc_q[3] = 0.0
                    else:
                        increment_sample_into(acc_q, g_noise[ig], g_quant, quant_res, g_row)
                else:
                    rate_sample_into(Mt, g_C_SB, w_B, bias, gm, g_noise[ig], g_quant, g_sat, g_row)
            for i in range(n_ax):
                if ig >= g_fail_row[i]:
                    g_row[i] = math.nan  # a failed gyro reads NaN
            for i in range(4):
                o_q_IB[ig, i] = y[i]
            for i in range(3):
                o_omega_B[ig, i] = w_B[i]
            # ---- onboard knowledge: the corrected gyro rate in B, C_BS M⁻¹ (ω* − b), of the live channels ----
            if knowledge != KNOWLEDGE_TRUTH:
                changed = live_rate_into(g_row, increments, dt_g, f_b_c, f_M_B, f_G2B, f_live, f_G2B_live,
                                         f_gyro_ok, G2B_old, g_corr, m_B)
                if changed and knowledge == KNOWLEDGE_KALMAN and have_est:
                    # a new combination of channels: the parity part of their biases enters the rate
                    reopen_bias_into(P_f, f_G2B_live, G2B_old, f_bias_var0)
                if f_gyro_ok[0] == 0:  # fewer than three gyro axes left: the torque model alone
                    torque_model_rate_into(I_B, f_I_inv, W, h_w, T_c, w_est, dt_g, m_B, tmp3, tmp3b)
                    if knowledge == KNOWLEDGE_KALMAN:
                        for i in range(3):
                            m_B[i] += b_f[i]
                # a rate sample holds until the next; an increment covers (t − Δt, t]
                src = m_B if increments else w_est_prev
                if knowledge == KNOWLEDGE_SENSORS:
                    if ig > 0 and have_est:
                        for i in range(3):
                            phi[i] = src[i] * dt_g
                        qpropagate_inplace(q_est, phi)
                    for i in range(3):
                        w_est[i] = m_B[i]
                else:  # KNOWLEDGE_KALMAN
                    if ig > 0 and have_est:
                        mekf_propagate(q_est, b_f, P_f, src, dt_g, f_sigma_v, f_sigma_u, f_work)
                    if ig == 0 or f_rate_gain >= 1.0:
                        for i in range(3):
                            w_est[i] = m_B[i] - b_f[i]
                    else:
                        # rate filter: predict with the torque model I ω̇ = T_c − ω × H (the
                        # torque held since the last sample), correct with the calibrated gyro
                        torque_model_rate_into(I_B, f_I_inv, W, h_w, T_c, w_est, dt_g, w_est, tmp3, tmp3b)
                        for i in range(3):
                            w_est[i] += f_rate_gain * (m_B[i] - b_f[i] - w_est[i])
                for i in range(3):
                    w_est_prev[i] = m_B[i]

        if star_due:
            # ---- star tracker: q_IS_k = q_IB ⊗ q_BS_k_actual ⊗ exp(δξ) (eqs. 2, 4), every head ----
            for hd in range(n_h):
                star_sample_into(q_IB, star_q_BS_act[hd], star_noise[js, hd], o_star_q[js, hd])
                ok = star_fix_valid(o_star_q[js, hd], w_B, star_sun_I, r_I, star_cos_sun_excl[hd],
                                    star_cos_earth_excl[hd], star_max_rate)
                o_star_valid[js, hd] = 1 if ok else 0
            js += 1

        if gyro_due and knowledge != KNOWLEDGE_TRUTH:
            # ---- onboard: every fix delivered by now (measured at t_m, delivered at t_m + latency),
            # brought to now with the rate the attitude is propagated with ----
            for i in range(3):
                w_fix[i] = m_B[i] - b_f[i] if knowledge == KNOWLEDGE_KALMAN else m_B[i]
            while jf < js:
                t_m = (jf * n_s) * dt
                if t_m + star_latency > t + 1e-9:
                    break
                have_est = take_fix(knowledge, have_est, o_star_q[jf], o_star_valid[jf], f_q_BS,
                                    (t - t_m) - lag_err, w_fix, w_est, f_R_B, f_W_B, f_gate, q_est, b_f, P_f, f_work,
                                    f_reset_after, f_n_rejected, o_filter_nis[jf], q_meas, q_tmp, tmp3, tmp3b)
                jf += 1

        if gyro_due:
            # ---- control: quaternion-feedback PD with feed-forward ----
            seg = reference_eval(t, seg, seg_t0, seg_T, seg_q0, seg_axis, seg_angle, seg_rate_max, seg_accel,
                                 q_IR, w_R, dw_R)
            if knowledge == KNOWLEDGE_TRUTH:
                for i in range(4):
                    q_est[i] = y[i]
                for i in range(3):
                    w_est[i] = w_B[i]
            pd_torque_into(q_IR, w_R, dw_R, q_est, w_est, I_B, W, h_w, Kp, Kd, T_c, w_RB, ctrl_work)
            wheel_command_into(T_c, Wpinv, tau_cmd)  # held with T_c until the next sample
            for i in range(4):
                o_q_IR[ig, i] = q_IR[i]
                o_q_IB_est[ig, i] = q_est[i]
            for i in range(3):
                o_omega_R_B[ig, i] = w_RB[i]
                o_omega_B_est[ig, i] = w_est[i]
                o_torque_B[ig, i] = T_c[i]
            for j in range(nw):
                o_h_wheels[ig, j] = y[7 + j]
            ig += 1

        if k >= n_steps:
            break
        # ---- wheels (limits checked every step), external torque held ----
        wheel_limit_into(tau_cmd, h_w, tau_max, h_max, tau)
        rk4_step(y, dt, T_ext, tau, I_B, Ainv, W, delta, K_modes, C_modes, nw, nm,
                 k1, k2, k3, k4, ytmp)
    cnt[LS_SEG] = seg
    cnt[LS_GYRO] = ig
    cnt[LS_STAR] = js
    cnt[LS_HAVE] = 1 if have_est else 0
    cnt[LS_FIX] = jf
    return ig, js
