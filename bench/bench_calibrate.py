"""Wall time of each calibration method on the ``paper`` dataset and on a 24-hour one
(10 Hz gyro, 5 Hz star tracker), on one core; and of the whole ``orbcal calibrate`` process.
Targets: paper's methods under 3 s and 15 s; batch 24 h under 10 s and 2 GB. Not a test.

usage: python bench/bench_calibrate.py [--quick]
"""

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from orbcal.calibration.run import METHODS
from orbcal.scenario import build_params, load_scenario
from orbcal.sim.output import write_simulation
from orbcal.sim.simulator import simulate
from orbcal.telemetry.reader import read_dataset


def main():
    quick = "--quick" in sys.argv
    params = build_params(load_scenario("paper"))
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("paper (3,580 s)", None)] + ([] if quick else [("24 hours", 86400.0)])
        warm = read_dataset(write_simulation(simulate(params, seed=1, duration=600.0), Path(tmp) / "warm"))
        for fn in METHODS.values():
            fn(warm)  # load the numba caches
        print(f"{'dataset':16s} {'method':8s} {'wall s':>7s}")
        for label, dur in cases:
            folder = write_simulation(simulate(params, seed=2, duration=dur), Path(tmp) / label.split()[0],
                                      fmt="parquet")
            t0 = time.perf_counter()
            ds = read_dataset(folder)
            print(f"{label:16s} {'(read)':8s} {time.perf_counter() - t0:7.2f}")
            for name, fn in METHODS.items():
                t0 = time.perf_counter()
                fn(ds)
                print(f"{label:16s} {name:8s} {time.perf_counter() - t0:7.2f}", flush=True)
            exe = Path(sys.executable).with_name("orbcal")
            t0 = time.perf_counter()
            subprocess.run([str(exe), "calibrate", str(folder), "--out", str(Path(tmp) / "cal"), "--method", "paper",
                            "--no-compare", "--no-report"], check=True, capture_output=True)
            print(f"{label:16s} {'CLI paper':8s} {time.perf_counter() - t0:7.2f}  (whole process)")
    print(f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
