"""The batch's memory-lean kernels (issue 8) against the array code they replace, bit for bit.

The fused gyro correction (``_batch_kernels.filter_pass_gyro``) against
``sensors.correction.correct_rates`` + ``filter_pass``; the filtered rate's cumulative
integral (``filtered_cumulative``) against ``rates.filtered_rate`` + ``rates.moving_average``;
the shrink from the cumulative against the window means and numpy's shrink formula; and the
traced peak of one pass, which must not hold the (Ng−1, 3) rate arrays of before.
"""

import tracemalloc

import numpy as np
import pytest

from orbcal.calibration.joint import _batch_kernels as _k
from orbcal.calibration.joint import rates as _r
from orbcal.calibration.joint.batch import BatchCalibrator, calibrate_batch
from orbcal.calibration.joint.inputs import joint_input
from orbcal.calibration.joint.noise import sensor_noise
from orbcal.calibration.joint.status import ACCEPTED, INIT
from orbcal.guidance.segments import Manoeuvre
from orbcal.sensors.correction import correct_rates
from orbcal.sim.kinematic import kinematic_dataset
from orbcal.units import ARCSEC

B_TRUE = np.array([1e-4, -2e-4, 1.5e-4])
M_TRUE = np.eye(3) + np.array([[-0.004, 1.0e-3, -2.0e-3], [1.5e-3, 0.003, 8.0e-4], [-1.0e-3, 2.0e-3, -0.002]])


def _data(output="rate", seed=3, hold=60.0):
    ms = [Manoeuvre("hold", duration=hold)]
    for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
        ms += [Manoeuvre("rotate", axis_B=axis, angle=1.0, rate_max=0.02, accel=0.002, duration=hold)]
    return kinematic_dataset(ms, rng=np.random.default_rng(seed), b_G=B_TRUE, M=M_TRUE, arw=4e-5,
                             star_sigma=np.array([6.0, 6.0, 45.0]) * ARCSEC, output=output)


def _outputs(Ns, n):
    return [np.empty((Ns, 4)), np.empty((Ns, 4)), np.empty((Ns, 3)), np.empty((Ns, 3)), np.empty((Ns, 3)),
            np.empty(Ns), np.empty(Ns, np.int8), np.empty(n), np.empty((n, n))]


@pytest.mark.parametrize("output", ["rate", "increment"])
def test_fused_correction_is_the_array_correction_bit_for_bit(output):
    inp = joint_input(_data(output))
    g, t_s, q = inp.gyro, inp.t_s, inp.q_meas
    b = np.array([0.7e-4, -1.1e-4, 2e-4])
    M = M_TRUE + 1e-4
    Minv = np.linalg.inv(M)
    w = correct_rates(g.data, b, Minv)
    w_a, w_b = (w[:-1], w[1:]) if output == "rate" else (w, w)
    w_a, w_b = np.ascontiguousarray(w_a), np.ascontiguousarray(w_b)
    w_j, _ = _r.shrink_insignificant(g.t, 0.5 * (w_a + w_b))
    n, Ns = 15, t_s.size
    P0 = np.diag([0.0] * 3 + [1e-6] * 3 + [1e-4] * 9)
    x0 = np.zeros(n)
    args = (t_s, q, np.ones(Ns, np.int8), 0, Minv, 4e-5, 0.0, 0.0, 0.0, np.array([6.0, 6.0, 45.0]) ** 2 * ARCSEC**2,
            11.34, True, True, True, x0, P0, n)
    ref, new = _outputs(Ns, n), _outputs(Ns, n)
    r_ref = _k.filter_pass(g.t, w_a, w_b, w_j, *args, *ref)
    data, off = _r.gyro_layout(g)
    r_new = _k.filter_pass_gyro(g.t, data, off, b, w_j, *args, *new)
    assert r_ref == r_new
    for a, c in zip(ref, new, strict=True):
        np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize("output", ["rate", "increment"])
