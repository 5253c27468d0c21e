"""The figure functions: what they draw is the input in the labelled unit, limits shared."""

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from orbcal.report._plot import decimate, png_bytes
from orbcal.report.figures import (
    Z_CLIP,
    fig_bias_convergence,
    fig_misalignment_convergence,
    fig_normalised_errors,
    fig_scale_factor,
)
from orbcal.report.figures_loop import fig_attitude_error, fig_rate, rate_limits

DEG_PER_H_RAD_S = 4.84813681109536e-6  # 1 °/h in rad/s (π/180/3600), written out as an oracle
ARCSEC_RAD = 4.84813681109536e-6  # 1 arcsec in rad


def _line_values(ax, label):
    return [ln.get_ydata() for ln in ax.get_lines() if ln.get_label() == label]


def test_decimate_keeps_the_envelope_and_the_limit():
    rng = np.random.default_rng(1)
    t = np.arange(100_003) * 0.01
    y = rng.standard_normal(t.size)
    y[54_321] = 50.0  # a spike stride decimation would likely drop
    td, yd = decimate(t, y, max_points=5000)
    assert len(td) <= 5000
    assert np.all(np.diff(td) > 0)
    assert yd.max() == 50.0 and yd.min() == y.min()
    assert td[-1] == t[-1]
    assert np.isin(td, t).all()  # only real samples


def test_decimate_short_series_untouched_and_gaps_kept():
    t = np.arange(10.0)
    y = np.arange(10.0)
    td, yd = decimate(t, y)
    np.testing.assert_array_equal(yd, y)
    y = np.ones(20_000)
    y[7000:7100] = np.nan
    _, yd = decimate(np.arange(20_000.0), y, max_points=1000)
    assert np.isnan(yd).any()


def test_fig_bias_convergence_draws_in_deg_per_h():
    t = np.linspace(0.0, 1000.0, 2001)
    truth = np.array([1e-4, 2e-4, -1.5e-4])
    b_hat = truth * (1 - np.exp(-t / 50.0))[:, None]
    fig = fig_bias_convergence(t, b_hat, steady_windows=[[300.0, 1000.0]], truth_b_G=truth,
                               estimate_b_G=truth, estimate_sigma=np.full(3, 1e-6))
    assert isinstance(fig, Figure)
    axes = fig.get_axes()
    assert len(axes) == 3
    for i, ax in enumerate(axes):
        (y_truth,) = _line_values(ax, "truth")
        np.testing.assert_allclose(y_truth, truth[i] / DEG_PER_H_RAD_S, rtol=1e-12)
        (y_est,) = _line_values(ax, "observer estimate")
        np.testing.assert_allclose(y_est[-1], b_hat[-1, i] / DEG_PER_H_RAD_S, rtol=1e-12)
        assert "°/h" in ax.get_ylabel()
    assert png_bytes(fig)[:8] == b"\x89PNG\r\n\x1a\n"


def test_fig_bias_convergence_rad_s_and_bad_input():
    t = np.linspace(0.0, 10.0, 11)
    fig = fig_bias_convergence(t, np.full((11, 3), 2e-4), unit="rad/s")
    (y,) = _line_values(fig.get_axes()[0], "observer estimate")
    np.testing.assert_allclose(y, 2e-4)
    with pytest.raises(ValueError, match=r"b_hat_G: expected shape \(11, 3\)"):
        fig_bias_convergence(t, np.zeros((11, 2)))
    with pytest.raises(ValueError, match="unit"):
        fig_bias_convergence(t, np.zeros((11, 3)), unit="furlong/fortnight")


def test_fig_scale_factor_points_in_ppm_and_missing_axis_noted():
    t = np.array([100.0, 200.0, 300.0, 400.0])
    est = np.array([-5.0e-3, -5.2e-3, -2.1e-3, -1.9e-3])
    sig = np.full(4, 1.7e-4)
    fig = fig_scale_factor(t, est, sig, [0, 0, 1, 1], final=[-5.1e-3, -2.0e-3, 0.0], final_sigma=[1e-4] * 3,
                           truth=[-5e-3, -2e-3, -4e-3])
    ax_x, ax_y, ax_z = fig.get_axes()
    pts = [ln for ln in ax_x.get_lines() if ln.get_marker() == "o"]
    np.testing.assert_allclose(pts[0].get_ydata(), est[:2] * 1e6)
    (tr,) = _line_values(ax_z, "truth")
    np.testing.assert_allclose(tr, -4000.0)
    assert any("no manoeuvre about gyro axis z" in x.get_text() for x in ax_z.texts)
    with pytest.raises(ValueError, match="equal lengths"):
        fig_scale_factor(t, est[:3], sig, [0, 0, 1, 1])


