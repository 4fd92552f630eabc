"""Linear-quadratic regulator (Sections 5.3-5.4) and a safe parser for weight matrices.

The Riccati equation is solved by python-control's :func:`control.lqr` (which uses
scipy's ``solve_continuous_are`` when slycot is absent). ``Q`` may be a matrix, a
vector of diagonal entries, a scalar (times the identity) or a string such as
``"diag(150,1,1,3)"``; strings are parsed without ``eval``.

Examples
--------
>>> parse_weight("diag(150, 1, 1, 3)", 4).diagonal().tolist()
[150.0, 1.0, 1.0, 3.0]
>>> parse_weight("2", 2).tolist()
[[2.0, 0.0], [0.0, 2.0]]
>>> import numpy as np
>>> res = lqr(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), "diag(1,1)", 1)
>>> np.round(res.K, 4)
array([[1.    , 1.7321]])
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DesignError
from ._util import system_matrices

__all__ = ["LQRResult", "lqr", "parse_weight"]

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_DIAG = re.compile(r"^\s*diag\s*\(\s*(.*?)\s*\)\s*$", re.IGNORECASE)
_SCALAR = re.compile(rf"^\s*{_NUM}\s*$")
_NUM_RE = re.compile(rf"^{_NUM}$")


def parse_weight(value: Any, n: int, *, name: str = "Q") -> np.ndarray:
    """A weight as an ``n x n`` symmetric positive semi-definite matrix.

    Parameters
    ----------
    value : str, float, sequence or array
        ``"diag(q1,...,qn)"``, a number (``q I``), ``"[[...],[...]]"`` (JSON), a
        vector of diagonal entries, or an ``n x n`` matrix.
    n : int
        The required size.
    name : str
        Used in error messages ("Q" or "R").
    """
    M: np.ndarray
    if isinstance(value, str):
        text = value.strip()
        m = _DIAG.match(text)
        if m:
            parts = [p.strip() for p in m.group(1).split(",") if p.strip()]
            for p in parts:
                if not _NUM_RE.match(p):
                    raise DesignError(f"{name}: {p!r} in {text!r} is not a number")
            M = np.diag([float(p) for p in parts]) if parts else np.zeros((0, 0))
        elif _SCALAR.match(text):
            M = float(text) * np.eye(n)
        elif text.startswith("["):
            try:
                M = np.asarray(json.loads(text), dtype=float)
            except (ValueError, TypeError) as exc:
                raise DesignError(f"{name}: cannot parse {text!r} as a matrix: {exc}") from None
        else:
            raise DesignError(
                f"{name}: cannot parse {text!r}; write diag(q1,...,qn), a number, "
                "or a JSON matrix [[...],[...]]"
            )
    else:
        try:
            M = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise DesignError(f"{name}: not a number or matrix: {value!r}") from None
        if M.ndim == 0:
            M = float(M) * np.eye(n)
    if M.ndim == 1:
        M = np.diag(M)
    if M.shape != (n, n):
        raise DesignError(
            f"{name} must be {n} x {n} for this model; got {M.shape[0]} x "
            f"{M.shape[1] if M.ndim > 1 else 1}"
        )
    if not np.all(np.isfinite(M)):
        raise DesignError(f"{name} has non-finite entries")
    if not np.allclose(M, M.T, rtol=1e-12, atol=0):
        raise DesignError(f"{name} must be symmetric")
    return M


@dataclass
class LQRResult:
    """An LQR design: ``u = -K x`` minimising ``∫ xᵀQx + uᵀRu dt``.

    Attributes
    ----------
    K : ndarray, shape (m, n)
    P : ndarray, shape (n, n)
        The stabilising solution of the Riccati equation (MATLAB's ``S``).
    E : ndarray of complex
        Closed-loop eigenvalues of ``A - B K``.
    Q, R : ndarray
    states : list of str
    """

    K: np.ndarray
    P: np.ndarray
    E: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    states: list[str] = field(default_factory=list)

    @property
    def S(self) -> np.ndarray:  # noqa: N802 - MATLAB's name
        return self.P

    def to_dict(self) -> dict[str, Any]:
        return {
            "K": self.K.tolist(),
            "P": self.P.tolist(),
            "E": [[e.real, e.imag] for e in self.E],
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "states": list(self.states),
        }


def lqr(model: Any, B: Any = None, Q: Any = None, R: Any = 1.0) -> LQRResult:
    """Continuous-time LQR on a :class:`LinearModel` (or on ``A, B``).

    Parameters
    ----------
    model : LinearModel or array_like
        The model, or ``A`` (then give ``B``).
    B : array_like, optional
    Q : str, float or array_like
        State weight (see :func:`parse_weight`); default the identity.
    R : str, float or array_like, default 1
        Input weight; must be positive definite.

    Raises
    ------
    DesignError
        Bad weights, or no stabilising solution (e.g. an uncontrollable unstable mode,
        or an unobservable mode of ``(A, Q)`` on the imaginary axis).
    """
    import control

    A, Bm, states = system_matrices(model, B)
    n, m = Bm.shape
    Qm = parse_weight(1.0 if Q is None else Q, n, name="Q")
    Rm = parse_weight(R, m, name="R")
    if np.min(np.linalg.eigvalsh(Qm)) < -1e-12 * max(1.0, np.abs(Qm).max()):
        raise DesignError("Q must be positive semi-definite")
    if np.min(np.linalg.eigvalsh(Rm)) <= 0:
        raise DesignError("R must be positive definite")
    try:
        K, P, E = control.lqr(A, Bm, Qm, Rm)
    except Exception as exc:  # python-control raises ValueError / ControlArgument / LinAlgError
        raise DesignError(f"lqr: no stabilising Riccati solution: {exc}") from None
    K = np.atleast_2d(np.asarray(K, dtype=float))
    E = np.asarray(E, dtype=complex)
    return LQRResult(K=K, P=np.asarray(P, dtype=float), E=E, Q=Qm, R=Rm, states=states)
