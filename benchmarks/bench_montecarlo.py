"""Benchmark: Monte Carlo of 10,000 closed-loop steps of ``lumped`` (5 s on the 1 ms grid).

Reports the wall time of :func:`flexlink.control.monte_carlo` (in-process, vectorised)
and of a loop of python-control ``step_response`` calls on the same cases (timed on a
subset and scaled), and their ratio. Targets (issue 4): under 10 s on two cores and at
least 20 times faster than the python-control loop.

Run: ``.venv/bin/python benchmarks/bench_montecarlo.py [--n 10000] [--ref 200]``
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--ref", type=int, default=200, help="python-control cases to time")
    ap.add_argument("--backend", default="auto", choices=("auto", "vectorized", "joblib"))
    args = ap.parse_args()

    import control

    from flexlink.control import StateFeedback, lqr, monte_carlo
    from flexlink.models.registry import load_model

    lin = load_model("lumped").linearize().dense()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)").K, lin.states, "theta")
    monte_carlo("lumped", c, n=50, seed=0)  # warm-up (imports, caches)

    t0 = time.perf_counter()
    res = monte_carlo("lumped", c, n=args.n, seed=0, backend=args.backend)
    t_mc = time.perf_counter() - t0
    t0 = time.perf_counter()
    res1 = monte_carlo("lumped", c, n=min(args.n, 2000), seed=0, backend="vectorized")
    t_vec = (time.perf_counter() - t0) / min(args.n, 2000) * args.n
    same = all(
        np.array_equal(res.metrics[k][: len(res1.metrics[k])], res1.metrics[k], equal_nan=True)
        for k in res.metrics
    )

    t = np.arange(5001) * 1e-3
    r = np.deg2rad(80.0)
    t0 = time.perf_counter()
    for row in res.samples[: args.ref]:
        over = dict(zip(res.parameters, map(float, row), strict=True))
        p = load_model("lumped", over).linearize().dense()
        cl = c.closed_loop(p)
        resp = control.step_response(cl.to_control(), T=t)
        y = np.asarray(resp.outputs)[0] * r
        control.step_info(y[0] if y.ndim > 1 else y, T=t)
    t_ref = (time.perf_counter() - t0) / args.ref * args.n

    out = {
        "n": args.n,
        "backend": args.backend,
        "monte_carlo_s": round(t_mc, 3),
        "per_step_ms": round(1e3 * t_mc / args.n, 4),
        "vectorized_one_process_s_estimated": round(t_vec, 2),
        "same_numbers_across_backends": bool(same),
        "python_control_loop_s_estimated": round(t_ref, 2),
        "python_control_per_step_ms": round(1e3 * t_ref / args.n, 3),
        "speedup": round(t_ref / t_mc, 1),
        "fraction_meeting_specs": res.fraction_meeting_specs,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
