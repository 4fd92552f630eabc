"""Small helpers shared by the control modules (not public API)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.linear import LinearModel
from ..errors import DesignError, ShapeError

__all__ = [
    "system_matrices",
    "as_gain",
    "parse_poles",
    "hub_index",
    "fmt_complex",
    "ModalSplit",
    "split_modes",
]


def system_matrices(model: Any, B: Any = None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(A, B, states)`` from a system (LinearModel, control/scipy StateSpace) or ``A, B``.

    Validation lives in :func:`flexlink.control._system.split_system`.
    """
    from ._system import split_system

    if B is not None and _is_system(model):
        raise DesignError("a B is given together with a model; the model has its own B")
    ss, _ = split_system("system", (model,) if B is None else (model, B))
    return ss.A, ss.B, list(ss.states)


def _is_system(obj: Any) -> bool:
    from ._system import is_system

    return is_system(obj)


def as_gain(K: Any, m: int, n: int) -> np.ndarray:
    """``K`` as an ``m x n`` float array (a flat vector is accepted for m = 1)."""
    Kd = np.asarray(K, dtype=float)
    if Kd.ndim == 1 and m == 1:
        Kd = Kd.reshape(1, -1)
    if Kd.shape != (m, n):
        raise ShapeError(f"gain K has shape {Kd.shape}; expected ({m}, {n})")
    return Kd


def parse_poles(text: str | Any) -> np.ndarray:
    """Parse ``"p1,p2,..."`` (complex written like ``-8+23j`` or ``-8+23i``) to an array.

    Examples
    --------
    >>> parse_poles("-1, -8+23j, -8-23j")
    array([-1. +0.j, -8.+23.j, -8.-23.j])
    """
    if not isinstance(text, str):
        return np.asarray(text, dtype=complex).ravel()
    items = [s.strip() for s in text.replace(";", ",").split(",")]
    items = [s for s in items if s]
    if not items:
        raise DesignError("--place: no poles given")
    out = []
    for s in items:
        t = s.replace(" ", "").replace("i", "j")
        try:
            # complex() parses a literal only; it never evaluates code
            v = complex(t)
        except ValueError as exc:
            raise DesignError(
                f"--place: {s!r} is not a number (write complex poles like -8+23j)"
            ) from exc
        if not (np.isfinite(v.real) and np.isfinite(v.imag)):
            raise DesignError(f"--place: pole {s!r} is not finite")
        out.append(v)
    return np.asarray(out, dtype=complex)


def hub_index(model: LinearModel) -> int:
    """Index of the hub-angle state (found through ``roles['hub_angle']``)."""
    role = model.roles.get("hub_angle")
    if role is None:
        if "theta" in model.states:
            return model.states.index("theta")
        raise DesignError(
            f"model {model.name!r} has no 'hub_angle' role; cannot place the reference "
            f"(states: {model.states})"
        )
    return model.state_index(role)


def fmt_complex(z: complex, digits: int = 6) -> str:
    """Write a pole like ``-8+23j`` (real poles without ``j``).

    Examples
    --------
    >>> fmt_complex(complex(-8, 23)), fmt_complex(-2.5)
    ('-8+23j', '-2.5')
    """
    z = complex(z)
    re = f"{z.real:.{digits}g}"
    if z.imag == 0:
        return re
    return f"{re}{z.imag:+.{digits}g}j"


class ModalSplit:
    """``A`` block-diagonalised into its slow (``|λ| ≤ w_max``) and fast modes.

    ``T, Z`` is the ordered real Schur form ``A = Z T Z'`` with the ``k`` slow modes
    first, ``X`` solves ``T₁₁ X − X T₂₂ = T₁₂``, so that ``η₁ = W x`` with
    ``W = Z₁' + X Z₂'`` obeys ``η̇₁ = T₁₁ η₁ + W B u`` exactly, decoupled from the fast
    coordinates ``ξ₂ = Z₂' x`` (``ξ̇₂ = T₂₂ ξ₂ + Z₂' B u``). ``V = Z₁`` lifts back
    (``x = V η₁`` when ``ξ₂ = 0``).

    Examples
    --------
    >>> A = np.diag([-1.0, -100.0])
    >>> m = split_modes(A, 10.0)
    >>> m.k, np.round(np.abs(m.A11), 6).tolist()
    (1, [[1.0]])
    """

    def __init__(self, T: np.ndarray, Z: np.ndarray, k: int, X: np.ndarray) -> None:
        self.T, self.Z, self.k, self.X = T, Z, int(k), X
        self.A11 = T[:k, :k]
        self.A22 = T[k:, k:]
        self.W = Z[:, :k].T + X @ Z[:, k:].T
        self.V = Z[:, :k]
        self.Z2 = Z[:, k:]

    @property
    def n(self) -> int:
        """Number of states of the full system."""
        return self.T.shape[0]


def split_modes(A: Any, w_max: float) -> ModalSplit:
    """Split ``A`` into its modes with ``|λ| ≤ w_max`` (rad/s) and the rest (:class:`ModalSplit`).

    The ordered real Schur form keeps complex pairs together; the Sylvester equation
    decouples the blocks (their spectra are disjoint by construction).
    """
    import scipy.linalg

    A = np.asarray(A, float)
    n = A.shape[0]
    T, Z, k = scipy.linalg.schur(
        A, output="real", sort=lambda re, im: abs(complex(re, im)) <= w_max
    )
    if k in (0, n):
        X = np.zeros((k, n - k))
    else:
        X = scipy.linalg.solve_sylvester(T[:k, :k], -T[k:, k:], T[:k, k:])
    return ModalSplit(T, Z, int(k), X)
