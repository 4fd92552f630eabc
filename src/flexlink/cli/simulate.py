"""``flexlink simulate MODEL --input NAME=EXPR ... --t-end T --dt DT``: open-loop simulation.

``arm`` runs its full nonlinear equations (implicit midpoint rule,
:mod:`flexlink.models.arm_sim`); every other model runs its linear state-space model
with the exact zero-order-hold discretisation. Inputs are expressions in ``t`` of the
safe expression language (:mod:`flexlink.bondgraph.expr`, with ``window(t, t0, t1)`` and
``step(t, t0)``), sampled on the ``--dt`` grid and held over each step; inputs not given
are zero. ``--json`` prints ``{"t": [...], "outputs": {NAME: [...]}, "energy": [...]}``
(``energy``: kinetic + elastic + gravitational energy where the model defines it, else
null). A simulation that blows up stops at the time it happened: what was computed is
printed or written, the message goes to stderr and the exit status is 3.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ._common import add_model_arg, add_set_arg

__all__ = ["register", "run", "OpenLoopResult", "open_loop", "input_signals"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="open-loop simulation of a model with input expressions",
        description="Simulate MODEL open loop: arm with its nonlinear equations, other models "
        "with their linear state-space model (exact zero-order hold). Inputs are expressions "
        "in t (window(t, t0, t1), step(t, t0), sin, ...), held over each --dt step.",
    )
    add_model_arg(p)
    add_set_arg(p)
    p.add_argument(
        "--input",
        action="append",
        default=[],
        metavar="NAME=EXPR",
        help="input signal, e.g. tau_1='0.5*window(t, 0, 0.5)' (repeatable; others are 0)",
    )
    p.add_argument(
        "--x0",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="initial state, e.g. theta_2=0.3 or dtheta_1=1 (rad, rad/s; repeatable)",
    )
    p.add_argument("--t-end", type=float, required=True, metavar="T", help="end time (s)")
    p.add_argument("--dt", type=float, required=True, metavar="DT", help="output step (s)")
    p.add_argument(
        "--out", metavar="FILE", help="write t, outputs, energy to FILE (.csv or .parquet)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


@dataclass
class OpenLoopResult:
    """``t`` (nt,), ``outputs`` {name: (nt,)}, ``energy`` (nt,) or None, ``message``."""

    t: Any
    outputs: dict[str, Any]
    energy: Any
    message: str | None = None


def _assignments(items: list[str], what: str) -> dict[str, str]:
    from ..errors import ParameterError

    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise ParameterError(f"{what} expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        name = name.strip()
        if not name:
            raise ParameterError(f"{what} {item!r}: empty name")
        if name in out:
            raise ParameterError(f"{what} {name} is given twice")
        out[name] = value.strip()
    return out


def _check_arm_input(model: Any, name: str) -> None:
    """A clear error for an input of the arm that is not among its inputs."""
    from ..errors import ParameterError

    base, _, k = name.rpartition("_")
    bases = {"tau": "torque", "current": "current", "voltage": "voltage"}
    if base in bases and k.isdigit():
        k_i = int(k)
        cfg = model.cfg
        if not 1 <= k_i <= cfg.n_links:
            raise ParameterError(
                f"--input {name}: joint {k_i} does not exist (n_links = {cfg.n_links})"
            )
        jk = cfg.joints[k_i - 1]
        if jk.joint != "driven":
            raise ParameterError(
                f"--input {name}: joint {k_i} is {jk.joint} (joint_{k_i} = {jk.joint}) and "
                "takes no input"
            )
        raise ParameterError(
            f"--input {name}: joint {k_i} is {jk.drive}-driven (drive_{k_i} = {jk.drive}); "
            f"its input is {jk.input_name_base}_{k_i}"
        )


def input_signals(model: Any, inputs: list[str], exprs: Mapping[str, str], t: Any) -> Any:
    """Sample ``exprs`` (name -> expression in ``t``) on ``t``: array ``(nt, len(inputs))``."""
    import numpy as np

    from ..bondgraph.expr import parse_expression
    from ..errors import ParameterError

    U = np.zeros((len(t), len(inputs)))
    for name, text in exprs.items():
        if name not in inputs:
            if getattr(model, "name", "") == "arm":
                _check_arm_input(model, name)
            raise ParameterError(
                f"--input {name}: not an input of {model.name} (inputs: {', '.join(inputs)})"
            )
        expr = parse_expression(text)
        extra = sorted(expr.names - {"t"})
        if extra:
            raise ParameterError(
                f"--input {name}={text!r}: unknown name(s) {', '.join(extra)} (only t is defined)"
            )
        j = inputs.index(name)
        U[:, j] = [expr.evaluate({"t": float(tt)}) for tt in t]
    return U


def open_loop(model: Any, t: Any, U: Any, x0: Mapping[str, float] | None = None) -> OpenLoopResult:
    """Simulate ``model`` open loop on the grid ``t`` with sampled inputs ``U``.

    ``arm``: nonlinear, absolute outputs. Other models: exact ZOH of the linear model,
    ``x0`` by state name (deviation variables).
    """
    import numpy as np

    from ..errors import ParameterError

    if getattr(model, "name", "") == "arm" and hasattr(model, "system"):
        from ..models.arm_sim import integrate

        s = model.system
        xs = s.initial_state(x0)
        traj = integrate(s, t, U, xs)
        Y = np.array([s.outputs(x) for x in traj.x])
        E = np.array([s.energy(x) for x in traj.x])
        names = s.output_names()
        return OpenLoopResult(traj.t, {nm: Y[:, i] for i, nm in enumerate(names)}, E, traj.message)
    from ..core.linear import as_dense
    from ..sim.linear import discretize

    lin = model.linearize()
    A, B, C, D = (as_dense(getattr(lin, k)) for k in "ABCD")
    x = np.zeros(lin.n_states)
    for name, val in (x0 or {}).items():
        if name not in lin.states:
            raise ParameterError(
                f"--x0 {name}: not a state of {lin.name} (states: {', '.join(lin.states)})"
            )
        x[lin.states.index(name)] = float(val)
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    Phi, G = discretize(A, B, dt)[:2]
    X = np.empty((len(t), lin.n_states))
    X[0] = x
    for i in range(len(t) - 1):
        X[i + 1] = Phi @ X[i] + G @ U[i]
    Y = X @ C.T + U @ D.T
    message = None
    bad = ~np.all(np.isfinite(X), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        message = f"simulation stopped at t = {t[i]:.6g} s: the state became non-finite"
        t, Y = t[:i], Y[:i]
    return OpenLoopResult(t, {nm: Y[:, i] for i, nm in enumerate(lin.outputs)}, None, message)


def _write(res: OpenLoopResult, path: str) -> None:
    import pandas as pd

    from ._common import atomic_write

    cols = {"t": res.t, **res.outputs}
    if res.energy is not None:
        cols["energy"] = res.energy
    df = pd.DataFrame(cols)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".csv":
        atomic_write(path, lambda p: df.to_csv(p, index=False), suffix=".csv")
    else:
        atomic_write(path, lambda p: df.to_parquet(p, index=False), suffix=".parquet")


def run(args: argparse.Namespace) -> int:
    import sys

    from ..errors import ParameterError
    from ..sim.linear import time_grid
    from ._common import load_from_args, print_json

    if args.out and os.path.splitext(args.out)[1].lower() not in (".csv", ".parquet"):
        raise ParameterError(f"--out {args.out!r}: the file must end in .csv or .parquet")
    exprs = _assignments(args.input, "--input")
    x0raw = _assignments(args.x0, "--x0")
    x0 = {}
    for name, text in x0raw.items():
        try:
            x0[name] = float(text)
        except ValueError as exc:
            raise ParameterError(f"--x0 {name}={text!r}: not a number") from exc
    t = time_grid(args.t_end, args.dt)
    model = load_from_args(args)
    inputs = list(model.system.inputs) if model.name == "arm" else model.linearize().inputs
    U = input_signals(model, inputs, exprs, t)
    res = open_loop(model, t, U, x0)
    if args.out:
        _write(res, args.out)
    if args.json:
        print_json(
            {
                "t": res.t,
                "outputs": res.outputs,
                "energy": res.energy,
                **({"message": res.message} if res.message else {}),
            }
        )
    elif not args.out:
        from rich.console import Console
        from rich.table import Table

        table = Table(title=f"simulate {model.name}: {len(res.t)} samples", title_justify="left")
        for col in ("output", "initial", "final", "min", "max"):
            table.add_column(col, justify="right")
        series = dict(res.outputs)
        if res.energy is not None:
            series["energy"] = res.energy
        for nm, y in series.items():
            if len(y):
                table.add_row(nm, *(f"{v:.6g}" for v in (y[0], y[-1], min(y), max(y))))
        Console(soft_wrap=False).print(table)
    if res.message:
        print(f"error: {res.message}", file=sys.stderr)
        return 3
    return 0
