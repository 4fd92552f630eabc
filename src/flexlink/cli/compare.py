"""``flexlink compare``: replay a rig log through a model; metrics side by side, NRMSE fit."""

from __future__ import annotations

import argparse

from ._common import add_set_arg, print_json
from ._control_args import add_controller_args
from .identify import add_log_args, log_from_args

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="model against experiment: replay a log through a model",
        description="Replays the logged voltage through MODEL (open loop), or the logged "
        "reference through the controller around MODEL (with controller options or "
        "--closed-loop, which reuses the controller recorded in meta.json).",
    )
    add_log_args(p)
    p.add_argument("model", metavar="MODEL", help="bundled model name or model file")
    add_set_arg(p)
    add_controller_args(p, with_specs=False)
    p.add_argument("--closed-loop", action="store_true",
                   help="replay the reference through the controller stored in meta.json")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="FILE.png", help="overlay plot of theta and alpha")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..control.controller import controller_from_dict
    from ..errors import DesignError
    from ..rig.compare import compare_log, plot_compare
    from ._common import load_from_args
    from ._control_args import controller_from_args

    log = log_from_args(args)
    lin = load_from_args(args).linearize().dense()
    c = controller_from_args(args, lin)
    if c is None and args.closed_loop:
        d = (log.meta or {}).get("controller")
        if not d:
            raise DesignError(f"{log.source}: meta.json records no controller; give controller "
                              "options")  # fmt: skip
        c = controller_from_dict(d, lin)
    r = compare_log(log, lin, controller=c)
    if args.plot:
        plot_compare(r, log, args.plot)
    pub = {k: v for k, v in r.items() if not k.startswith("_")}
    if args.json:
        print_json(pub)
        return 0
    me, mm = r["metrics"]["experiment"], r["metrics"]["model"]
    print(f"{r['mode']} replay of {log.source} through {r['model']}")
    print(f"{'':24s} {'experiment':>12s} {'model':>12s}")
    for k in me:
        print(f"{k:24s} {me[k]:12.4g} {mm[k]:12.4g}")
    f = r["fit"]
    print(f"NRMSE fit: theta {f['theta_nrmse_pct']:.1f} %, alpha {f['alpha_nrmse_pct']:.1f} %")
    return 0
