"""Star samples a hair outside the gyro record (time tags from different clocks and rounding).

Within ``GYRO_EDGE_TOL_S`` (1 µs) of either end a star sample is inside the record: every pass
kernel uses it (the triad batch, the unit batch, the triad EKF, the unit EKF), and the reader does
not count it; beyond the tolerance it is counted in the reader's warning and not used. Oracles:
the same dataset with that sample moved exactly onto the end gyro time (the estimates agree to
1e-6 σ: 1 ns of extrapolated rotation is ~1e-11 rad against 2e-5 rad of star noise), and the
dataset without that sample (a sample beyond the tolerance leaves the estimates bit-identical to
it, and the count of used samples one below).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

import orbcal
from orbcal.calibration.joint import steps
from orbcal.calibration.joint.batch import calibrate_batch
from orbcal.calibration.joint.status import ACCEPTED, INIT, UNUSED
from orbcal.calibration.run import METHODS
from orbcal.telemetry import _streams
from orbcal.telemetry.dataset import Dataset

sys.path.insert(0, str(Path(__file__).parent))
from _unit_data import cone, perturb, sequence, unit_dataset  # noqa: E402

METHOD = {"batch": calibrate_batch, "ekf": METHODS["ekf"]}  # ekf: the triad's or the unit's, as the CLI runs it


@pytest.fixture(scope="module")
def bases():
    """A triad (the paper scenario, 300 s: rate random walk and a Gauss-Markov bias, 21 states)
    and a four-gyro unit (kinematic, 410 s), each with star samples exactly at both gyro ends."""
    paper = orbcal.simulate(orbcal.load_scenario("paper"), seed=0, duration=300)
    rng = np.random.default_rng(3)
    H = cone(4)
    unit = unit_dataset(3, H, perturb(H, rng), rng.normal(0, 1e-4, 4),
                        manoeuvres=sequence(angle=2.0, rate=0.05, accel=0.01, hold=20.0))
    for ds in (paper, unit):
        assert ds.star.t[0] == ds.gyro.t[0] and ds.star.t[-1] == ds.gyro.t[-1]
    return {"triad": paper, "unit": unit}


def _rebuilt(ds, k, t=None):
    """``ds`` through the reader's checks (``Dataset.from_arrays``), star sample ``k`` at time
    ``t`` (s), or without it (``t`` None)."""
    ts, q = ds.star.t.copy(), ds.star.q_IS
    if t is None:
        keep = np.arange(ts.size) != (k % ts.size)
        ts, q = ts[keep], q[keep]
    else:
        ts[k] = t
    return Dataset.from_arrays(ds.gyro.t, ts, q, omega_G=ds.gyro.omega_G, meta=ds.meta)


def _outside(ds):
    return [w for w in ds.warnings if "outside the gyro record" in w]


def _params(r):
    return np.concatenate([np.ravel(r.bias_G), np.ravel(r.M)]), np.sqrt(np.diag(r.covariance))


def test_one_tolerance_for_the_reader_and_the_kernels():
    assert steps.GYRO_EDGE_TOL_S is _streams.GYRO_EDGE_TOL_S
    assert _streams.GYRO_EDGE_TOL_S == 1e-6
    t_g = np.array([10.0, 10.1, 10.2])
    for d, inside in ((0.0, True), (1e-9, True), (0.9e-6, True), (1.1e-6, False), (1e-3, False)):
        assert bool(steps.after_record(t_g, 10.2 + d)) is not inside
        assert bool(steps.before_record(t_g, 10.0 - d)) is not inside
        t_s = np.array([10.0 - d, 10.05, 10.2 + d])
        n_out = 0 if inside else 2
        assert bool(_streams.outside_gyro_record(t_g, t_s, "star")) is not inside
        if n_out:
            assert f"{n_out} samples outside the gyro record (1 before" in _streams.outside_gyro_record(t_g, t_s,
                                                                                                      "star")[0]
    # the propagation step: the next gyro time inside the record, the target in the last interval
    assert steps.step_end(t_g, 0, 10.15) == 10.1 and steps.step_end(t_g, 0, 10.05) == 10.05
    assert steps.step_end(t_g, 1, 10.2 + 1e-9) == 10.2 + 1e-9


@pytest.mark.parametrize("unit", ["triad", "unit"])
@pytest.mark.parametrize("method", ["batch", "ekf"])
@pytest.mark.parametrize("end", ["last", "first"])
def test_a_sample_within_1us_outside_is_used_beyond_it_is_not(bases, unit, method, end):
    ds = bases[unit]
    k, t_end, sign = (-1, ds.gyro.t[-1], 1.0) if end == "last" else (0, ds.gyro.t[0], -1.0)
    on, near, far, without = (_rebuilt(ds, k, t_end), _rebuilt(ds, k, t_end + sign * 1e-9),
                              _rebuilt(ds, k, t_end + sign * 1e-3), _rebuilt(ds, k))
    assert near.star.t[k] != t_end and abs(near.star.t[k] - t_end) < 2e-9
    # the reader: within the tolerance nothing is said, beyond it the sample is counted
    assert _outside(on) == [] and _outside(near) == [] and _outside(without) == []
    before, after = (0, 1) if end == "last" else (1, 0)
    assert len(_outside(far)) == 1 and f"1 sample outside the gyro record ({before} before" in _outside(far)[0]
    assert f", {after} after" in _outside(far)[0]
    r_on, r_near, r_far, r_without = (METHOD[method](d) for d in (on, near, far, without))
    used = [r.diagnostics["used_star_samples"] for r in (r_on, r_near, r_far, r_without)]
    assert used[0] == used[1] == used[3] + 1 and used[2] == used[3], used  # the near sample is used, the far not
    if "star_status" in r_near.diagnostics:  # the triad batch does not report the samples' status
        first_status = INIT if end == "first" else ACCEPTED
        assert r_near.diagnostics["star_status"][k] == r_on.diagnostics["star_status"][k] == first_status
        assert r_far.diagnostics["star_status"][k] == UNUSED
    p_on, s_on = _params(r_on)
    p_near, s_near = _params(r_near)
    p_far, _ = _params(r_far)
    p_without, s_without = _params(r_without)
    assert np.max(np.abs(p_near - p_on) / s_on) < 1e-6
    assert np.max(np.abs(s_near / s_on - 1.0)) < 1e-6
    # the sample matters far more than that (it is really used): dropping it moves the estimate
    assert np.max(np.abs(p_on - p_without) / s_on) > 1e-4
    # beyond the tolerance: as if the sample were not there, bit for bit
    assert np.array_equal(p_far, p_without) and np.array_equal(r_far.covariance, r_without.covariance)
