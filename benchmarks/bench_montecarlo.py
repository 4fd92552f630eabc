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

Run: ``.venv/bin/python benchmarks/bench_montecarlo.py [--n 10000] [--ref 100]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

CMD = ["montecarlo", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1", "--perturb",
       "0.3", "--seed", "1", "--json"]  # fmt: skip


def shell(n: int) -> float:
    """Wall time of the CLI command in a fresh interpreter (start-up included)."""
    exe = os.path.join(os.path.dirname(sys.executable), "flexlink")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "flexlink"]
    t0 = time.perf_counter()
    subprocess.run(cmd + CMD + ["--n", str(n)], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def api(n: int, **opts: float) -> float:
    """Wall time of the same study through the Python API in a fresh interpreter."""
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
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def python_control_loop(n: int, ref: int) -> float:
    """Seconds for ``n`` python-control step responses (+ step_info), timed on ``ref``."""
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
    t0 = time.perf_counter()
    for cl in cls:
        resp = control.step_response(cl, T=t)
        y = np.asarray(resp.outputs)[0] * r
        control.step_info(y[0] if y.ndim > 1 else y, T=t)
    return (time.perf_counter() - t0) / ref * n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--ref", type=int, default=100, help="python-control cases to time")
    args = ap.parse_args()
    t_ref = python_control_loop(args.n, args.ref)
    rows = {"shell (no delay, continuous)": shell(args.n)}
    for label, opts in (("api --delay 0.001", {"delay": 0.001}), ("api --vmax 10", {"vmax": 10.0}),
                        ("api --sample-rate 500", {"sample_rate": 500.0})):  # fmt: skip
        rows[label] = api(args.n, **opts)
    out = {
        "n": args.n,
        "python_control_loop_s": round(t_ref, 2),
        "python_control_per_step_ms": round(1e3 * t_ref / args.n, 3),
        "flexlink_s": {k: round(v, 2) for k, v in rows.items()},
        "ratio": {k: round(t_ref / v, 1) for k, v in rows.items()},
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
