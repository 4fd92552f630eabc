"""Benchmark: Monte Carlo of 10,000 closed-loop steps of ``lumped`` (5 s on the 1 ms grid).

Times, in the same run:

1. the command a user types, from the shell, start-up included::

       flexlink montecarlo lumped --lqr --Q "diag(150,1,1,3)" --R 1 --n 10000 \
           --perturb 0.3 --seed 1 --json [--delay 0.001 | --vmax 10 | --sample-rate 500]

   and the same with ``--R 10`` (a design every perturbed loop survives with the delay
   and the 500 Hz sampling; ``--vmax 5`` so that the limit is reached);
2. the peer a user would write instead: a loop of python-control ``step_response`` (+
   ``step_info``) on the same perturbed closed loops (timed on ``--ref`` cases, scaled to
   ``--n``, before and after the flexlink runs),

and prints each ratio. Issue 15's target: >= 100x the python-control loop for each.

With the thesis's LQR (R = 1, a 1.7 krad/s crossover) a 1 ms delay or 500 Hz sampling
makes most perturbed loops unstable, and sampled at 1 kHz with a 10 V limit some chatter
at the limit: those samples are flagged unstable (NaN metrics, not simulated to the end);
``unstable`` gives their number for each row, so the R = 10 rows are the ones where every
loop is simulated.

Wall and CPU time (``resource.getrusage`` of the child processes, ``process_time`` of the
peer) are both reported, with the load average before and after: on a shared machine
the CPU-time ratio is the steadier one.

Run: ``.venv/bin/python benchmarks/bench_montecarlo.py [--n 10000] [--ref 100] [--shell-only]
[--only "R=10 --vmax 5,plain"] [--repeat 3]`` (``--only``: rows by label; ``--repeat``: each
row that many times, interleaved, the smallest wall and CPU time kept).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

CMD = ["montecarlo", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--perturb", "0.3",
       "--seed", "1", "--json"]  # fmt: skip
#: (label, R, extra options)
ROWS = [
    ("plain", "1", []),
    ("--delay 0.001", "1", ["--delay", "0.001"]),
    ("--vmax 10", "1", ["--vmax", "10"]),
    ("--sample-rate 500", "1", ["--sample-rate", "500"]),
    ("R=10 plain", "10", []),
    ("R=10 --delay 0.001", "10", ["--delay", "0.001"]),
    ("R=10 --vmax 5", "10", ["--vmax", "5"]),
    ("R=10 --sample-rate 500", "10", ["--sample-rate", "500"]),
]


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def shell(n: int, R: str = "1", extra: list[str] | None = None) -> tuple[float, float, int]:
    """Wall and CPU time of the CLI command in a fresh interpreter (start-up included),
    and the number of samples flagged unstable."""
    exe = os.path.join(os.path.dirname(sys.executable), "flexlink")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "flexlink"]
    c0, t0 = _child_cpu(), time.perf_counter()
    out = subprocess.run(cmd + CMD + ["--R", R, "--n", str(n)] + (extra or []), check=True,
                         stdout=subprocess.PIPE, text=True).stdout  # fmt: skip
    wall, cpu = time.perf_counter() - t0, _child_cpu() - c0
    return wall, cpu, int(json.loads(out)["rise_time"]["n_nonfinite"])


def python_control_loop(n: int, ref: int) -> tuple[float, float]:
    """Wall and CPU seconds for ``n`` python-control step responses (+ step_info), timed
    on ``ref`` cases."""
    import control

    from flexlink.control import StateFeedback, lqr
    from flexlink.control.montecarlo import sample_parameters
    from flexlink.models.registry import load_model

    lin = load_model("lumped").linearize().dense()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1).K, lin.states, "theta")
    names, values = sample_parameters("lumped", ref, perturb=0.3, seed=1)
    t = np.arange(5001) * 1e-3
    r = np.deg2rad(80.0)
    cls = []
    for row in values:
        p = load_model("lumped", dict(zip(names, map(float, row), strict=True)))
        cls.append(c.closed_loop(p.linearize().dense()).to_control())
    control.step_response(cls[0], T=t)  # warm-up
    c0, t0 = time.process_time(), time.perf_counter()
    for cl in cls:
        resp = control.step_response(cl, T=t)
        y = np.asarray(resp.outputs)[0] * r
        control.step_info(y[0] if y.ndim > 1 else y, T=t)
    return (time.perf_counter() - t0) / ref * n, (time.process_time() - c0) / ref * n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--ref", type=int, default=100, help="python-control cases to time")
    ap.add_argument(
        "--shell-only", action="store_true", help="only the plain command (no variants)"
    )
    ap.add_argument("--only", help="comma-separated row labels (default: all)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per row (smallest time kept)")
    args = ap.parse_args()
    chosen = ROWS[:1] if args.shell_only else ROWS
    if args.only:
        want = [w.strip() for w in args.only.split(",")]
        bad = [w for w in want if w not in {r[0] for r in ROWS}]
        if bad:
            ap.error(f"--only: unknown row {bad[0]!r}; choose among {[r[0] for r in ROWS]}")
        chosen = [r for r in ROWS if r[0] in want]
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    # the peer timed on both sides of the flexlink runs (the machine's load drifts)
    ref_a = python_control_loop(args.n, args.ref // 2 or 1)
    runs: dict[str, list[tuple[float, float, int]]] = {}
    for _ in range(max(1, args.repeat)):
        for label, R, extra in chosen:
            runs.setdefault(label, []).append(shell(args.n, R, extra))
    rows = {k: (min(r[0] for r in v), min(r[1] for r in v), v[0][2]) for k, v in runs.items()}
    ref_b = python_control_loop(args.n, args.ref // 2 or 1)
    t_ref, c_ref = (ref_a[0] + ref_b[0]) / 2, (ref_a[1] + ref_b[1]) / 2
    out = {
        "n": args.n,
        "python_control_loop_s": round(t_ref, 2),
        "python_control_loop_cpu_s": round(c_ref, 2),
        "python_control_per_step_ms": round(1e3 * t_ref / args.n, 3),
        "python_control_per_step_cpu_ms": round(1e3 * c_ref / args.n, 3),
        "flexlink_s": {k: round(v[0], 2) for k, v in rows.items()},
        "flexlink_cpu_s": {k: round(v[1], 2) for k, v in rows.items()},
        "unstable": {k: v[2] for k, v in rows.items()},
        "ratio": {k: round(t_ref / v[0], 1) for k, v in rows.items()},
        "ratio_cpu": {k: round(c_ref / v[1], 1) for k, v in rows.items()},
        "repeat": max(1, args.repeat),
        "load_average": [load0, os.getloadavg()[0] if hasattr(os, "getloadavg") else None],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
