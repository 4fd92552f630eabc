"""Benchmark: Monte Carlo of 10,000 closed-loop steps of ``lumped`` (5 s on the 1 ms grid).

Times, in the same run:

1. the command a user types, from the shell, start-up included::

       flexlink montecarlo lumped --lqr --Q "diag(150,1,1,3)" --R 1 --n 10000 \
           --perturb 0.3 --seed 1 --json [--delay D | --vmax V | --sample-rate F]

   (``--shell`` variants: plain, ``--delay 0.001``, ``--vmax 10``, ``--sample-rate 500``
   through the Python API since ``montecarlo`` has no such options on the command line);
2. the peer a user would write instead: a loop of python-control ``step_response`` on the
   same perturbed closed loops (timed on ``--ref`` cases and scaled to ``--n``);

and prints each ratio. Issue 15's target: >= 100x the python-control loop.

Wall and CPU time (``resource.getrusage`` of the child processes, ``process_time`` of the
peer) are both reported, with the load average before and after: on a shared machine
the CPU-time ratio is the steadier one.

Run: ``.venv/bin/python benchmarks/bench_montecarlo.py [--n 10000] [--ref 100] [--shell-only]``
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

CMD = ["montecarlo", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1", "--perturb",
       "0.3", "--seed", "1", "--json"]  # fmt: skip


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def shell(n: int) -> tuple[float, float]:
    """Wall and CPU time of the CLI command in a fresh interpreter (start-up included)."""
    exe = os.path.join(os.path.dirname(sys.executable), "flexlink")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "flexlink"]
    c0, t0 = _child_cpu(), time.perf_counter()
    subprocess.run(cmd + CMD + ["--n", str(n)], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, _child_cpu() - c0


def api(n: int, **opts: float) -> tuple[float, float]:
    """Wall and CPU time of the same study through the Python API in a fresh interpreter."""
    code = (
        "import time; t0 = time.perf_counter()\n"
        "from flexlink.control import StateFeedback, lqr, monte_carlo\n"
        "from flexlink.models.registry import load_model\n"
        "from flexlink.sim import StepOptions\n"
        "lin = load_model('lumped').linearize().dense()\n"
        "c = StateFeedback(lqr(lin, Q='diag(150,1,1,3)', R=1).K, lin.states, 'theta')\n"
        f"monte_carlo('lumped', c, n={n}, perturb=0.3, seed=1,\n"
        f"            options=StepOptions.from_deg(80.0, **{opts!r}))\n"
        "print(time.perf_counter() - t0)\n"
    )
    c0, t0 = _child_cpu(), time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, _child_cpu() - c0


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
        "--shell-only", action="store_true", help="skip the --delay/--vmax/--sample-rate runs"
    )
    args = ap.parse_args()
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    # the peer timed on both sides of the flexlink run (the machine's load drifts)
    ref_a = python_control_loop(args.n, args.ref // 2 or 1)
    rows = {"shell (no delay, continuous)": shell(args.n)}
    ref_b = python_control_loop(args.n, args.ref // 2 or 1)
    t_ref, c_ref = (ref_a[0] + ref_b[0]) / 2, (ref_a[1] + ref_b[1]) / 2
    if not args.shell_only:
        for label, opts in (("api --delay 0.001", {"delay": 0.001}), ("api --vmax 10", {"vmax": 10.0}),
                            ("api --sample-rate 500", {"sample_rate": 500.0})):  # fmt: skip
            rows[label] = api(args.n, **opts)
    out = {
        "n": args.n,
        "python_control_loop_s": round(t_ref, 2),
        "python_control_loop_cpu_s": round(c_ref, 2),
        "python_control_per_step_ms": round(1e3 * t_ref / args.n, 3),
        "python_control_per_step_cpu_ms": round(1e3 * c_ref / args.n, 3),
        "flexlink_s": {k: round(v[0], 2) for k, v in rows.items()},
        "flexlink_cpu_s": {k: round(v[1], 2) for k, v in rows.items()},
        "ratio": {k: round(t_ref / v[0], 1) for k, v in rows.items()},
        "ratio_cpu": {k: round(c_ref / v[1], 1) for k, v in rows.items()},
        "load_average": [load0, os.getloadavg()[0] if hasattr(os, "getloadavg") else None],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
