"""``flexlink montecarlo MODEL``: one nominal design, N perturbed closed-loop steps."""

from __future__ import annotations

import argparse

from ._common import add_model_arg, add_quiet_arg, add_set_arg, print_json, progress
from ._control_args import add_controller_args

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "montecarlo",
        help="Monte Carlo of the closed-loop step under parameter perturbations",
        description="Design the controller once on the nominal MODEL, then simulate N "
        "closed-loop steps (as 'flexlink step') with the physical parameters (all, or those "
        "named by --params) drawn uniformly within ±PERTURB of nominal; print the "
        "distribution of every metric and the fraction meeting the specs.",
    )
    add_model_arg(p)
    add_set_arg(p)
    add_controller_args(p)
    p.add_argument("--n", type=int, default=1000, help="number of samples (default 1000)")
    p.add_argument("--perturb", type=float, default=0.3, help="relative half-width (default 0.3)")
    p.add_argument("--params", help="comma-separated parameter names (default: all numeric)")
    p.add_argument("--target-deg", type=float, default=80.0, help="step target (deg)")
    from .step import add_joint_target_arg

    add_joint_target_arg(p)  # arm: --target theta_k=ANGLE
    p.add_argument("--t-end", type=float, default=5.0, help="simulated time (s)")
    p.add_argument("--dt", type=float, default=1e-3, help="grid (s)")
    p.add_argument("--delay", type=float, help="transport delay (s, whole grid steps)")
    p.add_argument("--vmax", type=float, help="actuator saturation (V)")
    p.add_argument("--sample-rate", type=float,
                   help="digital control at this rate (Hz; the plant ZOH on the grid)")  # fmt: skip
    p.add_argument(
        "--backend",
        choices=("auto", "vectorized", "joblib", "dask"),
        default="auto",
        help="auto (default) = vectorized: in-process, --jobs threads; joblib: --jobs processes; "
        "dask: chunks streamed over a dask.distributed cluster (--scheduler, else a local "
        "cluster of --jobs workers)",
    )
    p.add_argument("--chunk-size", type=int, default=1000,
                   help="samples per chunk (task), default 1000; the numbers do not depend on it")  # fmt: skip
    p.add_argument("--jobs", type=int, default=2,
                   help="threads (vectorized) or processes (joblib), default 2")  # fmt: skip
    p.add_argument("--scheduler", metavar="ADDRESS", help="dask.distributed scheduler address")
    p.add_argument("--keep-traces", nargs="?", const="montecarlo-traces", metavar="DIR",
                   help="also write every sample's trajectories (theta, alpha, u) to DIR "
                   "(default montecarlo-traces/), one chunk_NNNNNN.npz per chunk; by default "
                   "only the metrics are kept")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_quiet_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..bondgraph.params import parse_assignments
    from ..control.montecarlo import monte_carlo
    from ..errors import DesignError
    from ..models.registry import load_model
    from ._control_args import (
        controller_from_args,
        has_controller,
        options_from_args,
        specs_from_args,
    )

    if args.model == "arm":
        return _run_arm(args)
    if not has_controller(args):
        raise DesignError("give a controller: --lqr [--Q ...], --place=LIST, --auto or --design")
    specs = specs_from_args(args)
    over = parse_assignments(args.set)
    lin = load_model(args.model, over).linearize().dense()
    with progress(args, "designing the controller"):
        c = controller_from_args(args, lin)
    params = [s.strip() for s in args.params.split(",") if s.strip()] if args.params else None
    from ._advanced_args import is_sampled

    mc = monte_carlo
    if is_sampled(c):  # PID, MPC, H-inf, SMC: each sample run sample by sample
        from ..rig.bench import monte_carlo_sampled

        if args.sample_rate is not None:
            raise DesignError(f"--{c.kind} runs at --rate-hz; do not give --sample-rate")
        if args.keep_traces is not None:
            raise DesignError(f"--keep-traces is not available for --{c.kind}")

        def mc(model, c, **kw):  # noqa: ANN001 - same call as monte_carlo
            for k in ("backend", "n_jobs", "scheduler", "chunk_size", "keep_traces"):
                kw.pop(k, None)
            return monte_carlo_sampled(model, c, **kw)

    with progress(args, f"Monte Carlo: {args.n} perturbed closed-loop steps"):
        res = mc(
            args.model,
            c,
            n=args.n,
            perturb=args.perturb,
            seed=args.seed,
            params=params,
            base_overrides=over,
            specs=specs,
            options=options_from_args(args),
            backend=args.backend,
            n_jobs=args.jobs,
            scheduler=args.scheduler,
            chunk_size=args.chunk_size,
            keep_traces=args.keep_traces,
        )
    d = res.to_dict()
    if args.json:
        print_json(d)
    else:
        print(
            f"n = {res.n}, parameters perturbed ±{100 * res.perturb:g} %: "
            + ", ".join(res.parameters)
        )
        print(f"{'metric':<24}{'mean':>10}{'min':>10}{'p5':>10}{'p50':>10}{'p95':>10}{'max':>10}")
        for k, s in res.distribution.items():
            print(
                f"{k:<24}"
                + "".join(f"{s[q]:>10.4g}" for q in ("mean", "min", "p5", "p50", "p95", "max"))
            )
        print(f"fraction meeting specs: {res.fraction_meeting_specs:.4f}")
    return 0


