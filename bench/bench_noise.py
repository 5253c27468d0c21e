"""Time of ``orbcal noise`` per phase (not a test): reading, then for each source (the raw
gyro, gyro minus star) the Allan deviation with its fits and the Gauss-Markov likelihood over
the τ_c grid and Brent's method, as :func:`orbcal.sensors.noise_dataset.identify_noise`
reports them to its ``progress`` (the phases the command's progress bars show).

Without ``--dataset`` a ``paper`` run of ``--hours`` hours (default a week: 6 M gyro rows at
10 Hz, 1.9 M star rows) is simulated into a temporary folder (Parquet). The kernels are
compiled first on the first half hour of the record, so the times are of cached code.
Wall and CPU seconds and the load average are printed: on a shared machine the CPU time is
the fairer number.

usage: python bench/bench_noise.py [--dataset DIR] [--hours H] [--seed S] [--no-star]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ORBCAL = str(Path(sys.executable).with_name("orbcal"))


def _timed(rows, name, fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    rows.append((name, time.perf_counter() - w0, time.process_time() - c0))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", type=Path)
    ap.add_argument("--hours", type=float, default=168.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-star", action="store_true")
    args = ap.parse_args()

    from orbcal.sensors.noise_dataset import identify_noise, leading_span
    from orbcal.telemetry.reader import read_dataset

    with tempfile.TemporaryDirectory() as tmp:
        ds_path = args.dataset
        if ds_path is None:
            ds_path = Path(tmp) / "paper"
            w0 = time.perf_counter()
            subprocess.run([ORBCAL, "simulate", "paper", "--out", str(ds_path), "--format", "parquet",
                            "--duration", str(args.hours * 3600.0), "--seed", str(args.seed)],
                           check=True, stdout=subprocess.DEVNULL)
            print(f"simulate paper, {args.hours:g} h: wall {time.perf_counter() - w0:.1f} s")
        rows = []
        ds = _timed(rows, "read", lambda: read_dataset(ds_path, load_truth=False))
        use_star = not args.no_star
        _timed(rows, "compile (first 0.5 h)", lambda: identify_noise(leading_span(ds, 1800.0), use_star=use_star))

        @contextmanager
        def phase(description):
            w0, c0 = time.perf_counter(), time.process_time()
            yield lambda done, total: None
            rows.append((description, time.perf_counter() - w0, time.process_time() - c0))

        n0 = len(rows)
        w0, c0 = time.perf_counter(), time.process_time()
        identify_noise(ds, use_star=use_star, progress=phase)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        rows.append(("other (gyro series, selection, spec)", wall - sum(r[1] for r in rows[n0:]),
                     cpu - sum(r[2] for r in rows[n0:])))
        rows.append(("identify_noise, total", wall, cpu))
        n_g, n_s = ds.gyro.t.size, ds.star.t.size
        print(f"{ds_path}: {n_g} gyro rows, {n_s} star rows, {(ds.gyro.t[-1] - ds.gyro.t[0]) / 3600:.1f} h")
        for name, w, c in rows:
            print(f"  {name:62s} wall {w:7.1f} s  CPU {c:7.1f} s")
        print(f"load average {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")


if __name__ == "__main__":
    main()
