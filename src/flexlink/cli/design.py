"""``flexlink design MODEL``: controllability, and an LQR / pole-placement / automatic design."""

from __future__ import annotations

import argparse
from typing import Any

from ._common import (
    add_model_arg,
    add_quiet_arg,
    add_set_arg,
    atomic_write,
    check_output_path,
    load_from_args,
    print_json,
    progress,
)
from ._control_args import add_controller_args

__all__ = ["register", "run", "design_dict"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "design",
        help="design a state-feedback controller (LQR, pole placement, automatic)",
        description="Check controllability/observability of MODEL and design a state-feedback "
        "controller: --lqr --Q 'diag(...)' --R r, --place=LIST, or --auto (search LQR weights "
        "to meet the Table 5.1 specs). Complex poles are written like -8+23j.",
    )
    add_model_arg(p)
    add_set_arg(p)
    add_controller_args(p)
    p.add_argument("--target-deg", type=float, default=80.0, help="step for --auto (deg)")
    p.add_argument("--t-end", type=float, default=5.0, help="horizon for --auto (s)")
    from .step import add_joint_target_arg

    add_joint_target_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--out",
        metavar="FILE.json",
        help="also write the design (the --json object) to FILE.json, the file that "
        "'flexlink step/run-experiment --design' read",
    )
    add_quiet_arg(p)
    p.set_defaults(func=run)


def design_dict(lin, c, *, specs=None) -> dict:
    """The JSON object of ``flexlink design --json``."""
    from ..control._util import fmt_complex
    from ..control.analysis import controllability, observability

    cr = controllability(lin)
    orep = observability(lin)
    ev = c.closed_loop_eigenvalues(lin)
    d = {
        "K": c.K.tolist(),
        "closed_loop_eigenvalues": [[float(e.real), float(e.imag)] for e in ev],
        "controllable": cr.controllable,
        "observable": orep.observable,
        "states": list(lin.states),
        "controllability_margin": cr.margin,
        "observability_margin": orep.margin,
        "poles": [fmt_complex(e) for e in ev],
        "kind": c.kind,
    }
    if c.Ki is not None:
        d["Ki"] = c.Ki.tolist()
    if "Q" in c.info:
        d["Q"] = c.info["Q"]
        d["R"] = c.info["R"]
    if "auto" in c.info:
        a = c.info["auto"]
        d["Q"], d["R"] = a["Q"], a["R"]
        d["specs"] = a["specs"]
        d["metrics"] = a["metrics"]
        d["feasible"] = a["feasible"]
        d["log_weights"] = a["log_weights"]
    d["controller"] = c.to_dict()
    return d


def sampled_design_dict(lin, c, args) -> dict:
    """The ``design --json`` object of a sampled controller (PID, MPC, H-inf, SMC).

    The keys of ``design --auto`` plus the kind's own: ``"pid"`` (gains, filter, rate)
    for --pid, ``"hinf"`` (γ, weights, orders) for --hinf/--h2, ``"smc"`` for --smc.
    ``metrics`` and ``specs`` are those of the sampled step (``--target-deg``,
    ``--t-end``) on this model. ``closed_loop_eigenvalues``/``poles``: the linear loop
    (PID: continuous; the others: ``ln(z)/T`` of the sampled loop — MPC while no
    constraint is active, SMC inside the boundary layer). A key that does not apply to
    the kind (``K`` of a dynamic controller, ``Q``/``R`` of one without weights,
    ``log_weights`` outside the LQR search) is ``null`` and named with the reason in
    ``"not_applicable"``.
    """
    import numpy as np

    from ..control._sampled import step_of
    from ..control._util import fmt_complex
    from ..control.analysis import controllability, observability
    from ._control_args import specs_from_args

    specs = specs_from_args(args)
    info = dict(getattr(c, "design_info", {}) or {})
    cr, orep = controllability(lin), observability(lin)
    if c.kind == "pid" and "metrics" in info:
        metrics = info["metrics"]
    else:
        from ..sim.options import StepOptions

        _, m = step_of(lin, c, StepOptions.from_deg(args.target_deg, t_end=args.t_end))
        metrics = {k: v for k, v in m.to_dict().items() if k != "flags"}
    table = specs.check(metrics)
    ev = c.closed_loop_eigenvalues(lin) if hasattr(c, "closed_loop_eigenvalues") else None
    na = _not_applicable(c, ev)
    if c.kind == "mpc":
        K = c.K.tolist()
    elif c.kind == "smc":
        K = (-c.layer_gain()).tolist()  # u = u_s − K x̃ inside the boundary layer
    else:
        K = None
    d = {
        "K": K,
        "closed_loop_eigenvalues": None
        if ev is None
        else [[float(e.real), float(e.imag)] for e in ev],
        "controllable": cr.controllable,
        "observable": orep.observable,
        "states": list(lin.states),
        "controllability_margin": cr.margin,
        "observability_margin": orep.margin,
        "poles": None if ev is None else [fmt_complex(e) for e in ev],
        "kind": c.kind,
        "Q": c.Q.tolist() if hasattr(c, "Q") else None,
        "R": c.R.tolist() if hasattr(c, "R") else None,
        "specs": table.to_dict(),
        "metrics": metrics,
        "feasible": bool(info.get("feasible", table.passed)),
        "log_weights": None,
        "controller": c.to_dict(),
        "assumptions": c.assumptions(),
        "not_applicable": na,
    }
    if c.kind == "pid":
        d["pid"] = c.gains()
        d["form"] = c.form
        if "tried" in info:
            d["tried"] = info["tried"]
            d["evaluations"] = info["evaluations"]
    if c.kind in ("hinf", "h2"):
        d["hinf"] = info
    if c.kind == "smc":
        d["smc"] = info
    if not np.isfinite(d["specs"]["min_margin"]):
        d["specs"]["min_margin"] = None
        na["specs.min_margin"] = "not finite (no spec limit applies)"
    return d


