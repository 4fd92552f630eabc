"""Engine benchmark: build, causality and A, B, C, D assembly for large chains.

Run: ``.venv/bin/python benchmarks/bench_engine.py`` (or ``make bench``).
Reports, for a chain of N (I, C, R) stages and for N thesis Rayleigh capsules in
series, the wall time of each phase and the peak traced memory, for
N = 10, 100, 1000, 5000; and the symbolic path for a chain of N = 20 stages.

``--scaling 1000,10000,100000`` times the (I, C, R) chain alone (build, causality,
equations) and fits the exponent ``p`` of ``time ~ N^p``; ``--loader 1000,2000,4000``
writes model files of N written-out (1-junction, I, R) stages and times loading and
linearising them (``ModelFile`` + ``linearize``), with the fitted exponent.
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc

from flexlink.bondgraph import BondGraph, Capsule, Input
from flexlink.bondgraph.causality import assign_causality
from flexlink.bondgraph.equations import linearize, linearize_flat
from flexlink.models.thesis_rayleigh import PARAMETERS, build_graph


def icr_chain(n: int) -> BondGraph:
    """Se -> n stages of (1-junction with I and R) -> (0-junction with C)."""
    stage = Capsule("stage", ports=("a", "b"), params={"I": 1.0, "C": 1.0, "R": 0.1})
    stage.add("1", "s")
    stage.add("I", "I", I="I")
    stage.add("R", "R", R="R")
    stage.add("0", "p")
    stage.add("C", "C", C="C")
    stage.bond("s", "I")
    stage.bond("s", "R")
    stage.bond("s", "p")
    stage.bond("p", "C")
    stage.expose("a", "s")
    stage.expose("b", "p")
    g = BondGraph(f"icr{n}")
    g.add("Se", "u", effort=Input("u"))
    names = g.chain(stage, "st", n, link=("b", "a"))
    g.bond("u", f"{names[0]}:a")
    g.add("R", "load", R=1.0)
    g.bond(f"{names[-1]}:b", "load")
    return g


def rayleigh_chain(n: int) -> BondGraph:
    return build_graph(PARAMETERS.resolve({"N": n}))


def measure(make, n: int) -> dict:
    """Wall time of each phase (no tracing), then peak memory in a second, traced run."""
    t0 = time.perf_counter()
    g = make(n)
    flat = g.flatten()
    t1 = time.perf_counter()
    caus = assign_causality(flat)
    t2 = time.perf_counter()
    lin = linearize_flat(flat, caus)
    t3 = time.perf_counter()
    tracemalloc.start()
    linearize(make(n))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        "N": n,
        "states": lin.n_states,
        "build_s": round(t1 - t0, 4),
        "causality_s": round(t2 - t1, 4),
        "equations_s": round(t3 - t2, 4),
        "total_s": round(t3 - t0, 4),
        "peak_MiB": round(peak / 2**20, 1),
    }


def fitted_exponent(ns: list[int], ts: list[float]) -> float:
    """Least-squares slope of log t against log N."""
    import numpy as np

    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


def scaling(sizes: list[int]) -> dict:
    rows = []
    for n in sizes:
        t0 = time.perf_counter()
        flat = icr_chain(n).flatten()
        lin = linearize_flat(flat, assign_causality(flat))
        rows.append({"N": n, "states": lin.n_states, "total_s": round(time.perf_counter() - t0, 3)})
    return {
        "rows": rows,
        "exponent": round(fitted_exponent(sizes, [r["total_s"] for r in rows]), 3),
    }


def written_out(n: int) -> str:
    """A model file of n written-out (1-junction, I, R) stages, one table per element."""
    out = [
        'format_version = 1\nname = "w"\n[[elements]]\nname = "u"\nkind = "Se"\n'
        'effort = { input = "u" }\n'
    ]
    for k in range(n):
        out.append(f'[[elements]]\nname = "j{k}"\nkind = "1"\n')
        out.append(f'[[elements]]\nname = "m{k}"\nkind = "I"\nI = 1.0\n')
        out.append(f'[[elements]]\nname = "r{k}"\nkind = "R"\nR = 0.5\n')
    out.append('[[bonds]]\nfrom = "u"\nto = "j0"\n')
    for k in range(n):
        out.append(
            f'[[bonds]]\nfrom = "j{k}"\nto = "m{k}"\n[[bonds]]\nfrom = "j{k}"\nto = "r{k}"\n'
        )
    return "".join(out)


def loader(sizes: list[int]) -> dict:
    import os
    import tempfile

    from flexlink.models.filemodel import load_file_model

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            path = os.path.join(tmp, f"w{n}.toml")
            with open(path, "w") as fh:
                fh.write(written_out(n))
            t0 = time.perf_counter()
            m = load_file_model(path)
            t1 = time.perf_counter()
            m.linearize()
            t2 = time.perf_counter()
            rows.append(
                {
                    "stages": n,
                    "bytes": os.path.getsize(path),
                    "load_s": round(t1 - t0, 3),
                    "linearize_s": round(t2 - t1, 3),
                }
            )
    ts = [r["load_s"] + r["linearize_s"] for r in rows]
    return {"rows": rows, "exponent": round(fitted_exponent(sizes, ts), 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="10,100,1000,5000")
    ap.add_argument("--scaling", help="comma-separated N: the (I, C, R) chain alone, with exponent")
    ap.add_argument("--loader", help="comma-separated N: written-out model files, with exponent")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.scaling or args.loader:
        out = {}
        if args.scaling:
            out["icr_scaling"] = scaling([int(x) for x in args.scaling.split(",")])
        if args.loader:
            out["loader"] = loader([int(x) for x in args.loader.split(",")])
        print(json.dumps(out, indent=2))
        return
    sizes = [int(x) for x in args.sizes.split(",")]
    out = {"icr_chain": [], "rayleigh_chain": []}
    for n in sizes:
        out["icr_chain"].append(measure(icr_chain, n))
        out["rayleigh_chain"].append(measure(rayleigh_chain, n))
    t0 = time.perf_counter()
    icr_chain(20).symbolic()
    out["symbolic_icr_chain_N20_s"] = round(time.perf_counter() - t0, 3)
    if args.json:
        print(json.dumps(out, indent=2))
        return
    for key in ("icr_chain", "rayleigh_chain"):
        print(f"\n{key}: build (capsules + flatten), causality (SCAP), equations (A, B, C, D)")
        print(
            f"{'N':>6} {'states':>7} {'build s':>8} {'causal s':>9} {'equations s':>12} {'total s':>8} {'peak MiB':>9}"
        )
        for r in out[key]:
            print(
                f"{r['N']:>6} {r['states']:>7} {r['build_s']:>8} {r['causality_s']:>9} {r['equations_s']:>12} {r['total_s']:>8} {r['peak_MiB']:>9}"
            )
    print(f"\nsymbolic path, I-C-R chain N = 20: {out['symbolic_icr_chain_N20_s']} s")


if __name__ == "__main__":
    main()
