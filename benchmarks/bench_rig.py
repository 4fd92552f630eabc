"""Benchmark of the emulated rig: 5 s of 1 kHz LQR control (thesis gains) on VirtualRig.

Simulated clock (target: under 2 s wall time) and paced to real time (deadline misses,
worst lateness). Then the emulated two-link rig (``VirtualArmRig``, ``params=2dsfl``, 8
elements per link, 500 Hz, LQR with R = 100 I): 5 s on the simulated clock, wall and CPU time,
and paced to real time. Run: ``.venv/bin/python benchmarks/bench_rig.py [--paced-seconds S]``.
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


def arm_one(paced: bool, t_end: float) -> dict:
    import numpy as np

    from flexlink.control.arm import ArmLQR
    from flexlink.rig.arm_rig import ArmRigDriver, VirtualArmRig, run_arm_to_dir

    sets = {"params": "2dsfl"}
    tg = {"theta_1": math.radians(20), "theta_2": math.radians(-10)}
    rig = VirtualArmRig(sets, seed=0, paced=paced)
    c = ArmLQR(sets, tg, R=100 * np.eye(2), dt=rig.dt)
    ref = np.array([tg["theta_1"], tg["theta_2"]])
    with tempfile.TemporaryDirectory() as d:
        cpu0 = time.process_time()
        res = run_arm_to_dir(rig, ArmRigDriver(c, rig), t_end, os.path.join(d, "run"),
                             reference=lambda t: ref)  # fmt: skip
        cpu = time.process_time() - cpu0
    return {"run_wall_s": res.wall_time, "cpu_s": cpu, "trip": res.trip,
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
    r = arm_one(False, 5.0)
    print(f"emulated 2DSFL arm, simulated clock, 5 s @ 500 Hz with the CSV log: run "
          f"{r['run_wall_s']:.3f} s wall, {r['cpu_s']:.3f} s CPU, trip {r['trip']}")  # fmt: skip
    r = arm_one(True, a.paced_seconds)
    print(f"emulated 2DSFL arm paced to real time, {a.paced_seconds} s: wall "
          f"{r['run_wall_s']:.3f} s, deadline misses {r['deadline_misses']} of {r['samples']}, "
          f"worst lateness {r['worst_lateness_ms']:.3f} ms")  # fmt: skip


if __name__ == "__main__":
    main()
