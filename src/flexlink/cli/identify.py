"""Identify a link's natural frequency, damping and K_s from the free-decay windows of a log
(found automatically, each fitted and checked), motor and friction parameters from an
open-loop voltage step or pulse, or the first resonance of a frequency-response table.
When the data do not identify what was asked it prints ``not identifiable: <reason>`` on
stderr and exits 3, printing no numbers."""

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
                       description="Identify, from a rig log, the link's natural frequency, "
                       "damping and K_s (a free-vibration log) or the motor and friction "
                       "parameters (a voltage step or pulse).")  # fmt: skip
    add_log_args(p)
    p.add_argument("--kind", default="auto",
                   choices=("auto", "free-vibration", "voltage", "voltage-step",
                            "frequency-response"),
                   help="free-vibration: free-decay windows found in the log (default for a "
                   "closed-loop log); voltage: an open-loop voltage step or pulse; "
                   "frequency-response: a table with columns omega, magnitude, phase; auto "
                   "(default) picks voltage for an open-loop log whose hub moves under a "
                   "logged voltage, else free-vibration; voltage-step is another name for voltage")  # fmt: skip
    p.add_argument("--link", type=int, default=1, metavar="K",
                   help="joint/link K of a multi-joint log (default 1)")  # fmt: skip
    p.add_argument("--t-start", type=float, metavar="S", help="search from this time (s)")
    p.add_argument("--t-end", type=float, metavar="S", help="search up to this time (s)")
    p.add_argument("--hold-ratio", type=float, default=None, metavar="R",
                   help="a hub counts as held while its peak-to-peak motion stays below R "
                   "times the link's deflection (default 0.2; a looser hold lets a controller "
                   "damp the link through the hub)")  # fmt: skip
    p.add_argument("--min-r2", type=float, default=None, metavar="R2",
                   help="quality gate: a window's fit must reach this r2 (default 0.99)")  # fmt: skip
    p.add_argument("--Js", type=float, help="link inertia J_s (kg m^2) for K_s = J_s w^2")
    p.add_argument("--mass", type=float, help="link mass (kg), J_s = m L^2/3")
    p.add_argument("--length", type=float, help="link length (m), J_s = m L^2/3")
    p.add_argument("--model", metavar="MODEL",
                   help="take J_s of link K from this model (e.g. --model arm --set "
                   "params=2dsfl), for a link carrying an end mass")  # fmt: skip
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="parameter of --model (repeatable)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _frequency_response(args: argparse.Namespace) -> dict:
    from ..errors import DataError
    from ..rig.identify import frequency_response
    from ..rig.sources import read_source

    if len(args.log) != 1:
        raise DataError("--kind frequency-response reads one table (omega, magnitude, phase)")
    src = read_source(args.log[0])
    names = {"omega": "omega", "magnitude": "magnitude", "phase": "phase"}
    names.update(_pairs(args.map, "--map"))
    units = {"magnitude": "abs", "phase": "deg", "omega": "rad/s"}
    units.update(_pairs(args.units, "--units"))
    cols = {}
    for k, v in names.items():
        if v not in src.signals:
            raise DataError(f"{args.log[0]}: missing column {v!r} for {k} (columns present: "
                            f"{', '.join(src.signals)}); give --map {k}=COLUMN")  # fmt: skip
        cols[k] = src.signals[v].values
    allowed = {"magnitude": ("abs", "dB"), "phase": ("deg", "rad"), "omega": ("rad/s", "Hz")}
    for k, u in units.items():
        if k not in allowed or u not in allowed[k]:
            raise DataError(f"--units {k}={u}: allowed magnitude=abs|dB, phase=deg|rad, "
                            "omega=rad/s|Hz")  # fmt: skip
    import math

    w = cols["omega"] * (2 * math.pi if units["omega"] == "Hz" else 1.0)
    r = frequency_response(w, cols["magnitude"], cols["phase"], db=units["magnitude"] == "dB",
                           degrees=units["phase"] == "deg", source=args.log[0])  # fmt: skip
    r["log"] = args.log[0]
    return r


def run(args: argparse.Namespace) -> int:
    import sys

    from ..rig.identify import NotIdentifiable, identify_log

    try:
        if args.kind == "frequency-response":
            r = _frequency_response(args)
            src = args.log[0]
        else:
            model = None
            if args.model:
                from ._common import load_from_args

                model = load_from_args(args)
            log = log_from_args(args)
            src = log.source
            hold = {} if args.hold_ratio is None else {"hold_ratio": args.hold_ratio}
            if args.min_r2 is not None:
                hold["min_r2"] = args.min_r2
            kind = "voltage" if args.kind == "voltage-step" else args.kind
            r = identify_log(log, kind=kind, J_s=args.Js, m=args.mass, L=args.length,
                             link=args.link, t_start=args.t_start, t_end=args.t_end,
                             model=model, **hold)  # fmt: skip
    except NotIdentifiable as exc:
        print(f"not identifiable: {exc.reason}", file=sys.stderr)
        return 3
    if args.json:
        print_json(r)
        return 0
    if r["kind"] == "frequency-response":
        print(f"first resonance ({src})")
        print(f"  omega_n  {r['omega_n']:.4f} rad/s   (peak at {r['peak_omega']:.4f})")
        print(f"  zeta     {r['zeta']:.5f}         (half-power {r['half_power_zeta']:.5f}), "
              f"fit r2 {r['r2']:.4f} on {r['n_points']} points")  # fmt: skip
    elif r["kind"] == "free-vibration":
        ld = r["log_decrement"]
        print(f"free vibration ({src}, link {r['link']}): {len(r['windows'])} window(s), "
              f"{len(r['rejected'])} rejected")  # fmt: skip
        for w in r["windows"]:
            print(f"  {w['t_start']:9.3f}-{w['t_end']:.3f} s  omega_n {w['omega_n']:.4f} rad/s  "
                  f"zeta {w['zeta']:.5f}  r2 {w['r2']:.4f}  {w['peaks']} peaks")  # fmt: skip
        for w in r["rejected"]:
            print(f"  {w['t_start']:9.3f}-{w['t_end']:.3f} s  rejected: {w['reason']}")
        print(f"  omega_n  {r['omega_n']:.4f} rad/s (spread {r['omega_n_spread']:.4f}; "
              f"log decrement {ld['omega_n']:.4f})")  # fmt: skip
        print(f"  zeta     {r['zeta']:.5f} (spread {r['zeta_spread']:.5f}; log decrement "
              f"{ld['zeta']:.5f})")  # fmt: skip
        ks = "n/a (give --Js, --mass/--length or --model)" if r["K_s"] is None else (
            f"{r['K_s']:.4f} N m/rad (J_s {r['J_s']:.6g} kg m^2, {r['J_s_source']})")  # fmt: skip
        print(f"  K_s      {ks}")
    else:
        print(f"voltage test ({src})")
        for k in ("K_v", "K_v_eff", "tau_m", "V_coulomb"):
            v = r[k]
            print(
                f"  {k:10s} {'not identifiable from one voltage level' if v is None else f'{v:.5g}'}"
            )
    return 0
