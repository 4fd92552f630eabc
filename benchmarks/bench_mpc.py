"""MPC solve time per sample (OSQP, warm start) on ``lumped`` and ``beam`` N = 10.

For each plant: the 80° step at 1 kHz with |V| ≤ 10 V and |α| ≤ 10°, horizon 50, run by
flexlink's loop; the wall time of every :meth:`MPC.step` (bounds update + OSQP solve +
polish) is recorded. Shown side by side: the same run with warm start off (OSQP restarted
from zero each sample) and the per-sample cost of the unconstrained equivalent (the
discrete LQR gain, one matrix-vector product), i.e. what the constraints cost.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_mpc.py [--t-end 2] [--horizon 50]
[--plants lumped,beam] [--no-cold]``
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from flexlink.control._sampled import run_sampled
from flexlink.control.mpc import mpc
from flexlink.models.registry import load_model


def one(name: str, overrides: dict, horizon: int, t_end: float, warm: bool) -> dict:
    lin = load_model(name, overrides).linearize().dense()
    t0 = time.perf_counter()
    c = mpc(lin, horizon=horizon, vmax=10.0, alpha_max_deg=10.0)
    setup = time.perf_counter() - t0
    if not warm:
        c._solver.update_settings(warm_starting=False)
        c._shift = lambda z: None  # no shifted warm start either
    res = run_sampled(lin, c, math.radians(80.0), t_end=t_end, vmax=10.0)
    a = np.asarray(c.solve_times)
    x = np.random.default_rng(0).normal(size=lin.n_states)
    t1 = time.perf_counter()
    for _ in range(1000):
        c.K @ x
    lqr_us = (time.perf_counter() - t1) / 1000 * 1e6
    return {
        "plant": f"{name}{'' if not overrides else ' ' + str(overrides)}",
        "states": lin.n_states,
        "qp_variables": c._nx + c._nu + c._ns,
        "setup_s": setup,
        "median_ms": 1e3 * float(np.median(a)),
        "p95_ms": 1e3 * float(np.percentile(a, 95)),
        "max_ms": 1e3 * float(np.max(a)),
        "over_1ms": int(np.sum(a > 1e-3)),
        "samples": int(a.size),
        "softened": c.softened_samples,
        "clamped": res.meta["clamped_samples"],
        "lqr_us": lqr_us,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--horizon", type=int, default=50)
    ap.add_argument("--plants", default="lumped,beam", help="comma list: lumped, beam")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-start comparison")
    a = ap.parse_args()
    want = {p.strip() for p in a.plants.split(",")}
    print(
        f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}"
    )
    for name, ov in (("lumped", {}), ("beam", {"N": 10})):
        if name not in want:
            continue
        for warm in (True,) if a.no_cold else (True, False):
            r = one(name, ov, a.horizon, a.t_end, warm)
            print(
                f"{r['plant']:<16} n={r['states']:<3} QP vars {r['qp_variables']:<5} "
                f"warm={'on ' if warm else 'off'} setup {r['setup_s']:.3f} s | per sample: "
                f"median {r['median_ms']:.3f} ms, p95 {r['p95_ms']:.3f} ms, max "
                f"{r['max_ms']:.2f} ms, {r['over_1ms']}/{r['samples']} over 1 ms | "
                f"clamped {r['clamped']} | unconstrained LQR u=-Kx: {r['lqr_us']:.2f} us"
            )


if __name__ == "__main__":
    main()
