"""``flexlink bench-controllers MODEL``: every controller on the same step, judged by the specs."""

from __future__ import annotations

import argparse

from ._common import add_model_arg, add_set_arg, print_json

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench-controllers",
        help="run every controller (LQR, PD, PID, MPC, H-inf, SMC, ...) on the same step",
        description="Design every applicable controller on MODEL and run the same step on the "
        "design model, on perturbed plants (stiffness x0.7/x1.3, payload 0/25/50 g) and, with "
        "--rig virtual, on the emulated rig. Prints one table: the step metrics, the Table 5.1 "
        "pass/fail with margins, the worst case over the perturbations, the RMS voltage and "
        "the computation time per sample.",
    )
    add_model_arg(p)
    add_set_arg(p)
    p.add_argument("--rig", choices=("virtual",), help="also run on the emulated rig")
    p.add_argument("--target-deg", type=float, default=80.0, help="step target (deg), default 80")
    from .step import add_joint_target_arg

    add_joint_target_arg(p)  # arm: joint targets (default theta_1=30deg, theta_2=-20deg)
    p.add_argument("--t-end", type=float, default=3.0, help="simulated time (s), default 3")
    p.add_argument(
        "--only",
        metavar="LIST",
        help="comma-separated subset of lqr,place,pd,pd-alpha,pid,mpc,hinf,h2,smc (arm: "
        "pd,lqr,lqg,mpc)",
    )
    p.add_argument("--no-perturb", action="store_true", help="skip the perturbed plants")
    p.add_argument(
        "--spec",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a spec limit (as for flexlink design); repeatable",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the designs and the rig noise")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--out", metavar="DIR", help="write bench.json, bench.csv, bench.txt and bench.png"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math

    from ..bondgraph.params import parse_assignments
    from ..errors import DesignError
    from ..rig.bench import BENCH_KINDS, bench_controllers
    from ._control_args import specs_from_args

    if args.model == "arm":
        return _run_arm(args)
    from .step import _split_targets

    if _split_targets(args):
        raise DesignError("--target theta_k=ANGLE is for the arm model; use --target-deg")
    if not (math.isfinite(args.target_deg) and args.target_deg != 0):
        raise DesignError("--target-deg must be finite and non-zero")
    if not (math.isfinite(args.t_end) and args.t_end > 0):
        raise DesignError("--t-end must be > 0")
    include = None
    if args.only:
        include = [s.strip() for s in args.only.split(",") if s.strip()]
        bad = [k for k in include if k not in BENCH_KINDS]
        if bad:
            raise DesignError(f"--only: unknown controller(s) {bad}; known: {list(BENCH_KINDS)}")
    b = bench_controllers(
        args.model,
        parse_assignments(args.set),
        specs=specs_from_args(args),
        target_deg=args.target_deg,
        t_end=args.t_end,
        include=include,
        perturb=not args.no_perturb,
        rig=args.rig,
        seed=args.seed,
    )
    if args.out:
        from ..rig.bench import plot_bench

        _write_out(args.out, b.to_dict(), b.to_csv_rows(), b.to_text(),
                   lambda path: plot_bench(b, path))  # fmt: skip
    if args.json:
        print_json(b.to_dict())
    else:
        print(b.to_text())
    return 0


def _run_arm(args: argparse.Namespace) -> int:
    """``bench-controllers arm``: joint PD, LQR, LQG and MPC on the nonlinear arm."""
    import math

    from ..bondgraph.params import parse_assignments
    from ..control.arm import parse_joint_targets
    from ..control.arm_bench import (
        ARM_BENCH_KINDS,
        bench_arm,
        bench_arm_csv_rows,
        bench_arm_text,
        pop_runs,
    )
    from ..errors import DesignError
    from ..models.registry import load_model
    from ._control_args import specs_from_args
    from .step import _split_targets

    if args.out:
        _check_out_dir(args.out)  # before the (long) bench
    if not (math.isfinite(args.t_end) and args.t_end > 0):
        raise DesignError("--t-end must be > 0")
    sets = parse_assignments(args.set)
    targets = parse_joint_targets(_split_targets(args))
    if not targets:
        cfg = load_model("arm", sets).cfg
        driven = [k for k, j in enumerate(cfg.joints, start=1) if j.joint == "driven"]
        default = {1: math.radians(30.0), 2: math.radians(-20.0)}
        targets = {f"theta_{k}": default[k] for k in driven if k in default}
    include = None
    if args.only:
        include = [s.strip() for s in args.only.split(",") if s.strip()]
        bad = [k for k in include if k not in ARM_BENCH_KINDS]
        if bad:
            raise DesignError(
                f"--only: unknown controller(s) {bad}; known: {list(ARM_BENCH_KINDS)}"
            )
    specs = specs_from_args(args)
    rig_run = None
    if args.rig == "virtual":

        def rig_run(key: str) -> dict:
            return _arm_rig_run(sets, targets, key, specs, t_end=args.t_end, seed=args.seed)

    b = bench_arm(sets, targets, specs=specs, t_end=args.t_end, include=include,
                  perturb=not args.no_perturb, rig_run=rig_run,
                  keep_runs=bool(args.out))  # fmt: skip
    runs = pop_runs(b)
    if args.out:
        from ..rig.bench import plot_arm_bench

        _write_out(args.out, b, bench_arm_csv_rows(b), bench_arm_text(b),
                   lambda path: plot_arm_bench(b, runs, path))  # fmt: skip
    if args.json:
        print_json(b)
    else:
        print(bench_arm_text(b))
    return 0


