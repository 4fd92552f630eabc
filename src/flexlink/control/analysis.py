"""Controllability and observability with numerically sound tests.

The textbook test, ``rank([B, AB, ..., A^{n-1}B]) == n``, fails on stiff models: the
columns of the controllability matrix of the thesis's Rayleigh model (Appendix III)
span sixteen orders of magnitude, so ``numpy.linalg.matrix_rank`` reports rank 3
for a system that is controllable (rank 5); on the 68-state two-link arm with FE
frequencies of 1e4-1e5 rad/s the matrix overflows and the SVD does not converge. This
module instead

1. balances ``A`` with a diagonal similarity (``scipy.linalg.matrix_balance``, LAPACK
   ``gebal``) and scales the columns of ``B`` (rows of ``C``) to unit norm;
2. decides the rank with the orthogonal controllability staircase form (SLICOT
   ``AB01ND`` through slycot: orthogonal similarity transformations only, backward
   stable): ``rank`` is the order of the controllable part, ``controllable`` means
   ``rank == n``; ``tol`` is the staircase's rank tolerance (a lower bound on the
   reciprocal condition number of its blocks; default SLICOT's ``n² eps``);
3. measures each eigenvalue with the Popov-Belevitch-Hautus eigenvector test: the
   *margin* at ``λ`` is the smallest singular value of ``W^H B`` with ``W`` an
   orthonormal basis of the left eigenvectors of ``λ`` (a defective eigenvalue, such
   as a rigid-body mode's double 0, counted once with its independent eigenvectors):
   0 exactly when some mode is orthogonal to every input, 1 when an input acts on the
   mode alone (the modal controllability measure of Hamdan & Nayfeh, J. Guid. Control
   Dyn. 12(3), 1989). ``margin`` is the smallest over the eigenvalues and
   ``worst_eigenvalue`` where it occurs: the least controllable mode.

On stiff FE models the margin is small (1.1e-8 on the default ``arm``, at its rigid
modes: the input columns ``M⁻¹G`` point mostly along the stiff FE directions, and an
input's share in a flexible mode falls like ``1/omega`` in nodal coordinates) while the
staircase still finds full rank; the margin ranks the modes, the staircase decides.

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


def _krylov(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore", invalid="ignore"):
        return _ctrb(A, B)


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
        ``True`` when the staircase form finds full rank (for observability, read it
        as "observable"; the attribute ``observable`` is an alias).
    margin : float
        Smallest Hautus modal measure ``σ_min(W_λ^H B)`` over the eigenvalues
        (balanced, unit-norm input columns): 0 for an uncontrollable mode.
    worst_eigenvalue : complex
        The eigenvalue of ``A`` at which the margin is attained.
    rank : int
        Order of the controllable part (staircase form, SLICOT ``AB01ND``).
    raw_rank : int or None
        ``numpy.linalg.matrix_rank`` of the *unscaled* controllability matrix: the
        pitfall, kept for comparison; ``None`` when that matrix overflows or its SVD
        does not converge (large stiff models).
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
    raw_rank: int | None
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


def _raw_rank(P: np.ndarray) -> int | None:
    """``matrix_rank`` of the unscaled Krylov matrix, or ``None`` when it overflows."""
    if not np.all(np.isfinite(P)):
        return None
    try:
        return int(np.linalg.matrix_rank(P))
    except np.linalg.LinAlgError:  # "SVD did not converge" on 1e300-wide columns
        return None


def _staircase(Ab: np.ndarray, Bb: np.ndarray, tol: float | None) -> int:
    """Order of the controllable part: SLICOT ``AB01ND`` (orthogonal staircase form)."""
    import slycot

    n, m = Bb.shape
    if m == 0 or not np.any(Bb):
        return 0
    try:
        out = slycot.ab01nd(n, m, Ab.copy(), Bb.copy(), jobz="N", tol=0.0 if tol is None else tol)
    except Exception as exc:  # slycot raises SlycotArithmeticError / ValueError
        raise DesignError(f"the controllability staircase (SLICOT AB01ND) failed: {exc}") from exc
    return int(out[2])


def _clusters(ev: np.ndarray, scale: float) -> list[np.ndarray]:
    """Group eigenvalues that are one eigenvalue to rounding: a defective eigenvalue of
    multiplicity ``k`` comes back spread by about ``(eps ||A||)^(1/k)``."""
    n = ev.size
    used = np.zeros(n, bool)
    groups = []
    spread = 10.0 * np.sqrt(np.finfo(float).eps * scale)
    for i in range(n):
        if used[i]:
            continue
        near = ~used & (np.abs(ev - ev[i]) <= max(spread, 1e-6 * abs(ev[i])))
        idx = np.flatnonzero(near)
        used[idx] = True
        groups.append(idx)
    return groups


def _modal_margins(Ab: np.ndarray, Bb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Hautus eigenvector test with a measure: per eigenvalue, the smallest singular
    value of ``W^H B`` (``W`` an orthonormal basis of the left eigenvectors of that
    eigenvalue, ``B``'s columns of unit norm): 0 exactly when a left eigenvector is
    orthogonal to every input (the mode is uncontrollable), 1 when an input acts on the
    mode alone (Hamdan & Nayfeh's modal controllability measure, 1989)."""
    import scipy.linalg as sla

    n = Ab.shape[0]
    try:
        ev, W = sla.eig(Ab, left=True, right=False)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"the eigenvalues of A did not converge: {exc}") from exc
    if not np.all(np.isfinite(ev)):
        raise DesignError("the state matrix A has non-finite eigenvalues")
    W = W / np.linalg.norm(W, axis=0)
    margins = np.empty(n)
    for idx in _clusters(ev, float(np.linalg.norm(Ab, 1))):
        U, s, _ = np.linalg.svd(W[:, idx], full_matrices=False)
        r = max(1, int(np.sum(s > 1e-6 * s[0])))  # independent eigenvectors of the cluster
        sv = np.linalg.svd(U[:, :r].conj().T @ Bb, compute_uv=False)
        margins[idx] = sv[r - 1] if sv.size >= r else 0.0
    return ev, margins


