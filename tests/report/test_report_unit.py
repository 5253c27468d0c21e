"""The report's per-gyro tables for a unit of N gyros (the redundant built-in scenario)."""

import pytest

import orbcal
from orbcal.calibration.run import run_methods
from orbcal.errors import ScenarioError
from orbcal.report.extract import normalised_errors
from orbcal.report.html import write_report
from orbcal.report.tables import parameter_tables


@pytest.fixture(scope="module")
def run():
    try:
        sc = orbcal.load_scenario("redundant")
    except ScenarioError:
        pytest.skip("the redundant built-in scenario is not in this tree")
    # the first 1800 s, with gyro 2 failing inside them (the built-in fails it half-way, later)
    sc = sc.model_copy(update={"gyro": sc.gyro.model_copy(update={"failure_time_s": {2: 1500.0}})})
    ds = orbcal.simulate(sc, seed=2, duration=1800.0)
    return ds, run_methods(ds, ["batch", "paper"], settings={"batch": {"estimate_latency": True}})


def test_per_gyro_tables_with_truth(run):
    ds, results = run
    tabs = parameter_tables(results, ds.truth, headline_method="batch")
    keys = [t.key for t in tabs]
    assert keys[:5] == ["table-unit-bias", "table-unit-scale", "table-unit-axis", "table-unit-alignment",
                        "table-unit-latency"]
    assert "table-misalignment" in keys  # the paper's virtual least-squares triad, without truth
    bias = tabs[0]
    assert bias.columns[1:] == [f"b_{i} (°/h)" for i in range(1, 5)] and bias.rows[0][0].text == "truth"
    assert "virtual triad" in tabs[-1].note
    z, labels, methods = normalised_errors(results, ds.truth)
    assert methods == ["batch"] and "τ" in labels and len(labels) == 4 + 4 + 8 + 3 + 1


def test_the_report_is_written(run, tmp_path):
    ds, results = run
    path = write_report(tmp_path, dataset=ds, results=results, headline_method="batch")
    page = path.read_text()
    assert 'id="table-unit-axis"' in page and "parity: gyro 2 stopped" in page
    assert all((tmp_path / "figures" / f).exists() for f in ("fig8_parity.png", "fig9_head_usage.png"))
