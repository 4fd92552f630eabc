"""Controllability and observability with numerically sound tests.

The textbook test, ``rank([B, AB, ..., A^{n-1}B]) == n``, fails on stiff models: the
columns of the controllability matrix of the thesis's Rayleigh model (Appendix III)
span sixteen orders of magnitude, so ``numpy.linalg.matrix_rank`` reports rank 3
for a system that is controllable (rank 5). This module instead

1. balances ``A`` with a diagonal similarity (``scipy.linalg.matrix_balance``, LAPACK
   ``gebal``) and scales the columns of ``B`` (rows of ``C``) to unit norm, and then
2. applies the Popov-Belevitch-Hautus (PBH) test at every eigenvalue ``λ`` of ``A``:
   the system is controllable iff ``[λI - A, B]`` has full row rank for every ``λ``.

The *margin* is the smallest singular value ``σ_n([λI - A, B])`` over the eigenvalues,
relative to ``‖[A, B]‖₂`` of the balanced system: a distance-to-uncontrollability
estimate in relative terms. The system counts as controllable when the margin
exceeds ``tol`` (default ``1e-9``).

Examples
--------
>>> import numpy as np
>>> A = np.array([[0.0, 1.0], [0.0, 0.0]]); B = np.array([[0.0], [1.0]])
>>> r = controllability(A, B)
>>> r.controllable, r.n_states
(True, 2)
>>> controllability(np.diag([-1.0, -1.0]), np.array([[1.0], [1.0]])).controllable
False
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DesignError
from ._system import split_system

__all__ = [
    "ctrb",
    "obsv",
    "RankReport",
    "controllability",
    "observability",
    "balance",
]


def ctrb(*args: Any, t: int | None = None) -> np.ndarray:
    """The controllability matrix ``[B, AB, ..., A^{t-1}B]`` (no scaling).

    ``ctrb(sys)`` or ``ctrb(A, B)`` as python-control; ``t`` columns blocks
    (default ``n``).

    Examples
    --------
    >>> ctrb([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]])
    array([[0., 1.],
           [1., 0.]])
    """
    ss, rest = split_system("ctrb", args)
    if rest:
        raise DesignError("ctrb: give a system, or the matrices A and B (nothing else)")
    return _ctrb(ss.A, ss.B, t)


def _ctrb(A: np.ndarray, B: np.ndarray, t: int | None = None) -> np.ndarray:
    t = A.shape[0] if t is None else int(t)
    if t < 1:
        raise DesignError(f"ctrb: t must be at least 1; got {t}")
    cols = [B]
    for _ in range(t - 1):
        cols.append(A @ cols[-1])
    return np.hstack(cols)


def obsv(*args: Any, t: int | None = None) -> np.ndarray:
    """The observability matrix ``[C; CA; ...; CA^{t-1}]`` (no scaling).

    ``obsv(sys)`` or ``obsv(A, C)`` as python-control.

    Examples
    --------
    >>> obsv([[0.0, 1.0], [0.0, 0.0]], [[1.0, 0.0]])
    array([[1., 0.],
           [0., 1.]])
    """
    ss, rest = split_system("obsv", args, ("C",))
    if rest:
        raise DesignError("obsv: give a system, or the matrices A and C (nothing else)")
    return _ctrb(ss.A.T, ss.C.T, t).T


def balance(A: Any, B: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Balance ``(A, B)``: return ``(Ab, Bb, d)`` with ``Ab = D⁻¹ A D``, ``Bb = D⁻¹ B`` scaled.

    ``d`` is the diagonal of ``D``. The columns of ``Bb`` are then scaled to unit norm
    (an input scaling, which changes neither controllability nor the eigenvalues).
    """
    import scipy.linalg as sla

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    _, (d, _perm) = sla.matrix_balance(A, permute=False, separate=True)
    Ab = (A / d[:, None]) * d[None, :]
    Bb = B / d[:, None]
    norms = np.linalg.norm(Bb, axis=0)
    norms[norms == 0] = 1.0
    return Ab, Bb / norms, d


