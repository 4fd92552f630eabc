"""Pole placement (full state feedback, Section 5.2) on any model.

Called as python-control's :func:`control.place`: ``place(sys, poles)`` or
``place(A, B, poles)``; ``sys`` is a LinearModel, ``control.StateSpace`` or
``scipy.signal.StateSpace``. The result holds what was asked and what was achieved
(like :func:`scipy.signal.place_poles`) and converts to the gain matrix
(``np.asarray(place(...))`` is ``K``, as python-control returns).

Uses :func:`scipy.signal.place_poles` on the balanced system (a diagonal similarity
``D⁻¹ A D``; the thesis's Rayleigh model has entries from 1 to 1e4 and poles up to
1.4e4) and maps the gain back, ``K = K_b D⁻¹``; it also places on the original system
and keeps the gain whose poles, recomputed from the original ``A - B K``, are closer to
the requested ones (balancing can cost accuracy on multi-input problems such as an
observer's dual). ``max_relative_error`` makes any loss of accuracy visible.

Examples
--------
>>> import numpy as np
>>> A = np.array([[0.0, 1.0], [0.0, 0.0]]); B = np.array([[0.0], [1.0]])
>>> res = place(A, B, [-1.0, -2.0])
>>> np.round(res.K, 6)
array([[2., 3.]])
>>> res.K.shape
(1, 2)
>>> np.asarray(place(A, B, [-1.0, -2.0])).shape
(1, 2)
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DesignError
from ._system import is_system, split_system
from ._util import parse_poles

__all__ = ["PlacementResult", "place"]


@dataclass
class PlacementResult:
    """A pole-placement design.

    Attributes
    ----------
    K : ndarray, shape (m, n)
        State-feedback gain (``u = -K x``), always two-dimensional.
    requested : ndarray of complex
        The poles asked for.
    achieved : ndarray of complex
        Eigenvalues of ``A - B K`` computed from the original matrices.
    max_relative_error : float
        ``max |achieved - requested| / |requested|`` after matching the two sets.
    states : list of str
    """

    K: np.ndarray
    requested: np.ndarray
    achieved: np.ndarray
    max_relative_error: float
    states: list[str] = field(default_factory=list)

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return np.asarray(self.K, dtype=dtype)

    def to_dict(self) -> dict[str, Any]:
        return {
            "K": self.K.tolist(),
            "requested": [[p.real, p.imag] for p in self.requested],
            "achieved": [[p.real, p.imag] for p in self.achieved],
            "max_relative_error": self.max_relative_error,
            "states": list(self.states),
        }


def _match_error(req: np.ndarray, got: np.ndarray) -> float:
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(req[:, None] - got[None, :]) / np.maximum(np.abs(req)[:, None], 1e-300)
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max()) if len(r) else 0.0


def place(*args: Any, poles: Any = None, B: Any = None, method: str = "YT") -> PlacementResult:
    """Place the closed-loop poles of ``A - B K``.

    ``place(sys, poles)`` or ``place(A, B, poles)`` (python-control's forms);
    ``poles`` may also be given by keyword.

    Parameters
    ----------
    sys : LinearModel, control.StateSpace or scipy.signal.StateSpace
        The plant; or give the matrices ``A, B``.
    poles : sequence of complex or str
        The desired poles (complex ones in conjugate pairs), or a string such as
        ``"-1,-8+23j,-8-23j"``.
    method : {"YT", "KNV0"}
        Passed to :func:`scipy.signal.place_poles`.

    Returns
    -------
    PlacementResult
        ``.K`` (also ``np.asarray(result)``), ``.requested``, ``.achieved``,
        ``.max_relative_error``.

    Raises
    ------
    DesignError
        Wrong number of poles, unpaired complex poles, a B given together with a
        model, or a placement scipy rejects (uncontrollable system, pole multiplicity
        above rank B).
    """
    import scipy.linalg as sla
    from scipy import signal

    if B is not None and len(args) == 1 and not is_system(args[0]):
        args, B = (args[0], B), None
    ss, rest = split_system("place", args)
    if ss.is_model and B is not None:
        raise DesignError("place: a B is given together with a model; the model has its own B")
    if len(rest) > 1 or (rest and poles is not None):
        if ss.is_model and len(rest) == 2:
            raise DesignError(
                "place(sys, poles): a B is not given together with a model; "
                "write place(sys, poles) or place(A, B, poles)"
            )
        raise DesignError("place: give the poles once (place(sys, poles) or place(A, B, poles))")
    if rest:
        poles = rest[0]
    if poles is None:
        raise DesignError("place: give the desired poles")
    A, Bm, states = ss.A, ss.B, list(ss.states)
    P = parse_poles(poles)
    n = A.shape[0]
    if P.size != n:
        raise DesignError(f"place: {P.size} poles given for a model with {n} states ({states})")
    cp = P[np.abs(P.imag) > 0]
    for p in cp:
        if not np.any(np.isclose(P, np.conj(p), rtol=1e-9, atol=0)):
            raise DesignError(f"place: complex pole {p} has no conjugate partner")
    # place on the balanced system (stiff models) and on the original one; keep the gain
    # whose recomputed poles are closer to the requested ones
    _, (d, _perm) = sla.matrix_balance(A, permute=False, separate=True)
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    errors: list[Exception] = []
    for scale in (d, np.ones_like(d)):
        Ab = (A / scale[:, None]) * scale[None, :]
        Bb = Bm / scale[:, None]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "convergence not reached"
                res = signal.place_poles(Ab, Bb, P, method=method)
        except (ValueError, np.linalg.LinAlgError) as exc:
            errors.append(exc)
            continue
        K = np.atleast_2d(np.real(res.gain_matrix)) / scale[None, :]
        got = np.linalg.eigvals(A - Bm @ K)
        err = _match_error(P, got)
        if best is None or err < best[0]:
            best = (err, K, got)
    if best is None:
        raise DesignError(f"place: cannot place poles {P.tolist()}: {errors[0]}") from errors[0]
    err, K, achieved = best
    achieved = achieved[np.lexsort((achieved.imag, achieved.real))]
    return PlacementResult(
        K=K,
        requested=P,
        achieved=achieved,
        max_relative_error=err,
        states=states,
    )
