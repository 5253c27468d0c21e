"""``orbcal filter`` on a unit of N gyros and several tracker heads (it raised on N×3 calibrations).

The gyro is corrected with the unit's least-squares rate of the channels present (the failed gyro
simply drops out), each head's samples go through that head's mounting with the calibration's
relative alignment, and each head has its own noise. Oracles: the simulated truth (the attitude
error, once the reference head's mounting error is taken off, inside its σ), every sample of
both heads accepted (through the reference head's mounting the second head is 90° off), and the
same dataset filtered with the nominal unit (no calibration).
"""

import dataclasses

import numpy as np
import pytest

import orbcal
from orbcal.attitude.quaternion import qconj, qmul, quat_log
from orbcal.errors import DatasetError
from orbcal.estimation.onboard import filter_dataset


@pytest.fixture(scope="module")
def redundant():
    return orbcal.simulate(orbcal.load_scenario("redundant"), seed=2, duration=2400.0)  # gyro 2 fails at 2160 s


def _attitude_error(ds, res):
    """The filter's attitude error against the truth (rad, B), the reference head's mounting error
    (unobservable from the gyro and the trackers) taken off: (n, 3), and the filter's σ (n, 3)."""
    T = ds.truth
    t = res["t"]
    i = np.clip(np.searchsorted(T.t, t), 0, T.t.size - 1)
    m = np.abs(T.t[i] - t) < 1e-9
    # the filter's q_IB = q_IS ⊗ conj(q_BS) = q_IB,true ⊗ q_BS,actual ⊗ conj(q_BS): that offset taken off
    q_off = qmul(ds.q_BS, qconj(T.q_BS_actual))
    e = quat_log(qmul(qmul(qconj(T.q_IB[i[m]]), res["q_IB"][m]), q_off))
    return e, res["sigma_theta_B"][m], t[m]


def test_a_unit_with_two_heads_and_a_failed_gyro_is_filtered(redundant):
    cal = orbcal.calibrate(redundant, estimate_latency=True)
    res = filter_dataset(redundant, cal)
    assert res["rejected_star_samples"] == 0  # both heads' samples, each through its own mounting
    assert sorted(res["star_sigma_heads"]) == [1, 2]
    assert res["t"][-1] > 2160.0 + 200.0  # on through the failure of gyro 2, on three gyros
    e, sig, t = _attitude_error(redundant, res)
    late = t > t[0] + 300.0
    rms, s = np.sqrt(np.mean(e[late] ** 2, axis=0)), np.mean(sig[late], axis=0)
    assert np.all(rms < 3.0 * s), (rms, s)  # measured: 15, 26, 25″ against σ 11, 13, 16″ (modes, GM bias)
    assert np.all(rms < 1.5e-4), rms  # tens of arcsec: the trackers are of the 5″/40″ class


def test_the_nominal_unit_without_a_calibration_is_filtered_too(redundant):
    res = filter_dataset(redundant, None)  # the raw gyro: its 0.2-0.5 % scale errors show in the turns
    assert res["t"].size > 0 and np.isfinite(res["q_IB"]).all()
    heads = redundant.star.head_ids()
    for h in (1, 2):  # both heads' samples are used
        assert np.sum(res["accepted"] & (heads == h)) > 0.5 * np.sum(heads == h)


def test_a_calibration_of_another_shape_is_a_one_line_dataset_error(redundant):
    cal = orbcal.calibrate(redundant)
    wrong = dataclasses.replace(cal, M=cal.M[:3], bias_G=cal.bias_G[:3])
    with pytest.raises(DatasetError, match="do not fit the dataset's 4 gyro channels") as err:
        filter_dataset(redundant, wrong)
    assert "\n" not in str(err.value)


def test_rows_whose_live_gyros_give_no_rate_are_left_out_and_counted(redundant):
    """Gyros 1 and 3 (the opposite pair) also dead from 1500 s: gyros 2 and 4 span no three axes."""
    g = redundant.gyro
    w = np.array(g.omega_G, float)
    w[g.t >= 1500.0, 0] = np.nan
    w[g.t >= 1500.0, 2] = np.nan
    ds = dataclasses.replace(redundant, gyro=dataclasses.replace(g, omega_G=w))
    res = filter_dataset(ds, None)
    assert res["gyro_rows_without_rate"] == int(np.sum(g.t >= 1500.0))
    assert res["t"][-1] < 1500.0
