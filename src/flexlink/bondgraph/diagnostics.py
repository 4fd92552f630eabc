"""Diagnostics of linear models: rigid-body (zero) modes, DC gains, flags.

Examples
--------
>>> import numpy as np
>>> from flexlink.core.linear import LinearModel
>>> m = LinearModel(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]),
...                 np.array([[1.0, 0.0]]), np.zeros((1, 1)), outputs=["theta"])
>>> [d.code for d in linear_diagnostics(m)]
['rigid-body-modes', 'dc-gain']
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense

__all__ = ["Diagnostic", "linear_diagnostics"]


@dataclass(frozen=True)
class Diagnostic:
    """One finding about a model.

    Parameters
    ----------
    level : {"info", "warning", "flag"}
        ``flag`` marks a modelling choice that departs from physics (reproduced on purpose).
    code : str
        A stable identifier, e.g. ``"spurious-ground-stiffness"``.
    message : str
        What was found, with numbers.
    data : dict
        Machine-readable values behind the message.
    """

    level: str
    code: str
    message: str
    data: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "level": self.level,
            "code": self.code,
            "message": self.message,
            "data": self.data or {},
        }


def _sparse_diagnostics(model: LinearModel) -> list[Diagnostic]:
    """Large sparse models: singularity and DC gains by sparse LU, no full eigenvalues."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    A = sp.csc_matrix(model.A)
    try:
        lu = spla.splu(A)
        G = -as_dense(model.C) @ lu.solve(as_dense(model.B)) + as_dense(model.D)
        singular = not np.all(np.isfinite(G))
    except RuntimeError:
        singular = True
    out = []
    if singular:
        out.append(
            Diagnostic(
                "info",
                "rigid-body-modes",
                f"A is singular: rigid-body (zero) mode(s) (n = {model.n_states}; full "
                "eigenvalues not computed for large sparse models)",
                {"zero_eigenvalues": None},
            )
        )
        out.append(Diagnostic("info", "dc-gain", "DC gain infinite", {"dc_gain": None}))
        return out
    out.append(
        Diagnostic(
            "info",
            "rigid-body-modes",
            f"A is regular: no rigid-body mode (n = {model.n_states}; full eigenvalues not "
            "computed for large sparse models)",
            {"zero_eigenvalues": 0},
        )
    )
    text = ", ".join(
        f"{o}/{u} = {G[i, j]:.6g}"
        for i, o in enumerate(model.outputs)
        for j, u in enumerate(model.inputs)
    )
    gains = {name: [float(g) for g in G[i]] for i, name in enumerate(model.outputs)}
    out.append(Diagnostic("info", "dc-gain", f"DC gains: {text}", {"dc_gain": gains}))
    return out


def linear_diagnostics(
    model: LinearModel, *, zero_tol: float = 1e-8, large: int = 2000
) -> list[Diagnostic]:
    """Rigid-body modes and DC gains of a linear model.

    Parameters
    ----------
    model : LinearModel
        The model.
    zero_tol : float, default 1e-8
        An eigenvalue counts as zero when ``|lambda| <= zero_tol * max(1, max|lambda|)``.
    large : int, default 2000
        Sparse models with more states are diagnosed by sparse LU (no eigenvalues).
    """
    out: list[Diagnostic] = []
    n = model.n_states
    if n == 0:
        return out
    if n > large and hasattr(model.A, "toarray"):
        return _sparse_diagnostics(model)
    A = as_dense(model.A)
    ev = np.linalg.eigvals(A)
    scale = max(1.0, float(np.max(np.abs(ev))))
    nzero = int(np.sum(np.abs(ev) <= zero_tol * scale))
    if nzero:
        msg = (
            f"{nzero} zero eigenvalue(s): rigid-body mode(s) - the output integrates "
            "a constant input (no finite DC gain)"
        )
    else:
        msg = "no zero eigenvalue: no rigid-body mode (every output has a finite DC gain)"
    out.append(Diagnostic("info", "rigid-body-modes", msg, {"zero_eigenvalues": nzero}))
    if np.any(np.real(ev) > zero_tol * scale):
        out.append(
            Diagnostic(
                "warning",
                "unstable",
                "eigenvalue(s) with positive real part: the open loop is unstable",
                {"max_real": float(np.max(np.real(ev)))},
            )
        )
    gains: dict[str, list[float]] = {}
    if nzero == 0:
        G = -as_dense(model.C) @ np.linalg.solve(A, as_dense(model.B)) + as_dense(model.D)
        for i, name in enumerate(model.outputs):
            gains[name] = [float(g) for g in G[i]]
        text = ", ".join(
            f"{o}/{u} = {G[i, j]:.6g}"
            for i, o in enumerate(model.outputs)
            for j, u in enumerate(model.inputs)
        )
        out.append(Diagnostic("info", "dc-gain", f"DC gains: {text}", {"dc_gain": gains}))
    else:
        out.append(
            Diagnostic(
                "info",
                "dc-gain",
                "DC gain infinite for outputs that see the rigid-body mode",
                {"dc_gain": None},
            )
        )
    return out