def _not_applicable(c, ev) -> dict:
    """``{key: why}`` for the ``design --auto`` keys that a sampled controller has not."""
    na = {"log_weights": "only the LQR weight search (design --auto) has searched log-weights"}
    if c.kind in ("pid", "hinf", "h2"):
        na["K"] = (
            "dynamic output feedback (a filter/integrator state), not a state-feedback gain"
            if c.kind == "pid"
            else f"dynamic output feedback of order {c.order}, not a state-feedback gain"
        )
    if not hasattr(c, "Q"):
        na["Q"] = "the design has no state weight" + (
            " (its weights are in the 'hinf' block)" if c.kind in ("hinf", "h2") else ""
        )
    if not hasattr(c, "R"):
        na["R"] = "the design has no input weight" + (
            " (its weights are in the 'hinf' block)" if c.kind in ("hinf", "h2") else ""
        )
    if ev is None:
        na["closed_loop_eigenvalues"] = na["poles"] = "the controller has no linear loop"
    return na


def run(args: argparse.Namespace) -> int:
    from ..control.analysis import controllability, observability
    from ..errors import DesignError
    from ._control_args import controller_from_args, has_controller
    from .step import _split_targets

    if args.out:
        check_output_path(args.out, "--out", formats=("json",))
    if _split_targets(args):  # joint targets: the arm's MIMO design at the target pose
        if args.model != "arm":
            raise DesignError("--target theta_k=ANGLE is for the arm model")
        return _run_arm(args)
    from .step import refuse_arm_only

    refuse_arm_only(args)
    lin = load_from_args(args).linearize().dense()
    if not has_controller(args):
        if args.json:
            print_json(
                {
                    "states": lin.states,
                    "controllability": controllability(lin).to_dict(),
                    "observability": observability(lin).to_dict(),
                }
            )
            return 0
        raise DesignError(
            "give a design: --lqr [--Q ... --R ...], --place=LIST, --auto, or one of --pid, "
            "--mpc, --hinf, --h2, --smc"
        )
    with progress(args, "searching LQR weights (--auto)") if args.auto else _nothing():
        c = controller_from_args(args, lin)
    from ._advanced_args import is_sampled

    if is_sampled(c):  # PID, MPC, H-inf, SMC
        d = sampled_design_dict(lin, c, args)
    else:
        d = design_dict(lin, c)
    if args.out:
        import json

        from ._common import to_jsonable

        text = json.dumps(to_jsonable(d), indent=1, allow_nan=False) + "\n"
        atomic_write(args.out, lambda tmp: open(tmp, "w", encoding="utf-8").write(text))
    if args.json:
        print_json(d)
    else:
        _print_text(d)
        if args.out:
            print(f"design written to {args.out} (read it with --design {args.out})")
    return 0 if d.get("feasible", True) else 1


def _nothing() -> Any:
    import contextlib

    return contextlib.nullcontext()


