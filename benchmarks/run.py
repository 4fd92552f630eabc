"""Run every benchmark in turn: ``make bench`` (or ``.venv/bin/python benchmarks/run.py``).

Performance is measured here, never asserted in the test suite. Each script prints its
own table; the README records the figures with the machine they came from.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time

SCRIPTS = [
    "bench_engine.py",
    "bench_models.py",
    "bench_arm.py",
    "bench_sim.py",
    "bench_montecarlo.py",
    "bench_rig.py",
    "bench_import.py",
    "bench_app.py",
    "bench_cli.py",
    "bench_mpc.py",
    "bench_arm_control.py",
    "peers.py",
]


def main() -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}"
    )
    rc = 0
    for script in SCRIPTS:
        print(f"\n===== {script} =====", flush=True)
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, os.path.join(here, script)], check=False)
        print(f"({script}: {time.perf_counter() - t0:.1f} s wall)", flush=True)
        rc = rc or r.returncode
    return rc


if __name__ == "__main__":
    sys.exit(main())
