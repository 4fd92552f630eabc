"""``flexlink modes MODEL [--set ...] [--json]``: natural frequencies and damping ratios."""

from __future__ import annotations

import argparse
from typing import Any

from ._common import add_model_arg, add_set_arg

__all__ = ["register", "run", "mode_list"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "modes",
        help="natural frequencies and damping ratios of a model",
        description="Eigenvalues of A as modes: omega_n = |lambda| (rad/s), "
        "zeta = -Re(lambda)/|lambda|; one entry per complex pair (Im > 0) and per real "
        "eigenvalue, rigid-body modes with omega_n = 0, sorted by omega_n.",
    )
    add_model_arg(p)
    add_set_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--zero-tol",
        type=float,
        default=1e-7,
        metavar="TOL",
        help="|lambda| <= TOL * max|lambda| counts as a rigid-body (zero) mode (default 1e-7)",
    )
    p.set_defaults(func=run)


def mode_list(eigenvalues: Any, *, zero_tol: float = 1e-7) -> list[dict[str, Any]]:
    """Modes from eigenvalues, sorted by ``omega_n``.

    Parameters
    ----------
    eigenvalues : array_like of complex
        Eigenvalues of ``A``.
    zero_tol : float, default 1e-7
        ``|lambda| <= zero_tol * max(1, max|lambda|)`` is a rigid-body mode: reported with
        ``omega_n = 0``, ``eigenvalue = [0, 0]`` and ``zeta = 0`` (undefined; 0 by convention).

    Examples
    --------
    >>> [m["omega_n"] for m in mode_list([0.0, -1 + 1j, -1 - 1j, -3.0])]
    [0.0, 1.4142135623730951, 3.0]
    """
    import numpy as np

    ev = np.asarray(eigenvalues, dtype=complex).ravel()
    if ev.size == 0:
        return []
    scale = max(1.0, float(np.max(np.abs(ev))))
    thr = zero_tol * scale
    out = []
    for lam in ev:
        r = abs(lam)
        if r <= thr:
            out.append({"omega_n": 0.0, "zeta": 0.0, "eigenvalue": [0.0, 0.0]})
            continue
        if abs(lam.imag) > thr * 1e-3 and lam.imag < 0:
            continue  # the conjugate (Im > 0) represents the pair
        im = float(lam.imag) if abs(lam.imag) > thr * 1e-3 else 0.0
        # a real part at rounding level (|Re| <= 1e-12 |lambda|) is an undamped mode
        re = float(lam.real) if abs(lam.real) > 1e-12 * scale else 0.0
        out.append({"omega_n": float(r), "zeta": -re / float(r) + 0.0, "eigenvalue": [re, im]})
    out.sort(key=lambda m: (m["omega_n"], m["eigenvalue"][1]))
    return out


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..core.linear import as_dense
    from ..errors import ParameterError
    from ._common import load_from_args, print_json

    if not (args.zero_tol >= 0 and np.isfinite(args.zero_tol)):
        raise ParameterError(f"--zero-tol must be a finite number >= 0, got {args.zero_tol!r}")
    model = load_from_args(args)
    lin = model.linearize()
    modes = mode_list(np.linalg.eigvals(as_dense(lin.A)), zero_tol=args.zero_tol)
    if args.json:
        print_json({"modes": modes})
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"modes of {lin.name} ({lin.n_states} states)", title_justify="left")
    for col in ("#", "omega_n (rad/s)", "f_n (Hz)", "zeta", "eigenvalue"):
        table.add_column(col, justify="right")
    for i, m in enumerate(modes, 1):
        re, im = m["eigenvalue"]
        lam = f"{re:.6g}" + (f" + {im:.6g}j" if im else "")
        table.add_row(
            str(i),
            f"{m['omega_n']:.6g}",
            f"{m['omega_n'] / (2 * np.pi):.6g}",
            f"{m['zeta']:.4g}",
            lam,
        )
    Console(soft_wrap=False).print(table)
    return 0
