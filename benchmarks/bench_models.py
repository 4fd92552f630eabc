"""Model benchmark: time to linearise ``beam`` (both assembly paths) for large N.

Run: ``.venv/bin/python benchmarks/bench_models.py [--json]``. Target (issue 3): ``beam``
with N = 1000 linearises in under 2 s. Reports the best of ``--repeat`` runs for
``zeta = 0`` (the default: banded Cholesky solves only) and ``zeta > 0`` (adds one dense
symmetric eigen-decomposition for the modal damping), for each assembly: ``auto`` (the
default: the bond graph up to N = 200, the direct banded assembly above) and
``bondgraph`` (element capsules through the engine at every N), and for
``assumed-modes``.
"""

from __future__ import annotations

import argparse
import json
import time

from flexlink.models.registry import load_model


def best_time(model: str, over: dict, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        load_model(model, over).linearize()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for assembly in ("auto", "bondgraph"):
        for N in (10, 100, 1000):
            for zeta in (0.0, 0.02):
                over = {"N": N, "zeta": zeta, "assembly": assembly}
                rep = 1 if (assembly == "bondgraph" and N == 1000) else args.repeat
                t = best_time("beam", over, rep)
                rows.append({"model": f"beam/{assembly}", "N": N, "zeta": zeta, "seconds": t})
    for n in (4, 30):
        t = best_time("assumed-modes", {"n_modes": n}, args.repeat)
        rows.append({"model": "assumed-modes", "n_modes": n, "seconds": t})
    if args.json:
        print(json.dumps(rows))
        return
    for r in rows:
        size = f"N={r['N']}, zeta={r['zeta']}" if "N" in r else f"n_modes={r['n_modes']}"
        print(f"{r['model']:15s} {size:22s} {r['seconds'] * 1e3:9.1f} ms")


if __name__ == "__main__":
    main()
