"""``flexlink compare``: replay a rig log through a model from the log's own state; metrics
per step side by side, NRMSE fit per output."""

from __future__ import annotations

import argparse
from typing import Any

from ._common import add_set_arg, print_json
from ._control_args import add_controller_args
from .identify import add_log_args, log_from_args

__all__ = ["register", "run", "compare_result"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="model against experiment: replay a log through a model",
        description="Replays the logged input through MODEL (open loop), or the logged "
        "reference through the controller around MODEL (with controller options, or "
        "--closed-loop: the controller recorded in meta.json or found by the profile), "
        "starting from the state estimated at the log's first sample. A log with several "
        "reference changes is scored step by step.",
    )
    add_log_args(p)
    p.add_argument("model", metavar="MODEL", help="bundled model name or model file")
    add_set_arg(p)
    add_controller_args(p, with_specs=False)
    p.add_argument("--closed-loop", action="store_true",
                   help="replay the reference through the controller stored in meta.json or "
                   "found in the file by the profile")  # fmt: skip
    p.add_argument("--target", type=float, metavar="DEG",
                   help="target of the step (deg), for a log without a reference column")  # fmt: skip
    p.add_argument("--input-kind", choices=("voltage", "current", "torque"),
                   help="the log's input kind (default: the profile's, else voltage)")  # fmt: skip
    p.add_argument("--vmax", type=float, metavar="V",
                   help="actuator limit applied in the replay of a voltage-driven model (V)")  # fmt: skip
    p.add_argument("--imax", type=float, metavar="A",
                   help="actuator limit applied in the replay of a current-driven model (A)")  # fmt: skip
    p.add_argument("--replay", choices=("nonlinear", "linear"),
                   help="arm with a multi-joint log: close the recorded controller around the "
                   "nonlinear arm (default; ~25 s of CPU for the lab's 102 s log) or around its "
                   "linearisation (fast); other models replay linear")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="FILE.png",
                   help="overlay plot of theta, alpha and the input (png, pdf or svg)")  # fmt: skip
    p.set_defaults(func=run)


def _u_max(args: argparse.Namespace, kind: str, log) -> float | None:  # noqa: ANN001
    from ..errors import DataError

    if args.vmax is not None and args.imax is not None:
        raise DataError("give --vmax or --imax, not both")
    if args.vmax is not None:
        if kind != "voltage":
            raise DataError(
                f"--vmax limits a voltage input; this replay's input is {kind} (--imax)"
            )
        if not args.vmax > 0:
            raise DataError(f"--vmax must be > 0 V, got {args.vmax}")
        return args.vmax
    if args.imax is not None:
        if kind != "current":
            raise DataError(
                f"--imax limits a current input; this replay's input is {kind} (--vmax)"
            )
        if not args.imax > 0:
            raise DataError(f"--imax must be > 0 A, got {args.imax}")
        return args.imax
    return None


def compare_result(args: argparse.Namespace, lin: Any = None) -> tuple[dict, Any]:
    """``compare``'s result (``--json`` prints its keys without ``_``) and the log.

    ``lin`` (the dense linear model of ``args``) may be given to skip loading the model.
    """
    import math

    from ..control.controller import controller_from_dict
    from ..errors import DesignError
    from ..rig.compare import compare_log, log_input_kind
    from ._common import load_from_args
    from ._control_args import controller_from_args

    log = log_from_args(args)
    model = None
    if lin is None:
        model = load_from_args(args)
        lin = model.linearize().dense()
    replay = getattr(args, "replay", None)
    system = getattr(model, "system", None) if args.model == "arm" else None
    if replay == "nonlinear" and system is None:
        raise DesignError(f"--replay nonlinear: model {args.model!r} has no nonlinear replay "
                          "(the arm has)")  # fmt: skip
    if replay == "linear":
        system = None
    c = controller_from_args(args, lin)
    if c is None and args.closed_loop:
        d = (log.meta or {}).get("controller")
        if not d:
            raise DesignError(f"{log.source}: the log records no controller (meta.json or "
                              "profile); give controller options")  # fmt: skip
        if isinstance(d, dict) and (log.meta or {}).get("model") == "arm" and "stages" not in d:
            raise DesignError(
                f"{log.source}: a log of the emulated arm (run-experiment --model arm, "
                f"controller {d.get('kind')!r} on the arm's full state): compare replays a "
                "multi-joint log only with per-joint gains on [theta_k, alpha_k, rates] (the "
                "2DSFL profile's); re-run the emulated rig instead"
            )
        c = d if isinstance(d, dict) and "stages" in d else controller_from_dict(d, lin)
    kind = args.input_kind or log_input_kind(log)
    r = compare_log(log, lin, controller=c,
                    target=None if args.target is None else math.radians(args.target),
                    input_kind=kind, u_max=_u_max(args, kind, log), nonlinear=system)  # fmt: skip
    return r, log


def run(args: argparse.Namespace) -> int:
    from ..rig.compare import ReplayDiverged, plot_compare
    from ._common import PLOT_FORMATS, check_output_path

    if args.plot:
        check_output_path(args.plot, "--plot", formats=PLOT_FORMATS)
    try:
        r, log = compare_result(args)
    except ReplayDiverged as exc:
        import sys

        print(f"not comparable: {exc.reason}", file=sys.stderr)
        return 3
    if args.plot:
        plot_compare(r, log, args.plot)
    pub = {k: v for k, v in r.items() if not k.startswith("_")}
    if args.json:
        print_json(pub)
        return 0
    lim = "" if r["u_max"] is None else f", limit {r['u_max']:g}"
    print(f"{r['mode']} {r.get('replay', 'linear')} replay of {log.source} through "
          f"{r['model']} ({r['input_kind']} input{lim})")  # fmt: skip
    me, mm = r["metrics"]["experiment"], r["metrics"]["model"]
    blocks = me.items() if isinstance(next(iter(me.values())), dict) else [("", me)]
    for name, e in blocks:
        m = mm[name] if name else mm
        print(f"{name or 'metrics':24s} {'experiment':>12s} {'model':>12s}")
        for k in e:
            print(f"  {k:22s} {e[k]:12.4g} {m[k]:12.4g}")
    if r["steps"]:
        print(f"{len(r['steps'])} steps:")
        for s in r["steps"]:
            j = f"joint {s['joint']} " if "joint" in s else ""
            e, m = s["experiment"], s["model"]
            print(f"  {j}{s['t_start']:8.3f}-{s['t_end']:.3f} s  {s['from_deg']:+.1f} -> "
                  f"{s['target_deg']:+.1f} deg  overshoot {e['overshoot_pct']:.1f} / "
                  f"{m['overshoot_pct']:.1f} %  settling {e['settling_time']:.3f} / "
                  f"{m['settling_time']:.3f} s  (experiment / model)")  # fmt: skip
    f = {k: v for k, v in r["fit"].items() if not k.endswith("_nrmse_pct")}
    print("NRMSE fit: " + ", ".join(f"{k} {v:.1f} %" for k, v in f.items()))
    return 0
