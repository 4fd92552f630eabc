"""Linear-quadratic regulator and estimator (Sections 5.3-5.4), python-control's call forms.

``lqr(sys, Q, R)`` / ``lqr(A, B, Q, R)``, ``dlqr`` and ``lqe(sys, QN, RN)`` /
``lqe(A, G, C, QN, RN)`` take the arguments python-control takes and return results
that unpack like python-control's (``K, S, E = lqr(...)``, ``L, P, E = lqe(...)``)
while keeping their attributes (``res.K``, ``res.Q``, ``res.to_dict()``). ``sys`` is a
:class:`~flexlink.core.linear.LinearModel`, a ``control.StateSpace`` or a
``scipy.signal.StateSpace``. The continuous Riccati equation is solved by SLICOT's
``SB02MD`` (slycot; the Schur method python-control uses), by scipy's
``solve_continuous_are`` with a cross weight or where ``SB02MD`` fails; the discrete one
by ``solve_discrete_are``. python-control is not imported. Every design is checked to
stabilise the loop (the eigenvalues of ``A - B K``).
A weight may be a matrix, a vector of diagonal entries, a scalar (times the
identity) or a string such as ``"diag(150,1,1,3)"``; strings are parsed without ``eval``.

Examples
--------
>>> parse_weight("diag(150, 1, 1, 3)", 4).diagonal().tolist()
[150.0, 1.0, 1.0, 3.0]
>>> parse_weight("2", 2).tolist()
[[2.0, 0.0], [0.0, 2.0]]
>>> import numpy as np
>>> A = np.array([[0.0, 1.0], [0.0, 0.0]]); B = np.array([[0.0], [1.0]])
>>> K, S, E = lqr(A, B, "diag(1,1)", 1)
>>> np.round(K, 4)
array([[1.    , 1.7321]])
>>> from flexlink.core.linear import LinearModel
>>> sys = LinearModel(A, B, np.eye(2), np.zeros((2, 1)), states=["x", "v"])
>>> res = lqr(sys, np.diag([1.0, 1.0]), 1)
>>> np.allclose(res.K, K), res.states
(True, ['x', 'v'])
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DesignError
from ._system import StateSpaceData, is_system, split_system

__all__ = ["LQRResult", "LQEResult", "lqr", "dlqr", "lqe", "parse_weight"]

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
                raise DesignError(f"{name}: cannot parse {text!r} as a matrix: {exc}") from exc
        else:
            raise DesignError(
                f"{name}: cannot parse {text!r}; write diag(q1,...,qn), a number, "
                "or a JSON matrix [[...],[...]]"
            )
    else:
        try:
            M = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DesignError(f"{name}: not a number or matrix: {value!r}") from exc
        if M.ndim == 0:
            M = float(M) * np.eye(n)
    if M.ndim == 1:
        M = np.diag(M)
    if M.shape != (n, n):
        raise DesignError(
            f"{name} must be {n} x {n} for this model; got {M.shape[0]} x "
            f"{M.shape[1] if M.ndim > 1 else 1}"
        )
    if not np.isfinite(M).all():
        raise DesignError(f"{name} has non-finite entries")
    # symmetric to 1e-12 relative (numpy.allclose(M, M.T, rtol=1e-12, atol=0), written out)
    if not (np.abs(M - M.T) <= 1e-12 * np.abs(M.T)).all():
        raise DesignError(f"{name} must be symmetric")
    return M


@dataclass
class LQRResult:
    """An LQR design: ``u = -K x`` minimising ``∫ xᵀQx + uᵀRu + 2xᵀNu dt`` (or the sum).

    Unpacks like python-control's result: ``K, S, E = lqr(...)``.

    Attributes
    ----------
    K : ndarray, shape (m, n)
    P : ndarray, shape (n, n)
        The stabilising solution of the Riccati equation (MATLAB's and
        python-control's ``S``; also available as ``S``).
    E : ndarray of complex
        Closed-loop eigenvalues of ``A - B K``.
    Q, R : ndarray
        The weights used.
    states : list of str
    N : ndarray or None
        The cross weight, if one was given.
    dt : float or None
        The sample time of a discrete design (:func:`dlqr`), ``None`` if continuous.
    """

    K: np.ndarray
    P: np.ndarray
    E: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    states: list[str] = field(default_factory=list)
    N: np.ndarray | None = None
    dt: float | None = None

    @property
    def S(self) -> np.ndarray:  # noqa: N802 - python-control's and MATLAB's name
        return self.P

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.K, self.P, self.E))

    def __len__(self) -> int:
        return 3

    def __getitem__(self, i: int) -> np.ndarray:
        return (self.K, self.P, self.E)[i]

    def to_dict(self) -> dict[str, Any]:
        return {
            "K": self.K.tolist(),
            "P": self.P.tolist(),
            "E": [[e.real, e.imag] for e in self.E],
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "states": list(self.states),
        }


@dataclass
class LQEResult:
    """A steady-state Kalman filter gain; unpacks as ``L, P, E = lqe(...)``.

    Attributes
    ----------
    L : ndarray, shape (n, p)
        The estimator gain (``dx̂/dt = A x̂ + B u + L (y - C x̂ - D u)``).
    P : ndarray, shape (n, n)
        The steady-state error covariance.
    E : ndarray of complex
        Eigenvalues of ``A - L C``.
    QN, RN : ndarray
        Process and measurement noise intensities.
    states : list of str
    """

    L: np.ndarray
    P: np.ndarray
    E: np.ndarray
    QN: np.ndarray
    RN: np.ndarray
    states: list[str] = field(default_factory=list)

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.L, self.P, self.E))

    def __len__(self) -> int:
        return 3

    def __getitem__(self, i: int) -> np.ndarray:
        return (self.L, self.P, self.E)[i]

    def to_dict(self) -> dict[str, Any]:
        return {
            "L": self.L.tolist(),
            "P": self.P.tolist(),
            "E": [[e.real, e.imag] for e in self.E],
            "QN": self.QN.tolist(),
            "RN": self.RN.tolist(),
            "states": list(self.states),
        }


def _weights(
    fn: str, rest: tuple[Any, ...], kw: dict[str, Any], names: tuple[str, ...]
) -> dict[str, Any]:
    """Merge the positional weights after the system with the keyword ones."""
    if len(rest) > len(names):
        raise DesignError(
            f"{fn}: too many positional arguments; after the system give only {', '.join(names)}"
        )
    out = dict(kw)
    for name, value in zip(names, rest, strict=False):
        if out.get(name) is not None:
            raise DesignError(f"{fn}: {name} given both by position and by keyword")
        out[name] = value
    return out


def _no_b_with_model(fn: str, ss: StateSpaceData, B: Any, first: Any) -> None:
    """A ``B`` together with a model is an error (the model has its own B)."""
    if not ss.is_model:
        if B is not None:
            raise DesignError(f"{fn}: give B either by position or by keyword, not both")
        return
    if B is not None:
        raise DesignError(f"{fn}: a B is given together with a model; the model has its own B")
    if first is None or isinstance(first, str) or np.ndim(first) != 2:
        return
    shape = np.shape(first)
    if shape == ss.B.shape and shape[0] != shape[1]:
        raise DesignError(
            f"{fn}(sys, Q, R): the argument after the model is Q ({ss.n_states} x "
            f"{ss.n_states}) but it has the shape of B ({shape[0]} x {shape[1]}); "
            f"a B is not given together with a model"
        )


def _b_keyword(args: tuple[Any, ...], B: Any) -> tuple[tuple[Any, ...], Any]:
    """``lqr(A, B=B, ...)``: move a keyword ``B`` after an explicit ``A``."""
    if B is not None and len(args) == 1 and not is_system(args[0]):
        return (args[0], B), None
    return args, B


def _check_weights(Qm: np.ndarray, Rm: np.ndarray, qn: str = "Q", rn: str = "R") -> None:
    if np.min(_eigvalsh(Qm), initial=0.0) < -1e-12 * max(1.0, np.abs(Qm).max(initial=0)):
        raise DesignError(f"{qn} must be positive semi-definite")
    if Rm.size and np.min(_eigvalsh(Rm)) <= 0:
        raise DesignError(f"{rn} must be positive definite")


def _eigvalsh(M: np.ndarray) -> np.ndarray:
    """The eigenvalues of a symmetric matrix: its diagonal when it is diagonal."""
    d = np.diagonal(M)
    if np.count_nonzero(M) == np.count_nonzero(d):
        return d
    return np.linalg.eigvalsh(M)


def _cross(N: Any, n: int, m: int, name: str = "N") -> np.ndarray | None:
    if N is None:
        return None
    Nm = np.atleast_2d(np.asarray(N, dtype=float))
    if Nm.shape != (n, m):
        raise DesignError(f"{name} must be {n} x {m}; got {Nm.shape[0]} x {Nm.shape[1]}")
    return Nm


def _sorted(E: np.ndarray) -> np.ndarray:
    E = np.asarray(E, dtype=complex)
    return E[np.lexsort((E.imag, E.real))]


def lqr(*args: Any, Q: Any = None, R: Any = None, N: Any = None, B: Any = None) -> LQRResult:
    """Continuous-time LQR, called as python-control's :func:`control.lqr`.

    ``lqr(sys, Q, R[, N])`` or ``lqr(A, B, Q, R[, N])``; the weights may also be
    given by keyword (``lqr(sys, Q="diag(150,1,1,3)", R=1)``).

    Parameters
    ----------
    sys : LinearModel, control.StateSpace or scipy.signal.StateSpace
        The plant; or give the matrices ``A, B`` instead.
    Q : str, float or array_like, optional
        State weight (see :func:`parse_weight`); default the identity.
    R : str, float or array_like, optional
        Input weight, positive definite; default 1 (the identity).
    N : array_like, optional
        Cross weight ``n x m`` (``2 xᵀ N u`` in the cost).

    Returns
    -------
    LQRResult
        Unpacks as ``K, S, E``; also ``.Q``, ``.R``, ``.states``, ``.to_dict()``.

    Raises
    ------
    DesignError
        Bad weights, a B given together with a model, or no stabilising solution
        (an uncontrollable unstable mode, or an unobservable mode of ``(A, Q)`` on
        the imaginary axis).
    ShapeError
        Inconsistent ``A, B`` shapes.

    Examples
    --------
    >>> import numpy as np
    >>> K, S, E = lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), 1)
    >>> np.round(E.real, 4)
    array([-0.866, -0.866])
    """
    args, B = _b_keyword(args, B)
    ss, rest = split_system("lqr", args)
    _no_b_with_model("lqr", ss, B, rest[0] if rest else Q)
    w = _weights("lqr", rest, {"Q": Q, "R": R, "N": N}, ("Q", "R", "N"))
    A, Bm = ss.A, ss.B
    n, m = Bm.shape
    Qm = parse_weight(1.0 if w["Q"] is None else w["Q"], n, name="Q")
    Rm = parse_weight(1.0 if w["R"] is None else w["R"], m, name="R")
    Nm = _cross(w["N"], n, m)
    _check_weights(Qm, Rm)
    K, P = _care(A, Bm, Qm, Rm, Nm, "lqr")
    E = _sorted(np.linalg.eigvals(A - Bm @ K))
    _stabilising(E, "lqr", discrete=False)
    return LQRResult(K=K, P=P, E=E, Q=Qm, R=Rm, states=list(ss.states), N=Nm)


def _care(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, N: np.ndarray | None, fn: str
) -> tuple[np.ndarray, np.ndarray]:
    """``K, P`` of the continuous Riccati equation: Laub's Schur method (SLICOT ``SB02MD``
    through slycot, what python-control runs) without a cross weight, scipy's
    ``solve_continuous_are`` (the extended pencil, QZ) with one or where ``SB02MD``
    fails or its solution is poorly conditioned or not finite."""
    P = _care_schur(A, B, Q, R) if N is None else None
    if P is None:
        import scipy.linalg as sla

        try:
            P = sla.solve_continuous_are(A, B, Q, R, s=N)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise DesignError(f"{fn}: no stabilising Riccati solution: {exc}") from exc
    BtP = B.T @ P if N is None else B.T @ P + N.T
    K = np.atleast_2d(np.linalg.solve(R, BtP))
    return K, 0.5 * (P + P.T)


#: SB02MD's estimate of the reciprocal condition number of the Schur basis ``U11`` below
#: which its solution is not used (scipy's pencil method is tried instead)
_SCHUR_RCOND = 1e-12


def _care_schur(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """The stabilising solution by SB02MD (the ordered real Schur form of the Hamiltonian),
    or None where SB02MD reports a failure (no ``n`` stable eigenvalues, a failed
    reordering), a poorly conditioned basis or a non-finite result."""
    try:
        from slycot import sb02md
    except ImportError:
        return None
    n = A.shape[0]
    if n == 0:
        return None
    G = B @ np.linalg.solve(R, B.T)
    try:
        X, rcond = sb02md(n, A, 0.5 * (G + G.T), Q, "C", sort="S")[:2]
    except Exception:  # noqa: BLE001 - slycot raises SlycotArithmeticError, ValueError, ...
        return None
    X = np.asarray(X)
    if not (np.isfinite(rcond) and rcond >= _SCHUR_RCOND and np.isfinite(X).all()):
        return None
    return X


#: a thousand roundoffs (the tolerance of :func:`_stabilising`)
_EPS = 1e3 * float(np.finfo(float).eps)


def _stabilising(E: np.ndarray, fn: str, *, discrete: bool) -> None:
    # A real part within roundoff of the boundary (1e3 eps |lambda|: e.g. +9e-12 on a
    # 1.18e6 rad/s beam mode) is numerical noise, not an instability; an eigenvalue within
    # roundoff of 0 (an uncontrolled integrator) stays a failure.
    eps = _EPS
    if discrete:
        bad = np.abs(E) >= 1.0 + eps
    else:
        bad = (E.real >= eps * np.abs(E)) | (np.abs(E) <= eps * np.max(np.abs(E), initial=1.0))
    if E.size and (not np.isfinite(E).all() or bad.any()):
        raise DesignError(
            f"{fn}: no stabilising Riccati solution (closed-loop eigenvalue "
            f"{E[np.argmax(np.abs(E) if discrete else E.real)]:.6g}); an unstable mode is "
            "uncontrollable or a mode on the stability boundary is not weighted"
        )


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    import scipy.linalg as sla

    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = sla.expm(M)
    return E[:n, :n], E[:n, n:]


def dlqr(
    *args: Any,
    Q: Any = None,
    R: Any = None,
    N: Any = None,
    B: Any = None,
    dt: float | None = None,
) -> LQRResult:
    """Discrete-time LQR, called as python-control's :func:`control.dlqr`.

    ``dlqr(dsys, Q, R[, N])`` for a discrete-time system, ``dlqr(A, B, Q, R[, N])``
    for the discrete matrices, or ``dlqr(sys, Q, R, dt=T)`` to discretise a
    continuous model with a zero-order hold at sample time ``T`` first.

    Returns
    -------
    LQRResult
        ``u[k] = -K x[k]``; ``E`` are the eigenvalues of ``Φ - Γ K`` (inside the unit
        circle); ``dt`` is the sample time when known.

    Examples
    --------
    >>> import numpy as np
    >>> K, S, E = dlqr([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], np.eye(2), 1)
    >>> bool(np.all(np.abs(E) < 1))
    True
    """
    args, B = _b_keyword(args, B)
    ss, rest = split_system("dlqr", args)
    _no_b_with_model("dlqr", ss, B, rest[0] if rest else Q)
    w = _weights("dlqr", rest, {"Q": Q, "R": R, "N": N}, ("Q", "R", "N"))
    A, Bm = ss.A, ss.B
    sample: float | None = None if ss.dt is True else ss.dt
    if dt is not None:
        if not (np.isfinite(dt) and dt > 0):
            raise DesignError(f"dlqr: dt must be positive; got {dt}")
        if ss.dt is not None:
            raise DesignError(f"dlqr: the system is already discrete (dt = {ss.dt}); omit dt")
        A, Bm = _zoh(A, Bm, float(dt))
        sample = float(dt)
    elif ss.is_model and ss.dt is None:
        raise DesignError(
            "dlqr: the system is continuous-time; give dt= to discretise it "
            "(zero-order hold) or pass a discrete-time system"
        )
    n, m = Bm.shape
    Qm = parse_weight(1.0 if w["Q"] is None else w["Q"], n, name="Q")
    Rm = parse_weight(1.0 if w["R"] is None else w["R"], m, name="R")
    Nm = _cross(w["N"], n, m)
    _check_weights(Qm, Rm)
    import scipy.linalg as sla

    try:
        P = sla.solve_discrete_are(A, Bm, Qm, Rm, s=Nm)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"dlqr: no stabilising Riccati solution: {exc}") from exc
    rhs = Bm.T @ P @ A if Nm is None else Bm.T @ P @ A + Nm.T
    K = np.atleast_2d(np.linalg.solve(Rm + Bm.T @ P @ Bm, rhs))
    E = _sorted(np.linalg.eigvals(A - Bm @ K))
    _stabilising(E, "dlqr", discrete=True)
    return LQRResult(
        K=K, P=0.5 * (P + P.T), E=E, Q=Qm, R=Rm, states=list(ss.states), N=Nm, dt=sample
    )


def lqe(*args: Any, QN: Any = None, RN: Any = None) -> LQEResult:
    """Continuous-time Kalman filter gain, called as python-control's :func:`control.lqe`.

    ``lqe(sys, QN, RN)`` (process noise enters through ``sys``'s ``B``) or
    ``lqe(A, G, C, QN, RN)``.

    Parameters
    ----------
    QN : str, float or array_like
        Process noise intensity (``k x k``, ``k`` the columns of ``G``).
    RN : str, float or array_like
        Measurement noise intensity (``p x p``), positive definite.

    Returns
    -------
    LQEResult
        Unpacks as ``L, P, E``.

    Examples
    --------
    >>> import numpy as np
    >>> L, P, E = lqe([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], 1, 1)
    >>> np.round(L.ravel(), 4)
    array([1.4142, 1.    ])
    """
    ss, rest = split_system("lqe", args, ("G", "C"))
    w = _weights("lqe", rest, {"QN": QN, "RN": RN}, ("QN", "RN"))
    if w["QN"] is None or w["RN"] is None:
        raise DesignError("lqe: give the noise intensities QN and RN")
    A, G, C = ss.A, ss.B, ss.C
    if C.shape[0] == 0:
        raise DesignError("lqe: the system has no outputs")
    QNm = parse_weight(w["QN"], G.shape[1], name="QN")
    RNm = parse_weight(w["RN"], C.shape[0], name="RN")
    _check_weights(QNm, RNm, "QN", "RN")
    Kt, P = _care(A.T, C.T, G @ QNm @ G.T, RNm, None, "lqe")
    L = Kt.T
    E = _sorted(np.linalg.eigvals(A - L @ C))
    _stabilising(E, "lqe", discrete=False)
    return LQEResult(L=L, P=P, E=E, QN=QNm, RN=RNm, states=list(ss.states))
