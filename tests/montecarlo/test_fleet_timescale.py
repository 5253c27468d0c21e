"""calibrate_many's ``epoch_utc``: each dataset's epoch read on its meta.json ``time_system``.

The oracle is the published offsets, written out here: TAI − UTC = 37 s since 2017-01-01
(36 s from 2015-07-01, 35 s from 2012-07-01, 34 s from 2009-01-01), GPS = TAI − 19 s,
TT = TAI + 32.184 s.
"""

import json
from datetime import UTC, datetime, timedelta

import pyarrow.parquet as pq
import pytest

from orbcal.montecarlo import calibrate_many
from orbcal.montecarlo.fleet import _epoch_utc
from orbcal.scenario import build_params, load_scenario
from orbcal.sim.output import write_simulation
from orbcal.sim.simulator import simulate

US = timedelta(microseconds=1)
TT_MINUS_TAI = timedelta(seconds=32.184)
GPS_MINUS_TAI = timedelta(seconds=-19)


def _naive(text: str) -> datetime:
    return datetime.fromisoformat(text).replace(tzinfo=UTC)


def _tag(t: datetime) -> str:
    return t.replace(tzinfo=None).isoformat(timespec="microseconds")


def _on_scales(utc: datetime, tai_minus_utc_s: float) -> dict:
    """The instant ``utc`` written on each scale by the published offsets."""
    tai = utc + timedelta(seconds=tai_minus_utc_s)
    return {"UTC": _tag(utc), "TAI": _tag(tai), "GPS": _tag(tai + GPS_MINUS_TAI), "TT": _tag(tai + TT_MINUS_TAI)}


@pytest.mark.parametrize("utc, dat", [
    (datetime(2024, 3, 1, 12, 0, 0, tzinfo=UTC), 37.0),
    (datetime(2024, 6, 1, 0, 0, 10, 123456, tzinfo=UTC), 37.0),
    (datetime(2024, 1, 1, 0, 0, 5, tzinfo=UTC), 37.0),
    (datetime(2023, 12, 31, 23, 59, 45, 500000, tzinfo=UTC), 37.0),  # TAI, GPS, TT already in 2024
    (datetime(2016, 12, 31, 23, 59, 30, tzinfo=UTC), 36.0),  # before the leap second; TAI tags of 2017
    (datetime(2017, 1, 1, 0, 0, 0, 250000, tzinfo=UTC), 37.0),  # just after it
    (datetime(2012, 3, 14, 15, 9, 26, 535897, tzinfo=UTC), 34.0),
    (datetime(2013, 3, 14, 15, 9, 26, 535897, tzinfo=UTC), 35.0),
])
def test_one_instant_on_every_scale_gives_one_utc_instant(utc, dat):
    for scale, text in _on_scales(utc, dat).items():
        got = _epoch_utc(text, scale)
        assert got is not None and got.tzinfo is not None, (scale, text)
        assert abs(got - utc) <= US, (scale, text, got, utc)


def test_scale_names_and_offsets_as_meta_json_may_write_them():
    utc = datetime(2024, 3, 5, 6, 30, tzinfo=UTC)
    assert _epoch_utc("2024-03-05T06:30:00Z", None) == utc  # no time_system: UTC
    assert _epoch_utc("2024-03-05T06:30:00Z", "UTC") == utc
    assert _epoch_utc("2024-03-05T08:30:00+02:00", "UTC") == utc
    assert _epoch_utc("2024-03-05T06:30:37", "tai") == utc
    assert abs(_epoch_utc("2024-03-05T06:31:09.184", " TT ") - utc) <= US
    assert _epoch_utc("2024-03-05T06:30:18", "GPS") == utc


def test_no_epoch_or_one_that_does_not_read_is_none():
    for epoch, scale in [(None, "UTC"), ("", "TAI"), ("not a date", "GPS"), ("2024-13-01T00:00:00", "TT"),
                         ("2024-03-01T00:00:00", "TCB"), ("1950-01-01T00:00:00", "UTC")]:
        assert _epoch_utc(epoch, scale) is None, (epoch, scale)


def test_an_instant_inside_a_leap_second_is_the_last_microsecond_before_it():
    # TAI 2017-01-01T00:00:36.5 is UTC 2016-12-31T23:59:60.5 (TAI − UTC = 36 s until the leap second ends)
    got = _epoch_utc("2017-01-01T00:00:36.5", "TAI")
    assert got == datetime(2016, 12, 31, 23, 59, 59, 999999, tzinfo=UTC)
    assert _epoch_utc("2017-01-01T00:00:37", "TAI") == datetime(2017, 1, 1, tzinfo=UTC)
    assert _epoch_utc("2017-01-01T00:00:35.5", "TAI") == datetime(2016, 12, 31, 23, 59, 59, 500000, tzinfo=UTC)


# Four passes whose epochs, read naively as UTC, come in the reverse of their true order.
BASE = datetime(2024, 6, 1, tzinfo=UTC)
FLEET = {  # name: (epoch as meta.json writes it, time_system, true UTC by the published offsets)
    "pass_utc": ("2024-06-01T00:00:30", "UTC", BASE + timedelta(seconds=30)),
    "pass_gps": ("2024-06-01T00:00:40", "GPS", BASE + timedelta(seconds=40 - 18)),
    "pass_tai": ("2024-06-01T00:00:50", "TAI", BASE + timedelta(seconds=50 - 37)),
    "pass_tt": ("2024-06-01T00:01:05", "TT", BASE + timedelta(seconds=65 - 37 - 32.184)),
}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory, scenario_path):
    root = tmp_path_factory.mktemp("fleet_ts")
    sim = simulate(build_params(load_scenario(scenario_path)), seed=3, duration=120.0)
    paths = []
    for name, (epoch, scale, _) in FLEET.items():
        d = write_simulation(sim, root / name)
        meta = json.loads((d / "meta.json").read_text())
        meta["epoch"], meta["time_system"] = epoch, scale
        (d / "meta.json").write_text(json.dumps(meta))
        paths.append(d)
    return paths


def test_a_fleet_of_mixed_time_systems_is_in_the_order_of_the_true_instants(fleet, tmp_path):
    naive = sorted(FLEET, key=lambda n: _naive(FLEET[n][0]))
    true = sorted(FLEET, key=lambda n: FLEET[n][2])
    assert naive == ["pass_utc", "pass_gps", "pass_tai", "pass_tt"] and true == naive[::-1]  # the case is one

    res = calibrate_many(fleet, tmp_path / "out", workers=1, method="batch")
    assert res.failed == []
    t = pq.read_table(tmp_path / "out" / "trend.parquet")
    names = t.column("dataset").to_pylist()
    assert names == true
    assert t.column("epoch").to_pylist() == [FLEET[n][0] for n in names]  # as written
    for n, got in zip(names, t.column("epoch_utc").to_pylist(), strict=True):
        assert got.tzinfo is not None and abs(got - FLEET[n][2]) <= US, (n, got)
