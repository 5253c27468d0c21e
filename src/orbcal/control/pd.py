"""The attitude controller: quaternion-feedback PD with gyroscopic compensation and
acceleration feed-forward (Wie, *Space Vehicle Dynamics and Control*, 2008, sec. 7.3).

    T_c = −Kp δθ − Kd (ω̂ − ω_R) + I ω̇_R + ω̂ × (I ω̂ + W h)

``δθ = log(conj(q_IR) ⊗ q̂_IB)`` (B), ``ω_R`` and ``ω̇_R`` resolved in B. The gains of
:func:`pd_gains`: ``Kp = ωn² I``, ``Kd = 2 ζ ωn I`` (second-order error dynamics per axis).
"""

from orbcal._jit import jit
from orbcal.attitude.kernels import qconj_into, qerror_into, qmul_into, rotate_inv_into

__all__ = ["pd_gains", "momentum_into", "cross_into", "pd_torque_into"]


def pd_gains(I_B, natural_frequency, damping):
    """``(Kp, Kd)`` (3x3) for the closed loop's natural frequency (rad/s) and damping."""
    return natural_frequency**2 * I_B, 2.0 * damping * natural_frequency * I_B


@jit
def momentum_into(I_B, W, h, w, out):
    """``out = I w + W h``: the body and wheel angular momentum (N m s, B)."""
    for i in range(3):
        out[i] = I_B[i, 0] * w[0] + I_B[i, 1] * w[1] + I_B[i, 2] * w[2]
        for j in range(W.shape[1]):
            out[i] += W[i, j] * h[j]


@jit
def cross_into(a, b, out):
    """``out = a × b``."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@jit
def pd_torque_into(q_IR, w_R, dw_R, q_IB, w_B, I_B, W, h, Kp, Kd, T_c, w_RB, work):
    """The commanded body torque ``T_c`` (N m) for the knowledge ``(q_IB, ω_B)``.

    ``w_RB`` receives the commanded rate resolved in B; ``work`` is scratch of shape (5, 4).
    """
    q_Rc, q_RB, dth, dw_RB, v = work[0], work[1], work[2, :3], work[3, :3], work[4, :3]
    qerror_into(q_IR, q_IB, dth)  # attitude error of B against R
    qconj_into(q_IR, q_Rc)
    qmul_into(q_Rc, q_IB, q_RB)
    rotate_inv_into(q_RB, w_R, w_RB)  # ω_R resolved in B
    rotate_inv_into(q_RB, dw_R, dw_RB)
    for i in range(3):
        T_c[i] = 0.0
        for j in range(3):
            T_c[i] += -Kp[i, j] * dth[j] - Kd[i, j] * (w_B[j] - w_RB[j]) + I_B[i, j] * dw_RB[j]
    momentum_into(I_B, W, h, w_B, v)
    cross_into(w_B, v, dth)  # gyroscopic compensation ω × H
    for i in range(3):
        T_c[i] += dth[i]
