"""Start-up time of small ``flexlink`` commands, hyperfine-style (repeated wall-clock runs).

Run: ``.venv/bin/python benchmarks/bench_cli.py [--runs 10]``. Each command runs as a
fresh process (``python -m flexlink ...``, as the ``flexlink`` script does) after one
warm-up run; the table gives the mean, standard deviation, minimum and maximum wall time.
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


def time_command(argv: list[str], runs: int) -> list[float]:
    cmd = [sys.executable, "-m", "flexlink", *argv]
    env = dict(os.environ)
    subprocess.run(cmd, capture_output=True, env=env)  # warm-up (page cache, bytecode)
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, env=env)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="timed runs per command (default 10)")
    args = ap.parse_args()
    print("| command | mean s | sd s | min s | max s |")
    print("|---|---:|---:|---:|---:|")
    for argv in COMMANDS:
        ts = time_command(argv, args.runs)
        sd = statistics.stdev(ts) if len(ts) > 1 else 0.0
        print(
            f"| `flexlink {' '.join(argv)}` | {statistics.mean(ts):.3f} | {sd:.3f} "
            f"| {min(ts):.3f} | {max(ts):.3f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
