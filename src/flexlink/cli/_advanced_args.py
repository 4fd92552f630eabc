"""Options of the sampled controllers (PID family, MPC, H∞/H2, sliding mode).

Added to every command that takes a controller (``design``, ``step``, ...) by
:func:`flexlink.cli._control_args.add_controller_args`::

    --pid [--auto | --kp KP [--kd KD] [--ki KI] [--k-alpha KA]] [--pid-form FORM]
          [--derivative-filter-hz F] [--rate-hz RATE]
    --mpc [--horizon N] [--alpha-max-deg A] [--Q ... --R ...] [--soft-penalty RHO]
          [--mpc-cutoff-hz nyquist|none|HZ]
    --hinf | --h2 [--order K] [--hinf-M M] [--hinf-wb WB] [--hinf-wu WU] [--hinf-walpha WA]
    --smc [--boundary-layer-deg W] [--smc-eta ETA] [--Q ...]
"""

from __future__ import annotations

import argparse
import math
from typing import Any

__all__ = ["add_advanced_args", "advanced_kind", "advanced_controller_from_args"]

KINDS = ("pid", "mpc", "hinf", "h2", "smc")


def add_advanced_args(g: argparse._ArgumentGroup) -> None:
    """Add the options of the sampled controllers to the controller group ``g``."""
    g.add_argument(
        "--pid",
        action="store_true",
        help="PID family u = kp e + ki ∫e − kd θ̇_f − k_alpha α: give --kp/--kd/--ki/--k-alpha "
        "or --auto to tune against the specs",
    )
    g.add_argument("--mpc", action="store_true", help="linear MPC with hard limits (OSQP)")
    g.add_argument("--hinf", action="store_true", help="H-infinity mixed-sensitivity design")
    g.add_argument("--h2", action="store_true", help="H2 design on the same weights")
    g.add_argument("--smc", action="store_true", help="sliding mode with a boundary layer")
    g.add_argument("--kp", type=float, help="PID proportional gain (V/rad)")
    g.add_argument("--kd", type=float, default=None, help="PID derivative gain (V s/rad)")
    g.add_argument("--ki", type=float, default=None, help="PID integral gain (V/(rad s))")
    g.add_argument("--k-alpha", type=float, default=None, help="PID strain-gauge gain on α (V/rad)")
    g.add_argument(
        "--pid-form",
        choices=("auto", "pd", "pd-alpha", "pid", "pid-alpha"),
        default="auto",
        help="with --pid --auto: the structure to tune (auto: the simplest that meets the specs)",
    )
    g.add_argument(
        "--derivative-filter-hz",
        type=float,
        default=50.0,
        help="corner of the hub-rate filter of the PID (Hz, default 50)",
    )
    g.add_argument(
        "--rate-hz",
        type=float,
        default=1000.0,
        help="rate of the sampled controllers (Hz, default 1000, the rig's)",
    )
    g.add_argument("--horizon", type=int, default=50, help="MPC horizon (samples, default 50)")
    g.add_argument(
        "--alpha-max-deg",
        type=float,
        default=None,
        help="MPC tip-deflection limit (deg; default the max_deflection_deg spec)",
    )
    g.add_argument(
        "--soft-penalty",
        type=float,
        default=None,
        help="MPC L1 penalty on the softened deflection limit (per rad and sample, default 1e4)",
    )
    g.add_argument(
        "--mpc-cutoff-hz",
        default="nyquist",
        help="MPC prediction model: the plant's modes up to this frequency (Hz; default "
        "'nyquist', half the rate; 'none': the full model)",
    )
    g.add_argument("--order", type=int, help="H-inf/H2: reduce the controller to this order")
    g.add_argument("--hinf-M", dest="hinf_M", type=float, default=2.0, help="peak |S| (default 2)")
    g.add_argument("--hinf-wb", type=float, help="sensitivity bandwidth (rad/s; default 4/Ts)")
    g.add_argument("--hinf-wu", type=float, help="voltage weight (1/V; default 1.5/vmax)")
    g.add_argument("--hinf-walpha", type=float, help="deflection weight (1/rad; default 1/α_max)")
    g.add_argument(
        "--boundary-layer-deg",
        type=float,
        default=5.0,
        help="sliding mode: boundary-layer width as a hub-angle error (deg, default 5)",
    )
    g.add_argument(
        "--smc-eta", type=float, help="sliding mode: reaching rate (rad/s; default 3.5 x target)"
    )


def advanced_kind(args: argparse.Namespace) -> str | None:
    """The sampled-controller kind asked for, or ``None`` (error if several)."""
    from ..errors import DesignError

    kinds = [k for k in KINDS if getattr(args, k, False)]
    if len(kinds) > 1:
        raise DesignError(f"choose one controller kind; got --{' and --'.join(kinds)}")
    if kinds:
        clash = [
            o for o in ("lqr", "place", "design") if getattr(args, o, None) not in (None, False)
        ]
        if clash:
            raise DesignError(f"--{kinds[0]} cannot be combined with --{clash[0]}")
        if getattr(args, "auto", False) and kinds[0] != "pid":
            raise DesignError(f"--auto tunes LQR or --pid; not --{kinds[0]}")
        for o in ("integral", "shaping", "feedforward"):
            if getattr(args, o, None):
                raise DesignError(f"--{o} applies to state feedback, not to --{kinds[0]}")
    if not kinds or kinds[0] != "pid":
        for o in ("kp", "kd", "ki", "k_alpha"):
            if getattr(args, o, None) is not None:
                raise DesignError(f"--{o.replace('_', '-')} needs --pid")
    return kinds[0] if kinds else None


