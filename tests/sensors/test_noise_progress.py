"""``orbcal noise`` reports its long phases: ``identify_noise(progress=...)`` opens one
context per phase and source, its ``update(done, total)`` counts up to the total, the numbers
do not depend on it, and the command asks the project's progress bar for them, which says
nothing off a terminal."""

import json
from contextlib import contextmanager

import pytest
from typer.testing import CliRunner

import orbcal.cli.noise as cli_noise
from orbcal.cli.app import app
from orbcal.sensors.noise_dataset import identify_noise, noise_report
from orbcal.sim.simulator import simulate

PHASES = ["gyro: Allan deviation", "gyro: likelihood (τ_c grid, Brent)", "gyro minus star: series",
          "gyro minus star: Allan deviation", "gyro minus star: likelihood (τ_c grid, Brent)"]


@pytest.fixture(scope="module")
def paper_ds():
    from orbcal.scenario import build_params, load_scenario

    return simulate(build_params(load_scenario("paper")), seed=3, duration=900.0).to_dataset()


def _recorder():
    calls = {}

    @contextmanager
    def progress(description):
        assert description not in calls  # each phase once
        calls[description] = []
        yield lambda done, total: calls[description].append((done, total))

    return progress, calls


def test_each_phase_counts_up_to_its_total_and_the_numbers_do_not_change(paper_ds):
    progress, calls = _recorder()
    with_bars = noise_report(identify_noise(paper_ds, progress=progress))
    silent = noise_report(identify_noise(paper_ds))
    assert json.dumps(with_bars, sort_keys=True) == json.dumps(silent, sort_keys=True)
    assert list(calls) == PHASES
    for name, seq in calls.items():
        assert seq, name
        done = [d for d, _ in seq]
        totals = {t for _, t in seq}
        assert len(totals) == 1, name  # the total is known from the start
        (total,) = totals
        assert all(0 <= d <= total for d in done) and done == sorted(done), name
        assert done[-1] == total, name  # the bar ends full
    # the likelihood: the three periodograms, then the four fits' τ_c (grid and Brent)
    ml = calls["gyro: likelihood (τ_c grid, Brent)"]
    assert len(ml) > 3 + 4 * 16


def test_without_star_there_are_the_raw_gyro_phases_only(paper_ds):
    progress, calls = _recorder()
    identify_noise(paper_ds, use_star=False, progress=progress)
    assert list(calls) == PHASES[:2]


def test_cli_asks_for_the_bars_and_shows_none_off_a_terminal(tmp_path, monkeypatch):
    runner = CliRunner()
    data = tmp_path / "ds"
    assert runner.invoke(app, ["simulate", "paper", "--out", str(data), "--duration", "900",
                               "--seed", "3"]).exit_code == 0
    asked = []
    real = cli_noise.progress_bar

    def spy(description, enabled=True):
        asked.append(description)
        return real(description, enabled)

    monkeypatch.setattr(cli_noise, "progress_bar", spy)
    r = runner.invoke(app, ["noise", str(data), "--out", str(tmp_path / "noise")])
    assert r.exit_code == 0, r.output
    assert asked == ["reading ds"] + PHASES
    # no terminal: the helper's bars are silent; the command's own lines are all there is
    assert r.output.startswith("noise from ") and "wrote " in r.output
    assert not any(ch in r.output for ch in "━%\r\x1b")
