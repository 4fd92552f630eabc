"""``flexlink fit``: fit model parameters to a closed-loop lab log by replaying its
recorded controller (a grey-box fit; :mod:`flexlink.rig.fit`)."""

from __future__ import annotations

import argparse

from ._common import add_set_arg, print_json
from .identify import add_log_args, log_from_args

__all__ = ["register", "run"]


def _bound(text: str) -> tuple[str, tuple[float, float]]:
    from ..errors import ParameterError

    name, eq, rng = text.partition("=")
    lo, colon, hi = rng.partition(":")
    try:
        if not (eq and colon):
            raise ValueError
        return name.strip(), (float(lo), float(hi))
    except ValueError as exc:
        raise ParameterError(f"--bound {text!r}: write NAME=LOWER:UPPER, e.g. EI_1=1:5") from exc


def _filter(text: str | None) -> tuple[float, float] | None:
    from ..errors import ParameterError

    if text is None:
        return None
    wc, colon, zeta = text.partition(":")
    try:
        if not colon:
            raise ValueError
        return float(wc), float(zeta)
    except ValueError as exc:
        raise ParameterError(
            f"--alpha-filter {text!r}: write WC:ZETA (rad/s), e.g. 12.57:0.9"
        ) from exc


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit",
        help="fit model parameters to a closed-loop multi-joint log",
        description="Replays the log's recorded per-joint controller (the 2dsfl profile's "
        "gains) around MODEL linearised at the log's first pose and fits the --free "
        "parameters (and sg_k, a scale of link k's strain-gauge angle) by least squares "
        "on theta_k and alpha_k, from several starting points. Exit 3 when the fit does "
        "not describe the data or the data do not fix it (the reasons are named).",
    )
    add_log_args(p)
    p.add_argument("model", metavar="MODEL", help="bundled model name (arm)")
    add_set_arg(p)
    p.add_argument("--free", action="append", default=[], metavar="NAME[=START]",
                   help="a parameter to fit, from the model's value or START (repeatable; "
                   "sg_k: link k's gauge scale, from 1)")  # fmt: skip
    p.add_argument("--bound", action="append", default=[], metavar="NAME=LO:HI",
                   help="bounds of a free parameter (default START/10 .. 10 START)")  # fmt: skip
    p.add_argument("--starts", type=int, default=4, help="starting points (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the extra starting points")
    p.add_argument("--t-start", type=float, metavar="S", help="residuals from this time (s)")
    p.add_argument("--t-end", type=float, metavar="S", help="residuals up to this time (s)")
    p.add_argument("--min-fit", type=float, default=50.0, metavar="PCT",
                   help="least NRMSE fit of every fitted signal (default 50 %%)")  # fmt: skip
    p.add_argument("--alpha-filter", metavar="WC:ZETA",
                   help="the logged deflections are low-pass filtered: compare the model's "
                   "through wc^2/(s^2 + 2 zeta wc s + wc^2) (rad/s; not in the loop)")  # fmt: skip
    p.add_argument("--alpha-filter-in-loop", action="store_true",
                   help="the controller read the filtered deflections too: the filter is "
                   "part of the replayed loop (with --alpha-filter)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..bondgraph.params import parse_assignments
    from ..rig.fit import fit_replay, parse_free

    free = parse_free(args.free)
    bounds = dict(_bound(b) for b in args.bound)
    log = log_from_args(args)
    r = fit_replay(log, args.model, parse_assignments(args.set), free, bounds=bounds,
                   starts=args.starts, seed=args.seed, t_start=args.t_start,
                   t_end=args.t_end, min_fit=args.min_fit,
                   alpha_filter=_filter(args.alpha_filter),
                   alpha_filter_in_loop=args.alpha_filter_in_loop)  # fmt: skip
    rc = 0 if r.ok else 3
    if args.json:
        print_json(r.to_dict())
        return rc
    w0, w1 = r.window
    print(f"fit of {', '.join(r.free)} on {log.source} ({w0:g}-{w1:g} s), {r.starts} "
          f"start(s), {r.nfev} replays")  # fmt: skip
    print("NRMSE fit before -> after: " + ", ".join(
        f"{s} {r.fit_before[s]:.1f} -> {r.fit_after[s]:.1f} %" for s in r.fit_after))  # fmt: skip
    if not r.ok:
        print("not a valid fit:")
        for why in r.reasons:
            print(f"  {why}")
        return rc
    print(f"{'parameter':12s} {'value':>12s} {'start':>12s} {'ratio':>8s} {'rel. std':>9s}")
    for name, v in r.free.items():
        print(f"{name:12s} {v['value']:12.5g} {v['start']:12.5g} {v['ratio']:8.3g} "
              f"{v['relative_std']:9.2g}")  # fmt: skip
    print(f"largest correlation between estimates {r.correlation_max:.3f}")
    return rc
