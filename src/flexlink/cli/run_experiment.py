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
        "(row by row), DIR/meta.json and DIR/log.parquet. --model arm: the emulated serial "
        "arm (--set params=2dsfl: the 2-DOF Serial Flexible Link at 500 Hz), --set takes the "
        "arm's and the rig's parameters (NAME_k per joint), joint targets --target "
        "theta_k=ANGLE, --lqr or --pid; per-joint columns theta_k, alpha_k, current_k, ... "
        "(docs/rig.md).",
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
    from .step import add_joint_target_arg

    add_joint_target_arg(p)  # --model arm: the joint targets, e.g. --target theta_1=30deg
    p.add_argument("--t-end", type=float, default=5.0, help="duration (s, default 5)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--calibration", metavar="FILE", help="calibration JSON from 'flexlink calibrate'"
    )
    p.add_argument("--vmax", type=float, default=None, help="voltage clamp (V, default 10)")
    p.add_argument("--imax", type=float, default=None,
                   help="--model arm: current clamp of every joint (A, default 1: the 2dsfl profile's "
                   "imax; per joint "
                   "--set u_max_k=A)")  # fmt: skip
    p.add_argument("--tip-trip-deg", type=float, default=30.0, help="tip trip (deg, default 30)")
    p.add_argument("--hub-limit-deg", type=float, default=180.0,
                   help="hub-angle limits ±DEG (default 180)")  # fmt: skip
    p.add_argument("--watchdog-samples", type=int, default=5,
                   help="samples without a command before the watchdog trips (default 5)")  # fmt: skip
    p.add_argument("--estimator", choices=["differentiator", "kalman", "state"],
                   default="differentiator",
                   help="state estimate from the encoder and strain gauge: filtered "
                   "differentiation (Section 5.5; design model states theta, alpha and rates) "
                   "or a steady-state Kalman filter on the design model (any model: LQG); "
                   "--model arm: 'state' hands the controller the emulated arm's true state "
                   "(the ideal reference run)")  # fmt: skip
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

    if args.model == "arm":
        return _run_arm(args)
    if args.imax is not None:
        raise DesignError("--imax is the arm's current clamp (--model arm); use --vmax")
    if args.estimator == "state":
        raise DesignError("--estimator state is for the emulated arm (--model arm)")
    if args.vmax is None:
        args.vmax = 10.0
    from .step import _split_targets

    if _split_targets(args):
        raise DesignError("--target theta_k=ANGLE is for --model arm; use --target-deg")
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


