"""``flexlink identify``: natural frequency, damping and K_s (free vibration), motor and
friction parameters (voltage step or pulse) from a rig log."""

from __future__ import annotations

import argparse

from ._common import print_json

__all__ = ["register", "run", "add_log_args", "log_from_args"]


def add_log_args(p: argparse.ArgumentParser, *, several: bool = True) -> None:
    """LOG positional(s) and the import options (profile, mapping, units, calibration)."""
    from .import_ import add_import_args

    p.add_argument("log", metavar="LOG", nargs="+" if several else None,
                   help="log file (.csv/.txt, .parquet, .mat) or run directory; several raw "
                   "files are merged on time")  # fmt: skip
    add_import_args(p)


def _pairs(items: list[str], opt: str) -> dict[str, str]:
    from .import_ import pairs

    return pairs(items, opt)


def log_from_args(args: argparse.Namespace, **kw: object):  # noqa: ANN201 - RigLog, imported lazily
    """Load the log the arguments name, importing raw sources in memory."""
    from ..rig.base import Calibration
    from ..rig.io import load_log

    cal = Calibration.load(args.calibration) if args.calibration else None
    return load_log(args.log, mapping=_pairs(args.map, "--map") or None,
                    units=_pairs(args.units, "--units") or None, calibration=cal,
                    profile=getattr(args, "profile", None),
                    resample=getattr(args, "resample", None), **kw)  # fmt: skip


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identify", help="identify link frequency/damping/K_s or motor parameters",
                       description=__doc__)  # fmt: skip
    add_log_args(p)
    p.add_argument("--kind", default="auto", choices=("auto", "free-vibration", "voltage"))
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
