"""Throughput of the MEKF batch runner (gyro samples per second). Not a test.

    .venv/bin/python bench/bench_mekf.py [N]

A 100 Hz gyro with a 5 Hz star tracker (one update per 20 gyro samples), 3x3 anisotropic
measurement covariance in B, gate on.
"""

import sys
import time

import numpy as np

from orbcal.attitude import dcm_from_quat, qmul, quat_exp
from orbcal.estimation.mekf import run_mekf
from orbcal.units import ARCSEC, DEG_PER_SQRT_H


def main(n=2_000_000):
    rng = np.random.default_rng(0)
    dt = 0.01
    t_g = np.arange(n) * dt
    omega_B = np.array([1e-3, -2e-3, 5e-4])
    w_meas = omega_B + 1e-4 + rng.normal(size=(n, 3)) * 0.15 * DEG_PER_SQRT_H / np.sqrt(dt)
    t_s = t_g[::20]
    q_meas = qmul(quat_exp(t_s[:, None] * omega_B), quat_exp(rng.normal(size=(len(t_s), 3)) * 5 * ARCSEC))
    C_BS = dcm_from_quat(quat_exp(np.array([0.3, 0.5, -0.2])))
    R_B = np.ascontiguousarray(np.broadcast_to(
        C_BS @ np.diag((np.array([5.0, 5.0, 35.0]) * ARCSEC) ** 2) @ C_BS.T, (len(t_s), 3, 3)))
    args = (t_g, w_meas, t_s, q_meas, R_B, 0.15 * DEG_PER_SQRT_H, 1e-8,
            np.array([1.0, 0, 0, 0]), np.zeros(3), np.diag([1e-8] * 3 + [1e-8] * 3), 30.66)
    run_mekf(*(a[:1000] if isinstance(a, np.ndarray) and a.ndim and len(a) == n else a for a in args))
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        out = run_mekf(*args)
        best = min(best, time.perf_counter() - t0)
    print(f"run_mekf: {n} gyro samples, {len(t_s)} star updates in {best:.3f} s "
          f"= {n / best / 1e6:.2f} M gyro samples/s ({int(out[4].sum())} accepted)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2_000_000)