def _run_arm(args: argparse.Namespace) -> int:
    """``--model arm``: the emulated serial arm (rig/arm_rig.py), per-joint safety and log."""
    import numpy as np

    from ..control.arm import _controller
    from ..control.montecarlo_arm import arm_joint_metrics
    from ..errors import DesignError
    from ..rig.arm_rig import (
        ArmRigDriver,
        ArmRigParameters,
        VirtualArmRig,
        joint_limits,
        run_arm_to_dir,
        split_rig_overrides,
    )
    from ._control_args import specs_from_args
    from .step import arm_args

    if args.rig != "virtual":
        raise DesignError(f"--rig {args.rig}: the arm runs on the emulated rig only (--rig "
                          "virtual); a real 2DSFL backend would subclass MultiJointRig")  # fmt: skip
    for o in ("voltage_step", "voltage_pulse", "free_vibration", "calibration"):
        if getattr(args, o) is not None:
            raise DesignError(f"--{o.replace('_', '-')} is not available for the arm: give "
                              "--lqr or --pid and --target theta_k=ANGLE")  # fmt: skip
    if args.estimator == "kalman":
        raise DesignError("--estimator kalman: for the arm give --lqg (one Kalman filter on "
                          "theta_k and alpha_k); --estimator is differentiator or state")  # fmt: skip
    if args.vmax is not None:
        raise DesignError("--vmax: the emulated arm is current-commanded; use --imax")
    sets_all, targets, kind, opts = arm_args(args)
    if not kind:
        raise DesignError("give a controller for the arm: --lqg, --mpc, --lqr or --pid (joint PD)")
    if not targets:
        raise DesignError("give the arm's joint targets: --target theta_1=30deg [...]")
    from ..bondgraph.params import parse_assignments

    arm_sets, rig_sets = split_rig_overrides(sets_all)
    from ..models.arm_params import resolve_arm

    cfg = resolve_arm(arm_sets)
    rp = ArmRigParameters.from_overrides(cfg, rig_sets)
    from ..rig.arm_rig import DEFAULT_U_MAX as umax_default

    drive = next((j.drive for j in cfg.joints if j.joint == "driven"), "current")
    lims = joint_limits(cfg.n_links, rig_sets,
                        u_max=args.imax if args.imax is not None else umax_default[drive],
                        tip_trip_deg=args.tip_trip_deg, hub_limit_deg=args.hub_limit_deg)  # fmt: skip
    rig = VirtualArmRig(arm_sets, rp, seed=args.seed, paced=args.paced, limits=lims,
                        watchdog_samples=args.watchdog_samples)  # fmt: skip
    design_sets = {**arm_sets, **parse_assignments(args.model_set)}
    with progress(args, "designing the controller"):
        c = _controller(design_sets, targets, kind, dt=rig.dt, **opts)
    driver = ArmRigDriver(c, rig, estimator=args.estimator, omega_c=args.omega_c)
    estimator = "the LQG's Kalman filter on the readings" if driver.own_filter else args.estimator
    ref = np.array([targets.get(f"theta_{k}", cfg.joints[k - 1].q) for k in
                    range(1, cfg.n_links + 1)])  # fmt: skip
    meta = {"seed": args.seed, "experiment": "closed-loop", "model": "arm", "model_set":
            args.model_set, "controller": c.to_dict(), "estimator": estimator,
            "omega_c": args.omega_c,
            "targets_deg": {k: float(np.rad2deg(v)) for k, v in sorted(targets.items())}}  # fmt: skip
    with progress(args, f"running {args.t_end:g} s on the emulated arm"):
        res = run_arm_to_dir(rig, driver, args.t_end, args.out, meta=meta,
                             reference=lambda t: ref)  # fmt: skip
    cols = res.columns
    n = cfg.n_links
    th = {k: cols[f"theta_{k}"] for k in range(1, n + 1)}
    al = {k: cols[f"alpha_{k}"] for k in range(1, n + 1)}
    u = {k + 1: cols[f"{rig.input_name}_{k + 1}"] for k in rig.system.input_joint}
    drives = {k: cfg.joints[k - 1].drive for k in range(1, n + 1)}
    m = arm_joint_metrics(cols["t"], th, al, u, targets, drives, specs_from_args(args),
                          {k: lims[k - 1].u_max for k in u})  # fmt: skip
    import json
    import os

    from ..rig._util import write_json

    meta_path = os.path.join(args.out, "meta.json")
    with open(meta_path, encoding="utf-8") as f:
        done = json.load(f)
    write_json(meta_path, {**done, "metrics": m})
    out = {"kind": c.kind, "model": "arm", "rig": "virtual", "rate_hz": rig.rate_hz, **m,
           "trip": None if res.trip is None else res.trip.to_dict(),
           "n_samples": res.n_samples, "n_clamped": res.n_clamped,
           "deadline_misses": res.deadline_misses, "out": args.out}  # fmt: skip
    if args.json:
        print_json(out)
        return 0
    if res.trip is not None:
        print(f"TRIPPED: {res.trip}")
    print(f"rig                      virtual arm ({', '.join(f'{k}={v}' for k, v in arm_sets.items())}"
          f"), {rig.rate_hz:g} Hz, {rig.input_name}-commanded")  # fmt: skip
    print(f"controller               {c.kind}, estimator {estimator}")
    for name, o in m["outputs"].items():
        print(f"{name} -> {o['target_deg']:g} deg: settling {o['settling_time']:.3f} s, "
              f"overshoot {o['overshoot_pct']:.1f} %, error {o['steady_state_error_pct']:.2f} %  "
              f"specs {'met' if o['specs']['passed'] else 'NOT met'}")  # fmt: skip
    for name, a in m["links"].items():
        print(f"{name}: max {a['max_deflection_deg']:+.2f} deg (limit {a['limit_deg']})")
    for name, ui in m["inputs"].items():
        print(f"{name}: peak {ui['peak']:.4g} {ui['unit']} (limit {ui['limit']})")
    print(f"samples {res.n_samples}, clamped {res.n_clamped}, deadline misses "
          f"{res.deadline_misses}; log in {args.out}")  # fmt: skip
    return 0
