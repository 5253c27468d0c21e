"""The unit EKF's Gauss-Markov bias with one σ per gyro (``meta.json`` ``gyro_bias_instability``: N values).

Oracles: the scalar statement (a list of N equal values is the same model: the same numbers, bit
for bit), the batch on the same data (``unit_batch``: an independent implementation that already
takes a σ per gyro), the simulated truth of a unit whose gyros have different bias instabilities
(the scenario's per-gyro ``bias_instability_deg_per_h``), and the channel a changed σ belongs to
(only that channel's ``M`` σ responds, as in the batch). Tolerances in the estimator's σ.
"""

import dataclasses
import tomllib
from importlib import resources

import numpy as np
import pytest

import orbcal
from orbcal.calibration.joint.batch import calibrate_batch
from orbcal.calibration.joint.unit_ekf import calibrate_unit_ekf
from orbcal.errors import DatasetError
from orbcal.scenario.loader import scenario_from_dict

KEY = "gyro_bias_instability"
DURATION_S = 1200.0  # the holds and the turns about x (gyro 3 fails at 2160 s, after this span)
BI_PER_GYRO = [0.5, 0.5, 1.5, 0.5]  # deg/h: gyro 3 (index 2) wanders 3x the others


def _params(r):
    return np.concatenate([r.bias_G, r.M.ravel()])


def _sigma(r):
    return np.sqrt(np.diag(r.covariance))


def _stating(ds, value):
    return dataclasses.replace(ds, meta={**ds.meta, KEY: value})


@pytest.fixture(scope="module")
def redundant():
    """The built-in ``redundant`` scenario (four gyros, two heads, one σ for every gyro), 1200 s."""
    return orbcal.simulate(orbcal.load_scenario("redundant"), seed=1, duration=DURATION_S)


@pytest.fixture(scope="module")
def per_gyro():
    """``redundant`` with gyro 3's bias instability 3x the others' (simulated so; ``meta.json`` states N values)."""
    d = tomllib.loads((resources.files("orbcal.scenario") / "builtin" / "redundant.toml").read_bytes().decode())
    d["gyro"]["bias_instability_deg_per_h"] = BI_PER_GYRO
    return orbcal.simulate(scenario_from_dict(d), seed=1, duration=DURATION_S)


@pytest.mark.parametrize("latency", [False, True])
def test_n_equal_values_give_the_scalar_numbers_bit_for_bit(redundant, latency):
    s = redundant.meta[KEY]
    assert np.ndim(s) == 0 and s > 0  # the built-in scenario states one number
    a = calibrate_unit_ekf(redundant, estimate_latency=latency)
    b = calibrate_unit_ekf(_stating(redundant, [s] * 4), estimate_latency=latency)
    for x, y in ((a.bias_G, b.bias_G), (a.M, b.M), (a.covariance, b.covariance),
                 (a.diagnostics["bias_end_G"], b.diagnostics["bias_end_G"])):
        assert np.array_equal(x, y)
    if latency:
        assert (a.star_latency_s, a.star_latency_s_sigma) == (b.star_latency_s, b.star_latency_s_sigma)
    assert b.diagnostics["noise"][KEY] == s  # one number when it is every gyro's (the triad's form)


def test_different_values_against_the_batch_and_the_truth(per_gyro):
    ds = per_gyro
    stated = np.asarray(ds.meta[KEY], float)
    np.testing.assert_allclose(stated / stated[0], [1.0, 1.0, 3.0, 1.0], rtol=1e-12)
    r, rb = calibrate_unit_ekf(ds), calibrate_batch(ds)
    assert r.diagnostics["noise"][KEY] == stated.tolist()
    assert r.diagnostics["noise"]["source"][KEY] == "spec"
    sig = _sigma(r)
    d = (_params(r) - _params(rb)) / sig
    assert np.all(np.abs(d) < 0.5), d  # measured: max 0.18
    T = ds.truth
    z = (_params(r) - np.concatenate([T.gyro_bias, T.gyro_matrix.ravel()])) / sig
    assert np.all(np.abs(z) < 3.0), z  # measured: max 1.33


