"""MPC solve time per sample (OSQP, warm start) on ``lumped`` and ``beam`` N = 10.

For each plant: the 80° step at 1 kHz (the rig's rate: 1 ms per sample) with |V| ≤ 10 V
and |α| ≤ 10°, horizon 50, run by flexlink's loop; the wall time of every
:meth:`MPC.step` (projection on the prediction model + bounds update + OSQP solve +
polish) is recorded, with the process CPU time of the whole run beside it. Variants:

- ``model``: the prediction model — ``reduced`` (default: the modes below the Nyquist
  frequency, 14 of 42 states on ``beam`` N = 10) or ``full``;
- ``form``: ``condensed`` (default: the inputs and slacks are the variables) or
  ``sparse`` (the states too);
- ``warm``: OSQP warm-started from the previous plan shifted by a sample (default), or
  cold (restarted from zero each sample).

Beside each: the limits checked on the full plant (max |α| in degrees, clamped
samples), the step's settling time and overshoot, and the per-sample cost of the
unconstrained equivalent (the discrete LQR gain, one matrix-vector product).

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_mpc.py [--t-end 2] [--horizon 50]
[--plants lumped,beam] [--variants default|all]``
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np

from flexlink.control._sampled import run_sampled
from flexlink.control.mpc import mpc
from flexlink.control.simulate import metrics_of
from flexlink.models.registry import load_model


def one(
    name: str, overrides: dict, horizon: int, t_end: float, *, warm: bool, form: str, reduced: bool
) -> dict:
    lin = load_model(name, overrides).linearize().dense()
    t0 = time.perf_counter()
    c = mpc(
        lin,
        horizon=horizon,
        vmax=10.0,
        alpha_max_deg=10.0,
        formulation=form,
        cutoff_hz="nyquist" if reduced else None,
    )
    setup = time.perf_counter() - t0
    if not warm:
        c._solver.update_settings(warm_starting=False)
        c._shift = lambda z: None  # no shifted warm start either
    step, cpu_times = c.step, []

    def timed_step(t, y, r):  # the CPU time of each step beside its wall time
        c0 = time.thread_time()
        u = step(t, y, r)
        cpu_times.append(time.thread_time() - c0)
        return u

    c.step = timed_step
    cpu0, w0 = time.process_time(), time.perf_counter()
    res = run_sampled(lin, c, math.radians(80.0), t_end=t_end, vmax=10.0)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - w0
    a = np.asarray(c.solve_times)
    ac = np.asarray(cpu_times)
    m = metrics_of(res, lin, math.radians(80.0))
    x = np.random.default_rng(0).normal(size=lin.n_states)
    t1 = time.perf_counter()
    for _ in range(1000):
        c.K @ x
    lqr_us = (time.perf_counter() - t1) / 1000 * 1e6
    return {
        "plant": f"{name}{'' if not overrides else ' N=' + str(overrides['N'])}",
        "states": lin.n_states,
        "model_states": c.n_model,
        "qp_variables": c._nx + c._nu + c._ns,
        "setup_s": setup,
        "median_ms": 1e3 * float(np.median(a)),
        "p95_ms": 1e3 * float(np.percentile(a, 95)),
        "max_ms": 1e3 * float(np.max(a)),
        "over_1ms": int(np.sum(a > 1e-3)),
        "cpu_median_ms": 1e3 * float(np.median(ac)),
        "cpu_max_ms": 1e3 * float(np.max(ac)),
        "cpu_over_1ms": int(np.sum(ac > 1e-3)),
        "samples": int(a.size),
        "run_cpu_s": cpu,
        "run_wall_s": wall,
        "softened": c.softened_samples,
        "fallback": c.fallback_samples,
        "clamped": res.meta["clamped_samples"],
        "alpha_max_deg": float(np.degrees(np.max(np.abs(res.output("alpha"))))),
        "settling_s": m.settling_time,
        "overshoot_pct": m.overshoot_pct,
        "lqr_us": lqr_us,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--horizon", type=int, default=50)
    ap.add_argument("--plants", default="lumped,beam", help="comma list: lumped, beam")
    ap.add_argument(
        "--variants",
        choices=("default", "all"),
        default="all",
        help="default: the default MPC only; all: also full model, sparse, cold start",
    )
    a = ap.parse_args()
    want = {p.strip() for p in a.plants.split(",")}
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, load {os.getloadavg()[0]:.1f}"
    )
    default = (True, "condensed", True)
    variants = [default]
    if a.variants == "all":
        variants += [(False, "condensed", True), (True, "sparse", True), (True, "sparse", False)]
        variants += [(True, "condensed", False)]
    for name, ov in (("lumped", {}), ("beam", {"N": 10})):
        if name not in want:
            continue
        for reduced, form, warm in variants:
            if name == "lumped" and not reduced:
                continue  # lumped has no mode above the Nyquist frequency: same model
            r = one(name, ov, a.horizon, a.t_end, warm=warm, form=form, reduced=reduced)
            print(
                f"{r['plant']:<10} n={r['states']:<3} model {r['model_states']:<3} "
                f"{form:<9} warm={'on ' if warm else 'off'} QP vars {r['qp_variables']:<5} "
                f"setup {r['setup_s']:.3f} s | per sample: median {r['median_ms']:.3f} ms, "
                f"p95 {r['p95_ms']:.3f} ms, max {r['max_ms']:.2f} ms, "
                f"{r['over_1ms']}/{r['samples']} over 1 ms | CPU per sample: median "
                f"{r['cpu_median_ms']:.3f} ms, max {r['cpu_max_ms']:.2f} ms, "
                f"{r['cpu_over_1ms']} over 1 ms | run CPU {r['run_cpu_s']:.2f} s "
                f"wall {r['run_wall_s']:.2f} s | |a|max {r['alpha_max_deg']:.4f} deg, "
                f"clamped {r['clamped']}, softened {r['softened']}, fallback {r['fallback']}, "
                f"Ts {r['settling_s']:.3f} s, OS {r['overshoot_pct']:.2f} % | "
                f"LQR u=-Kx {r['lqr_us']:.2f} us"
            )


if __name__ == "__main__":
    main()
