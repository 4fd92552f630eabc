"""``flexlink identify``: natural frequency, damping and K_s (free vibration), motor and
friction parameters (voltage step or pulse) from a rig log."""

from __future__ import annotations

import argparse

from ._common import print_json

__all__ = ["register", "run", "add_log_args", "log_from_args"]


def add_log_args(p: argparse.ArgumentParser) -> None:
    """LOG positional and the import options (mapping, units, calibration)."""
    p.add_argument("log", metavar="LOG", help="log file (.csv, .parquet, .mat) or run directory")
    p.add_argument("--map", action="append", default=[], metavar="COLUMN=FILECOLUMN",
                   help="column mapping, e.g. --map theta=enc (repeatable)")  # fmt: skip
    p.add_argument("--units", action="append", default=[], metavar="COLUMN=UNIT",
                   help="units: t=s|ms, theta=rad|deg|counts, alpha=rad|deg|V (repeatable)")  # fmt: skip
    p.add_argument("--calibration", metavar="FILE", help="calibration JSON (counts, volts)")


def _pairs(items: list[str], opt: str) -> dict[str, str]:
    from ..errors import DataError

    out = {}
    for it in items:
        if "=" not in it:
            raise DataError(f"{opt} expects NAME=VALUE, got {it!r}")
        k, v = (s.strip() for s in it.split("=", 1))
        out[k] = v
    return out


def log_from_args(args: argparse.Namespace):  # noqa: ANN201 - RigLog, imported lazily
    from ..rig.base import Calibration
    from ..rig.io import load_log

    cal = Calibration.load(args.calibration) if args.calibration else None
    return load_log(args.log, mapping=_pairs(args.map, "--map") or None,
                    units=_pairs(args.units, "--units") or None, calibration=cal)  # fmt: skip


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identify", help="identify link frequency/damping/K_s or motor parameters",
                       description="Identify, from a rig log, the link's natural frequency, "
                       "damping and K_s (a free-vibration log) or the motor and friction "
                       "parameters (a voltage step or pulse).")  # fmt: skip
    add_log_args(p)
    p.add_argument("--kind", default="auto", choices=("auto", "free-vibration", "voltage"),
                   help="what the log holds: free-vibration (link frequency, damping, K_s), "
                   "voltage (a voltage step or pulse: motor and friction parameters) or auto "
                   "(decide from the log; default)")  # fmt: skip
    p.add_argument("--Js", type=float, help="link inertia J_s (kg m^2) for K_s = J_s w^2")
    p.add_argument("--mass", type=float, help="link mass (kg), J_s = m L^2/3")
    p.add_argument("--length", type=float, help="link length (m), J_s = m L^2/3")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..rig.identify import identify_log

    log = log_from_args(args)
    r = identify_log(log, kind=args.kind, J_s=args.Js, m=args.mass, L=args.length)
    if args.json:
        print_json(r)
        return 0
    if r["kind"] == "free-vibration":
        ld = r["log_decrement"]
        print(f"free vibration ({log.source})")
        print(f"  omega_n  {r['omega_n']:.4f} rad/s   (log decrement {ld['omega_n']:.4f})")
        print(f"  zeta     {r['zeta']:.5f}         (log decrement {ld['zeta']:.5f}, "
              f"{ld['n_peaks']} peaks)")  # fmt: skip
        ks = "n/a (give --Js or --mass/--length)" if r["K_s"] is None else f"{r['K_s']:.4f} N m/rad"
        print(f"  K_s      {ks}")
    else:
        print(f"voltage test ({log.source})")
        for k in ("K_v", "K_v_eff", "tau_m", "V_coulomb"):
            v = r[k]
            print(
                f"  {k:10s} {'not identifiable from one voltage level' if v is None else f'{v:.5g}'}"
            )
    return 0
