"""``flexlink step MODEL``: the closed-loop step of Figs. 5.10/5.12 and its metrics.

A controller option (as for ``flexlink design``) is required for the closed loop;
``--voltage V`` instead applies an open-loop voltage step of V volts (then the
steady-state error is still measured against ``--target-deg``).
"""

from __future__ import annotations

import argparse
from typing import Any

from ._common import add_model_arg, add_set_arg, atomic_write, load_from_args, print_json
from ._control_args import add_controller_args

__all__ = ["register", "run", "step_result"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "step",
        help="simulate the tracking step (closed loop) and report the step metrics",
        description="Simulate the tracking loop u = K(x_ref - x) of Figs. 5.10/5.12 from rest, "
        "the step at t = 0, continuous control, on a 1 ms grid including t = 0 (the peak "
        "voltage includes the initial kick). Give a controller option, or --voltage V for an "
        "open-loop voltage step.",
    )
    add_model_arg(p)
    add_set_arg(p)
    add_controller_args(p)
    p.add_argument("--voltage", type=float, help="open-loop voltage step (V) instead of a loop")
    p.add_argument("--target-deg", type=float, default=80.0, help="step target (deg), default 80")
    p.add_argument("--t-end", type=float, default=5.0, help="simulated time (s), default 5")
    p.add_argument("--dt", type=float, default=1e-3, help="report grid (s), default 1e-3")
    p.add_argument("--delay", type=float, default=0.0, help="transport delay (s)")
    p.add_argument("--vmax", type=float, help="actuator saturation (V)")
    p.add_argument("--sample-rate", type=float, help="digital control at this rate (Hz)")
    p.add_argument("--plot", metavar="FILE.png", help="write a plot of θ, α and V")
    p.add_argument("--csv", metavar="FILE", help="write the time histories as CSV")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def step_result(args: argparse.Namespace, lin: Any = None) -> tuple:
    """The object ``step --json`` prints, with the simulation behind it.

    Returns ``(out, res, lin, target, controller)``; ``lin`` (the dense linear model of
    ``args``) may be given to skip loading the model (``flexlink app`` caches it).
    """
    import numpy as np

    from ..control.simulate import metrics_of, step_response
    from ..errors import DesignError
    from ._control_args import (
        controller_from_args,
        has_controller,
        options_from_args,
        specs_from_args,
    )

    specs = specs_from_args(args)
    if lin is None:
        lin = load_from_args(args).linearize().dense()
    target = float(np.deg2rad(args.target_deg))
    if args.target_deg == 0 or not np.isfinite(target):
        raise DesignError("--target-deg must be finite and non-zero")
    if has_controller(args):
        if args.voltage is not None:
            raise DesignError(
                "--voltage is the open-loop step; do not combine it with a controller"
            )
        c = controller_from_args(args, lin)
        if _is_sampled(c):  # PID, MPC, H-inf, SMC: run sample by sample at their rate
            from ..control._sampled import step_of

            if args.sample_rate is not None:
                raise DesignError(f"--{c.kind} runs at --rate-hz; do not give --sample-rate")
            res, m = step_of(lin, c, options_from_args(args))
        else:
            res, m = step_response(lin, c, options_from_args(args))
    elif args.voltage is not None:
        from ..sim.linear import simulate
        from ..sim.signals import Step

        res = simulate(
            lin,
            Step(float(args.voltage)),
            t_end=args.t_end,
            dt=args.dt,
            delay=args.delay,
            vmax=args.vmax,
        )
        m = metrics_of(res, lin, target)
        c = None
    else:
        raise DesignError(
            "give a controller (--lqr, --place=LIST, --auto or --design FILE) or an open-loop "
            "--voltage V"
        )
    md = m.to_dict()
    out = {k: md[k] for k in md}
    out["specs"] = specs.check(md).to_dict()
    if c is not None and _is_sampled(c):
        out.update(_sampled_fields(c, res))
    elif c is not None:
        out["K"] = c.K.tolist()
        out["states"] = list(c.states)
    return out, res, lin, target, c


def run(args: argparse.Namespace) -> int:
    from ._control_args import specs_from_args

    out, res, lin, target, _ = step_result(args)
    md = {k: v for k, v in out.items() if k not in ("specs", "K", "states")}
    specs = specs_from_args(args)
    if args.csv:
        res.to_csv(args.csv)
    if args.plot:
        _plot(res, lin, args.plot, target)
    if args.json:
        print_json(out)
    else:
        for k, v in md.items():
            print(f"{k:<24} {v}")
        print(specs.check(md).to_text())
    return 0


def _is_sampled(c) -> bool:
    from ._advanced_args import is_sampled

    return is_sampled(c)


def _sampled_fields(c, res) -> dict:
    """Extra ``step --json`` keys of a sampled controller (kind, timing, clamping)."""
    d: dict = {"kind": c.kind, "controller": c.to_dict()}
    d["time_per_sample_s"] = res.meta["time_per_sample_s"]
    d["clamped_samples"] = int(res.meta["clamped_samples"])
    if c.kind == "mpc":
        d["solve_time_s"] = c.solve_time_stats()
        d["softened_samples"] = int(c.softened_samples)
        d["fallback_samples"] = int(c.fallback_samples)
        d["K"] = c.K.tolist()  # the unconstrained MPC is this (discrete) LQR
        d["states"] = list(c.inputs)
    elif c.kind == "pid":
        d["pid"] = c.gains()
    return d


def _plot(res, lin, path: str, target: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..control.simulate import deflection_output, hub_output

    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    ax[0].plot(res.t, np.rad2deg(res.output(hub_output(lin))), label="θ")
    ax[0].axhline(np.rad2deg(target), color="0.6", ls="--", lw=0.8, label="target")
    ax[0].set_ylabel("hub angle θ (deg)")
    ax[0].legend(loc="lower right")
    a = deflection_output(lin)
    if a:
        ax[1].plot(res.t, np.rad2deg(res.output(a)))
    ax[1].set_ylabel("tip deflection α (deg)")
    ax[2].plot(res.t, res.u[:, 0])
    ax[2].set_ylabel("voltage V (V)")
    ax[2].set_xlabel("time (s)")
    for x in ax:
        x.grid(True, lw=0.4)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110), suffix=".png")
    plt.close(fig)
