"""``flexlink calibrate``: encoder and strain-gauge checks, written to a calibration JSON."""

from __future__ import annotations

import argparse

from ._common import print_json

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    from .run_experiment import add_rig_args

    p = sub.add_parser(
        "calibrate",
        help="encoder and strain-gauge calibration checks -> calibration JSON",
        description="Guides the checks (encoder direction and counts/rev, strain-gauge offset "
        "at rest and gain from a known tip deflection). On --rig virtual the operator's "
        "actions are emulated, so it runs unattended; on a real rig it prompts.",
    )
    add_rig_args(p)
    p.add_argument("--log", nargs="+", metavar="SRC",
                   help="calibrate on recorded data instead of a rig: the strain-gauge zero "
                   "from the longest span at rest (raw files are imported in memory)")  # fmt: skip
    from .import_ import add_import_args

    add_import_args(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the emulated rig (default 0)")
    p.add_argument("--known-deflection-deg", type=float, default=5.0,
                   help="tip deflection of the gain check (deg, default 5)")  # fmt: skip
    p.add_argument("--samples", type=int, default=1000, help="readings per check (default 1000)")
    p.add_argument("--out", required=True, metavar="FILE", help="calibration JSON to write")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def _run_on_log(args: argparse.Namespace) -> int:
    import datetime

    from .. import __version__
    from ..rig._util import write_json
    from ..rig.base import Calibration
    from ..rig.calibrate import calibration_from_log
    from .identify import log_from_args

    ns = argparse.Namespace(**{**vars(args), "log": args.log})
    log = log_from_args(ns)
    base = Calibration.load(args.calibration) if args.calibration else None
    cal, checks = calibration_from_log(log, base)
    doc = {"calibration": cal.to_dict(), "checks": checks, "rig": "recorded log",
           "log": log.source, "flexlink_version": __version__,
           "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}  # fmt: skip
    write_json(args.out, doc)
    if args.json:
        print_json(doc)
        return 0
    r = checks["rest"]
    print(f"rest span {r['t_start']:.3f}-{r['t_end']:.3f} s of {log.source}")
    for c, v in r["alpha_offset_rad"].items():
        print(f"  {c} offset at rest {v:.6g} rad ({v * 57.29577951308232:.4g} deg)")
    print(f"strain gauge: offset {cal.sg_offset:.6g} V, gain {cal.sg_gain:.6g} rad/V (kept); "
          "counts/rev and direction kept (a recorded log cannot check them)")  # fmt: skip
    print(f"  note: {checks['note']}")
    print(f"written to {args.out}")
    return 0


def run(args: argparse.Namespace) -> int:
    import datetime

    if args.log:
        return _run_on_log(args)

    from .. import __version__
    from ..bondgraph.params import parse_assignments
    from ..rig._util import write_json
    from ..rig.backends import make_rig
    from ..rig.calibrate import OperatorFixture, VirtualFixture, calibrate

    rig = make_rig(args.rig, overrides=parse_assignments(args.set), seed=args.seed,
                   paced=args.paced)  # fmt: skip
    fixture = VirtualFixture(rig) if args.rig == "virtual" else OperatorFixture()
    rig.open()
    try:
        cal, checks = calibrate(rig, fixture, known_deflection_deg=args.known_deflection_deg,
                                n_samples=args.samples)  # fmt: skip
    finally:
        rig.write(0.0)
        rig.close()
    doc = {
        "calibration": cal.to_dict(),
        "checks": checks,
        "rig": args.rig,
        "seed": args.seed if args.rig == "virtual" else None,
        "flexlink_version": __version__,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    write_json(args.out, doc)
    if args.json:
        print_json(doc)
    else:
        e = checks["encoder"]
        print(
            f"encoder: {e['counts_per_rev']:.0f} counts/rev, direction {e['direction']:+d}"
            f"{'' if e['ok'] else '  (differs from the nominal ' + str(e['nominal']) + ')'}"
        )
        print(
            f"strain gauge: offset {cal.sg_offset:.5f} V, gain {cal.sg_gain:.6f} rad/V "
            f"(1/{1 / cal.sg_gain:.3f})"
        )
        print(f"written to {args.out}")
    return 0
