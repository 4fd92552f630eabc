"""Benchmark of the emulated rig: 5 s of 1 kHz LQR control (thesis gains) on VirtualRig.

Simulated clock (target: under 2 s wall time) and paced to real time (deadline misses,
worst lateness). Run: ``.venv/bin/python benchmarks/bench_rig.py [--paced-seconds S]``.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time

from flexlink.rig.base import CsvLogger
from flexlink.rig.design import design_model, thesis_lqr
from flexlink.rig.experiment import reference_of, rig_controller
from flexlink.rig.virtual import VirtualRig


def one(paced: bool, t_end: float, log: bool) -> dict:
    lin = design_model("lumped")
    c = thesis_lqr(lin)
    ctl = rig_controller(c, lin, 1e-3)
    t0 = time.perf_counter()
    rig = VirtualRig(seed=0, paced=paced)
    build = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        logger = CsvLogger(os.path.join(d, "log.csv")) if log else None
        res = rig.run(ctl, t_end, logger=logger, reference=reference_of(c, math.radians(80)))
    return {"build_s": build, "run_wall_s": res.wall_time, "trip": res.trip,
            "deadline_misses": res.deadline_misses, "worst_lateness_ms": 1e3 * res.worst_lateness,
            "samples": res.n_samples}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--paced-seconds", type=float, default=5.0)
    a = ap.parse_args()
    for log in (False, True):
        r = one(False, 5.0, log)
        print(f"simulated clock, 5 s @ 1 kHz, CSV log {'on ' if log else 'off'}: build "
              f"{r['build_s']:.3f} s, run {r['run_wall_s']:.3f} s wall (target < 2 s), "
              f"trip {r['trip']}")  # fmt: skip
    r = one(True, a.paced_seconds, True)
    print(f"paced to real time, {a.paced_seconds} s: wall {r['run_wall_s']:.3f} s, deadline "
          f"misses {r['deadline_misses']} of {r['samples']}, worst lateness "
          f"{r['worst_lateness_ms']:.3f} ms")  # fmt: skip


if __name__ == "__main__":
    main()
