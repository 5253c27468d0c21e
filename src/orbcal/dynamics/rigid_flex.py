"""The spacecraft model (5) of the seed paper: rigid core, flexible appendages, wheels.

    Ȧ = 0.5 A ∘ ω                                   (kinematics)
    I ω̇ + ω × (I ω) + L ẍ = M                       (rigid core)
    ẍ + K ẋ + C x = Φ ω̇                             (elastic elements)

with ``L = δᵀ`` and ``Φ = −δ`` for the modal participation matrix ``δ`` (n_modes x 3,
√kg·m), ``K = diag(2 ζ_i Ω_i)``, ``C = diag(Ω_i²)``, and the torque on the core
``M = T_ext − W τ_w − ω × (δᵀ ẋ + W h)``: external torque, reaction of the wheel motor
torques ``τ_w`` (wheel spin axes as the columns of ``W``, momenta ``h``), and the
gyroscopic coupling of the appendage and wheel momenta. With this ``L``/``Φ`` pairing the
model conserves the inertial angular momentum ``H = I ω + δᵀ ẋ + W h`` and, undamped and
torque-free, the energy ``½ωᵀIω + ωᵀδᵀẋ + ½ẋᵀẋ + ½xᵀCx`` (``tests/dynamics``).

Eliminating ``ẍ``: ``(I − δᵀδ) ω̇ = M' + δᵀ(K ẋ + C x)`` with
``M' = T_ext − W τ_w − ω × H_B``.

State ``y = [q_IB (4), ω_B (3), h (n_w), x (n_m), ẋ (n_m)]``; SI.
"""

import numpy as np

from orbcal._jit import jit

__all__ = ["state_size", "deriv", "rk4_step", "energy", "momentum_B", "core_inertia_inverse"]


def state_size(n_wheels, n_modes):
    return 7 + n_wheels + 2 * n_modes


def core_inertia_inverse(I_B, delta):
    """``(I − δᵀδ)⁻¹``; raises ValueError when the rigid core's inertia is not positive."""
    A = np.asarray(I_B, float) - np.asarray(delta, float).T @ np.asarray(delta, float)
    if np.any(np.linalg.eigvalsh(0.5 * (A + A.T)) <= 0):
        raise ValueError("I - deltaᵀdelta is not positive definite: the mode couplings are too large")
    return np.linalg.inv(A)


@jit
def deriv(y, T_ext, tau_w, I_B, Ainv, W, delta, K, C, nw, nm, dy):
    """``dy = f(y)`` of model (5) with the wheel and appendage couplings (see module doc)."""
    q0, q1, q2, q3 = y[0], y[1], y[2], y[3]
    wx, wy, wz = y[4], y[5], y[6]
    # kinematics: dq/dt = 0.5 q ⊗ [0, ω]
    dy[0] = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
    dy[1] = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
    dy[2] = 0.5 * (q0 * wy - q1 * wz + q3 * wx)
    dy[3] = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
    # total body-frame momentum H = I ω + δᵀ ẋ + W h
    Hx = I_B[0, 0] * wx + I_B[0, 1] * wy + I_B[0, 2] * wz
    Hy = I_B[1, 0] * wx + I_B[1, 1] * wy + I_B[1, 2] * wz
    Hz = I_B[2, 0] * wx + I_B[2, 1] * wy + I_B[2, 2] * wz
    # torque reaction of the wheels and their momentum
    rx, ry, rz = T_ext[0], T_ext[1], T_ext[2]
    for j in range(nw):
        h = y[7 + j]
        Hx += W[0, j] * h
        Hy += W[1, j] * h
        Hz += W[2, j] * h
        rx -= W[0, j] * tau_w[j]
        ry -= W[1, j] * tau_w[j]
        rz -= W[2, j] * tau_w[j]
        dy[7 + j] = tau_w[j]
    ix = 7 + nw
    iv = ix + nm
    for i in range(nm):
        xd = y[iv + i]
        Hx += delta[i, 0] * xd
        Hy += delta[i, 1] * xd
        Hz += delta[i, 2] * xd
        f = K[i] * xd + C[i] * y[ix + i]  # δᵀ(K ẋ + C x)
        rx += delta[i, 0] * f
        ry += delta[i, 1] * f
        rz += delta[i, 2] * f
    # − ω × H
    rx -= wy * Hz - wz * Hy
    ry -= wz * Hx - wx * Hz
    rz -= wx * Hy - wy * Hx
    ax = Ainv[0, 0] * rx + Ainv[0, 1] * ry + Ainv[0, 2] * rz
    ay = Ainv[1, 0] * rx + Ainv[1, 1] * ry + Ainv[1, 2] * rz
    az = Ainv[2, 0] * rx + Ainv[2, 1] * ry + Ainv[2, 2] * rz
    dy[4] = ax
    dy[5] = ay
    dy[6] = az
    for i in range(nm):
        # ẍ = Φ ω̇ − K ẋ − C x,  Φ = −δ
        dy[ix + i] = y[iv + i]
        dy[iv + i] = -(delta[i, 0] * ax + delta[i, 1] * ay + delta[i, 2] * az) \
            - K[i] * y[iv + i] - C[i] * y[ix + i]


@jit
def rk4_step(y, dt, T_ext, tau_w, I_B, Ainv, W, delta, K, C, nw, nm, k1, k2, k3, k4, ytmp):
    """One classical RK4 step of :func:`deriv` in place (inputs held over the step);
    the quaternion is renormalised afterwards."""
    n = y.shape[0]
    deriv(y, T_ext, tau_w, I_B, Ainv, W, delta, K, C, nw, nm, k1)
    for i in range(n):
        ytmp[i] = y[i] + 0.5 * dt * k1[i]
    deriv(ytmp, T_ext, tau_w, I_B, Ainv, W, delta, K, C, nw, nm, k2)
    for i in range(n):
        ytmp[i] = y[i] + 0.5 * dt * k2[i]
    deriv(ytmp, T_ext, tau_w, I_B, Ainv, W, delta, K, C, nw, nm, k3)
    for i in range(n):
        ytmp[i] = y[i] + dt * k3[i]
    deriv(ytmp, T_ext, tau_w, I_B, Ainv, W, delta, K, C, nw, nm, k4)
    for i in range(n):
        y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    s = np.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3])
    for i in range(4):
        y[i] /= s


def momentum_B(y, I_B, W, delta, nw, nm):
    """Total angular momentum in B: ``I ω + δᵀ ẋ + W h`` (3,)."""
    w = y[4:7]
    h = y[7:7 + nw]
    xd = y[7 + nw + nm:7 + nw + 2 * nm]
    return I_B @ w + np.asarray(delta).T @ xd + np.asarray(W) @ h


def energy(y, I_B, C, nw, nm, delta):
    """Kinetic + strain energy of core and appendages (wheels excluded), J."""
    w = y[4:7]
    x = y[7 + nw:7 + nw + nm]
    xd = y[7 + nw + nm:7 + nw + 2 * nm]
    return 0.5 * w @ I_B @ w + w @ (np.asarray(delta).T @ xd) + 0.5 * xd @ xd + 0.5 * np.sum(C * x * x)
