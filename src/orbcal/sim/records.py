"""The records the simulation kernel takes: a few typed named tuples, passed whole.

Each record groups one part of the closed loop (numba compiles named tuples of float64
arrays and scalars in nopython mode, as it does plain arguments). Every field is written
once here with its shape and unit; SI throughout. Fields marked *state* are updated in
place by the kernel and carry the part's state from one chunk of steps to the next.

Shapes: ``n_w`` wheels, ``n_m`` flexible modes, ``n_seg`` guidance segments, ``n_gyro``
gyro samples, ``n_star`` star-tracker samples, ``n_y = 7 + n_w + 2 n_m`` dynamics states,
``n_ax`` gyro sensing axes (3 for a triad, N for a unit of N single-axis gyros: the axis is
the first dimension of ``M0``/``M_amp`` and the last of the per-axis arrays), ``n_h``
star-tracker heads (the reference head first).

See docs/simulator.md for the record layout and :mod:`orbcal.sim.kernel` for the loop.
"""

from typing import NamedTuple

import numpy as np

__all__ = ["Dynamics", "Guidance", "Control", "Onboard", "GyroModel", "StarModel", "Outputs", "LoopState",
           "KNOWLEDGE_TRUTH", "KNOWLEDGE_SENSORS", "KNOWLEDGE_KALMAN", "LS_SEG", "LS_GYRO", "LS_STAR", "LS_HAVE",
           "LS_FIX", "NEVER"]

KNOWLEDGE_TRUTH = 0  # the controller knows the true attitude and rate
KNOWLEDGE_SENSORS = 1  # star tracker, propagated with the (corrected) gyro between samples
KNOWLEDGE_KALMAN = 2  # the onboard MEKF (attitude + residual bias) on the corrected gyro

# LoopState.counters
LS_SEG, LS_GYRO, LS_STAR, LS_HAVE, LS_FIX = 0, 1, 2, 3, 4

NEVER = 2**62  # GyroModel.fail_row of a channel that never fails


class Dynamics(NamedTuple):
    """The spacecraft (rigid core, flexible modes, wheels) and its orbit (:mod:`orbcal.dynamics`).

    ========= ========== ========== ====================================================
    field     shape      unit       meaning
    ========= ========== ========== ====================================================
    I_B       (3, 3)     kg m²      inertia of the spacecraft about its centre, in B
    Ainv      (3, 3)     1/(kg m²)  ``(I − δᵀδ)⁻¹``, the core's inverse inertia
    W         (3, n_w)   1          wheel spin axes in B (columns)
    Wpinv     (n_w, 3)   1          ``W⁺``, the minimum-norm allocation
    delta     (n_m, 3)   √kg m      modal participation matrix δ (a row per mode)
    K_modes   (n_m,)     1/s        modal damping ``2 ζ_i Ω_i``
    C_modes   (n_m,)     1/s²       modal stiffness ``Ω_i²``
    tau_max   ()         N m        wheel motor torque limit
    h_max     ()         N m s      wheel momentum limit
    gg_on     ()         bool       gravity-gradient torque on
    u0        ()         rad        argument of latitude at ``t = 0``
    n_orb     ()         rad/s      orbital mean motion
    raan      ()         rad        right ascension of the ascending node
    inc       ()         rad        inclination
    ========= ========== ========== ====================================================
    """

    I_B: np.ndarray
    Ainv: np.ndarray
    W: np.ndarray
    Wpinv: np.ndarray
    delta: np.ndarray
    K_modes: np.ndarray
    C_modes: np.ndarray
    tau_max: float
    h_max: float
    gg_on: bool
    u0: float
    n_orb: float
    raan: float
    inc: float


class Guidance(NamedTuple):
    """The commanded attitude: a table of eigen-axis segments (:mod:`orbcal.guidance.segments`).

    ========= ============ ====== ==================================================
    field     shape        unit   meaning
    ========= ============ ====== ==================================================
    t0        (n_seg,)     s      segment start times, increasing
    T         (n_seg,)     s      segment durations
    q0        (n_seg, 4)   1      ``q_IR`` at each segment's start
    axis      (n_seg, 3)   1      unit rotation axis, in R
    angle     (n_seg,)     rad    rotation angle (0: a hold)
    rate_max  (n_seg,)     rad/s  coast rate of the trapezoidal profile
    accel     (n_seg,)     rad/s² acceleration of the profile
    ========= ============ ====== ==================================================
    """

    t0: np.ndarray
    T: np.ndarray
    q0: np.ndarray
    axis: np.ndarray
    angle: np.ndarray
    rate_max: np.ndarray
    accel: np.ndarray


