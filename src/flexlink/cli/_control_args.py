"""Controller options shared by ``design``, ``step``, ``montecarlo`` and ``run-experiment``.

``add_controller_args(parser)`` adds::

    --lqr [--Q "diag(q1,...)"] [--R r] | --place=LIST | --auto | --design FILE.json
    [--map-gains thesis]
    [--shaping [zv|zvd|ei]] [--integral [--q-integral Q]] [--feedforward]
    [--seed S] [--margin M] [--spec NAME=VALUE ...]

and ``controller_from_args(args, linear_model)`` returns the designed
:class:`flexlink.control.StateFeedback` (or ``None`` when no controller option was
given). ``--place`` takes a comma-separated list that starts with a minus sign, so
write it with ``=``: ``--place=-10,-8+23j,-8-23j,-900``.
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = [
    "add_controller_args",
    "controller_from_args",
    "specs_from_args",
    "has_controller",
    "options_from_args",
]


def add_controller_args(p: argparse.ArgumentParser, *, with_specs: bool = True) -> None:
    """Add the controller options (one of --lqr, --place, --auto, --design)."""
    g = p.add_argument_group("controller")
    mx = g.add_mutually_exclusive_group()
    mx.add_argument(
        "--lqr",
        action="store_true",
        help="LQR design with --Q and --R (defaults Q = I, R = 1; a warning when the model "
        "has more than the thesis's four states and no --Q is given)",
    )
    mx.add_argument(
        "--place",
        metavar="LIST",
        help="pole placement, e.g. --place=-10,-8+23j,-8-23j,-900 (use '=': values start "
        "with a minus sign)",
    )
    mx.add_argument(
        "--auto",
        action="store_true",
        help="search LQR weights to meet the specs (Table 5.1 by default) with 5%% margin",
    )
    mx.add_argument(
        "--design", metavar="FILE", help="a controller saved from 'flexlink design --json'"
    )
    g.add_argument(
        "--map-gains",
        choices=["thesis"],
        default=None,
        help="with --design: map the file's gains onto this model's states by the thesis's "
        "rule (Sections 5.2-5.3: hub gain on the hub, element gains on every element)",
    )
    g.add_argument(
        "--Q",
        dest="Q",
        metavar="Q",
        help='state weight, e.g. "diag(150,1,1,3)", a number (times I) or a JSON matrix; '
        "default the identity I",
    )
    g.add_argument("--R", dest="R", metavar="R", help="input weight (default 1)")
    g.add_argument(
        "--shaping",
        nargs="?",
        const="zv",
        choices=("zv", "zvd", "ei"),
        help="shape the reference against the closed loop's least-damped mode (default zv)",
    )
    g.add_argument(
        "--integral", action="store_true", help="add integral action on the hub-angle error"
    )
    g.add_argument(
        "--q-integral",
        type=float,
        default=100.0,
        help="LQR weight of the integral state with --lqr --integral (default 100)",
    )
    g.add_argument(
        "--feedforward",
        action="store_true",
        help="scale the reference (N-bar) so the DC gain from reference to hub angle is 1",
    )
    g.add_argument("--seed", type=int, default=0, help="seed of the --auto search (default 0)")
    g.add_argument(
        "--margin",
        type=float,
        default=0.05,
        help="required relative margin on every spec for --auto (default 0.05)",
    )
    g.add_argument(
        "--lqg",
        action="store_true",
        help="arm: LQR on one Kalman filter for all joints fed by the encoders theta_k and "
        "strain gauges alpha_k (with --target theta_k=ANGLE)",
    )
    g.add_argument("--input-noise", type=float, metavar="SIGMA",
                   help="arm --lqg: process-noise std on every input, in the input's unit "
                   "(default 5%% of the Bryson input scale)")  # fmt: skip
    g.add_argument("--encoder-noise-deg", type=float,
                   help="arm --lqg: encoder noise std (deg; default 4096-count quantisation)")  # fmt: skip
    g.add_argument("--gauge-noise-deg", type=float,
                   help="arm --lqg: strain-gauge noise std (deg; default 5 mV on 16.5 V/rad)")  # fmt: skip
    g.add_argument("--umax", type=float,
                   help="arm --mpc: hard limit on every |u_k| in the input's unit (A, V or "
                   "N m; default the Bryson input scale: 1 A, 10 V, 5 N m)")  # fmt: skip
    from ._advanced_args import add_advanced_args

    add_advanced_args(g)  # --pid, --mpc, --hinf, --h2, --smc and their options
    if with_specs:
        g.add_argument(
            "--spec",
            action="append",
            default=[],
            metavar="NAME=VALUE",
            help="override a spec limit (settling_time, overshoot_pct, steady_state_error_pct, "
            "max_deflection_deg, peak_voltage); repeatable",
        )


def has_controller(args: argparse.Namespace) -> bool:
    """Whether any controller option was given."""
    return bool(
        getattr(args, "lqr", False)
        or getattr(args, "place", None)
        or getattr(args, "auto", False)
        or getattr(args, "design", None)
        or any(getattr(args, k, False) for k in ("pid", "mpc", "hinf", "h2", "smc"))
        or any(getattr(args, k, None) is not None for k in ("kp", "kd", "ki", "k_alpha"))
    )


def options_from_args(args: argparse.Namespace, **over: Any) -> Any:
    """:class:`flexlink.sim.StepOptions` from ``--target-deg``, ``--t-end``, ``--dt``,
    ``--delay``, ``--vmax`` and ``--sample-rate`` (those the command has); degrees are
    converted here, at the edge."""
    from ..sim.options import StepOptions

    kw: dict[str, Any] = {}
    for opt in ("t_end", "dt", "delay", "vmax", "sample_rate"):
        v = getattr(args, opt, None)
        if v is not None:
            kw[opt] = float(v)
    kw.update(over)
    return StepOptions.from_deg(float(getattr(args, "target_deg", 80.0)), **kw)


def specs_from_args(args: argparse.Namespace) -> Any:
    """:class:`flexlink.control.Specs` from ``--spec NAME=VALUE`` (Table 5.1 otherwise)."""
    from ..control.specs import Specs
    from ..errors import DesignError

    over: dict[str, float] = {}
    for item in getattr(args, "spec", []) or []:
        if "=" not in item:
            raise DesignError(f"--spec expects NAME=VALUE, got {item!r}")
        k, v = (s.strip() for s in item.split("=", 1))
        try:
            over[k] = float(v)
        except ValueError as exc:
            raise DesignError(f"--spec {k}: {v!r} is not a number") from exc
    return Specs.from_dict({**Specs().to_dict(), **over})


def controller_from_args(args: argparse.Namespace, linear_model: Any) -> Any:
    """Design (or load) the controller the options ask for, on ``linear_model``.

    Returns
    -------
    StateFeedback, Controller or None
        ``None`` when no controller option was given; a sampled
        :class:`flexlink.sim.controller.Controller` for --pid, --mpc, --hinf, --h2, --smc. For ``--auto`` the search result
        is in ``controller.info["auto"]`` (weights, metrics, spec table).
    """
    import json
    import os
    from dataclasses import replace

    from ..control import auto as auto_mod
    from ..control._util import hub_index
    from ..control.controller import (
        StateFeedback,
        controller_from_dict,
        lqr_integral,
        with_feedforward,
    )
    from ..control.lqr import lqr
    from ..control.place import place
    from ..control.shaping import make_shaper
    from ..errors import DesignError

    lin = linear_model.dense()
    from ._advanced_args import advanced_controller_from_args, advanced_kind

    specs = specs_from_args(args)  # unknown --spec names are refused for every design kind
    if advanced_kind(args) is not None:  # a sampled controller (PID, MPC, H-inf, SMC)
        return advanced_controller_from_args(args, lin, specs)
    if not has_controller(args):
        for opt in ("Q", "R"):
            if getattr(args, opt, None) is not None:
                raise DesignError(f"--{opt} needs --lqr")
        return None
    if (args.Q is not None or args.R is not None) and not args.lqr:
        raise DesignError("--Q and --R go with --lqr")
    ref = lin.states[hub_index(lin)]
    integral = bool(getattr(args, "integral", False))
    shaping = getattr(args, "shaping", None)
    if args.auto:
        from ..sim.options import StepOptions

        target = float(getattr(args, "target_deg", 80.0) or 80.0)
        t_end = float(getattr(args, "t_end", 5.0) or 5.0)
        res = auto_mod.auto_design(
            lin,
            specs_from_args(args),
            margin=float(args.margin),
            options=StepOptions.from_deg(target, t_end=max(t_end, 2.0)),
            shaping=shaping or False,
            integral=integral,
            seed=int(args.seed),
        )
        c = res.controller
        c.info = {**c.info, "auto": res.to_dict()}
        c.info["auto"].pop("controller", None)
    elif args.design:
        if integral or shaping:
            raise DesignError("--integral/--shaping cannot modify a --design file")
        if not os.path.exists(args.design):
            raise DesignError(f"--design {args.design!r}: no such file")
        try:
            with open(args.design, encoding="utf-8") as fh:
                data = json.load(fh)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DesignError(f"--design {args.design!r}: not a JSON design file: {exc}") from exc
        try:
            if getattr(args, "map_gains", None) == "thesis":
                # Sections 5.2-5.3: gains designed on one model (e.g. one Rayleigh element)
                # applied to another (N elements): hub gain on the hub, each element's
                # gain on the same state of every element
                from ..control.mapping import map_controller

                c = map_controller(controller_from_dict(data, None), lin)
            else:
                c = controller_from_dict(data, lin)
        except DesignError as exc:
            raise DesignError(f"--design {args.design!r}: {exc}") from exc
    elif args.place:
        if integral:
            raise DesignError("--integral needs --lqr or --auto (not --place)")
        res = place(lin, poles=args.place)
        c = StateFeedback(
            res.K,
            lin.states,
            ref,
            kind="place",
            info={"requested_poles": [[p.real, p.imag] for p in res.requested]},
        )
    else:
        if args.Q is None and lin.n_states > 4:
            import sys

            print(
                f"warning: --lqr without --Q uses Q = I on the {lin.n_states} states of "
                f"{lin.name!r}, a weight chosen for nothing in particular; give --Q (e.g. "
                f'"diag(...)" with {lin.n_states} entries)',
                file=sys.stderr,
            )
        Q = args.Q if args.Q is not None else 1.0
        R = args.R if args.R is not None else 1.0
        if integral:
            c = lqr_integral(lin, Q, R, q_integral=float(args.q_integral))
        else:
            res = lqr(lin, Q=Q, R=R)
            c = StateFeedback(
                res.K, lin.states, ref, kind="lqr", info={"Q": res.Q.tolist(), "R": res.R.tolist()}
            )
    if shaping and not args.auto and c.shaper is None:
        mode = auto_mod.dominant_mode(c.closed_loop_eigenvalues(lin))
        if mode is None:
            raise DesignError("--shaping: the closed loop has no oscillatory mode to shape against")
        c = replace(c, shaper=make_shaper(shaping, *mode))
    if getattr(args, "feedforward", False):
        c = with_feedforward(c, lin)
    return c
