"""A week of telemetry (issue 8): 7 days of 10 Hz gyro and 5 Hz star tracker in Parquet
(6 M gyro rows), calibrated with ``orbcal calibrate DATASET --method batch --no-compare
--no-report`` as a whole process: wall time, CPU time and peak memory (RSS of the child),
and the load average (the machine is shared: CPU time is the fairer number).
Targets: <= 60 s and <= 2 GB. Not a test.

``--phases`` runs the same steps in one child process (read, checks, batch, bound) and
gives each its wall, CPU and peak RSS (sampled every 5 ms from ``/proc/self/statm``).

The first run after a source change compiles the numba kernels (the cache is keyed by the
sources): ``--runs 2`` (the default) shows the compiled and the cached run.

usage: python bench/bench_week.py [--dataset DIR] [--days D] [--runs N] [--phases]
       (without --dataset, ``orbcal simulate paper --duration D*86400`` makes one in a temp folder)
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ORBCAL = str(Path(sys.executable).with_name("orbcal"))

_PHASES = r'''
import os, sys, threading, time
page = os.sysconf("SC_PAGE_SIZE")
state = {"phase": None, "peak": {}}
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * page
def sample():
    while True:
        p, r = state["phase"], rss()
        if p is not None and r > state["peak"].get(p, 0):
            state["peak"][p] = r
        time.sleep(0.005)
threading.Thread(target=sample, daemon=True).start()
rows = []
def phase(name, fn):
    state["phase"] = name
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    time.sleep(0.01)
    rows.append((name, time.perf_counter() - w0, time.process_time() - c0, state["peak"].get(name, rss()), rss()))
    return out
phase("import", lambda: __import__("orbcal.calibration.run"))
from orbcal.calibration.checks import require_conventions
from orbcal.calibration.run import crlb_block, run_methods
from orbcal.telemetry.reader import read_dataset
ds = phase("read", lambda: read_dataset(sys.argv[1]))
phase("checks", lambda: require_conventions(ds))
res = phase("batch", lambda: run_methods(ds, ["batch"]))
phase("bound", lambda: crlb_block(ds, res["batch"]))
for name, w, c, peak, end in rows:
    print(f"  {name:7s} wall {w:5.1f} s  CPU {c:5.1f} s  peak {peak / 2**20:5.0f} MB  after {end / 2**20:5.0f} MB")
'''


def run(cmd):
    """Wall s, CPU s and peak RSS (MB) of one child process (``os.wait4``: that child alone;
    ``RUSAGE_CHILDREN``'s ``ru_maxrss`` is the largest child so far, the simulation's)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise subprocess.CalledProcessError(proc.returncode, cmd)
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", type=Path)
    ap.add_argument("--days", type=float, default=7.0)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--phases", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ds = args.dataset
        if ds is None:
            ds = Path(tmp) / "week"
            w, c, m = run([ORBCAL, "simulate", "paper", "--out", str(ds), "--format", "parquet",
                           "--duration", str(args.days * 86400.0)])
            print(f"simulate {args.days:g} days: wall {w:.1f} s, CPU {c:.1f} s, peak {m:.0f} MB")
        for k in range(args.runs):
            w, c, m = run([ORBCAL, "calibrate", str(ds), "--out", str(Path(tmp) / "cal"), "--method", "batch",
                           "--no-compare", "--no-report"])
            print(f"calibrate --method batch (run {k + 1}): wall {w:.1f} s, CPU {c:.1f} s, peak RSS {m:.0f} MB "
                  f"(targets: 60 s, 2048 MB); load average {os.getloadavg()[0]:.1f}")
        if args.phases:
            print(f"phases (one process; load average {os.getloadavg()[0]:.1f}):")
            subprocess.run([sys.executable, "-c", _PHASES, str(ds)], check=True)


if __name__ == "__main__":
    main()
