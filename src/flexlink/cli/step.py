"""``flexlink step MODEL``: the closed-loop step of Figs. 5.10/5.12 and its metrics.

A controller option (as for ``flexlink design``) is required for the closed loop;
``--voltage V`` instead applies an open-loop voltage step of V volts (then the
steady-state error is still measured against ``--target-deg``).
"""

from __future__ import annotations

import argparse
from typing import Any

from ._common import (
    PLOT_FORMATS,
    add_model_arg,
    add_quiet_arg,
    add_set_arg,
    check_output_path,
    load_from_args,
    metrics_text,
    print_json,
    progress,
    save_figure,
)
from ._control_args import add_controller_args

__all__ = ["register", "run", "step_result", "add_joint_target_arg", "arm_args", "refuse_arm_only"]


def add_joint_target_arg(p: argparse.ArgumentParser) -> None:
    """``--target theta_k=ANGLE`` (repeatable): joint targets of the ``arm`` model."""
    p.add_argument(
        "--target",
        action="append",
        default=[],
        metavar="theta_k=ANGLE",
        help="arm: target of joint k with its unit, e.g. theta_1=30deg (repeatable; a bare "
        "number is --target-deg)",
    )


def _split_targets(args: argparse.Namespace) -> list[str]:
    """Joint targets (``NAME=VALUE``); a bare number is the ``--target-deg`` it used to
    abbreviate."""
    from ..errors import DesignError

    joint = []
    for item in getattr(args, "target", []) or []:
        if "=" in item:
            joint.append(item)
            continue
        try:
            args.target_deg = float(item)
        except ValueError as exc:
            raise DesignError(f"--target {item!r}: expected theta_k=ANGLE or degrees") from exc
    return joint


_ARM_UNSUPPORTED = ("place", "auto", "design", "hinf", "h2", "smc", "shaping",
                    "integral", "feedforward", "map_gains", "Q", "ki", "k_alpha")  # fmt: skip


_ARM_ONLY = ("lqg", "input_noise", "encoder_noise_deg", "gauge_noise_deg", "umax")


def refuse_arm_only(args: argparse.Namespace) -> None:
    """Arm-only options without joint targets: a named error (exit 2)."""
    from ..errors import DesignError

    for opt in _ARM_ONLY:
        if getattr(args, opt, None) not in (None, False):
            raise DesignError(
                f"--{opt.replace('_', '-')} is for the arm's joint targets (--target "
                "theta_k=ANGLE); a single link's LQG is 'run-experiment --estimator kalman'"
            )


def arm_args(args: argparse.Namespace) -> tuple[dict, dict, str, dict]:
    """``(sets, targets, kind, options)`` of an ``arm`` design or step from the CLI options.

    ``--lqr`` is the MIMO LQR, ``--lqg`` the LQR on a Kalman filter (``--input-noise``,
    ``--encoder-noise-deg``, ``--gauge-noise-deg``), ``--mpc`` the MPC with hard limits
    (``--horizon``, ``--umax``, ``--alpha-max-deg``, ``--soft-penalty``), ``--pid`` the
    decentralised joint PD (``--kp``/``--kd`` in N m/rad and N m s/rad on every joint);
    other controller options are refused by name.
    """
    from ..bondgraph.params import parse_assignments
    from ..control.arm import parse_joint_targets
    from ..errors import DesignError

    targets = parse_joint_targets(_split_targets(args))
    for opt in _ARM_UNSUPPORTED:
        v = getattr(args, opt, None)
        if v not in (None, False, "", []):
            flag = opt.replace("_", "-") if opt != "Q" else "Q"
            raise DesignError(f"--{flag} is not available for the arm: use --lqr or --pid")
    kinds = [k for k in ("lqr", "lqg", "mpc", "pid") if getattr(args, k, False)]
    if len(kinds) > 1:
        raise DesignError(
            f"choose one of --lqr, --lqg, --mpc and --pid; got --{' and --'.join(kinds)}"
        )
    kind = {"pid": "pd"}.get(kinds[0], kinds[0]) if kinds else ""
    opts: dict = {}
    import math

    for opt, key, scale in (("input_noise", "input_noise", 1.0),
                            ("encoder_noise_deg", "encoder_noise", math.pi / 180),
                            ("gauge_noise_deg", "gauge_noise", math.pi / 180),
                            ("umax", "u_max", 1.0), ("alpha_max_deg", "alpha_max", math.pi / 180),
                            ("soft_penalty", "soft_l1", 1.0)):  # fmt: skip
        v = getattr(args, opt, None)
        if v is not None:
            opts[key] = float(v) * scale
    if kind == "mpc":
        opts["horizon"] = int(getattr(args, "horizon", 50))
    if getattr(args, "R", None) is not None:
        try:
            opts["R"] = float(args.R)
        except ValueError as exc:
            raise DesignError(f"--R {args.R!r}: the arm takes one number (R = r I)") from exc
    for k in ("kp", "kd"):
        if getattr(args, k, None) is not None:
            opts[k.capitalize()] = float(getattr(args, k))
    return parse_assignments(getattr(args, "set", [])), targets, kind, opts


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
    add_joint_target_arg(p)
    p.add_argument("--t-end", type=float, default=5.0, help="simulated time (s), default 5")
    p.add_argument("--dt", type=float, default=1e-3, help="report grid (s), default 1e-3")
    p.add_argument("--delay", type=float, default=0.0, help="transport delay (s)")
    p.add_argument("--vmax", type=float, help="actuator saturation (V)")
    p.add_argument("--sample-rate", type=float, help="digital control at this rate (Hz)")
    p.add_argument(
        "--plot",
        metavar="FILE.png",
        help="write a plot of θ, α and V; the format follows the suffix (.png, .pdf, .svg)",
    )
    p.add_argument("--csv", metavar="FILE", help="write the time histories as CSV")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_quiet_arg(p)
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