def _arm_rig_run(sets: dict, targets: dict, key: str, specs, *, t_end: float, seed: int) -> dict:
    """Controller ``key`` designed at the rig's rate and run on the emulated two-link rig
    (rig/arm_rig.py: encoders, noisy strain gauges, amplifier clamp, friction, delay; the
    state reconstructed from theta_k, alpha_k and filtered rates)."""
    import numpy as np

    from ..control.arm import _controller, _input_scale
    from ..control.arm_bench import flatten_tables
    from ..control.montecarlo_arm import arm_joint_metrics
    from ..errors import FlexlinkError
    from ..rig.arm_rig import ArmRigDriver, VirtualArmRig, split_rig_overrides

    arm_sets, _ = split_rig_overrides(sets)
    rig = VirtualArmRig(arm_sets, seed=seed)
    try:
        c = _controller(arm_sets, targets, key, dt=rig.dt)
    except FlexlinkError as exc:
        return {"passed": False, "error": str(exc)}
    cfg = rig.system.cfg
    ref = np.array([targets.get(f"theta_{k}", cfg.joints[k - 1].q)
                    for k in range(1, cfg.n_links + 1)])  # fmt: skip
    try:
        res = rig.run(ArmRigDriver(c, rig), t_end, reference=lambda t: ref)
    except FlexlinkError as exc:  # the emulated arm blew up
        return {"passed": False, "error": str(exc)}
    cols = res.columns
    n = cfg.n_links
    th = {k: cols[f"theta_{k}"] for k in range(1, n + 1)}
    al = {k: cols[f"alpha_{k}"] for k in range(1, n + 1)}
    u = {k + 1: cols[f"{rig.input_name}_{k + 1}"] for k in rig.system.input_joint}
    drives = {k: cfg.joints[k - 1].drive for k in range(1, n + 1)}
    lims = {k + 1: _input_scale(cfg.joints[k]) for k in rig.system.input_joint}
    m = arm_joint_metrics(cols["t"], th, al, u, targets, drives, specs, lims)
    names = list(rig.system.inputs)
    inputs = {names[j]: v for j, v in enumerate(m["inputs"].values())}
    flat = flatten_tables(m["outputs"], m["links"], inputs, specs)
    trip = None if res.trip is None else res.trip.to_dict()
    return {"metrics": flat["metrics"], "specs": flat["specs"],
            "passed": bool(flat["passed"] and trip is None), "joints": flat["joints"],
            "trip": trip, "n_clamped": int(res.n_clamped), "rate_hz": rig.rate_hz,
            "estimator": "theta_k, alpha_k measured; rates by filtered differentiators"}  # fmt: skip


def _check_out_dir(out: str) -> None:
    import os

    if os.path.exists(out) and not os.path.isdir(out):
        from ..errors import FlexlinkError

        raise FlexlinkError(f"--out {out!r} exists and is not a directory")


def _write_out(out: str, d: dict, csv_rows: list, text: str, plot) -> None:
    """Write the bench ``d`` (bench.json), ``csv_rows`` (bench.csv), ``text`` (bench.txt)
    and ``plot(path)``'s figure (bench.png) into ``out``, atomically per file."""
    import json
    import os

    import matplotlib.pyplot as plt
    import pandas as pd

    from .._io import atomic_write, to_jsonable

    _check_out_dir(out)
    os.makedirs(out, exist_ok=True)
    js = json.dumps(to_jsonable(d), indent=1, allow_nan=False)
    df = pd.DataFrame(csv_rows)

    def write_text(s: str):
        def w(tmp: str) -> None:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(s)

        return w

    atomic_write(os.path.join(out, "bench.json"), write_text(js), suffix=".json")
    atomic_write(os.path.join(out, "bench.csv"), lambda p: df.to_csv(p, index=False), suffix=".csv")
    atomic_write(os.path.join(out, "bench.txt"), write_text(text + "\n"), suffix=".txt")
    plt.close(plot(os.path.join(out, "bench.png")))
