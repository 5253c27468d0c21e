"""Run every benchmark in bench/ (``make bench``); each prints its own numbers. Not tests."""

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main():
    scripts = sorted(p for p in HERE.glob("bench_*.py"))
    failed = []
    for p in scripts:
        print(f"\n=== {p.name} ===", flush=True)
        if subprocess.run([sys.executable, str(p)], check=False).returncode != 0:
            failed.append(p.name)
    if failed:
        print(f"\nfailed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
