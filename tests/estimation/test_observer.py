"""The paper's observer (eq. 6): gains, convergence, frames and the noise of its estimate."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from orbcal.attitude.quaternion import attitude_error, dcm_from_quat, qmul, quat_exp
from orbcal.estimation.observer import (
    design_observer_gains,
    observer_steady_state_attitude_sigma,
    observer_steady_state_sigma,
    run_observer,
)
from orbcal.units import ARCSEC, DEG, DEG_PER_SQRT_H

B_S = np.array([1e-4, 2e-4, -1.5e-4])
Q0 = np.array([0.5, 0.5, 0.5, 0.5])


def _rest_streams(T, seed=0, arw=0.0, star_sigma=(0, 0, 0), dt_g=0.1, dt_s=0.2):
    """Gyro increments in S and star quaternions of a spacecraft at rest (exact model)."""
    rng = np.random.default_rng(seed)
    t_g = np.arange(0.0, T + 1e-9, dt_g)
    t_s = np.arange(0.0, T + 1e-9, dt_s)
    phi = B_S * dt_g + rng.standard_normal((len(t_g), 3)) * arw * np.sqrt(dt_g)
    phi[0] = 0.0
    q = qmul(Q0, quat_exp(rng.standard_normal((len(t_s), 3)) * np.asarray(star_sigma)))
    return t_g, phi, t_s, q


def test_design_gains_follow_the_second_order_rule():
    K_A, K_D = design_observer_gains(40.0, 0.8)
    omega_n = 4.0 / (0.8 * 40.0)
    assert K_A == pytest.approx(4 * 0.8 * omega_n, rel=1e-14)
    assert K_D == pytest.approx(2 * omega_n**2, rel=1e-14)
    with pytest.raises(ValueError):
        design_observer_gains(-1.0, 0.7)


@pytest.mark.parametrize("settling", [30.0, 100.0])
def test_constant_bias_without_noise_converges_within_the_settling_time(settling):
    t_g, phi, t_s, q = _rest_streams(25 * settling)
    K_A, K_D = design_observer_gains(settling, 0.7)
    h = run_observer(t_g, phi, t_s, q, K_A, K_D)
    rel = np.max(np.abs(h.b_S - B_S), axis=1) / np.max(np.abs(B_S))
    assert np.nanmax(rel[t_g >= settling]) < 0.03  # the 2 % rule, within the discretisation
    assert np.nanmax(rel[t_g >= 20 * settling]) < 1e-9
    assert np.max(np.abs(attitude_error(Q0, h.q_IS[-1]))) < 1e-12


def test_noise_of_the_estimate_matches_the_closed_form():
    arw = 0.15 * DEG_PER_SQRT_H
    sn = np.array([5.0, 5.0, 40.0]) * ARCSEC
    t_g, phi, t_s, q = _rest_streams(20000.0, seed=1, arw=arw, star_sigma=sn)
    K_A, K_D = design_observer_gains(30.0, 0.7)
    h = run_observer(t_g, phi, t_s, q, K_A, K_D)
    s = t_g > 300.0
    sig_b = observer_steady_state_sigma(K_A, K_D, sn, 0.2, arw)
    sig_q = observer_steady_state_attitude_sigma(K_A, K_D, sn, 0.2, arw)
    np.testing.assert_allclose(h.b_S[s].std(0), sig_b, rtol=0.08)
    err = attitude_error(np.broadcast_to(Q0, (s.sum(), 4)), h.q_IS[s])
    np.testing.assert_allclose(err.std(0), sig_q, rtol=0.08)


@pytest.mark.parametrize("output, tol", [("increment", 1e-12), ("rate", 3e-7)])
def test_frames_tilted_mountings_while_rotating(output, tol):
    """Gyro rates mapped to S by the nominal C_SG: the drift mapped back is b_G, in motion too.

    Increments are exact; rate samples integrated by the trapezoid rule miss ``α Δt²/8`` at a
    corner of the rate profile between two samples, a transient of ~1e-7 rad/s.
    """
    from orbcal.calibration.paper.propagate import compensate, gyro_increments
    from orbcal.guidance.segments import Manoeuvre
    from orbcal.sim.kinematic import kinematic_dataset

    q_BG = np.array([np.cos(0.4), 0.0, np.sin(0.4), 0.0])
    q_BS = np.array([np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0])
    b_G = np.array([2e-4, -1e-4, 3e-4])
    man = [Manoeuvre("hold", duration=200.0),
           Manoeuvre("rotate", axis_B=(0.3, 1.0, 0.2), angle=3.0, rate_max=1 * DEG, accel=0.1 * DEG)]
    ds = kinematic_dataset(man, rng=np.random.default_rng(0), b_G=b_G, q_BG=q_BG, q_BS=q_BS, output=output)
    t, phi_G = gyro_increments(ds.gyro)
    C_SG = dcm_from_quat(q_BS).T @ dcm_from_quat(q_BG)
    K_A, K_D = design_observer_gains(20.0, 0.7)
    h = run_observer(t, compensate(t, phi_G, C_SG), ds.star.t, ds.star.q_IS, K_A, K_D)
    b_hat_G = h.b_S @ C_SG
    late = t > 150.0
    assert np.max(np.abs(b_hat_G[late] - b_G)) < tol


def test_same_numbers_with_the_jit_off(tmp_path):
    t_g, phi, t_s, q = _rest_streams(60.0, seed=2, arw=1e-4, star_sigma=(1e-4, 1e-4, 5e-4))
    K_A, K_D = design_observer_gains(10.0, 0.7)
    h = run_observer(t_g, phi, t_s, q, K_A, K_D)
    np.savez(tmp_path / "in.npz", t_g=t_g, phi=phi, t_s=t_s, q=q)
    code = (
        "import json, sys, numpy as np\n"
        "from orbcal.estimation.observer import run_observer\n"
        f"d = np.load({str(tmp_path / 'in.npz')!r})\n"
        f"h = run_observer(d['t_g'], d['phi'], d['t_s'], d['q'], {K_A!r}, {K_D!r})\n"
        "print(json.dumps([h.b_S[-1].tolist(), h.q_IS[-1].tolist()]))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    b_py, q_py = json.loads(out.stdout)
    assert np.max(np.abs(np.array(b_py) - h.b_S[-1])) < 1e-15
    assert np.max(np.abs(np.array(q_py) - h.q_IS[-1])) < 1e-14


def test_gate_rejects_a_gross_outlier():
    t_g, phi, t_s, q = _rest_streams(300.0)
    q[700] = qmul(q[700], quat_exp(np.array([0.0, 0.05, 0.0])))
    K_A, K_D = design_observer_gains(30.0, 0.7)
    h = run_observer(t_g, phi, t_s, q, K_A, K_D, gate_rad=0.01)
    assert not h.used[700] and h.used.sum() == len(t_s) - 1
    assert np.max(np.abs(h.b_S[-1] - B_S)) < 1e-6
