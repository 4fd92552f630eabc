"""Engine benchmark: build, causality and A, B, C, D assembly for large chains.

Run: ``.venv/bin/python benchmarks/bench_engine.py`` (or ``make bench``). It prints

1. the scaling table of issue 15: a chain of 1,000 / 10,000 / 100,000 (I, C, R) stages,
   each size in a fresh process (build = capsules + flattening, causality, equations;
   wall and CPU seconds; peak resident memory from ``resource.getrusage``), and the
   fitted exponent ``p`` of ``time ~ N^p`` (wall and CPU);
2. ``beam`` N = 1000 (zeta = 0 and 0.02) linearised through the bond graph and by the
   direct FE assembly, wall and CPU seconds.

``--stages 1000,10000,100000`` and ``--beam-n 1000`` change the sizes, ``--json`` prints
the same as JSON. ``--sizes 10,100,1000,5000`` prints the older per-phase table (chains of
(I, C, R) stages and of thesis Rayleigh capsules, peak traced memory) and the symbolic path
on a 20-stage chain. ``--scaling 1000,10000,100000`` times the (I, C, R) chain alone in this
process and fits the exponent; ``--loader 1000,2000,4000`` writes model files of N
written-out (1-junction, I, R) stages and times loading and linearising them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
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


def one_chain(n: int) -> dict:
    """Build, causality and equations of an n-stage chain in this (fresh) process."""
    w, c = time.perf_counter, time.process_time
    w0, c0 = w(), c()
    flat = icr_chain(n).flatten()
    w1, c1 = w(), c()
    caus = assign_causality(flat)
    w2, c2 = w(), c()
    lin = linearize_flat(flat, caus)
    w3, c3 = w(), c()
    return {
        "stages": n,
        "states": lin.n_states,
        "build_s": round(w1 - w0, 3),
        "causality_s": round(w2 - w1, 3),
        "equations_s": round(w3 - w2, 3),
        "total_s": round(w3 - w0, 3),
        "build_cpu_s": round(c1 - c0, 3),
        "causality_cpu_s": round(c2 - c1, 3),
        "equations_cpu_s": round(c3 - c2, 3),
        "total_cpu_s": round(c3 - c0, 3),
        "peak_rss_MiB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }


def chain_table(sizes: list[int]) -> dict:
    """:func:`one_chain` for each size in a fresh interpreter (clean peak memory)."""
    rows = []
    env = dict(os.environ)
    src = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (src, env.get("PYTHONPATH")) if p)
    for n in sizes:
        out = subprocess.run(
            [sys.executable, os.path.abspath(__file__), "--one-chain", str(n)],
            check=True,
            capture_output=True,
            text=True,
            env=env,
        ).stdout
        rows.append(json.loads(out))
    return {
        "rows": rows,
        "exponent_wall": round(fitted_exponent(sizes, [r["total_s"] for r in rows]), 3),
        "exponent_cpu": round(fitted_exponent(sizes, [r["total_cpu_s"] for r in rows]), 3),
    }


def beam_times(n: int) -> list[dict]:
    """``beam`` N = n linearised through the bond graph and directly (zeta = 0, 0.02).

    With damping, the row ``assembly = "damping matrix only"`` times the modal damping
    matrix alone (``fe.modal_damping_matrix``, a dense symmetric eigen-decomposition),
    which both paths compute first: the floor under both figures (timed after them).
    """
    from flexlink.models import fe
    from flexlink.models.registry import load_model

    for assembly in ("bondgraph", "direct"):  # warm up: imports, first-call costs
        load_model("beam", {"N": 2, "zeta": 0.02, "assembly": assembly}).linearize()
    rows = []
    for zeta in (0.0, 0.02):
        for assembly in ("bondgraph", "direct"):
            w0, c0 = time.perf_counter(), time.process_time()
            lin = load_model("beam", {"N": n, "zeta": zeta, "assembly": assembly}).linearize()
            rows.append(
                {
                    "N": n,
                    "zeta": zeta,
                    "assembly": assembly,
                    "states": lin.n_states,
                    "wall_s": round(time.perf_counter() - w0, 3),
                    "cpu_s": round(time.process_time() - c0, 3),
                }
            )
        if zeta > 0:
            values = load_model("beam", {"N": n, "zeta": zeta}).values
            w0, c0 = time.perf_counter(), time.process_time()
            st = fe.beam_structure(values)
            fe.modal_damping_matrix(st.M, st.K, zeta, st.n_rigid)
            rows.append(
                {
                    "N": n,
                    "zeta": zeta,
                    "assembly": "damping matrix only",
                    "states": 2 * st.M.shape[0],
                    "wall_s": round(time.perf_counter() - w0, 3),
                    "cpu_s": round(time.process_time() - c0, 3),
                }
            )
    return rows


def load_average() -> float:
    try:
        return round(os.getloadavg()[0], 1)
    except OSError:  # pragma: no cover - not on every platform
        return float("nan")


def print_tables(out: dict) -> None:
    t = out["icr_chain"]
    print(
        f"(I, C, R) chain: build (capsules + flatten), causality, equations; wall s, "
        f"CPU s, peak RSS (load average {out['load_average']})"
    )
    print(
        f"{'stages':>7} {'states':>7} {'build':>7} {'causal':>7} {'equat':>7} "
        f"{'total':>7} {'CPU':>7} {'RSS MiB':>8}"
    )
    for r in t["rows"]:
        print(
            f"{r['stages']:>7} {r['states']:>7} {r['build_s']:>7} {r['causality_s']:>7} "
            f"{r['equations_s']:>7} {r['total_s']:>7} {r['total_cpu_s']:>7} {r['peak_rss_MiB']:>8}"
        )
    print(f"fitted exponent (time ~ N^p): p = {t['exponent_wall']} wall, {t['exponent_cpu']} CPU")
    print("\nbeam linearise: through the bond graph vs direct FE assembly")
    print(f"{'N':>5} {'zeta':>5} {'assembly':>19} {'states':>7} {'wall s':>7} {'CPU s':>7}")
    for r in out["beam"]:
        print(
            f"{r['N']:>5} {r['zeta']:>5} {r['assembly']:>19} {r['states']:>7} "
            f"{r['wall_s']:>7} {r['cpu_s']:>7}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--stages", default="1000,10000,100000", help="chain sizes of the table")
    ap.add_argument("--beam-n", type=int, default=1000, help="beam elements (0: skip)")
    ap.add_argument("--one-chain", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--sizes", help="the older per-phase table, e.g. 10,100,1000,5000")
    ap.add_argument("--scaling", help="comma-separated N: the (I, C, R) chain alone, with exponent")
    ap.add_argument("--loader", help="comma-separated N: written-out model files, with exponent")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.one_chain:
        print(json.dumps(one_chain(args.one_chain)))
        return
    if not (args.sizes or args.scaling or args.loader):
        out = {"load_average": load_average()}
        out["icr_chain"] = chain_table([int(x) for x in args.stages.split(",")])
        out["beam"] = beam_times(args.beam_n) if args.beam_n else []
        if args.json:
            print(json.dumps(out, indent=2))
        else:
            print_tables(out)
        return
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
