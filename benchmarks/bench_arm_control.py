"""Benchmark of the arm's controllers (issue 10 item 5, issue 12 item 5).

Run from the repository root::

    PYTHONPATH=src .venv/bin/python benchmarks/bench_arm_control.py [--json]

On the 2DSFL set (``params=2dsfl``, 8 elements per link, 68 states), targets 30° / −20°:

- the controllability and observability test of the full linearisation (staircase form
  plus the Hautus margins; the Krylov test it replaced crashed here);
- the design of the LQR, the LQG and the MPC (modal truncation, Riccati equations, the
  condensed QP set up in OSQP);
- per-sample time of each controller over a 1 s closed loop on the nonlinear arm at
  1 kHz (median and worst; for the MPC also OSQP's solve time), wall clock; the CPU
  time of the whole loop beside it.

Wall and CPU times (``time.process_time``) are both printed: on a shared machine the
wall times are provisional.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from flexlink.control.analysis import controllability, observability
from flexlink.control.arm import ArmLQG, ArmLQR, arm_closed_loop
from flexlink.control.arm_mpc import ArmMPC
from flexlink.models.registry import load_model

SETS = {"params": "2dsfl"}
TARGETS = {"theta_1": np.deg2rad(30.0), "theta_2": np.deg2rad(-20.0)}


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--t-end", type=float, default=1.0)
    args = p.parse_args()
    out: dict = {}
    lin = load_model("arm", SETS).linearize()
    (cr, orep), w, c = _timed(lambda: (controllability(lin), observability(lin)))
    out["controllability_observability"] = {"wall_s": w, "cpu_s": c, "rank": cr.rank,
                                            "observable_rank": orep.rank}  # fmt: skip
    for name, cls in (("lqr", ArmLQR), ("lqg", ArmLQG), ("mpc", ArmMPC)):
        ctl, w, c = _timed(lambda cls=cls: cls(SETS, TARGETS))
        run, w2, c2 = _timed(lambda ctl=ctl: arm_closed_loop(ctl, t_end=args.t_end, dt=1e-3))
        ts = np.asarray(run.controller_times)
        d = {"design_wall_s": w, "design_cpu_s": c, "loop_wall_s": w2, "loop_cpu_s": c2,
             "per_sample_median_s": float(np.median(ts)), "per_sample_max_s": float(ts.max()),
             "samples": int(ts.size)}  # fmt: skip
        if name == "mpc":
            d["osqp_solve_s"] = ctl.solve_time_stats()
            d["clamped_samples"] = int(ctl.clamped_samples)
        out[name] = d
    if args.json:
        print(json.dumps(out, indent=1))
        return
    co = out["controllability_observability"]
    print(f"controllability + observability, 68 states: {co['wall_s'] * 1e3:.1f} ms wall, "
          f"{co['cpu_s'] * 1e3:.1f} ms CPU (rank {co['rank']})")  # fmt: skip
    for name in ("lqr", "lqg", "mpc"):
        d = out[name]
        extra = ""
        if name == "mpc":
            s = d["osqp_solve_s"]
            extra = f"; OSQP median {s['median'] * 1e3:.2f} ms, max {s['max'] * 1e3:.1f} ms"
        print(f"{name}: design {d['design_wall_s']:.2f} s wall / {d['design_cpu_s']:.2f} s CPU; "
              f"per sample median {d['per_sample_median_s'] * 1e6:.0f} us, max "
              f"{d['per_sample_max_s'] * 1e6:.0f} us; {d['samples']} samples in "
              f"{d['loop_wall_s']:.2f} s wall / {d['loop_cpu_s']:.2f} s CPU{extra}")  # fmt: skip


if __name__ == "__main__":
    main()
