"""Benchmark of log import and identification, side by side with the plain reads a user
would write instead (scipy.io.loadmat, pandas.read_csv / read_parquet).

Run: ``.venv/bin/python benchmarks/bench_import.py [--rows N]``. Prints the best of three
wall times per task. flexlink's import adds the mapping, unit conversion and validation on
top of the same readers; the ratio shows what that costs.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np
import pandas as pd
import scipy.io

from flexlink.rig.identify import identify_log
from flexlink.rig.importer import import_sources
from flexlink.rig.io import load_log
from flexlink.rig.reference import reference_dir


def best(f, n: int = 3) -> float:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=1_000_000, help="rows of the synthetic files")
    a = ap.parse_args()
    lab = os.path.join(reference_dir(), "2dsfl", "lqr_full_10deg.mat")
    rows = []
    rows.append(("2DSFL .mat (51087 x 10 columns), profile 2dsfl",
                 best(lambda: import_sources([lab], profile="2dsfl")),
                 best(lambda: scipy.io.loadmat(lab, squeeze_me=True, struct_as_record=False)),
                 "scipy.io.loadmat"))  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        n = a.rows
        t = np.arange(n) * 1e-3
        df = pd.DataFrame({"t": t, "theta": np.sin(t), "alpha": np.cos(t)})
        csv, pq, mat = (os.path.join(d, f"x.{e}") for e in ("csv", "parquet", "mat"))
        df.to_csv(csv, index=False)
        df.to_parquet(pq)
        scipy.io.savemat(mat, {c: df[c].to_numpy() for c in df})
        rows.append((f"CSV, {n} rows", best(lambda: import_sources([csv])),
                     best(lambda: pd.read_csv(csv)), "pandas.read_csv"))  # fmt: skip
        rows.append((f"Parquet, {n} rows", best(lambda: import_sources([pq])),
                     best(lambda: pd.read_parquet(pq)), "pandas.read_parquet"))  # fmt: skip
        rows.append((f".mat v5, {n} rows", best(lambda: import_sources([mat])),
                     best(lambda: scipy.io.loadmat(mat)), "scipy.io.loadmat"))  # fmt: skip
    print(f"{'task':48s} {'flexlink (s)':>12s} {'peer (s)':>10s}  peer")
    for name, ours, peer, what in rows:
        print(f"{name:48s} {ours:12.3f} {peer:10.3f}  {what}")
    log = load_log(lab, profile="2dsfl")
    t1 = best(lambda: identify_log(log, link=1), 1)
    print(f"\nidentify link 1 of the 2DSFL log (window search + 20 fits): {t1:.2f} s")


if __name__ == "__main__":
    main()
