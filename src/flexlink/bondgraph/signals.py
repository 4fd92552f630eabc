"""Expressions of states, inputs and time: modulated two-ports, controlled sources, outputs.

A :class:`StateFunction` is a restricted expression (:mod:`flexlink.bondgraph.expr`)
over the graph's parameters, its declared *state symbols* (the displacement of a
C element, the momentum of an I element -- e.g. an angle state, a C element with
``K = 0`` on a joint's rate junction), its declared *inputs* and time ``t``. It is
derived symbolically once (SymPy) and compiled to a NumPy function, which accepts
arrays and complex numbers, so the nonlinear path can evaluate many points at
once and differentiate by complex step.

It is the value of an ``MTF`` modulus ``n``, an ``MGY`` modulus ``r``, an ``MSe``
effort or an ``MSf`` flow that depends on states or inputs, and of an output given
as an expression (``expr``), in which the declared outputs' names may also appear.

Examples
--------
>>> fn = StateFunction("-L*sin(q)", {"L": 0.5}, states={"q": ("th", "")}, inputs=[])
>>> fn.bind({("th", ""): 0}, [])
>>> import numpy as np
>>> round(float(fn.value(0.0, np.array([np.pi / 2]), np.zeros(0))), 12)
-0.5
>>> fn.names
('q',)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import ModelError
from .expr import Expression, parse_expression

__all__ = ["StateFunction"]


class StateFunction:
    """An expression of states, inputs, signals and ``t`` (see the module docstring).

    Parameters
    ----------
    text : str or Expression
        The expression.
    params : mapping
        Numeric values of the graph's parameters it may use.
    states : mapping
        State symbol -> (element, port) of the storage port whose energy variable it is.
    inputs : sequence of str
        Declared input names it may use.
    signals : sequence of str, optional
        Other names it may use (declared outputs, for an output expression).
    where : str
        Names the element or output in messages.
    """

    state_dependent = True

    def __init__(
        self,
        text: str | Expression,
        params: Mapping[str, float],
        *,
        states: Mapping[str, tuple[str, str]],
        inputs: Sequence[str],
        signals: Sequence[str] = (),
        where: str = "expression",
    ):
        self.expr = text if isinstance(text, Expression) else parse_expression(text)
        self.where = where
        self.states = {n: states[n] for n in sorted(self.expr.names) if n in states}
        self.inputs = [n for n in sorted(self.expr.names) if n in inputs]
        self.signals = [n for n in sorted(self.expr.names) if n in signals]
        known = set(params) | set(states) | set(inputs) | set(signals) | {"t"}
        unknown = sorted(set(self.expr.names) - known)
        if unknown:
            raise ModelError(
                f"{where}: undefined name(s) {', '.join(map(repr, unknown))} in expression "
                f"{self.expr.text!r} (known: parameters, state symbols, inputs, t)"
            )
        import sympy

        syms = {n: sympy.Symbol(n, real=True) for n in self.expr.names if n not in params}
        scope = {**{n: float(params[n]) for n in self.expr.names if n in params}, **syms}
        self.sympy = self.expr.to_sympy(scope)
        self.names = tuple(sorted(self.states)) + tuple(self.inputs) + tuple(self.signals)
        args = [sympy.Symbol("t", real=True)] + [syms[n] for n in self.names]
        if "t" in syms:
            args[0] = syms["t"]
        self._fn = sympy.lambdify(args, self.sympy, modules="numpy")
        self._z: list[int] = []
        self._u: list[int] = []
        self.operating_point: dict[str, float] = {}

    def __repr__(self) -> str:
        return f"<function of states: {self.expr.text}>"

    @property
    def uses_time(self) -> bool:
        return "t" in self.expr.names

    def bind(self, port_index: Mapping[tuple[str, str], int], inputs: Sequence[str]) -> None:
        """Fix where each state symbol and input sits in the ``z`` and ``u`` vectors."""
        try:
            self._z = [port_index[self.states[n]] for n in sorted(self.states)]
        except KeyError as exc:
            raise ModelError(
                f"{self.where}: state symbol of {exc.args[0]} is not an integral storage port"
            ) from exc
        self._u = [list(inputs).index(n) for n in self.inputs]

    def value(self, t: Any, z: Any, u: Any, signals: Sequence[Any] = ()) -> Any:
        """The value at time ``t``, formal states ``z`` and inputs ``u`` (arrays allowed)."""
        args = [z[i] for i in self._z] + [u[k] for k in self._u] + list(signals)
        out = self._fn(t, *args)
        if np.ndim(out) == 0 and np.ndim(z) > 1:
            out = np.full(np.shape(z)[1:], out, dtype=np.result_type(out, z))
        return out

    def at_operating_point(self) -> float:
        """The value at ``t = 0``, the initial states and zero inputs (for linear paths)."""
        args = [float(self.operating_point.get(n, 0.0)) for n in self.names]
        try:
            v = float(np.real(self._fn(0.0, *args)))
        except (ArithmeticError, ValueError) as exc:
            raise ModelError(f"{self.where}: cannot evaluate {self.expr.text!r}") from exc
        if not np.isfinite(v):
            raise ModelError(f"{self.where}: {self.expr.text!r} is not finite at the initial state")
        return v