class Control(NamedTuple):
    """The attitude controller's gains (:mod:`orbcal.control.pd`), run at every gyro sample.

    ===== ====== ========= ===============================================
    field shape  unit      meaning
    ===== ====== ========= ===============================================
    Kp    (3, 3) N m/rad   proportional gain on the attitude error ``δθ``
    Kd    (3, 3) N m s/rad derivative gain on the rate error ``ω̂ − ω_R``
    ===== ====== ========= ===============================================
    """

    Kp: np.ndarray
    Kd: np.ndarray


class Onboard(NamedTuple):
    """What the onboard software knows (``knowledge``) and its estimator (:mod:`orbcal.estimation.mekf`).

    The onboard software sees the gyro rows as they are written (a failed channel reads NaN)
    and combines the live channels by least squares; it fuses every tracker head with a
    valid fix, each through its mounting ``q_BS``, at the first gyro sample after the fix is
    delivered, i.e. the tracker's true latency after its measurement instant; the fix is
    propagated from the instant the software believes (its tag minus ``latency``) to then.

    ============== =========== ========== ==============================================
    field          shape       unit       meaning
    ============== =========== ========== ==============================================
    knowledge      ()          int        ``KNOWLEDGE_TRUTH``, ``_SENSORS`` or ``_KALMAN``
    G2B            (3, n_ax)   1          corrected gyro to B: ``C_BS M⁻¹`` (``M⁺``: N gyros)
    M_B            (n_ax, 3)   1          the correction's gyro rows in B, ``M C_SB``
    b_c            (n_ax,)     rad/s      bias the onboard software removes, in G
    q_BS           (n_h, 4)    1          the mounting ``q_BS_k`` it uses for each head
    I_inv          (3, 3)      1/(kg m²)  inverse inertia of the rate filter's torque model
    sigma_v        ()          rad/√s     filter: gyro white noise (ARW)
    sigma_u        ()          rad/s^1.5  filter: bias random walk (RRW)
    R_B            (n_h, 3, 3) rad²       filter: each head's attitude covariance in B
    W_B            (n_h, 3, 3) 1/rad²     fusion weights of the heads (``R_B⁻¹``; ``I``
                                          for all when a σ is 0)
    gate           ()          1          filter: χ²(3) innovation gate (0: none)
    rate_gain      ()          1          rate filter: weight of the gyro (1: gyro only)
    bias_var0      ()          rad²/s²    filter: prior variance of each channel's residual
                                          bias (opens ``P`` when the live channels change)
    latency        ()          s          the tracker latency the software assumes
    reset_after    ()          int        filter: re-acquire after this many star instants
                                          in a row all gated out (0: never)
    q_IB           (4,)        1          *state*: estimated attitude ``q̂_IB``
    omega_B        (3,)        rad/s      *state*: estimated rate ``ω̂_B``
    omega_B_prev   (3,)        rad/s      *state*: the previous corrected gyro rate in B
    P              (6, 6)      rad², ...  *state*: filter covariance (attitude, bias)
    b_B            (3,)        rad/s      *state*: filter's residual bias, in B
    work           (5, 6, 6)   -          scratch of the filter (``WORK_SHAPE``)
    live           (n_ax,)     int64      *state*: 1 for a channel in ``G2B_live``
    G2B_live       (3, n_ax)   1          *state*: least squares of the live channels
                                          (``G2B`` while all are live; zeros: no rate)
    gyro_ok        (1,)        int64      *state*: 1 while the live channels give the
                                          3-axis rate (0: the torque model alone)
    n_rejected     (1,)        int64      *state*: star instants in a row whose every fix
                                          was gated out (re-acquisition at ``RESET_AFTER``)
    ============== =========== ========== ==============================================
    """

    knowledge: int
    G2B: np.ndarray
    M_B: np.ndarray
    b_c: np.ndarray
    q_BS: np.ndarray
    I_inv: np.ndarray
    sigma_v: float
    sigma_u: float
    R_B: np.ndarray
    W_B: np.ndarray
    gate: float
    rate_gain: float
    bias_var0: float
    latency: float
    reset_after: int
    q_IB: np.ndarray
    omega_B: np.ndarray
    omega_B_prev: np.ndarray
    P: np.ndarray
    b_B: np.ndarray
    work: np.ndarray
    live: np.ndarray
    G2B_live: np.ndarray
    gyro_ok: np.ndarray
    n_rejected: np.ndarray


