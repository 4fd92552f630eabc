"""``flexlink run-experiment``: run a controller or an open-loop input on a rig and log it."""

from __future__ import annotations

import argparse
import math

from ._common import add_quiet_arg, add_set_arg, metrics_text, print_json, progress
from ._control_args import add_controller_args

__all__ = ["register", "run"]


def add_rig_args(p: argparse.ArgumentParser) -> None:
    """Rig options shared by run-experiment and calibrate."""
    p.add_argument("--rig", default="virtual", choices=("virtual", "nidaq"),
                   help="rig backend (default virtual: the emulated rig)")  # fmt: skip
    add_set_arg(p)  # rig parameters (docs/rig.md lists them)
    p.add_argument("--paced", action="store_true", help="pace the emulated rig to real time")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run-experiment",
        help="run a controller or open-loop input on a rig, log every sample",
        description="Run on a rig (--rig virtual: the emulated rig). --set NAME=VALUE sets rig "
        "parameters; --model-set sets parameters of the design model. Writes DIR/log.csv "
        "(row by row), DIR/meta.json and DIR/log.parquet.",
    )
    add_rig_args(p)
    p.add_argument("--model", default="lumped", help="model the controller is designed on")
    p.add_argument("--model-set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a design-model parameter (repeatable)")  # fmt: skip
    add_controller_args(p, with_specs=True)
    ol = p.add_mutually_exclusive_group()
    ol.add_argument("--voltage-step", type=float, metavar="V", help="open loop: V volts from t=0")
    ol.add_argument("--voltage-pulse", metavar="V,T", help="open loop: V volts for T s, then 0")
    ol.add_argument("--free-vibration", type=float, metavar="DEG",
                    help="hub held at zero, link released from DEG degrees of tip deflection")  # fmt: skip
    p.add_argument("--target-deg", type=float, default=80.0, help="step target (closed loop)")
    p.add_argument("--t-end", type=float, default=5.0, help="duration (s, default 5)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--calibration", metavar="FILE", help="calibration JSON from 'flexlink calibrate'"
    )
    p.add_argument("--vmax", type=float, default=10.0, help="voltage clamp (V, default 10)")
    p.add_argument("--tip-trip-deg", type=float, default=30.0, help="tip trip (deg, default 30)")
    p.add_argument("--hub-limit-deg", type=float, default=180.0,
                   help="hub-angle limits ±DEG (default 180)")  # fmt: skip
    p.add_argument("--watchdog-samples", type=int, default=5,
                   help="samples without a command before the watchdog trips (default 5)")  # fmt: skip
    p.add_argument("--estimator", choices=["differentiator", "kalman"], default="differentiator",
                   help="state estimate from the encoder and strain gauge: filtered "
                   "differentiation (Section 5.5; design model states theta, alpha and rates) "
                   "or a steady-state Kalman filter on the design model (any model: LQG)")  # fmt: skip
    p.add_argument("--omega-c", type=float, default=200.0,
                   help="corner of the filtered differentiators (rad/s, default 200)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the step metrics as JSON")
    add_quiet_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..bondgraph.params import parse_assignments
    from ..errors import DesignError
    from ..rig.backends import make_rig
    from ..rig.base import Calibration, SafetyLimits
    from ..rig.design import design_model
    from ..rig.experiment import (
        VoltagePulse,
        VoltageStep,
        ZeroVoltage,
        reference_of,
        rig_controller,
        run_to_dir,
    )
    from ._control_args import controller_from_args, has_controller

    open_loop = [o for o in ("voltage_step", "voltage_pulse", "free_vibration")
                 if getattr(args, o) is not None]  # fmt: skip
    if open_loop and has_controller(args):
        raise DesignError(f"--{open_loop[0].replace('_', '-')} is open loop: give no controller")
    if not open_loop and not has_controller(args):
        raise DesignError("give a controller (--lqr/--place/--auto/--design) or an open-loop "
                          "input (--voltage-step, --voltage-pulse, --free-vibration)")  # fmt: skip
    limits = SafetyLimits(v_max=args.vmax, tip_trip_deg=args.tip_trip_deg,
                          hub_min_deg=-args.hub_limit_deg, hub_max_deg=args.hub_limit_deg,
                          watchdog_samples=args.watchdog_samples)  # fmt: skip
    cal = Calibration.load(args.calibration) if args.calibration else None
    overrides = parse_assignments(args.set)
    fv = args.free_vibration
    rig = make_rig(args.rig, overrides=overrides, seed=args.seed, paced=args.paced,
                   hub_locked=fv is not None, alpha0=math.radians(fv or 0.0), limits=limits,
                   calibration=cal)  # fmt: skip
    meta: dict = {"seed": args.seed, "calibration_file": args.calibration}
    reference = None
    target = None
    if fv is not None:
        ctl = ZeroVoltage()
        meta.update(experiment="free-vibration", free_vibration_deg=fv)
    elif args.voltage_step is not None:
        ctl = VoltageStep(args.voltage_step)
        meta.update(experiment="voltage-step", voltage=args.voltage_step)
    elif args.voltage_pulse is not None:
        try:
            v, T = (float(x) for x in args.voltage_pulse.split(","))
        except ValueError as exc:
            raise DesignError(f"--voltage-pulse expects V,T, got {args.voltage_pulse!r}") from exc
        ctl = VoltagePulse(v, T)
        meta.update(experiment="voltage-pulse", voltage=v, pulse_duration=T)
    else:
        lin = design_model(args.model, parse_assignments(args.model_set))
        with progress(args, "designing the controller (--auto search)" if args.auto else
                      "designing the controller"):  # fmt: skip
            c = controller_from_args(args, lin)
        target = math.radians(args.target_deg)
        from ._advanced_args import is_sampled

        if is_sampled(c):  # PID, MPC, H-inf, SMC (full-state ones get a Kalman filter)
            from ..rig.bench import rig_ready

            ctl = rig_ready(c, lin, v_max=args.vmax)
            reference = lambda t: target  # noqa: E731
        else:
            ctl = rig_controller(c, lin, rig.dt, estimator=args.estimator,
                                 omega_c=args.omega_c, v_max=args.vmax)  # fmt: skip
            reference = reference_of(c, target)
        meta.update(experiment="closed-loop", model=args.model, model_set=args.model_set,
                    design_model=lin.name, controller=c.to_dict(), target_deg=args.target_deg,
                    omega_c=args.omega_c, estimator=args.estimator)  # fmt: skip
    with progress(args, f"running {args.t_end:g} s on the {args.rig} rig"):
        res, metrics = run_to_dir(rig, ctl, args.t_end, args.out, meta=meta,
                                  reference=reference, target=target)  # fmt: skip
    out = dict(metrics)
    out["trip"] = None if res.trip is None else res.trip.to_dict()
    out["n_clamped"] = res.n_clamped
    out["deadline_misses"] = res.deadline_misses
    out["out"] = args.out
    if args.json:
        print_json(out)
    else:
        if res.trip is not None:
            print(f"TRIPPED: {res.trip}")
        _print_setup(args, meta)
        if target is not None:
            from ._control_args import specs_from_args

            table = specs_from_args(args).check(metrics)
            print(metrics_text(metrics, args.target_deg, table))
        else:
            print(metrics_text(metrics, 0.0).split("\n", 1)[1])  # no target: open loop
        print(f"samples {res.n_samples}, clamped {res.n_clamped}, deadline misses "
              f"{res.deadline_misses}; log in {args.out}")  # fmt: skip
    return 0


def _print_setup(args: argparse.Namespace, meta: dict) -> None:
    """Which rig, model, controller and gains the run used."""
    print(f"rig                      {args.rig}")
    print(f"experiment               {meta.get('experiment')}")
    if meta.get("experiment") != "closed-loop":
        return
    c = meta["controller"]
    model = meta.get("design_model") or args.model
    extra = f" (--model-set {' '.join(args.model_set)})" if args.model_set else ""
    print(f"design model             {model}{extra}")
    print(f"controller               {c.get('kind', '?')}, estimator {meta.get('estimator')}")
    K = c.get("K")
    states = c.get("states") or []
    if K is not None:
        row = K[0] if K and isinstance(K[0], list) else K
        gains = ", ".join(
            f"{s}={k:.4g}" for s, k in zip(states or range(len(row)), row, strict=False)
        )
        print(f"gains K                  {gains}")
    if c.get("Ki") is not None:
        print(f"integral gain Ki         {c['Ki']}")