def test_fig_misalignment_convergence_in_arcsec_zoomed_on_the_end():
    t = np.linspace(0.0, 100.0, 51)
    truth = np.array([[0.0, 2.5e-3, -3e-3], [-2.5e-3, 0.0, -2e-3], [3e-3, 2e-3, 0.0]])
    E = np.tile(truth, (51, 1, 1)) + np.eye(3) * 0.005
    E[:5] += 1.0  # wild early estimates
    fig = fig_misalignment_convergence(t, E, final=truth, final_sigma=np.full((3, 3), 1e-5), truth=truth)
    axes = fig.get_axes()
    assert [a.get_title() for a in axes] == [f"δΨ_{p} (arcsec)" for p in ("xy", "xz", "yx", "yz", "zx", "zy")]
    (tr,) = _line_values(axes[0], "truth")
    np.testing.assert_allclose(tr, 2.5e-3 / ARCSEC_RAD)
    lo, hi = axes[0].get_ylim()
    assert lo < 2.5e-3 / ARCSEC_RAD < hi and hi - lo < 100.0  # the 1 rad early values are off the axes
    with pytest.raises(ValueError, match="E_hist"):
        fig_misalignment_convergence(t, E[:, :2])


def _run(scale, t_hold=60.0):
    t = np.linspace(0.0, 100.0, 1001)
    w_R = np.zeros((t.size, 3))
    w_R[(t > 20) & (t < 50), 1] = 0.01
    w = w_R + scale * np.sin(t)[:, None] * np.array([1.0, 2.0, 3.0])
    return {"t": t, "omega_B": w, "omega_R_B": w_R, "t_hold": t_hold}


def test_fig_rate_shared_limits_cover_both_runs():
    a, b = _run(1e-4), _run(1e-6)
    lim = rate_limits([a, b])
    fa = fig_rate(a["t"], a["omega_B"], a["omega_R_B"], t_hold=60.0, limits=lim)
    fb = fig_rate(b["t"], b["omega_B"], b["omega_R_B"], t_hold=60.0, limits=lim)
    for ax_a, ax_b in zip(fa.get_axes(), fb.get_axes(), strict=True):
        assert ax_a.get_ylim() == ax_b.get_ylim()
        assert ax_a.get_xlim() == ax_b.get_xlim()
    err_max = 3e-4 / ARCSEC_RAD  # the larger run's z error amplitude, arcsec/s
    assert lim["error"][1] >= err_max * 0.99 and lim["error"][1] < err_max * 1.2
    assert lim["rate"][1] >= 0.01 * 180 / np.pi  # the commanded 0.01 rad/s in °/s
    assert fa.get_axes()[2].get_xlim()[0] == 60.0  # the zoomed hold


def test_fig_attitude_error_log_panels():
    t = np.linspace(0.0, 100.0, 101)
    series = {"uncompensated": {"t": t, "pointing_error_rad": np.full(101, 1e-3), "rate_error_rad_s": t * 1e-6},
              "compensated": {"t": t, "pointing_error_rad": np.full(101, 1e-4)}}
    fig = fig_attitude_error(series, t_hold=50.0)
    axes = fig.get_axes()
    assert len(axes) == 2  # no knowledge error given: no panel for it
    assert all(ax.get_yscale() == "log" for ax in axes)
    (u,) = _line_values(axes[0], "uncompensated")
    np.testing.assert_allclose(u, 1e-3 / ARCSEC_RAD)
    png_bytes(fig)


def test_fig_normalised_errors_clips_far_values():
    z = np.array([[0.5, -12.0, np.nan], [1.0, 2.0, 40.0]])
    fig = fig_normalised_errors(z, ["a", "b", "c"], ["m1", "m2"])
    ax = fig.get_axes()[0]
    ys = np.concatenate([ln.get_ydata() for ln in ax.get_lines() if ln.get_marker() in (6, 7)])
    np.testing.assert_allclose(sorted(ys), [-Z_CLIP, Z_CLIP])
    assert sorted(a.get_text() for a in ax.texts) == ["-12", "40"]
    with pytest.raises(ValueError, match="z: expected shape"):
        fig_normalised_errors(z, ["a", "b"], ["m1", "m2"])


def test_no_pyplot_and_agg():
    code = ("import sys, numpy as np; from orbcal.report.figures import fig_bias_convergence;"
            "from orbcal.report._plot import png_bytes;"
            "png_bytes(fig_bias_convergence(np.arange(5.0), np.zeros((5, 3))));"
            "print('matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"
