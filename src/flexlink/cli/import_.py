"""``flexlink import``: turn raw rig files (MATLAB .mat, text, Parquet) into a flexlink log.

Prints the mapping it used (source variable -> column, unit conversion, sign, time base), so
that what was read is visible; ``--json`` prints ``{"rows", "columns": {name: {"source",
"unit"}}, "t_start", "t_end", "dt"}``. Without a mapping that tells which variables hold the
columns, it lists every numeric variable with its shape and exits 2."""

from __future__ import annotations

import argparse

from ._common import print_json

__all__ = ["register", "run", "add_import_args", "pairs"]


def pairs(items: list[str], opt: str) -> dict[str, str]:
    """``["a=b", ...]`` -> ``{"a": "b"}`` (a DataError naming ``opt`` otherwise)."""
    from ..errors import DataError

    out = {}
    for it in items:
        if "=" not in it:
            raise DataError(f"{opt} expects NAME=VALUE, got {it!r}")
        k, v = (s.strip() for s in it.split("=", 1))
        out[k] = v
    return out


def add_import_args(p: argparse.ArgumentParser) -> None:
    """The mapping options shared by every command that reads a log."""
    p.add_argument("--profile", metavar="NAME|FILE.toml",
                   help="import profile: bundled 2dsfl or rfl (see 'flexlink data'), or a file")  # fmt: skip
    p.add_argument("--map", action="append", default=[], metavar="COLUMN=SOURCE",
                   help="column mapping, e.g. --map theta=enc or --map theta_1=stage1_X1_meas:0 "
                   "(repeatable; SOURCE may be qualified by the file stem, theta/ans:1)")  # fmt: skip
    p.add_argument("--units", action="append", default=[], metavar="COLUMN=UNIT",
                   help="units: t=s|ms, angles rad|deg|counts, alpha=rad|deg|V, current A, "
                   "voltage V (repeatable)")  # fmt: skip
    p.add_argument("--calibration", metavar="FILE", help="calibration JSON (counts, volts)")
    p.add_argument("--resample", metavar="METHOD[:DT]",
                   help="put sources on different time bases onto one: linear, previous or "
                   "nearest, optionally :DT (s) for a new uniform step")  # fmt: skip


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("import", help="turn raw rig files into a flexlink log (.parquet/.csv)",
                       description=__doc__)  # fmt: skip
    p.add_argument("sources", nargs="+", metavar="SRC",
                   help="raw files (.mat v5/v7/v7.3, .csv/.txt, .parquet); several are merged on time")  # fmt: skip
    add_import_args(p)
    p.add_argument("--out", required=True, metavar="LOG.parquet|LOG.csv", help="log to write")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..rig.base import Calibration
    from ..rig.importer import import_sources, write_log
    from ._common import check_output_path

    check_output_path(args.out, "--out", formats=("parquet", "csv"))
    cal = Calibration.load(args.calibration) if args.calibration else None
    r = import_sources(args.sources, profile=args.profile, mapping=pairs(args.map, "--map"),
                       units=pairs(args.units, "--units"), calibration=cal,
                       resample=args.resample)  # fmt: skip
    write_log(r, args.out)
    if args.json:
        print_json(r.summary())
    else:
        print(r.mapping_text())
        print(f"written to {args.out}")
    return 0
