"""Model (5): conservation laws, an independent integrator, the clamped modes."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from orbcal.attitude.quaternion import dcm_from_quat
from orbcal.dynamics.rigid_flex import core_inertia_inverse, deriv, energy, momentum_B, rk4_step

I_B = np.array([[10.0, 0.3, -0.2], [0.3, 12.0, 0.4], [-0.2, 0.4, 8.0]])
DELTA = np.array([[0.9, 0.0, 0.3], [0.0, 0.7, 0.2]])
OMEGA = 2 * np.pi * np.array([0.6, 1.3])


def _setup(zeta=(0.0, 0.0), wheels=True):
    W = np.eye(3) if wheels else np.zeros((3, 0))
    nw = W.shape[1]
    K = 2 * np.asarray(zeta) * OMEGA
    C = OMEGA**2
    Ainv = core_inertia_inverse(I_B, DELTA)
    y = np.zeros(7 + nw + 4)
    y[0:4] = [0.8, 0.2, -0.4, np.sqrt(1 - 0.64 - 0.04 - 0.16)]
    y[4:7] = [0.05, -0.1, 0.2]  # a tumble, rad/s
    if nw:
        y[7:7 + nw] = [0.1, -0.05, 0.02]
    y[7 + nw:7 + nw + 2] = [0.01, -0.02]
    y[7 + nw + 2:] = [0.05, 0.03]
    return y, W, K, C, Ainv, nw


def _run(y, W, K, C, Ainv, nw, dt, n):
    ns = y.size
    bufs = [np.zeros(ns) for _ in range(5)]
    T = np.zeros(3)
    tau = np.zeros(nw)
    for _ in range(n):
        rk4_step(y, dt, T, tau, I_B, Ainv, W, DELTA, K, C, nw, 2, *bufs)
    return y


def test_torque_free_conserves_inertial_momentum_and_energy():
    """Undamped modes, no wheels: H_I exact to rounding; the energy drift is RK4's own
    truncation, small and falling at fourth order with the step."""
    drift = []
    for dt in (0.005, 0.0025):
        y, W, K, C, Ainv, nw = _setup(wheels=False)
        H0 = dcm_from_quat(y[0:4]) @ momentum_B(y, I_B, W, DELTA, nw, 2)
        E0 = energy(y, I_B, C, nw, 2, DELTA)
        y = _run(y, W, K, C, Ainv, nw, dt, int(round(200.0 / dt)))  # 200 s of tumbling
        H1 = dcm_from_quat(y[0:4]) @ momentum_B(y, I_B, W, DELTA, nw, 2)
        E1 = energy(y, I_B, C, nw, 2, DELTA)
        assert np.linalg.norm(H1 - H0) < 1e-9 * np.linalg.norm(H0)
        drift.append(abs(E1 - E0) / E0)
    assert drift[0] < 1e-6
    assert drift[0] / drift[1] > 10.0  # ~16 for a fourth-order method


def test_momentum_conserved_with_spinning_wheels():
    y, W, K, C, Ainv, nw = _setup(zeta=(0.01, 0.02), wheels=True)
    H0 = dcm_from_quat(y[0:4]) @ momentum_B(y, I_B, W, DELTA, nw, 2)
    y = _run(y, W, K, C, Ainv, nw, 0.005, 20_000)
    H1 = dcm_from_quat(y[0:4]) @ momentum_B(y, I_B, W, DELTA, nw, 2)
    assert np.linalg.norm(H1 - H0) < 1e-9 * np.linalg.norm(H0)


def test_rk4_agrees_with_solve_ivp_on_a_flexible_tumble():
    y0, W, K, C, Ainv, nw = _setup(zeta=(0.005, 0.005), wheels=True)
    T = np.zeros(3)
    tau = np.zeros(nw)

    def f(_t, y):
        dy = np.zeros_like(y)
        deriv(y, T, tau, I_B, Ainv, W, DELTA, K, C, nw, 2, dy)
        return dy

    ref = solve_ivp(f, (0.0, 30.0), y0.copy(), method="DOP853", rtol=1e-13, atol=1e-15)
    y_ref = ref.y[:, -1].copy()
    y_ref[0:4] /= np.linalg.norm(y_ref[0:4])
    errs = []
    for dt in (0.004, 0.002):
        y = _run(y0.copy(), W, K, C, Ainv, nw, dt, int(round(30.0 / dt)))
        errs.append(np.max(np.abs(y - y_ref)))
    assert errs[1] < 2e-8  # quaternion, rad/s, wheel N m s, modal coordinates: all small
    assert errs[0] / errs[1] > 12.0  # fourth-order convergence to the independent solution


@pytest.mark.parametrize("mode", [0, 1])
def test_clamped_core_mode_oscillates_at_sqrt_C(mode):
    """With a core of (nearly) infinite inertia, mode i rings at sqrt(C_ii)."""
    I_big = np.eye(3) * 1e12
    Ainv = core_inertia_inverse(I_big, DELTA)
    W = np.zeros((3, 0))
    K = np.zeros(2)
    C = OMEGA**2
    y = np.zeros(11)
    y[0] = 1.0
    y[7 + mode] = 0.01
    dt = 0.001
    n = 20_000
    xs = np.empty(n)
    bufs = [np.zeros(11) for _ in range(5)]
    for k in range(n):
        rk4_step(y, dt, np.zeros(3), np.zeros(0), I_big, Ainv, W, DELTA, K, C, 0, 2, *bufs)
        xs[k] = y[7 + mode]
    # frequency from the zero crossings
    s = np.signbit(xs)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    t_cross = (idx + 1 - xs[idx + 1] / (xs[idx + 1] - xs[idx])) * dt  # linear interpolation
    f = 0.5 / np.mean(np.diff(t_cross))
    assert f == pytest.approx(OMEGA[mode] / (2 * np.pi), rel=1e-5)


def test_core_inertia_must_stay_positive():
    with pytest.raises(ValueError, match="positive definite"):
        core_inertia_inverse(np.eye(3), np.array([[2.0, 0, 0]]))
