"""One place that turns a "system" argument into validated state-space matrices.

Every design and analysis function accepts python-control's call forms: a system
(:class:`~flexlink.core.linear.LinearModel`, ``control.StateSpace`` or
``scipy.signal.StateSpace``, or anything with ``A, B, C, D`` attributes) or the
explicit matrices (``lqr(A, B, Q, R)``, ``obsv(A, C)``, ``lqe(A, G, C, QN, RN)``).
:func:`split_system` separates the two forms and validates the shapes with
python-control's messages; :func:`as_state_space` reads a system.

Examples
--------
>>> import numpy as np
>>> ss, rest = split_system("lqr", (np.zeros((4, 4)), np.zeros((3, 1)), 1, 1))
Traceback (most recent call last):
...
flexlink.errors.ShapeError: lqr: state-space matrix B has the wrong number of rows; expected 4 instead of 3
>>> ss, rest = split_system("lqr", (np.eye(2), [0.0, 1.0], "diag(1,1)", 1))
>>> ss.B.shape, rest
((2, 1), ('diag(1,1)', 1))
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense, check_shapes
from ..errors import DesignError, ShapeError

__all__ = ["StateSpaceData", "is_system", "as_state_space", "split_system", "as_linear_model"]


@dataclass(frozen=True)
class StateSpaceData:
    """Dense, validated ``A, B, C, D`` with signal names and the sample time.

    Attributes
    ----------
    A, B, C, D : ndarray
    states, inputs, outputs : list of str
    dt : float or None
        ``None`` for a continuous-time system, the sample time otherwise (``True``
        from python-control, "discrete, unspecified", is kept as ``True``).
    source : object
        The object the matrices came from (``None`` for explicit matrices).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    dt: Any = None
    source: Any = None

    @property
    def is_model(self) -> bool:
        """``True`` when the matrices came from a system object, not explicit arrays."""
        return self.source is not None

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_inputs(self) -> int:
        return int(self.B.shape[1])


def is_system(obj: Any) -> bool:
    """``True`` for a LinearModel or a state-space object (``A, B, C, D`` attributes)."""
    if isinstance(obj, LinearModel):
        return True
    if isinstance(obj, np.ndarray | list | tuple | str | int | float | complex):
        return False
    return all(hasattr(obj, k) for k in ("A", "B", "C", "D"))


def _labels(obj: Any, attr: str, count: int, prefix: str) -> list[str]:
    names = getattr(obj, attr, None)
    if names is not None and not isinstance(names, str):
        names = [str(x) for x in names]
        if len(names) == count:
            return names
    return [f"{prefix}{i}" for i in range(count)]


def _dt(obj: Any) -> Any:
    dt = getattr(obj, "dt", None)
    if dt is None or dt is False:
        return None
    if dt is True:
        return True
    dt = float(dt)
    return None if dt == 0 else dt


def _finite(fn: str, **mats: np.ndarray) -> None:
    for name, M in mats.items():
        if not np.all(np.isfinite(M)):
            raise DesignError(f"{fn}: state-space matrix {name} is not finite (NaN or inf found)")


def as_state_space(sys: Any, *, fn: str = "system") -> StateSpaceData:
    """Read a LinearModel, ``control.StateSpace`` or ``scipy.signal.StateSpace``.

    Raises
    ------
    ShapeError
        Inconsistent matrix shapes (python-control's wording).
    DesignError
        Not a state-space system (e.g. a transfer function) or non-finite entries.

    Examples
    --------
    >>> from scipy import signal
    >>> ss = as_state_space(signal.StateSpace([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]],
    ...                                       [[1.0, 0.0]], [[0.0]]))
    >>> ss.A.shape, ss.states, ss.dt
    ((2, 2), ['x0', 'x1'], None)
    """
    if isinstance(sys, LinearModel):
        A, B, C, D = (as_dense(M) for M in (sys.A, sys.B, sys.C, sys.D))
        ss = StateSpaceData(
            A, B, C, D, list(sys.states), list(sys.inputs), list(sys.outputs), None, sys
        )
    elif is_system(sys):
        try:
            A, B, C, D = (np.atleast_2d(as_dense(getattr(sys, k))) for k in "ABCD")
        except (TypeError, ValueError) as exc:
            raise DesignError(f"{fn}: cannot read the matrices of {type(sys).__name__}") from exc
        try:
            n, m, p = check_shapes(A, B, C, D)
        except ShapeError as exc:
            raise ShapeError(f"{fn}: {exc}") from exc
        ss = StateSpaceData(
            A,
            B,
            C,
            D,
            _labels(sys, "state_labels", n, "x"),
            _labels(sys, "input_labels", m, "u"),
            _labels(sys, "output_labels", p, "y"),
            _dt(sys),
            sys,
        )
    else:
        raise DesignError(
            f"{fn}: expected a state-space system (LinearModel, control.StateSpace or "
            f"scipy.signal.StateSpace); got {type(sys).__name__}"
        )
    _finite(fn, A=ss.A, B=ss.B, C=ss.C, D=ss.D)
    return ss


