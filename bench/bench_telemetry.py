"""Write and read time of a 24-hour synthetic dataset, CSV and Parquet (not a test).

Gyro 10 Hz (864,000 rows), star tracker 5 Hz (432,000 rows), truth 10 Hz with 8 columns
(t, q0..q3, wx..wz) and with 20 (+ bx..bz, m00..m22 less three). All values carry 17
significant digits, as simulated telemetry does. Run: ``.venv/bin/python bench/bench_telemetry.py``.
"""

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from orbcal.telemetry.reader import read_dataset
from orbcal.telemetry.writer import write_dataset


def synthetic_day(seed: int = 0, truth_columns: int = 20) -> dict:
    """Arrays for ``write_dataset``: a slow tumble with noise (values only need realistic digits);
    a truth table of ``truth_columns`` columns (8: t, q0..q3, wx..wz; up to 20 with the history)."""
    rng = np.random.default_rng(seed)
    t_g = np.arange(1, 864_001) * 0.1
    t_s = np.arange(432_000) * 0.2
    omega = 1e-3 * np.sin(np.outer(t_g, [1e-3, 2e-3, 3e-3])) + 1e-5 * rng.standard_normal((len(t_g), 3))
    ang = 1e-3 * t_s
    q = np.column_stack([np.cos(ang / 2), np.sin(ang / 2), 0.0 * ang, 0.0 * ang])
    q += 1e-5 * rng.standard_normal(q.shape)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[::7] *= -1.0
    truth_table = {"t": t_g}
    for name in ("q0", "q1", "q2", "q3", "wx", "wy", "wz", "bx", "by", "bz",
                 "m00", "m01", "m02", "m10", "m11", "m12", "m20", "m21", "m22")[: truth_columns - 1]:
        truth_table[name] = rng.standard_normal(len(t_g))
    truth = {"gyro_bias": [1e-4, 2e-4, 3e-4], "gyro_matrix": np.eye(3).tolist(),
             "scale_factor_error": [0.0, 0.0, 0.0], "misalignment": np.zeros((3, 3)).tolist(),
             "q_BS_actual": [1.0, 0.0, 0.0, 0.0], "q_BG": [1.0, 0.0, 0.0, 0.0], "method": "truth"}
    meta = {"q_BG": [1.0, 0.0, 0.0, 0.0], "q_BS": [1.0, 0.0, 0.0, 0.0], "gyro_arw": 4e-5,
            "star_sigma": [3e-5, 3e-5, 2e-4]}
    return dict(gyro_t=t_g, omega_G=omega, star_t=t_s, q_IS=q, meta=meta, truth=truth,
                truth_table=truth_table)


def _timed(f, *args, **kwargs) -> tuple[float, float]:
    """Wall-clock and process CPU seconds of ``f(*args, **kwargs)`` (CPU sums all threads)."""
    w0, c0 = time.perf_counter(), time.process_time()
    f(*args, **kwargs)
    return time.perf_counter() - w0, time.process_time() - c0


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        for n_truth in (8, 20):
            arrays = synthetic_day(truth_columns=n_truth)
            for fmt in ("csv", "parquet"):
                folder = Path(tmp) / f"{fmt}{n_truth}"
                t_write, c_write = _timed(write_dataset, folder, fmt=fmt, **arrays)
                size = sum(p.stat().st_size for p in folder.iterdir()) / 1e6
                t_read, c_read = _timed(read_dataset, folder, load_truth=False)
                t_truth, c_truth = _timed(read_dataset, folder)
                print(f"{fmt:8s} truth {n_truth:2d} columns ({size:3.0f} MB): write {t_write:5.2f} s "
                      f"(cpu {c_write:5.2f})   read gyro+star {t_read:5.2f} s (cpu {c_read:5.2f})   "
                      f"read with truth {t_truth:5.2f} s (cpu {c_truth:5.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
