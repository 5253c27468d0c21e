"""Zero drift: the observer's steady-state average and the accumulated attitude error."""

import numpy as np
import pytest
from _paper_scenarios import B_G, paper_dataset

from orbcal.calibration.paper import prepare, zero_drift_accumulated, zero_drift_observer
from orbcal.guidance.segments import Manoeuvre
from orbcal.units import DEG


@pytest.fixture(scope="module")
def clean():
    ds = paper_dataset(0, noise=False)
    return ds, prepare(ds)


@pytest.mark.parametrize("output", ["rate", "increment"])
def test_observer_average_is_the_bias_without_noise(output):
    ds = paper_dataset(0, noise=False, output=output)
    r = zero_drift_observer(ds)
    assert r.method == "observer"
    assert np.max(np.abs(r.bias_G - B_G)) < 1e-9
    # M is not estimated: nominal with a large σ, and said so
    assert np.allclose(r.M, ds.C_GS) and np.all(r.M_sigma > 0.05)
    assert any("zero drift only" in w for w in r.warnings)


def test_steady_windows_follow_the_documented_rule(clean):
    ds, prep = clean
    r = zero_drift_observer(ds, prep=prep, settling_time_s=30.0)
    win = r.diagnostics["steady_windows"]
    # truth: the turns of the scenario end at 600 + 370 + k·670 s; no window may start
    # earlier than 2 settling times after a turn ends, nor contain a turn
    ends = 600.0 + 370.0 + 670.0 * np.arange(6)
    starts = ends - 370.0
    for a, b in win:
        assert a >= 60.0 - 1e-9
        assert not np.any((starts < b) & (ends > a))
        before = ends[ends <= a]
        assert len(before) == 0 or a - before[-1] >= 60.0 - 5.0  # MA flags motion ~4 s late at most
    assert r.diagnostics["steady_window"] == (win[0, 0], win[-1, 1])
    t, b_hat = r.diagnostics["bias_history"]["t"], r.diagnostics["bias_history"]["b_hat"]
    assert b_hat.shape == (len(t), 3) and np.all(np.diff(t) > 0)


def test_observer_sigma_is_near_the_white_noise_limit():
    ds = paper_dataset(3)
    r = zero_drift_observer(ds)
    T = r.diagnostics["steady_duration_s"]
    limit = ds.spec.gyro_arw / np.sqrt(T)
    assert np.all(r.bias_sigma >= limit * (1 - 1e-9)) and np.all(r.bias_sigma < 1.5 * limit)
    assert np.all(np.abs(r.bias_G - B_G) < 3 * r.bias_sigma)


def test_observer_background_mode_warns_without_rest():
    man = [Manoeuvre("rotate", axis_B=(0, 0, 1), angle=40 * np.pi, rate_max=0.5 * DEG, accel=0.05 * DEG)]
    ds = paper_dataset(1, noise=False, manoeuvres=man)
    r = zero_drift_observer(ds)
    assert r.diagnostics["steady_mode"] == "background"
    assert any("no rest" in w for w in r.warnings)


def test_accumulated_is_exact_without_noise(clean):
    ds, prep = clean
    r = zero_drift_accumulated(ds, prep=prep)
    assert r.method == "accumulated"
    assert np.max(np.abs(r.bias_G - B_G)) < 1e-12
    assert len(r.diagnostics["intervals"]) == 7


def test_accumulated_user_intervals_and_motion_warning(clean):
    ds, prep = clean
    r = zero_drift_accumulated(ds, intervals=[(100.0, 500.0), (1800.0, 1950.0)], prep=prep)
    assert [iv["t_start"] for iv in r.diagnostics["intervals"]] == [100.0, 1800.0]
    assert any("contains motion" in w for w in r.warnings)
    r = zero_drift_accumulated(ds, intervals=[(100.0, 500.0)], prep=prep)
    assert np.max(np.abs(r.bias_G - B_G)) < 1e-12
    r = zero_drift_accumulated(ds, intervals=[(100.0, 120.0)], prep=prep)
    assert np.all(r.bias_sigma > 1e-3) and any("not determined" in w for w in r.warnings)


@pytest.mark.parametrize("seed", [11, 12])
def test_accumulated_with_noise_is_within_its_sigma(seed):
    ds = paper_dataset(seed)
    r = zero_drift_accumulated(ds)
    assert np.all(np.abs(r.bias_G - B_G) < 3 * r.bias_sigma)
    assert np.all(r.bias_sigma < 1.2e-6)
