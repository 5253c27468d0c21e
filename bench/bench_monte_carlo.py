"""Monte Carlo of the calibration methods on the ``paper`` scenario (issues 3 and 5).

For N seeds: simulate the calibration run, calibrate with the batch estimator and the paper's
methods, and compare with the truth. Prints, per method and parameter group: the RMS error,
the mean reported σ, their ratio (honest σ: near 1), the NEES of the 12 parameters against its
95% chi-square interval, and the batch's advantage over the paper's methods.

usage: python bench/bench_monte_carlo.py [N_SEEDS] [--scenario paper]
"""

import sys
import time

import numpy as np
from scipy.stats import chi2

from orbcal.calibration.run import available_methods, run_methods
from orbcal.scenario import build_params, load_scenario
from orbcal.sim.simulator import simulate


def _params(r):
    """[b (3), δK (3), δΨ off-diagonal (6)] and their σ."""
    off = ~np.eye(3, dtype=bool)
    v = np.concatenate([r.bias_G, r.scale_factor_error, r.misalignment[off]])
    s = np.concatenate([r.bias_sigma, r.scale_factor_error_sigma, r.misalignment_sigma[off]])
    return v, s


def _truth(ds):
    off = ~np.eye(3, dtype=bool)
    tr = ds.truth
    return np.concatenate([tr.gyro_bias, tr.scale_factor_error, np.asarray(tr.misalignment)[off]])


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    n = int(args[0]) if args else 50
    scen = sys.argv[sys.argv.index("--scenario") + 1] if "--scenario" in sys.argv else "paper"
    params = build_params(load_scenario(scen))
    methods = [m for m in available_methods() if m in ("batch", "paper", "ekf")]
    err = {m: [] for m in methods}
    sig = {m: [] for m in methods}
    nees = {m: [] for m in methods}
    t0 = time.perf_counter()
    for seed in range(1, n + 1):
        ds = simulate(params, seed=seed).to_dataset()
        truth = _truth(ds)
        res = run_methods(ds, methods)
        for m in methods:
            v, s = _params(res[m])
            err[m].append(v - truth)
            sig[m].append(s)
            r = res[m]
            e12 = np.concatenate([r.bias_G - ds.truth.gyro_bias, (r.M - ds.truth.gyro_matrix).ravel()])
            nees[m].append(float(e12 @ np.linalg.solve(r.covariance, e12)))
    dt = time.perf_counter() - t0
    groups = {"bias (rad/s)": slice(0, 3), "scale factor": slice(3, 6), "misalignment (rad)": slice(6, 12)}
    lo, hi = chi2.ppf([0.025, 0.975], 12 * n) / n
    print(f"{n} seeds of {scen!r} in {dt:.0f} s; methods {methods}")
    print(f"{'method':8s} {'group':20s} {'RMS error':>10s} {'mean σ':>10s} {'RMS/σ':>6s}  per-parameter RMS/σ")
    for m in methods:
        E, S = np.array(err[m]), np.array(sig[m])
        for g, sl in groups.items():
            rms = np.sqrt(np.mean(E[:, sl] ** 2, axis=0))
            ms = np.mean(S[:, sl], axis=0)
            print(f"{m:8s} {g:20s} {rms.mean():10.3e} {ms.mean():10.3e} {np.mean(rms / ms):6.2f}  "
                  + " ".join(f"{x:.2f}" for x in rms / ms))
        mean_nees = np.mean(nees[m])
        verdict = "inside" if lo <= mean_nees <= hi else "OUTSIDE"
        print(f"{m:8s} NEES of the 12 parameters: mean {mean_nees:.2f} (95% interval [{lo:.2f}, {hi:.2f}]: {verdict})")
    if "batch" in methods and "paper" in methods:
        def rms(m):
            return np.sqrt(np.mean(np.array(err[m]) ** 2, axis=0))

        rb = rms("paper") / rms("batch")
        print("paper RMS error / batch RMS error per parameter (b xyz, δK xyz, δΨ 01 02 10 12 20 21): "
              + " ".join(f"{x:.1f}" for x in rb) + f"; batch better on {int(np.sum(rb > 1))}/12")


if __name__ == "__main__":
    main()