def _run_arm(args: argparse.Namespace) -> int:
    """The arm: every sample a nonlinear closed-loop run (control/montecarlo_arm.py)."""
    from ..control.montecarlo_arm import arm_monte_carlo
    from ..errors import DesignError
    from ._control_args import specs_from_args
    from .step import arm_args

    sets, targets, kind, opts = arm_args(args)
    if not kind:
        raise DesignError("give a controller for the arm: --lqr or --pid (joint PD)")
    if not targets:
        raise DesignError("give the arm's joint targets: --target theta_1=30deg [...]")
    if args.backend not in ("auto", "vectorized") or args.scheduler:
        raise DesignError("--backend/--scheduler: the arm's Monte Carlo runs in-process, one "
                          "nonlinear run per sample")  # fmt: skip
    params = [s.strip() for s in args.params.split(",") if s.strip()] if args.params else None
    with progress(args, f"Monte Carlo: {args.n} perturbed nonlinear arm runs"):
        d = arm_monte_carlo(sets, targets, kind, n=args.n, perturb=args.perturb, seed=args.seed,
                            params=params, t_end=args.t_end, dt=args.dt,
                            specs=specs_from_args(args), **opts)  # fmt: skip
    if args.json:
        print_json(d)
        return 0
    print(f"n = {d['n']} nonlinear runs ({d['kind']}), parameters perturbed "
          f"±{100 * d['perturb']:g} %: {', '.join(d['parameters'])}")  # fmt: skip
    head = f"{'metric':<30}{'mean':>10}{'min':>10}{'p5':>10}{'p50':>10}{'p95':>10}{'max':>10}"
    for name, o in d["outputs"].items():
        print(f"{name} -> {d['targets_deg'][name]:g} deg  (meets its specs: "
              f"{o['fraction_meeting_specs']:.3f})")  # fmt: skip
        print(head)
        for k in ("settling_time", "overshoot_pct", "steady_state_error_pct", "rise_time"):
            if k in o:
                q = o[k]
                print(f"  {k:<28}" + "".join(f"{q[c]:>10.4g}" for c in
                                             ("mean", "min", "p5", "p50", "p95", "max")))  # fmt: skip
    for name, a in d["links"].items():
        q = a["max_deflection_deg"]
        print(f"{name}: max |deflection| p50 {q['p50']:.3g} deg, max {q['max']:.3g} deg "
              f"(limit {a['limit_deg']}), within: {a['fraction_passed']:.3f}")  # fmt: skip
    for name, u in d["inputs"].items():
        print(f"{name}: peak p50 {u['peak']['p50']:.4g} {u['unit']} (limit {u['limit']})")
    print(f"fraction meeting specs (every joint, link and input): "
          f"{d['fraction_meeting_specs']:.4f}; blown up: {d['n_blown_up']}")  # fmt: skip
    return 0