def advanced_controller_from_args(args: argparse.Namespace, lin: Any, specs: Any) -> Any:
    """Design the sampled controller the options ask for (see :func:`advanced_kind`).

    Returns a :class:`flexlink.sim.controller.Controller`; design data (PID tuning, H∞
    γ) is in its ``design_info`` attribute.
    """
    from ..errors import DesignError

    kind = advanced_kind(args)
    rate = float(args.rate_hz)
    target = float(getattr(args, "target_deg", 80.0) or 80.0)
    vmax = getattr(args, "vmax", None) or specs.peak_voltage or 10.0
    amax = args.alpha_max_deg if args.alpha_max_deg is not None else specs.max_deflection_deg
    if kind == "pid":
        from ..control.pid import PID, tune_pid
        from ..control.simulate import deflection_output, hub_output

        if args.auto:
            if args.kp is not None:
                raise DesignError("--pid --auto chooses the gains; do not give --kp")
            res = tune_pid(
                lin,
                specs,
                form=args.pid_form,
                margin=float(args.margin),
                target_deg=target,
                derivative_filter_hz=float(args.derivative_filter_hz),
                rate_hz=rate,
                u_max=vmax,
                seed=int(args.seed),
            )
            c = res.controller
            c.design_info = res.to_dict()
            return c
        if args.kp is None:
            raise DesignError("--pid needs --kp (and --kd, --ki, --k-alpha) or --auto")
        c = PID(
            kp=args.kp,
            kd=args.kd or 0.0,
            ki=args.ki or 0.0,
            k_alpha=args.k_alpha or 0.0,
            derivative_filter_hz=float(args.derivative_filter_hz),
            rate_hz=rate,
            u_max=vmax,
            theta=hub_output(lin),
            alpha=deflection_output(lin),
        )
        c.design_info = {"pid": c.gains(), "form": c.form}
        return c
    if kind == "mpc":
        from ..control.mpc import SOFT_L1, mpc

        c = mpc(
            lin,
            horizon=int(args.horizon),
            vmax=float(vmax),
            alpha_max_deg=amax,
            Q=args.Q,
            R=args.R,
            rate_hz=rate,
            target_deg=target,
            soft_l1=SOFT_L1 if args.soft_penalty is None else float(args.soft_penalty),
            cutoff_hz=_cutoff(getattr(args, "mpc_cutoff_hz", "nyquist")),
        )
        c.design_info = {}
        return c
    if kind in ("hinf", "h2"):
        from ..control.hinf import HinfWeights, h2, hinf

        w = HinfWeights(M=args.hinf_M, wb=args.hinf_wb, wu=args.hinf_wu, walpha=args.hinf_walpha)
        f = hinf if kind == "hinf" else h2
        d = f(
            lin,
            weights=w,
            order=args.order,
            rate_hz=rate,
            settling_time=specs.settling_time or 1.0,
            vmax=float(vmax),
            alpha_max_deg=amax or 10.0,
        )
        c = d.controller
        c.design_info = d.to_dict()
        return c
    if kind == "smc":
        from ..control.smc import sliding_mode

        c = sliding_mode(
            lin,
            Q=args.Q,
            eta=args.smc_eta,
            boundary_layer_deg=float(args.boundary_layer_deg),
            rate_hz=rate,
            target_deg=target,
            vmax=float(vmax),
        )
        c.design_info = {
            "S": c.S.tolist(),
            "eta": c.eta,
            "phi": c.phi,
            "q": c.q,
            "gain_design": c.design,
        }
        return c
    raise DesignError(f"unknown controller kind {kind!r}")  # pragma: no cover


def _cutoff(text: Any) -> Any:
    """``--mpc-cutoff-hz``: a frequency (Hz), ``nyquist`` or ``none``."""
    from ..errors import DesignError

    t = str(text).strip().lower()
    if t in ("nyquist", "none"):
        return None if t == "none" else "nyquist"
    try:
        return float(t)
    except ValueError as exc:
        raise DesignError(
            f"--mpc-cutoff-hz must be a frequency in Hz, 'nyquist' or 'none'; got {text!r}"
        ) from exc


def is_sampled(c: Any) -> bool:
    """Whether ``c`` is one of the sampled controllers (runs sample by sample)."""
    from ..sim.closed_loop import LinearController
    from ..sim.controller import Controller

    return isinstance(c, Controller) and not isinstance(c, LinearController)


def finite(v: Any) -> Any:
    """JSON-friendly: NaN/inf to ``None``."""
    return v if not isinstance(v, float) or math.isfinite(v) else None