def test_filtered_cumulative_is_filtered_rate_then_cumulative(output):
    inp = joint_input(_data(output))
    g, t_s = inp.gyro, inp.t_s
    rng = np.random.default_rng(5)
    b, Minv = np.array([1e-4, 2e-4, -3e-4]), np.linalg.inv(M_TRUE)
    w = correct_rates(g.data, b, Minv)
    w_mid = 0.5 * (w[:-1] + w[1:]) if output == "rate" else 0.5 * (w + w)
    status = rng.choice(np.array([ACCEPTED, ACCEPTED, ACCEPTED, INIT, -1], np.int8), t_s.size)
    resets = rng.normal(0.0, 1e-5, (t_s.size, 3))
    idx = np.flatnonzero(status >= ACCEPTED)
    f = np.empty_like(w_mid)
    _r.filtered_rate(g.t, w_mid, t_s, idx, resets, status == INIT, f)
    _, cum_ref = _r.moving_average(g.t, f, 1.0)
    data, off = _r.gyro_layout(g)
    cum = np.empty((g.t.size, 3))
    _k.filtered_cumulative(g.t, data, off, b, Minv, t_s, idx, resets, status == INIT, cum)
    np.testing.assert_array_equal(cum, cum_ref)
    _, cum0_ref = _r.moving_average(g.t, w_mid, 1.0)  # no previous pass: the corrected rate itself
    _k.filtered_cumulative(g.t, data, off, b, Minv, t_s, np.empty(0, np.int64), np.empty((0, 3)),
                           np.empty(0, np.bool_), cum)
    np.testing.assert_array_equal(cum, cum0_ref)


@pytest.mark.parametrize("per_interval", [True, False])
def test_shrink_is_the_window_means_and_the_shrink_formula(per_interval):
    rng = np.random.default_rng(11)
    t = np.cumsum(rng.uniform(0.08, 0.12, 4000))
    m = t.size - 1 if per_interval else t.size
    f = rng.normal(0.0, 1e-3, (m, 3))
    f[1500:2500, 1] += 0.02  # a slew on one axis: kept; the noise elsewhere: shrunk
    w, sig = _r.shrink_insignificant(t, f, per_interval=per_interval)
    w1, _ = _r.moving_average(t, f, _r.WINDOW_S, per_interval=per_interval)
    w10, _ = _r.moving_average(t, f, _r.DETECT_S, per_interval=per_interval)
    thr2 = (_r.SHRINK_K * sig) ** 2
    d2 = w10 * w10
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = w1 * np.where(d2 > thr2, 1.0 - thr2 / d2, 0.0)
    np.testing.assert_array_equal(w, ref)
    assert w[2000, 1] > 0.015 and np.mean(w[:1000] == 0.0) > 0.9


def test_one_pass_holds_no_gyro_sized_rate_copies():
    """The traced peak of a pass: its outputs per star sample, the Jacobian rate and the
    cumulative integral it is made from (2 gyro-sized arrays), not the 7 or 8 of before."""
    ds = _data(hold=600.0)
    inp = joint_input(ds)
    noise = sensor_noise(ds, inp.gyro, inp.q_meas)
    cal = BatchCalibrator()
    Ng, Ns = inp.gyro.t.size, inp.t_s.size
    cal._pass(inp, noise, np.zeros(3), inp.C_GS, None)  # compiled, warm
    tracemalloc.start()
    cal._pass(inp, noise, np.zeros(3), inp.C_GS, None)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    outputs = Ns * (4 + 4 + 3 + 3 + 3 + 1) * 8 + Ns
    gyro_sized = Ng * 3 * 8
    assert peak < outputs + 2.3 * gyro_sized, (peak, outputs, gyro_sized)


def test_progress_is_told_per_pass_and_ends_complete():
    seen = []
    calibrate_batch(_data(), progress=lambda done, total: seen.append((done, total)))
    assert seen[-1][0] == seen[-1][1] >= 3  # the screen and at least two Gauss-Newton passes
    assert [d for d, _ in seen[:-1]] == list(range(1, len(seen)))
    assert all(t == d + 1 for d, t in seen[:-1])