def _pbh(
    A: np.ndarray, B: np.ndarray, tol: float | None, kind: str, raw_rank: int | None
) -> RankReport:
    n = A.shape[0]
    if n == 0:
        return RankReport(True, np.inf, 0j, 0, 0, 0, 0.0, [], [], kind)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise DesignError(f"{kind}: the state-space matrices hold non-finite entries")
    Ab, Bb, _ = balance(A, B)
    rank = _staircase(Ab, Bb, tol)
    ev, margins = _modal_margins(Ab, Bb)
    i = int(np.argmin(margins))
    eff = tol if tol is not None else n * n * np.finfo(float).eps
    return RankReport(
        controllable=bool(rank == n),
        margin=float(margins[i]),
        worst_eigenvalue=complex(ev[i]),
        rank=rank,
        raw_rank=raw_rank,
        n_states=n,
        tol=float(eff),
        margins=[float(m) for m in margins],
        eigenvalues=[complex(e) for e in ev],
        kind=kind,
    )


def controllability(*args: Any, tol: float | None = None) -> RankReport:
    """Test controllability with balancing + PBH: ``controllability(sys)`` or ``(A, B)``.

    Parameters
    ----------
    sys : LinearModel, control.StateSpace or scipy.signal.StateSpace
        The model; or give the matrices ``A, B``.
    tol : float, optional
        Rank tolerance of the staircase form (a lower bound on the reciprocal
        condition number of its blocks); default SLICOT's ``n² eps``.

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
    if tol is not None and not tol > 0:
        raise DesignError(f"tol must be positive, got {tol}")
    ss, rest = split_system("controllability", args)
    if rest:
        raise DesignError("controllability: give a system, or the matrices A and B")
    A, Bm = ss.A, ss.B
    raw = _raw_rank(_krylov(A, Bm)) if A.size else 0
    return _pbh(A, Bm, tol, "controllability", raw)


def observability(*args: Any, tol: float | None = None) -> RankReport:
    """Test observability (the dual PBH test): ``observability(sys)`` or ``(A, C)``.

    Examples
    --------
    >>> import numpy as np
    >>> observability(np.array([[0.0, 1.0], [0.0, 0.0]]), [[0.0, 1.0]]).observable
    False
    """
    if tol is not None and not tol > 0:
        raise DesignError(f"tol must be positive, got {tol}")
    ss, rest = split_system("observability", args, ("C",))
    if rest:
        raise DesignError("observability: give a system, or the matrices A and C")
    A, Cm = ss.A, ss.C
    raw = _raw_rank(_krylov(A.T, Cm.T)) if A.size else 0
    return _pbh(A.T, Cm.T, tol, "observability", raw)