class GyroModel(NamedTuple):
    """The gyro unit, ``ω*_G = M(t) ω_S + b(t) + n`` (paper eqs. 1, 3; :mod:`orbcal.sensors.gyro`).

    Row ``i`` of ``M`` is sensing axis ``i`` (in S, times its scale factor); the per-axis
    arrays have the axis last. The noise is drawn beforehand, one row per gyro sample.

    ============ ============== ========== ===============================================
    field        shape          unit       meaning
    ============ ============== ========== ===============================================
    n_g          ()             1          dynamics steps per gyro sample
    increments   ()             bool       angle-increment output (else rate)
    M0           (n_ax, 3)      1          gyro matrix, mean part
    M_amp        (n_ax, 3)      1          amplitude of its orbit-periodic thermal term
    w_M          ()             rad/s      angular frequency of the thermal term
    phase_M      ()             rad        phase of the thermal term
    C_SB         (3, 3)         1          actual ``C_S'B`` (B to the mis-mounted S)
    noise        (n_gyro, n_ax) rad/s|rad  white noise of each sample (rate | increment)
    rw_steps     (n_gyro, n_ax) rad/s      rate-random-walk step of each interval
    gm_phi       ()             1          Gauss-Markov factor ``exp(−Δt/τ)`` per interval
    gm_noise     (n_gyro, n_ax) rad/s      Gauss-Markov driving noise per interval
    quant        ()             rad/s|rad  quantum (0: none)
    sat          ()             rad/s      rate saturation (0: none; rate output only)
    single_axis  ()             bool       N single-axis gyros: increments per axis
    fail_row     (n_ax,)        int64      first row a channel reads NaN (``NEVER``)
    bias         (n_ax,)        rad/s      *state*: turn-on bias plus its random walk
    gm           (n_ax,)        rad/s      *state*: Gauss-Markov bias instability
    acc_q        (4,)           1          *state*: rotation accumulated over the interval
    m_prev       (n_ax,)        rad/s      *state*: noise-free measured rate, last step
    quant_res    (n_ax,)        rad        *state*: quantisation remainder (increments)
    acc_ax       (n_ax,)        rad        *state*: angle of each axis over the interval
    ============ ============== ========== ===============================================

    ``acc_q`` serves the triad's increment output (the rotation vector of the interval's
    rotation, coning included); a unit of single-axis gyros (``single_axis``) integrates
    the rate along each axis into ``acc_ax`` instead (trapezoid per dynamics step).
    """

    n_g: int
    increments: bool
    M0: np.ndarray
    M_amp: np.ndarray
    w_M: float
    phase_M: float
    C_SB: np.ndarray
    noise: np.ndarray
    rw_steps: np.ndarray
    gm_phi: float
    gm_noise: np.ndarray
    quant: float
    sat: float
    single_axis: bool
    fail_row: np.ndarray
    bias: np.ndarray
    gm: np.ndarray
    acc_q: np.ndarray
    m_prev: np.ndarray
    quant_res: np.ndarray
    acc_ax: np.ndarray


class StarModel(NamedTuple):
    """The star tracker's heads, ``q_IS_k = q_IB ⊗ q_BS_k' ⊗ exp(δξ)`` (paper eqs. 2, 4;
    :mod:`orbcal.sensors.star_tracker`); every head samples at the same instants.

    ============== ================= ====== ===================================================
    field          shape             unit   meaning
    ============== ================= ====== ===================================================
    n_s            ()                1      dynamics steps per star-tracker sample
    q_BS_act       (n_h, 4)          1      actual mountings ``q_BS_k'`` (nominal ⊗ its error)
    noise          (n_star, n_h, 3)  rad    attitude error ``δξ`` of each sample, in S_k
    sun_I          (3,)              1      unit Sun direction, in I
    cos_sun_excl   (n_h,)            1      cosine of the Sun exclusion angle (> 1: none)
    cos_earth_excl (n_h,)            1      cosine of the Earth limb + margin (> 1: none)
    max_rate       ()                rad/s  body rate beyond which there is no fix
    latency        ()                s      a fix is delivered (and tagged) this long after
                                            its measurement instant
    ============== ================= ====== ===================================================
    """

    n_s: int
    q_BS_act: np.ndarray
    noise: np.ndarray
    sun_I: np.ndarray
    cos_sun_excl: np.ndarray
    cos_earth_excl: np.ndarray
    max_rate: float
    latency: float


