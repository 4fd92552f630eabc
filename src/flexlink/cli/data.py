"""``flexlink data``: the logs and import profiles shipped with flexlink, with their paths.

Use a path wherever a command takes a LOG, e.g.
``flexlink identify $(flexlink data --path 2dsfl) --profile 2dsfl --link 1``."""

from __future__ import annotations

import argparse

from ._common import print_json

__all__ = ["register", "run", "shipped"]


def shipped() -> list[dict[str, str]]:
    """Every shipped log and profile: name, kind, path, description."""
    import os

    from ..rig.profile import bundled_profiles, load_profile
    from ..rig.reference import REFERENCE_RUNS, reference_dir, reference_path

    desc = {
        "voltage_step": "emulated rig (VirtualRig, seed 2024): open loop, 1 V step, 1.5 s",
        "voltage_pulse": "emulated rig: open loop, 3 V for 0.2 s, 1.5 s",
        "lqr": "emulated rig: the thesis's LQR, step to 80 deg, 5 s",
        "free_vibration": "emulated rig: hub held, link released from 5 deg, 5 s",
    }
    out = [{"name": r, "kind": "emulated log", "path": reference_path(r), "description": desc[r]}
           for r in REFERENCE_RUNS]  # fmt: skip
    d = os.path.join(reference_dir(), "2dsfl")
    out.append({"name": "2dsfl", "kind": "real log", "path": os.path.join(d, "lqr_full_10deg.mat"),
                "description": "Quanser 2DSFL, lab LQR run, 102 s at 500 Hz, both stages on "
                "square waves (MIT, aa4cc; read with --profile 2dsfl)"})  # fmt: skip
    out.append({"name": "2dsfl-X2", "kind": "real log", "path": os.path.join(d, "X2_meas.mat"),
                "description": "Quanser 2DSFL: the stage-2 setpoint only (columns 1-3 zero)"})  # fmt: skip
    for name, path in bundled_profiles().items():
        out.append({"name": name, "kind": "profile", "path": path,
                    "description": load_profile(path).description})  # fmt: skip
    return out


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("data", help="list the shipped reference logs and import profiles",
                       description=__doc__)  # fmt: skip
    p.add_argument("--path", metavar="NAME", help="print only the path of NAME")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import DataError

    items = shipped()
    if args.path:
        hit = [i for i in items if i["name"] == args.path and i["kind"] != "profile"]
        if not hit:
            names = ", ".join(i["name"] for i in items if i["kind"] != "profile")
            raise DataError(f"no shipped log {args.path!r} (known: {names})")
        print(hit[0]["path"])
        return 0
    if args.json:
        print_json(items)
        return 0
    w = max(len(i["name"]) for i in items)
    for i in items:
        print(f"{i['name']:<{w}}  {i['kind']:<12s} {i['description']}")
        print(f"{'':<{w}}  {'':<12s} {i['path']}")
    return 0