def _run_arm(args: argparse.Namespace) -> int:
    from ..control.arm import arm_step
    from ..errors import DesignError
    from ._control_args import specs_from_args

    for opt in ("voltage", "vmax", "sample_rate", "plot", "csv"):
        if getattr(args, opt, None) is not None:
            raise DesignError(f"--{opt.replace('_', '-')} is not available for the arm yet")
    if args.delay:
        raise DesignError("--delay is not available for the arm yet")
    sets, targets, kind, opts = arm_args(args)
    if not kind:
        raise DesignError("give a controller for the arm: --lqg, --mpc, --lqr or --pid (joint PD)")
    out, _ = arm_step(sets, targets, kind, t_end=float(args.t_end), dt=float(args.dt),
                      specs=specs_from_args(args), **opts)  # fmt: skip
    rc = 1 if out["message"] else 0  # the loop blew up: what was computed is printed
    if args.json:
        print_json(out)
        return rc
    print(f"{out['kind']} on the nonlinear arm, {out['t_end']:g} s")
    for name, m in out["outputs"].items():
        print(f"{name} -> {m['target_deg']:g} deg: settling {m['settling_time']:.3f} s, "
              f"overshoot {m['overshoot_pct']:.1f} %, error {m['steady_state_error_pct']:.2f} %  "
              f"specs {'met' if m['specs']['passed'] else 'NOT met'}")  # fmt: skip
    for name, a in out["links"].items():
        print(f"{name}: max {a['max_deflection_deg']:+.2f} deg (limit {a['limit_deg']})")
    for name, u in out["inputs"].items():
        lim = "no limit given" if u["limit"] is None else f"limit {u['limit']}"
        print(f"{name}: peak {u['peak']:.4g} {u['unit']} ({lim})")
    if out["message"]:
        print(out["message"])
    return rc


def run(args: argparse.Namespace) -> int:
    import math

    from ..errors import UsageError
    from ._control_args import specs_from_args

    if _split_targets(args):  # joint targets: the arm's MIMO loop on the nonlinear arm
        if args.model == "arm":
            return _run_arm(args)
        from ..errors import DesignError

        raise DesignError("--target theta_k=ANGLE is for the arm model; use --target-deg")
    refuse_arm_only(args)
    # arguments first, before any model is loaded or library imported
    if not math.isfinite(args.target_deg) or args.target_deg == 0:
        raise UsageError("--target-deg must be finite and non-zero")
    if args.plot:
        check_output_path(args.plot, "--plot", formats=PLOT_FORMATS)
    if args.csv:
        check_output_path(args.csv, "--csv")
    specs = specs_from_args(args)
    label = "searching LQR weights (--auto), then simulating" if args.auto else "simulating"
    with progress(args, label) if args.auto else _nothing():
        out, res, lin, target, _ = step_result(args)
    md = {k: v for k, v in out.items() if k not in ("specs", "K", "states")}
    if args.csv:
        res.to_csv(args.csv)
    if args.plot:
        _plot(res, lin, args.plot, target)
    if args.json:
        print_json(out)
    else:
        print(metrics_text(_metric_part(md), args.target_deg, specs.check(md)))
    return 0


def _metric_part(md: dict) -> dict:
    """The step metrics of ``md`` (without a sampled controller's extra keys)."""
    from ..metrics import METRIC_KEYS

    return {k: md[k] for k in (*METRIC_KEYS, "flags") if k in md}


def _nothing() -> Any:
    import contextlib

    return contextlib.nullcontext()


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
    save_figure(fig, path, dpi=110)
    plt.close(fig)
