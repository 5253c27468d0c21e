"""The calibration report shows the Allan figure of the noise identification it used."""

import json

from orbcal.report.html import NOISE_FIGURE_FILES, write_report
from orbcal.scenario import build_params, load_scenario
from orbcal.sensors.noise_dataset import noise_spec_from_dataset
from orbcal.sim.simulator import simulate


def test_calibrate_report_draws_the_allan_figure_from_noise_json(tmp_path):
    ds = simulate(build_params(load_scenario("paper")), seed=3, duration=900.0).to_dataset()
    spec, doc = noise_spec_from_dataset(ds)
    doc = json.loads(json.dumps(doc, allow_nan=False))  # the figure needs the document only
    allan = doc["sources"][doc["selected"]]["allan"]["x"]
    assert len(allan["gauss_markov_ml_adev"]) == len(allan["tau_s"])
    assert len(allan["ieee_fit"]["tau_s"]) == len(allan["ieee_fit"]["adev"]) > 2
    page = write_report(tmp_path, dataset=ds, results={}, headline_method="batch", noise=doc).read_text()
    png = tmp_path / "figures" / NOISE_FIGURE_FILES["allan"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert '<figure id="allan">' in page and "identified from the data" in page
    assert f"gyro_arw = {spec.gyro_arw:.4g}" in page
    # a later report of a calibration that did not need it leaves no stale figure
    page = write_report(tmp_path, dataset=ds, results={}, headline_method="batch").read_text()
    assert not png.exists() and 'id="allan"' not in page
