"""The linear state-space model that every layer above the engine consumes.

:class:`LinearModel` holds ``A, B, C, D`` (dense ``numpy`` arrays or ``scipy.sparse``
matrices for large models) together with the names of states, inputs and outputs
and a ``roles`` map from physical roles (``"hub_angle"``, ``"tip_deflection"`` ...)
to state or output names, so that a controller can find the hub-angle state by
name whatever the model's state order.

Examples
--------
>>> import numpy as np
>>> m = LinearModel(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]),
...                 np.eye(2), np.zeros((2, 1)), states=["x", "v"], inputs=["F"],
...                 outputs=["x", "v"])
>>> m.n_states, m.n_inputs, m.n_outputs
(2, 1, 2)
>>> m.state_index("v")
1
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ModelError, ShapeError

__all__ = ["LinearModel", "check_shapes", "as_dense"]


def as_dense(M: Any) -> np.ndarray:
    """Return ``M`` as a dense float ``ndarray`` (``scipy.sparse`` matrices are expanded)."""
    if hasattr(M, "toarray"):
        return np.asarray(M.toarray(), dtype=float)
    return np.asarray(M, dtype=float)


def _shape(M: Any) -> tuple[int, int]:
    s = M.shape
    if len(s) != 2:
        raise ShapeError(f"state-space matrix must be 2-D, got shape {s}")
    return int(s[0]), int(s[1])


def check_shapes(A: Any, B: Any, C: Any, D: Any) -> tuple[int, int, int]:
    """Validate state-space shapes; return ``(n_states, n_inputs, n_outputs)``.

    Raises
    ------
    ShapeError
        With a message in the style of python-control, e.g. "state-space matrix B
        has the wrong number of rows; expected 4 instead of 3".

    Examples
    --------
    >>> import numpy as np
    >>> check_shapes(np.zeros((4, 4)), np.zeros((3, 1)), np.zeros((1, 4)), np.zeros((1, 1)))
    Traceback (most recent call last):
    ...
    flexlink.errors.ShapeError: state-space matrix B has the wrong number of rows; expected 4 instead of 3
    """
    na, na2 = _shape(A)
    if na != na2:
        raise ShapeError(f"state-space matrix A must be square; got {na} x {na2}")
    nb, m = _shape(B)
    if nb != na:
        raise ShapeError(
            f"state-space matrix B has the wrong number of rows; expected {na} instead of {nb}"
        )
    p, nc = _shape(C)
    if nc != na:
        raise ShapeError(
            f"state-space matrix C has the wrong number of columns; expected {na} instead of {nc}"
        )
    pd, md = _shape(D)
    if pd != p:
        raise ShapeError(
            f"state-space matrix D has the wrong number of rows; expected {p} instead of {pd}"
        )
    if md != m:
        raise ShapeError(
            f"state-space matrix D has the wrong number of columns; expected {m} instead of {md}"
        )
    return na, m, p


@dataclass(eq=False)
class LinearModel:
    """A continuous-time linear state-space model with named signals.

    Parameters
    ----------
    A, B, C, D : array_like or scipy.sparse matrix
        ``dx/dt = A x + B u``, ``y = C x + D u`` in SI units.
    states, inputs, outputs : sequence of str
        Names, one per state, input and output.
    name : str
        The model's name.
    roles : mapping of str to str
        Physical roles to signal names: ``hub_angle`` and ``tip_deflection`` name
        states or outputs; ``hub_angle_output``/``tip_deflection_output`` name outputs.
    params : mapping
        The parameter values the model was built from.
    meta : mapping
        Anything else (diagnostic flags, the causality table, ...).
    """

    A: Any
    B: Any
    C: Any
    D: Any
    states: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    name: str = "model"
    roles: dict[str, str] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n, m, p = check_shapes(self.A, self.B, self.C, self.D)
        self.states = list(self.states) if self.states else [f"x{i}" for i in range(n)]
        self.inputs = list(self.inputs) if self.inputs else [f"u{i}" for i in range(m)]
        self.outputs = list(self.outputs) if self.outputs else [f"y{i}" for i in range(p)]
        for label, names, count in (
            ("states", self.states, n),
            ("inputs", self.inputs, m),
            ("outputs", self.outputs, p),
        ):
            if len(names) != count:
                raise ShapeError(f"{label} has {len(names)} names; expected {count}")
        self.roles = dict(self.roles)
        self.params = dict(self.params)
        self.meta = dict(self.meta)

    # -- sizes ---------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_inputs(self) -> int:
        return int(self.B.shape[1])

    @property
    def n_outputs(self) -> int:
        return int(self.C.shape[0])

    @property
    def is_sparse(self) -> bool:
        return hasattr(self.A, "toarray")

    # -- lookup --------------------------------------------------------------
    def state_index(self, name: str) -> int:
        """Index of the state called ``name`` (or playing the role ``name``)."""
        name = self.roles.get(name, name)
        try:
            return self.states.index(name)
        except ValueError as exc:
            raise ModelError(
                f"model {self.name!r} has no state {name!r}; states are {self.states}"
            ) from exc

    def output_index(self, name: str) -> int:
        """Index of the output called ``name`` (or playing the role ``name``)."""
        name = self.roles.get(name, name)
        try:
            return self.outputs.index(name)
        except ValueError as exc:
            raise ModelError(
                f"model {self.name!r} has no output {name!r}; outputs are {self.outputs}"
            ) from exc

    def input_index(self, name: str) -> int:
        """Index of the input called ``name``."""
        try:
            return self.inputs.index(name)
        except ValueError as exc:
            raise ModelError(
                f"model {self.name!r} has no input {name!r}; inputs are {self.inputs}"
            ) from exc

    # -- views ---------------------------------------------------------------
    def dense(self) -> LinearModel:
        """A copy with dense matrices."""
        return self.replace(
            A=as_dense(self.A), B=as_dense(self.B), C=as_dense(self.C), D=as_dense(self.D)
        )

    def replace(self, **changes: Any) -> LinearModel:
        """A copy with some fields replaced."""
        kw = dict(
            A=self.A,
            B=self.B,
            C=self.C,
            D=self.D,
            states=self.states,
            inputs=self.inputs,
            outputs=self.outputs,
            name=self.name,
            roles=self.roles,
            params=self.params,
            meta=self.meta,
        )
        kw.update(changes)
        return LinearModel(**kw)

    def select_outputs(self, names: Sequence[str]) -> LinearModel:
        """A copy keeping only the outputs named (or given by role)."""
        idx = [self.output_index(nm) for nm in names]
        C = as_dense(self.C)[idx, :]
        D = as_dense(self.D)[idx, :]
        return self.replace(C=C, D=D, outputs=[self.outputs[i] for i in idx])

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of ``A`` sorted by magnitude, then by imaginary part."""
        ev = np.linalg.eigvals(as_dense(self.A))
        order = np.lexsort((ev.imag, np.abs(ev)))
        return ev[order]

    def dc_gain(self, *, tol: float = 1e-10) -> np.ndarray:
        """Steady-state gain ``-C A^-1 B + D``; ``inf`` where ``A`` has a zero eigenvalue.

        Parameters
        ----------
        tol : float, default 1e-10
            An eigenvalue counts as zero when ``|lambda| <= tol * max|lambda|`` (a test on
            eigenvalues, not on the condition number, which badly scaled but regular
            models such as fine FE beams would fail).
        """
        A = as_dense(self.A)
        C = as_dense(self.C)
        B = as_dense(self.B)
        D = as_dense(self.D)
        if A.size == 0:
            return D.copy()
        ev = np.abs(np.linalg.eigvals(A))
        if ev.min() <= tol * max(1.0, ev.max()):
            return np.full(D.shape, np.inf)
        return -C @ np.linalg.solve(A, B) + D

    # -- interop -------------------------------------------------------------
    def to_control(self) -> Any:
        """The model as a python-control ``StateSpace`` (names carried over)."""
        import control

        return control.ss(
            as_dense(self.A),
            as_dense(self.B),
            as_dense(self.C),
            as_dense(self.D),
            states=list(self.states),
            inputs=list(self.inputs),
            outputs=list(self.outputs),
            name=self.name,
        )

    @classmethod
    def from_control(cls, sys: Any, *, name: str | None = None) -> LinearModel:
        """Build from a python-control ``StateSpace`` (names kept)."""
        return cls(
            np.asarray(sys.A, float),
            np.asarray(sys.B, float),
            np.asarray(sys.C, float),
            np.asarray(sys.D, float),
            states=list(sys.state_labels),
            inputs=list(sys.input_labels),
            outputs=list(sys.output_labels),
            name=name or getattr(sys, "name", "model") or "model",
        )

    def to_scipy(self) -> Any:
        """The model as a ``scipy.signal.StateSpace``."""
        from scipy import signal

        return signal.StateSpace(
            as_dense(self.A), as_dense(self.B), as_dense(self.C), as_dense(self.D)
        )

    @classmethod
    def from_scipy(
        cls,
        sys: Any,
        *,
        states: Sequence[str] | None = None,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        name: str = "model",
    ) -> LinearModel:
        """Build from a ``scipy.signal.StateSpace`` (or anything with ``A, B, C, D``)."""
        return cls(
            np.asarray(sys.A, float),
            np.asarray(sys.B, float),
            np.asarray(sys.C, float),
            np.asarray(sys.D, float),
            states=list(states or []),
            inputs=list(inputs or []),
            outputs=list(outputs or []),
            name=name,
        )

    def to_json_dict(self) -> dict[str, Any]:
        """The JSON object of ``flexlink linearize --json``."""
        return {
            "states": list(self.states),
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "A": as_dense(self.A).tolist(),
            "B": as_dense(self.B).tolist(),
            "C": as_dense(self.C).tolist(),
            "D": as_dense(self.D).tolist(),
        }

    def __repr__(self) -> str:
        return (
            f"LinearModel(name={self.name!r}, states={self.n_states}, "
            f"inputs={self.inputs}, outputs={self.outputs})"
        )
