"""The tables: numbers in the stated units, z flagged past 3σ, what is not determined said so."""

import numpy as np
import pytest

from orbcal.report.tables import (
    Cell,
    Table,
    closed_loop_table,
    data_table,
    fmt_pm,
    parameter_tables,
    scenario_table,
    sensor_table,
    warnings_list,
)
from orbcal.telemetry.dataset import Dataset, GyroStream, SensorSpec, StarStream

from .test_extract import _result, _truth

DEG_PER_H_RAD_S = 4.84813681109536e-6
ARCSEC_RAD = 4.84813681109536e-6


@pytest.mark.parametrize(("value", "sigma", "text"), [
    (20.3568, 0.152, "20.36 ± 0.15"),
    (1234.6, 98.0, "1235 ± 98"),
    (-5022.4, 121.0, "-5022 ± 121"),
    (3.14159e-4, 2.2e-6, "0.0003142 ± 0.0000022"),
    (1.5, 0.0, "1.5"),
    (1.5, float("nan"), "1.5"),
])
def test_fmt_pm(value, sigma, text):
    assert fmt_pm(value, sigma) == text


def _cells(table):
    return [[c if isinstance(c, Cell) else Cell(str(c)) for c in r] for r in table.rows]


def test_parameter_tables_units_z_and_flags():
    off = _result("off", b=(1e-4 + 5e-6, 2e-4, -1.5e-4))  # b_x 5σ off, σ 1e-6 rad/s
    nd = _result("obs", sig_E=0.1)  # E not determined
    bias, scale, mis = parameter_tables({"off": off, "obs": nd}, _truth(), headline_method="off")
    rows = _cells(bias)
    assert rows[0][0].text == "truth"
    assert rows[0][1].text == f"{1e-4 / DEG_PER_H_RAD_S:.6g}"  # 20.6265 °/h
    assert rows[1][0].text == "off (headline)"
    bx = rows[1][1]
    assert bx.text == fmt_pm((1e-4 + 5e-6) / DEG_PER_H_RAD_S, 1e-6 / DEG_PER_H_RAD_S)
    assert bx.cls == "bad" and "z = +5.00" in bx.lines
    assert rows[1][2].cls == "ok" and "z = +0.00" in rows[1][2].lines
    assert any("rad/s" in s for s in bx.lines)
    srows = _cells(scale)
    assert srows[0][1].text == "-5000"  # δK_x = -0.005 in ppm
    assert srows[1][1].text == "-5000 ± 100"
    assert len(srows) == 2 and "Not estimated by: obs." in scale.note  # obs: no δK row
    assert [r[0].text for r in _cells(bias)] == ["truth", "off (headline)", "obs"]
    mrows = _cells(mis)
    assert mis.columns[1] == "δΨ_xy (arcsec)"
    assert mrows[0][1].text == f"{2.5e-3 / ARCSEC_RAD:.6g}"


def test_parameter_tables_mark_one_undetermined_element():
    r = _result("sf")
    r.covariance[11, 11] = 0.1**2  # E_zz, i.e. δK_z, not determined (identity C_GS)
    srows = _cells(parameter_tables({"sf": r, "batch": _result("batch")}, _truth(), headline_method="batch")[1])
    assert [x[0].text for x in srows] == ["truth", "batch (headline)", "sf"]
    assert srows[2][3].cls == "nd" and srows[2][3].text == "not determined"
    assert srows[2][1].text == "-5000 ± 100"


def test_parameter_tables_without_truth_have_no_z():
    (bias, _, _) = parameter_tables({"m": _result()}, None)
    rows = _cells(bias)
    assert rows[0][0].text == "m"
    assert not any(s.startswith("z =") for c in rows[0][1:] for s in c.lines)
    assert "no truth" in bias.note


def test_closed_loop_table_in_arcsec():
    cl = {"uncompensated": {"pointing_error_rms_rad": 1e-3, "pointing_error_max_rad": 2e-3,
                            "rate_error_rms_rad_s": 5e-5, "settling_time_s": 12.0},
          "compensated": {"pointing_error_rms_rad": 5e-5, "pointing_error_max_rad": 1e-4,
                          "rate_error_rms_rad_s": 1e-5, "settling_time_s": 3.0},
          "improvement": {"pointing": 20.0, "rate": 5.0}, "calibration_method": "batch", "seed": 3}
    t = closed_loop_table(cl)
    rows = _cells(t)
    assert rows[0][0].text.startswith("pointing error RMS")
    assert rows[0][1].text == f"{1e-3 / ARCSEC_RAD:.4g}" and rows[0][3].text == "20.0 ×"
    assert rows[2][2].text == f"{1e-5 / ARCSEC_RAD:.4g}" and rows[2][3].text == "5.0 ×"
    assert rows[3][1].text == "12"
    assert "batch" in t.note and "seed 3" in t.note
    assert "20.0 ×" in t.to_text()


def _dataset(**kw):
    t = np.arange(0.0, 100.0, 0.1)
    q = np.tile([1.0, 0, 0, 0], (200, 1))
    return Dataset(gyro=GyroStream(t=t, omega_G=np.zeros((t.size, 3))), star=StarStream(t=np.arange(200) * 0.5, q_IS=q),
                   rejected_star_samples=4, warnings=("5 rows marked invalid",), source="some/folder", **kw)


def test_sensor_data_and_warnings():
    ds = _dataset(spec=SensorSpec(gyro_arw=4.3633231299858234e-05, star_sigma=np.array([2.4240684e-05] * 2
                                                                                          + [1.9392547e-04])))
    rows = {r[0].text: r[1] for r in _cells(sensor_table(ds))}
    assert rows["gyro sample rate (median)"].text == "10 Hz"
    assert rows["gyro angle random walk"].text == "0.15 °/√h"
    assert rows["gyro rate random walk"].cls == "nd"
    assert rows["star-tracker noise 1σ (x, y, boresight z)"].text == "5, 5, 40 arcsec"
    r = _result("paper", diag={"rejected_star_samples": 3})
    r.warnings.append("scale_factor: no turn about gyro axis z")
    r2 = _result("obs")
    r2.warnings.append("scale_factor: no turn about gyro axis z")
    drows = {a.text: b.text for a, b in _cells(data_table(ds, {"paper": r}))}
    assert drows["star samples rejected by the reader"] == "4"
    assert drows["star samples rejected as outliers by paper"] == "3"
    assert drows["gyro samples (used)"] == "1000"
    w = warnings_list(ds, {"paper": r, "obs": r2})
    assert w == [("5 rows marked invalid", ["dataset"]), ("scale_factor: no turn about gyro axis z", ["paper", "obs"])]
    no_spec = {r[0].text: r[1] for r in _cells(sensor_table(_dataset()))}
    assert "estimated from the data" in no_spec["gyro angle random walk"].text


def test_scenario_table_flattens(paper_run):
    params = paper_run[0]
    rows = {r[0].text: r[1] for r in _cells(scenario_table(params.scenario))}
    assert rows["gyro.rate_hz"].text == "10"
    assert rows["manoeuvres"].text == "8 item(s)" and "+360 about x" in rows["manoeuvres"].lines
    assert rows["star_tracker.noise_cross_arcsec"].text == "5"


def test_table_html_escapes():
    t = Table("a <b>", ["x", "y"], [[Cell("<script>"), Cell("1 & 2", ("<i>",), "bad")]])
    h = t.to_html()
    assert "<script>" not in h and "&lt;script&gt;" in h and "1 &amp; 2" in h and 'class="bad"' in h