class Outputs(NamedTuple):
    """What the kernel writes: a row per gyro sample, or per star-tracker sample.

    =========== ================ ========== =================================================
    field       shape            unit       meaning
    =========== ================ ========== =================================================
    gyro        (n_gyro, n_ax)   rad/s|rad  the gyro's output: rate, or increment over the
                                            interval before the sample
    q_IB        (n_gyro, 4)      1          true attitude
    omega_B     (n_gyro, 3)      rad/s      true body rate
    bias        (n_gyro, n_ax)   rad/s      true bias (random walk + instability)
    M           (n_gyro, 3 n_ax) 1          true gyro matrix ``M(t)``, row-major
    q_IR        (n_gyro, 4)      1          commanded attitude
    omega_R_B   (n_gyro, 3)      rad/s      commanded rate, resolved in B
    q_IB_est    (n_gyro, 4)      1          onboard attitude knowledge
    omega_B_est (n_gyro, 3)      rad/s      onboard rate knowledge
    torque_B    (n_gyro, 3)      N m        commanded torque
    h_wheels    (n_gyro, n_w)    N m s      wheel momenta
    star_q      (n_star, n_h, 4) 1          measured ``q_IS`` of each head
    star_valid  (n_star, n_h)    1          int8; 1: a fix, 0: an outage
    filter_nis  (n_star, n_h)    1          onboard filter's NIS per head (negative: gated
                                            out; 0: not processed)
    =========== ================ ========== =================================================
    """

    gyro: np.ndarray
    q_IB: np.ndarray
    omega_B: np.ndarray
    bias: np.ndarray
    M: np.ndarray
    q_IR: np.ndarray
    omega_R_B: np.ndarray
    q_IB_est: np.ndarray
    omega_B_est: np.ndarray
    torque_B: np.ndarray
    h_wheels: np.ndarray
    star_q: np.ndarray
    star_valid: np.ndarray
    filter_nis: np.ndarray

    @classmethod
    def zeros(cls, n_gyro, n_star, n_wheels, n_ax=3, n_heads=1):
        """Outputs for ``n_gyro`` gyro and ``n_star`` star-tracker samples, all zero."""
        return cls(
            gyro=np.zeros((n_gyro, n_ax)), q_IB=np.zeros((n_gyro, 4)), omega_B=np.zeros((n_gyro, 3)),
            bias=np.zeros((n_gyro, n_ax)), M=np.zeros((n_gyro, 3 * n_ax)), q_IR=np.zeros((n_gyro, 4)),
            omega_R_B=np.zeros((n_gyro, 3)), q_IB_est=np.zeros((n_gyro, 4)), omega_B_est=np.zeros((n_gyro, 3)),
            torque_B=np.zeros((n_gyro, 3)), h_wheels=np.zeros((n_gyro, n_wheels)),
            star_q=np.zeros((n_star, n_heads, 4)), star_valid=np.zeros((n_star, n_heads), dtype=np.int8),
            filter_nis=np.zeros((n_star, n_heads)),
        )


class LoopState(NamedTuple):
    """The state the loop carries between chunks that belongs to no one part (all *state*).

    ======== ====== ======= ==========================================================
    field    shape  unit    meaning
    ======== ====== ======= ==========================================================
    y        (n_y,) SI      dynamics state ``[q_IB, ω_B, h, x, ẋ]`` (1, rad/s, N m s,
                            √kg m, √kg m/s)
    T_ext    (3,)   N m     external (gravity-gradient) torque, held between gyro samples
    T_c      (3,)   N m     commanded torque, held between gyro samples
    counters (5,)   int64   ``LS_SEG`` guidance segment, ``LS_GYRO`` / ``LS_STAR`` next
                            output row, ``LS_HAVE`` 1 when an estimate exists,
                            ``LS_FIX`` the next star row the onboard software takes
    ======== ====== ======= ==========================================================
    """

    y: np.ndarray
    T_ext: np.ndarray
    T_c: np.ndarray
    counters: np.ndarray