def _matrix(value: Any, name: str, fn: str) -> np.ndarray:
    try:
        M = as_dense(value)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{fn}: state-space matrix {name} is not a numeric array") from exc
    if M.ndim > 2:
        raise ShapeError(f"{fn}: state-space matrix {name} must be 2-D, got shape {M.shape}")
    return M


def _explicit(fn: str, args: Sequence[Any], names: Sequence[str]) -> StateSpaceData:
    A = np.atleast_2d(_matrix(args[0], "A", fn))
    if A.shape[0] != A.shape[1]:
        raise ShapeError(
            f"{fn}: state-space matrix A must be square; got {A.shape[0]} x {A.shape[1]}"
        )
    n = A.shape[0]
    mats: dict[str, np.ndarray] = {"A": A}
    for name, value in zip(names, args[1:], strict=False):
        M = _matrix(value, name, fn)
        if name == "C":  # an output matrix: one row per output, n columns
            M = M.reshape(1, -1) if M.ndim == 1 else np.atleast_2d(M)
            if M.shape[1] != n:
                raise ShapeError(
                    f"{fn}: state-space matrix C has the wrong number of columns; "
                    f"expected {n} instead of {M.shape[1]}"
                )
        else:  # an input matrix (B, G): n rows
            M = M.reshape(-1, 1) if M.ndim == 1 else np.atleast_2d(M)
            if M.shape[0] != n:
                raise ShapeError(
                    f"{fn}: state-space matrix {name} has the wrong number of rows; "
                    f"expected {n} instead of {M.shape[0]}"
                )
        mats[name] = M
    _finite(fn, **mats)
    B = mats.get("B", mats.get("G", np.zeros((n, 0))))
    C = mats.get("C", np.zeros((0, n)))
    return StateSpaceData(
        A,
        B,
        C,
        np.zeros((C.shape[0], B.shape[1])),
        [f"x{i}" for i in range(n)],
        [f"u{i}" for i in range(B.shape[1])],
        [f"y{i}" for i in range(C.shape[0])],
        None,
        None,
    )


def split_system(
    fn: str, args: Sequence[Any], names: Sequence[str] = ("B",)
) -> tuple[StateSpaceData, tuple[Any, ...]]:
    """Split python-control's two call forms: ``(sys, *rest)`` or ``(A, *names, *rest)``.

    Parameters
    ----------
    fn : str
        The calling function's name (for messages).
    args : sequence
        The positional arguments as given.
    names : sequence of str
        The matrices that follow ``A`` in the explicit form (``("B",)`` for
        ``lqr``/``place``/``ctrb``, ``("C",)`` for ``obsv``, ``("G", "C")`` for ``lqe``).

    Returns
    -------
    (StateSpaceData, tuple)
        The validated system and the remaining positional arguments.
    """
    args = tuple(args)
    if not args or args[0] is None:
        raise DesignError(f"{fn}: give a system, or the matrices A, {', '.join(names)}")
    if is_system(args[0]):
        return as_state_space(args[0], fn=fn), args[1:]
    k = len(names)
    if len(args) < 1 + k or any(a is None for a in args[1 : 1 + k]):
        raise DesignError(f"{fn}: give a system, or all of the matrices A, {', '.join(names)}")
    return _explicit(fn, args[: 1 + k], names), args[1 + k :]


def as_linear_model(sys: Any, *, fn: str = "system") -> LinearModel:
    """A :class:`LinearModel` for any state-space system (itself when it already is one).

    A ``control.StateSpace`` keeps its signal labels, so a plant whose output is
    labelled ``theta`` (and a state ``theta``) works with the tracking functions.
    """
    if isinstance(sys, LinearModel):
        return sys
    ss = as_state_space(sys, fn=fn)
    if ss.dt is not None:
        raise DesignError(f"{fn}: expected a continuous-time system; got dt = {ss.dt}")
    roles = {}
    if "theta" in ss.states:
        roles["hub_angle"] = "theta"
    if "theta" in ss.outputs:
        roles["hub_angle_output"] = "theta"
    return LinearModel(
        ss.A,
        ss.B,
        ss.C,
        ss.D,
        states=ss.states,
        inputs=ss.inputs,
        outputs=ss.outputs,
        name=str(getattr(sys, "name", None) or type(sys).__name__),
        roles=roles,
    )