def _run_arm(args: argparse.Namespace) -> int:
    from ..control.arm import arm_design
    from ..errors import DesignError
    from .step import arm_args

    sets, targets, kind, opts = arm_args(args)
    if not kind:
        raise DesignError("give a controller for the arm: --lqg, --mpc, --lqr or --pid (joint PD)")
    d = arm_design(sets, targets, kind, **opts)
    full = d.get("full_linearisation", {"stable": True})
    rc = 0 if full["stable"] else 1  # the loop spills over into the truncated FE modes
    if args.json:
        print_json(d)
        return rc
    tg = {k: round(v, 6) for k, v in d["targets_deg"].items()}
    print(f"{d['kind']} for the arm, targets {tg} deg, inputs {d['inputs']}")
    if "K" in d:
        print(f"K: {len(d['K'])} x {len(d['K'][0])} on {len(d['states'])} states; "
              f"discrete closed loop {'stable' if d['stable'] else 'UNSTABLE'}")  # fmt: skip
        ev = d["closed_loop_eigenvalues"][:6]
        print("slowest closed-loop poles: " + ", ".join(f"{a:.4g}{b:+.4g}j" for a, b in ev))
        if not full["stable"]:
            print(f"UNSTABLE on the full linearisation (max |z| {full['max_abs_z']:.6g}): "
                  "spillover into the truncated FE modes")  # fmt: skip
    else:
        wc = "" if d["omega_c"] is None else f" (omega_c {d['omega_c']:.4g} rad/s)"
        kp = ", ".join(f"{v:.4g}" for v in d["Kp"])
        kd = ", ".join(f"{v:.4g}" for v in d["Kd"])
        print(f"Kp [{kp}] N m/rad, Kd [{kd}] N m s/rad{wc}")
        if not full["stable"]:
            re, im = full["worst_pole_s"]
            print(f"UNSTABLE on the full linearisation (max |z| {full['max_abs_z']:.6g}, "
                  f"growth {re:.4g} 1/s at {im:.4g} rad/s after aliasing): the sampled "
                  "loop destabilises an FE mode above the Nyquist rate (on De Luca's "
                  "arm: link 1's tip rotation, which has no rotary inertia at the elbow; "
                  "--set J_stator_2=0.01 cures it)")  # fmt: skip
        else:
            print(f"discrete closed loop stable on the full linearisation (max |z| "
                  f"{full['max_abs_z']:.6g})")  # fmt: skip
    return rc


def _print_text(d: dict) -> None:
    print(f"controllable: {d['controllable']} (PBH margin {d['controllability_margin']:.3g})")
    print(f"observable:   {d['observable']} (PBH margin {d['observability_margin']:.3g})")
    if d.get("K") is None:
        _print_sampled(d)
        return
    print("K:")
    for s, k in zip(d["states"], d["K"][0], strict=True):
        print(f"  {s:<20} {k: .6g}")
    if "Ki" in d:
        print(f"  {'integral':<20} {d['Ki'][0][0]: .6g}")
    print("closed-loop poles: " + ", ".join(d["poles"]))
    if "Q" in d:
        print("Q diagonal: " + ", ".join(f"{q[i]:.4g}" for i, q in enumerate(d["Q"])))
        print(f"R: {d['R'][0][0]:.4g}")
    if "specs" in d:
        print(f"specs ({'met' if d['specs']['passed'] else 'NOT met'}):")
        for name, row in d["specs"]["table"].items():
            print(
                f"  {name:<24} {row['value']:>9.4g} {row['unit']:<4} limit {row['limit']:<6g} "
                f"margin {100 * row['margin']:6.1f}%  {'pass' if row['passed'] else 'FAIL'}"
            )


def _print_sampled(d: dict) -> None:
    print(f"controller: {d['kind']}  ({d['assumptions']['feedback']} feedback)")
    for key in ("pid", "hinf", "smc"):
        if key in d:
            for k, v in d[key].items():
                if isinstance(v, float | int | str):
                    print(f"  {k:<22} {v:.6g}" if isinstance(v, float) else f"  {k:<22} {v}")
    if d.get("poles"):
        print("closed-loop poles: " + ", ".join(d["poles"]))
    print(f"specs ({'met' if d['specs']['passed'] else 'NOT met'}):")
    for name, row in d["specs"]["table"].items():
        print(
            f"  {name:<24} {row['value']:>9.4g} {row['unit']:<4} limit {row['limit']:<6g} "
            f"margin {100 * row['margin']:6.1f}%  {'pass' if row['passed'] else 'FAIL'}"
        )
