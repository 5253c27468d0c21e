"""The PD law term by term."""

import numpy as np

from orbcal.attitude.quaternion import qmul, quat_exp
from orbcal.control.pd import pd_gains, pd_torque_into

I_B = np.diag([10.0, 12.0, 8.0])
W = np.eye(3)
Kp, Kd = pd_gains(I_B, 0.4, 0.9)


def _torque(q_IR, w_R, dw_R, q_IB, w_B, h=(0.0, 0.0, 0.0)):
    T, w_RB = np.zeros(3), np.zeros(3)
    pd_torque_into(np.asarray(q_IR, float), np.asarray(w_R, float), np.asarray(dw_R, float),
                   np.asarray(q_IB, float), np.asarray(w_B, float), I_B, W, np.asarray(h, float), Kp, Kd, T, w_RB,
                   np.zeros((5, 4)))
    return T, w_RB


def test_attitude_error_alone_gives_the_proportional_term():
    q_IR = quat_exp(np.array([0.3, -0.2, 0.5]))
    dth = np.array([1e-4, -2e-4, 3e-4])
    T, _ = _torque(q_IR, np.zeros(3), np.zeros(3), qmul(q_IR, quat_exp(dth)), np.zeros(3))
    np.testing.assert_allclose(T, -Kp @ dth, rtol=1e-6)


def test_on_track_the_torque_is_feed_forward_and_gyroscopic():
    q = quat_exp(np.array([0.1, 0.2, 0.3]))
    w = np.array([0.01, -0.02, 0.015])
    dw = np.array([1e-3, 0.0, -2e-3])
    h = np.array([0.1, -0.2, 0.05])
    T, w_RB = _torque(q, w, dw, q, w, h)
    np.testing.assert_allclose(w_RB, w, atol=1e-15)
    np.testing.assert_allclose(T, I_B @ dw + np.cross(w, I_B @ w + W @ h), atol=1e-15)


def test_rate_error_gives_the_derivative_term():
    q = quat_exp(np.array([0.0, 0.0, 0.7]))
    dw_B = np.array([2e-4, 0.0, -1e-4])
    T, _ = _torque(q, np.zeros(3), np.zeros(3), q, dw_B)
    np.testing.assert_allclose(T, -Kd @ dw_B + np.cross(dw_B, I_B @ dw_B), rtol=1e-9)
