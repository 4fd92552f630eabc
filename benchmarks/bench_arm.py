"""Benchmark and convergence study of the ``arm`` model.

Run from the repository root::

    PYTHONPATH=src .venv/bin/python benchmarks/bench_arm.py            # timings
    PYTHONPATH=src .venv/bin/python benchmarks/bench_arm.py --convergence

Timings (best of ``--repeat`` runs, wall clock and CPU time of the process):

- linearise a 3-link arm (De Luca's links and hubs, 8 elements per link, 102 states):
  ``load_model`` + ``linearize`` (target < 50 ms);
- simulate De Luca's two-link arm nonlinearly for 2 s of torque pulses (8 elements per
  link, output step 1 ms, internal step 1 ms; target < 0.5 s), with the deviation from
  a run at a quarter of the step (``--accuracy``);
- the same 2 s case in Exudyn (ANCF cables) when ``import exudyn`` works; it is an
  optional peer and is skipped with a message otherwise.

``--convergence`` prints the first four natural frequencies of the straight two-link
De Luca arm (joints free, joints locked) against the exact Euler-Bernoulli chain (the
transfer-matrix reference of ``tests/test_arm_accuracy.py``) for 1 ... 16 finite elements
and 1 ... 8 assumed modes per link.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import numpy as np

from flexlink.models.arm_sim import integrate
from flexlink.models.registry import load_model

ROOT = Path(__file__).resolve().parents[1]


def _best(fn, repeat: int) -> tuple[float, float]:
    """Best wall-clock and best CPU (process) time of ``repeat`` runs (s)."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def pulses(t: np.ndarray) -> np.ndarray:
    """Bang-bang torque pulses: joint 1 +-0.5 N m, joint 2 +-0.2 N m over the first second."""
    u = np.zeros((t.size, 2))
    on, off = t < 0.5, (t >= 0.5) & (t < 1.0)
    u[on, 0], u[off, 0] = 0.5, -0.5
    u[on, 1], u[off, 1] = 0.2, -0.2
    return u


def bench_linearize(repeat: int) -> dict:
    sets = {"params": "deluca", "n_links": 3, "N": 8}
    n = load_model("arm", sets).linearize().n_states
    wall, cpu = _best(lambda: load_model("arm", sets).linearize(), repeat)
    return {"case": "linearize 3-link, N=8", "states": n, "seconds": wall, "cpu_seconds": cpu}


def bench_simulate(repeat: int, accuracy: bool) -> dict:
    s = load_model("arm", {"params": "deluca", "N": 8}).system
    t = np.arange(0.0, 2.0 + 1e-12, 1e-3)
    u = pulses(t)
    x0 = s.initial_state()
    out = {"case": "simulate De Luca 2 s, N=8, h=1 ms", "states": s.nx}
    out["seconds"], out["cpu_seconds"] = _best(lambda: integrate(s, t, u, x0), repeat)
    if accuracy:
        a = integrate(s, t, u, x0).x
        b = integrate(s, t, u, x0, h_max=2.5e-4).x
        for k, i in (("theta_1", 0), ("theta_2", s.i_theta[1])):
            out[f"max |{k}(h) - {k}(h/4)| (rad)"] = float(np.max(np.abs(a[:, i] - b[:, i])))
    return out


def bench_exudyn() -> dict:
    if importlib.util.find_spec("exudyn") is None:
        return {"case": "exudyn", "skipped": "exudyn is not installed (optional peer)"}
    return {"case": "exudyn", "skipped": "the Exudyn ANCF model of the arm is not written yet"}


def _reference():
    spec = importlib.util.spec_from_file_location(
        "arm_ref", ROOT / "tests" / "test_arm_accuracy.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def convergence() -> list[dict]:
    ref = _reference()
    rows = []
    for kinds in (["free", "free"], ["locked", "locked"]):
        links, joints, payload, sets = ref._chain(2, kinds)
        exact = ref.reference_frequencies(links, joints, payload, 4, 200.0)
        rows.append({"joints": kinds[0], "discretisation": "exact", "n": None, "omega": exact})
        for N in (1, 2, 4, 8, 16):
            lin = load_model("arm", {**sets, "N": N}).linearize()
            w = ref.flexible_frequencies(lin, 4)
            rows.append({"joints": kinds[0], "discretisation": "fe", "n": N, "omega": w,
                         "rel_err": np.abs(w - exact) / exact})  # fmt: skip
        for nm in (1, 2, 4, 8):
            lin = load_model(
                "arm", {**sets, "discretisation": "assumed-modes", "n_modes": nm}
            ).linearize()
            w = ref.flexible_frequencies(lin, 4)
            w = np.concatenate([w, np.full(4 - w.size, np.nan)])
            rows.append({"joints": kinds[0], "discretisation": "assumed-modes", "n": nm,
                         "omega": w, "rel_err": np.abs(w - exact) / exact})  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--accuracy", action="store_true", help="also the step-size deviation")
    ap.add_argument("--convergence", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.convergence:
        rows = convergence()
        if args.json:
            print(json.dumps([{k: (v.tolist() if isinstance(v, np.ndarray) else v)
                               for k, v in r.items()} for r in rows]))  # fmt: skip
            return
        for r in rows:
            om = " ".join(f"{x:10.5f}" for x in r["omega"])
            err = " ".join(f"{x:9.1e}" for x in r.get("rel_err", [])) or ""
            print(f"{r['joints']:7s} {r['discretisation']:14s} {str(r['n'] or ''):>3s} {om}  {err}")
        return
    results = [bench_linearize(args.repeat), bench_simulate(args.repeat, args.accuracy)]
    results.append(bench_exudyn())
    if args.json:
        print(json.dumps(results))
        return
    for r in results:
        print(r)


if __name__ == "__main__":
    main()