@pytest.mark.parametrize("channel", [2, 0])
def test_a_larger_sigma_of_one_gyro_reaches_that_channel_only(redundant, channel):
    """3σ stated on one channel of ``redundant`` (its stated RRW the equivalent of σ: that channel's
    walk goes to 0, the Gauss-Markov term takes it all): that channel's σ of ``M[c, 0]`` (the turns
    about x) grows (EKF 1.67x, batch 1.47x), the other channels' hardly (EKF < 1e-4, batch 6 %); the
    same channel is the batch's largest response. An index slip (another channel's σ², one σ² for
    all) fails it."""
    per_gyro = redundant
    s = float(redundant.meta[KEY])
    one = [s] * 4
    one[channel] = 3.0 * s
    col = 4 + 3 * np.arange(4)  # M[c, 0]
    ratio, ratio_b = [], []
    for fit, out in ((calibrate_unit_ekf, ratio), (calibrate_batch, ratio_b)):
        base, big = fit(_stating(per_gyro, [s] * 4)), fit(_stating(per_gyro, one))
        out.append((_sigma(big) / _sigma(base))[col])
    ratio, ratio_b = ratio[0], ratio_b[0]
    others = np.arange(4) != channel
    assert ratio[channel] > 1.4, ratio
    assert np.all(np.abs(ratio[others] - 1.0) < 0.02), ratio
    assert int(np.argmax(ratio_b)) == channel and ratio_b[channel] > 1.3, ratio_b
    assert abs(ratio[channel] / ratio_b[channel] - 1.0) < 0.25, (ratio, ratio_b)


def test_a_gyro_without_gauss_markov_term_beside_others_with_it(per_gyro):
    s = float(np.asarray(per_gyro.meta[KEY])[0])
    ds = _stating(per_gyro, [s, s, 0.0, s])
    r, rb = calibrate_unit_ekf(ds), calibrate_batch(ds)
    d = (_params(r) - _params(rb)) / _sigma(r)
    assert np.all(np.abs(d) < 0.5), d  # measured: max 0.18
    noise = r.diagnostics["noise"]
    assert noise[KEY] == [s, s, 0.0, s]  # N values when they differ
    assert noise["gyro_rrw"][2] > 0.0  # the stated RRW walks whole where no Gauss-Markov term takes a part


WRONG = {  # a wrong shape of each key: (key, value from the scalar σ)
    "3 values": (KEY, lambda s: [s] * 3), "5 values": (KEY, lambda s: [s] * 5),
    "a matrix": (KEY, lambda s: [[s] * 4]), "a word": (KEY, lambda s: "large"),
    "tau a list": ("gyro_bias_instability_tau_s", lambda s: [300.0]),
    "tau a word": ("gyro_bias_instability_tau_s", lambda s: "long"),
}


@pytest.mark.parametrize("case", list(WRONG))
def test_a_wrong_shape_is_a_one_line_dataset_error_naming_the_key(redundant, case):
    key, value = WRONG[case]
    ds = dataclasses.replace(redundant, meta={**redundant.meta, key: value(redundant.meta[KEY])})
    for run in (calibrate_unit_ekf, lambda d: orbcal.calibrate(d, method="ekf"), calibrate_batch):
        with pytest.raises(DatasetError, match=f"meta.json: {key} must be one number") as err:
            run(ds)
        assert "\n" not in str(err.value)


@pytest.mark.parametrize("key", ["gyro_arw", "gyro_rrw"])
@pytest.mark.parametrize("n", [3, 5])
def test_a_wrong_count_of_per_gyro_noise_levels_is_a_one_line_dataset_error(redundant, key, n):
    """Through the Python API (the file reader checks the count itself): the batch and the EKF both say which key."""
    spec = dataclasses.replace(redundant.spec, **{key: np.full(n, 1e-6)})
    ds = dataclasses.replace(redundant, spec=spec)
    for run in (calibrate_unit_ekf, calibrate_batch):
        with pytest.raises(DatasetError, match=f"{key} must be one number or a list of 4") as err:
            run(ds)
        assert "\n" not in str(err.value)
