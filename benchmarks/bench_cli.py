"""Start-up time of small ``flexlink`` commands, hyperfine-style (repeated wall-clock runs).

Run: ``.venv/bin/python benchmarks/bench_cli.py [--runs 10]``. Each command runs as a
fresh process (``python -m flexlink ...``, as the ``flexlink`` script does) after one
warm-up run; the table gives the mean, standard deviation and minimum wall time and the
mean CPU time (user + system of the child process, which a busy machine inflates less).
Timings are printed, never asserted.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

COMMANDS: list[list[str]] = [
    ["--help"],
    ["step", "--bogus"],
    ["step", "lumped", "--target-deg", "abc"],
    ["models"],
    ["linearize", "lumped", "--json"],
    [
        "step",
        "lumped",
        "--lqr",
        "--Q",
        "diag(150,1,1,3)",
        "--R",
        "1",
        "--target-deg",
        "80",
        "--json",
    ],
]


def time_command(argv: list[str], runs: int) -> tuple[list[float], list[float]]:
    """Wall times and CPU times (user + system of the child) of ``runs`` runs."""
    import resource

    cmd = [sys.executable, "-m", "flexlink", *argv]
    env = dict(os.environ)
    subprocess.run(cmd, capture_output=True, env=env)  # warm-up (page cache, bytecode)
    wall, cpu = [], []
    for _ in range(runs):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, env=env)
        wall.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="timed runs per command (default 10)")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f}")
    print("| command | wall mean s | wall sd s | wall min s | CPU mean s |")
    print("|---|---:|---:|---:|---:|")
    for argv in COMMANDS:
        ts, cpu = time_command(argv, args.runs)
        sd = statistics.stdev(ts) if len(ts) > 1 else 0.0
        shown = " ".join(f'"{a}"' if "(" in a else a for a in argv)
        print(
            f"| `flexlink {shown}` | {statistics.mean(ts):.3f} | {sd:.3f} "
            f"| {min(ts):.3f} | {statistics.mean(cpu):.3f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
