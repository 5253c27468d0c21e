"""Farrenkopf's steady state: closed form vs the Riccati solution, the textbook example, and
the three-axis MEKF against it."""

import math

import numpy as np
import pytest

from orbcal.attitude import qmul, quat_exp
from orbcal.estimation.farrenkopf import farrenkopf_dare, farrenkopf_steady_state
from orbcal.estimation.mekf import run_mekf
from orbcal.units import ARCSEC, DEG_PER_SQRT_H

KEYS = ("P_theta_minus", "P_theta_plus", "P_beta_minus", "P_beta_plus")

# Crassidis & Junkins, Optimal Estimation of Dynamic Systems, Example 3.3
EX33 = {"sigma_v": math.sqrt(10.0) * 1e-7, "sigma_u": math.sqrt(10.0) * 1e-10,
        "sigma_n": 17e-6, "dt": 1.0}
MEMS = {"sigma_v": 0.15 * DEG_PER_SQRT_H, "sigma_u": 1e-7, "sigma_n": 5 * ARCSEC, "dt": 1.0}


@pytest.mark.parametrize("case", [
    EX33, MEMS,
    {"sigma_v": 1e-5, "sigma_u": 1e-8, "sigma_n": 1e-5, "dt": 0.1},
    {"sigma_v": 0.0, "sigma_u": 1e-9, "sigma_n": 1e-4, "dt": 10.0},
    {"sigma_v": 1e-3, "sigma_u": 1e-5, "sigma_n": 1e-6, "dt": 0.2},
])
def test_closed_form_equals_dare(case):
    closed = farrenkopf_steady_state(**case)
    dare = farrenkopf_dare(**case)
    for k in KEYS:
        assert closed[k] == pytest.approx(dare[k], rel=1e-9), k


def test_crassidis_junkins_example_3_3():
    p = farrenkopf_steady_state(**EX33)
    assert math.sqrt(p["P_theta_plus"]) == pytest.approx(2.3669e-6, abs=0.00005e-6)
    assert math.sqrt(p["P_beta_plus"]) == pytest.approx(1.0256e-8, abs=0.00005e-8)


def test_rejects_nonpositive_noise():
    with pytest.raises(ValueError, match="sigma_n"):
        farrenkopf_steady_state(1e-5, 1e-8, 0.0, 1.0)


@pytest.mark.parametrize("case, t_end", [(EX33, 20000.0), (MEMS, 3000.0)])
def test_three_axis_mekf_matches_farrenkopf(case, t_end):
    """Equal noise on the axes, slow constant rotation, star at 1 Hz, gyro at 10 Hz."""
    dt_g = 0.1
    t_g = np.arange(int(round(t_end / dt_g)) + 1) * dt_g
    axis = np.array([1.0, -2.0, 0.5]) / math.sqrt(5.25)
    omega_B = 1e-3 * axis  # 0.06 °/s
    q0 = quat_exp(np.array([0.3, 0.2, -0.1]))
    t_s = np.arange(1.0, t_end + 0.5, case["dt"])
    q_meas = qmul(q0, quat_exp(t_s[:, None] * omega_B))  # exact truth, noise-free
    R = np.tile(case["sigma_n"] ** 2 * np.eye(3), (len(t_s), 1, 1))
    P0 = np.diag([1e-8] * 3 + [1e-12] * 3)
    _, _, sig, _, acc, _, _ = run_mekf(
        t_g, np.tile(omega_B, (len(t_g), 1)), t_s, q_meas, R, case["sigma_v"], case["sigma_u"],
        q0, np.zeros(3), P0, 0.0)
    assert acc.all()
    ref = farrenkopf_steady_state(**case)
    # the last gyro time is a star time: sig[-1] is the posterior just after an update
    rel_theta = sig[-1, :3] / math.sqrt(ref["P_theta_plus"]) - 1.0
    rel_beta = sig[-1, 3:] / math.sqrt(ref["P_beta_plus"]) - 1.0
    assert np.all(np.abs(rel_theta) < 0.05), rel_theta
    assert np.all(np.abs(rel_beta) < 0.05), rel_beta
    # and it is steady: the same 100 s earlier
    np.testing.assert_allclose(sig[-1001], sig[-1], rtol=1e-3)