@dataclass
class RankReport:
    """Result of a controllability (or observability) test.

    Attributes
    ----------
    controllable : bool
        ``True`` when every PBH margin exceeds ``tol`` (for observability, read it as
        "observable"; the attribute ``observable`` is an alias).
    margin : float
        Smallest relative singular value ``σ_n([λI - A, B]) / ‖[A, B]‖₂`` (balanced).
    worst_eigenvalue : complex
        The eigenvalue of ``A`` at which the margin is attained.
    rank : int
        Numerical rank from the PBH test (``n`` minus the number of weak eigenvalues).
    raw_rank : int
        ``numpy.linalg.matrix_rank`` of the *unscaled* controllability matrix: the
        pitfall, kept for comparison.
    n_states : int
    tol : float
    margins : list of float
        The margin at each eigenvalue (same order as ``eigenvalues``).
    eigenvalues : list of complex
    kind : str
        ``"controllability"`` or ``"observability"``.
    """

    controllable: bool
    margin: float
    worst_eigenvalue: complex
    rank: int
    raw_rank: int
    n_states: int
    tol: float
    margins: list[float] = field(default_factory=list)
    eigenvalues: list[complex] = field(default_factory=list)
    kind: str = "controllability"

    @property
    def observable(self) -> bool:
        return self.controllable

    def to_dict(self) -> dict[str, Any]:
        key = "controllable" if self.kind == "controllability" else "observable"
        return {
            key: self.controllable,
            "margin": self.margin,
            "rank": self.rank,
            "raw_rank": self.raw_rank,
            "n_states": self.n_states,
            "tol": self.tol,
            "worst_eigenvalue": [self.worst_eigenvalue.real, self.worst_eigenvalue.imag],
        }


def _pbh(A: np.ndarray, B: np.ndarray, tol: float, kind: str, raw_rank: int) -> RankReport:
    n = A.shape[0]
    if n == 0:
        return RankReport(True, np.inf, 0j, 0, 0, 0, tol, [], [], kind)
    Ab, Bb, _ = balance(A, B)
    scale = np.linalg.norm(np.hstack([Ab, Bb]), 2)
    if scale == 0:
        scale = 1.0
    ev = np.linalg.eigvals(Ab)
    margins = []
    eye = np.eye(n)
    for lam in ev:
        M = np.hstack([lam * eye - Ab, Bb.astype(complex)])
        s = np.linalg.svd(M, compute_uv=False)
        margins.append(float(s[n - 1] / scale))
    margins_a = np.asarray(margins)
    i = int(np.argmin(margins_a))
    # eigenvalues whose PBH matrix loses rank, counted once per distinct value
    weak = ev[margins_a <= tol]
    lost = 0
    if weak.size:
        distinct: list[complex] = []
        for lam in weak:
            if not any(abs(lam - d) <= 1e-8 * max(1.0, abs(d)) for d in distinct):
                distinct.append(lam)
        lost = len(distinct)
    return RankReport(
        controllable=bool(margins_a[i] > tol),
        margin=float(margins_a[i]),
        worst_eigenvalue=complex(ev[i]),
        rank=n - lost,
        raw_rank=raw_rank,
        n_states=n,
        tol=tol,
        margins=[float(m) for m in margins_a],
        eigenvalues=[complex(e) for e in ev],
        kind=kind,
    )


def controllability(*args: Any, tol: float = 1e-9) -> RankReport:
    """Test controllability with balancing + PBH: ``controllability(sys)`` or ``(A, B)``.

    Parameters
    ----------
    sys : LinearModel, control.StateSpace or scipy.signal.StateSpace
        The model; or give the matrices ``A, B``.
    tol : float, default 1e-9
        Relative margin below which an eigenvalue counts as uncontrollable.

    Returns
    -------
    RankReport

    Examples
    --------
    >>> import control
    >>> r = controllability(control.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], 0))
    >>> r.controllable, r.rank
    (True, 2)
    """
    if tol <= 0:
        raise DesignError(f"tol must be positive, got {tol}")
    ss, rest = split_system("controllability", args)
    if rest:
        raise DesignError("controllability: give a system, or the matrices A and B")
    A, Bm = ss.A, ss.B
    raw = int(np.linalg.matrix_rank(_ctrb(A, Bm))) if A.size else 0
    return _pbh(A, Bm, tol, "controllability", raw)


def observability(*args: Any, tol: float = 1e-9) -> RankReport:
    """Test observability (the dual PBH test): ``observability(sys)`` or ``(A, C)``.

    Examples
    --------
    >>> import numpy as np
    >>> observability(np.array([[0.0, 1.0], [0.0, 0.0]]), [[0.0, 1.0]]).observable
    False
    """
    if tol <= 0:
        raise DesignError(f"tol must be positive, got {tol}")
    ss, rest = split_system("observability", args, ("C",))
    if rest:
        raise DesignError("observability: give a system, or the matrices A and C")
    A, Cm = ss.A, ss.C
    raw = int(np.linalg.matrix_rank(_ctrb(A.T, Cm.T).T)) if A.size else 0
    return _pbh(A.T, Cm.T, tol, "observability", raw)
