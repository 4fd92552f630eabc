"""A restricted arithmetic expression language for model files.

Expressions in model files (``I = "2*L0"``, ``m = "mtot/N"``) are parsed with
Python's :mod:`ast` module and only a whitelist of node types is accepted:
numbers, the operators ``+ - * / **`` and unary ``-``/``+``, parentheses, named
parameters, the constant ``pi`` and the functions ``sqrt exp log sin cos tan abs
min max`` and ``window(t, t0, t1)`` (1 for t0 <= t < t1, else 0), ``step(t, t0)``. Anything else -- attribute access, subscripts, calls to anything not
on the list, lambdas, comprehensions, strings, f-strings, comparisons, ... -- is
rejected before any evaluation, so a model file can never execute code.

The expression is never handed to :func:`eval`; it is evaluated by walking the
validated tree with floats (``math`` functions), or converted to SymPy.

Denial-of-service guards: the text is limited in length (``max_length``), the
tree in depth (``max_depth``), constant exponents in magnitude (``max_exponent``,
so SymPy never builds a gigantic integer), and all arithmetic is done in floats,
where overflow raises instead of allocating.

Examples
--------
>>> e = parse_expression("2*L0 + sqrt(R)/1e-3")
>>> sorted(e.names)
['L0', 'R']
>>> e.evaluate({"L0": 0.5, "R": 4.0})
2001.0
>>> evaluate("max(1, -x)**2", {"x": -3})
9.0
>>> evaluate("Kx*2", {"K": 1.0})
Traceback (most recent call last):
...
flexlink.bondgraph.expr.ExpressionError: undefined parameter 'Kx' in expression 'Kx*2'
>>> parse_expression("__import__('os')")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
flexlink.bondgraph.expr.ExpressionError: call of '__import__' is not allowed ...
>>> parse_expression("m/N").to_sympy()
m/N
"""

from __future__ import annotations

import ast
import math
import re
import warnings
from collections.abc import Mapping
from functools import lru_cache
from typing import Any

from ..errors import ModelError

__all__ = [
    "ExpressionError",
    "Expression",
    "parse_expression",
    "evaluate",
    "FUNCTIONS",
    "CONSTANTS",
    "RESERVED_NAMES",
]


class ExpressionError(ModelError):
    """An expression is malformed, uses something not allowed, or cannot be evaluated.

    The message names the expression and the offending part. ``expression`` holds
    the expression text.
    """

    def __init__(
        self,
        message: str,
        *,
        expression: str | None = None,
        file: str | None = None,
        line: int | None = None,
    ):
        self.expression = expression
        super().__init__(message, file=file, line=line)

    # Make the exception picklable (joblib workers) despite keyword-only arguments.
    def __reduce__(self) -> Any:
        return (_rebuild_error, (self.detail, self.expression, self.file, self.line))


def _rebuild_error(
    detail: str, expression: str | None, file: str | None, line: int | None
) -> ExpressionError:
    return ExpressionError(detail, expression=expression, file=file, line=line)


def _sympy_funcs() -> dict[str, Any]:
    import sympy

    return {
        "sqrt": sympy.sqrt,
        "exp": sympy.exp,
        "log": sympy.log,
        "sin": sympy.sin,
        "cos": sympy.cos,
        "tan": sympy.tan,
        "abs": sympy.Abs,
        "min": sympy.Min,
        "max": sympy.Max,
        "window": lambda t, t0, t1: sympy.Piecewise((1, (t >= t0) & (t < t1)), (0, True)),
        "step": lambda t, t0: sympy.Piecewise((1, t >= t0), (0, True)),
    }


#: function name -> (minimum, maximum number of arguments; None = any)
FUNCTIONS: dict[str, tuple[int, int | None]] = {
    "sqrt": (1, 1),
    "exp": (1, 1),
    "log": (1, 1),
    "sin": (1, 1),
    "cos": (1, 1),
    "tan": (1, 1),
    "abs": (1, 1),
    "min": (1, None),
    "max": (1, None),
    "window": (3, 3),
    "step": (2, 2),
}

_FLOAT_FUNCS: dict[str, Any] = {
    "sqrt": math.sqrt,
    "exp": math.exp,
    "log": math.log,
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "abs": abs,
    "min": lambda *a: min(a),
    "max": lambda *a: max(a),
    # window(t, t0, t1) = 1 for t0 <= t < t1, else 0; step(t, t0) = 1 for t >= t0, else 0
    "window": lambda t, t0, t1: 1.0 if t0 <= t < t1 else 0.0,
    "step": lambda t, t0: 1.0 if t >= t0 else 0.0,
}

#: named constants
CONSTANTS: dict[str, float] = {"pi": math.pi}

#: names a parameter may not have (they mean a function or a constant)
RESERVED_NAMES: frozenset[str] = frozenset(FUNCTIONS) | frozenset(CONSTANTS)

_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}


def _short(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _q(text: str) -> str:
    """Quote an expression for a message."""
    return repr(_short(text))


# Internal tree: tuples, built only from whitelisted nodes.
#   ("num", value)            float constant
#   ("name", name)            parameter
#   ("neg", node)             unary minus
#   ("bin", op, a, b, seg)    binary operator, seg = source text of the node
#   ("call", fname, args, seg)


class Expression:
    """A parsed, validated expression. Create with :func:`parse_expression`.

    Attributes
    ----------
    text : str
        The expression as written.
    names : frozenset of str
        The parameter names it uses (not functions or ``pi``).
    """

    __slots__ = ("text", "names", "_tree", "_const")

    def __init__(self, text: str, names: frozenset[str], tree: tuple, const: float | None):
        self.text = text
        self.names = names
        self._tree = tree
        self._const = const

    def __repr__(self) -> str:
        return f"Expression({self.text!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Expression) and other.text == self.text

    def __hash__(self) -> int:
        return hash(self.text)

    @property
    def is_constant(self) -> bool:
        """True if the expression uses no parameters."""
        return self._const is not None

    # ------------------------------------------------------------------
    def evaluate(self, values: Mapping[str, float] | None = None) -> float:
        """Evaluate with parameter ``values``; the result is a finite float.

        Raises
        ------
        ExpressionError
            A name is not in ``values`` or its value is not a finite number, or the
            arithmetic fails (division by zero, domain error, overflow, NaN or inf).

        Examples
        --------
        >>> parse_expression("1/(x-1)").evaluate({"x": 1})
        Traceback (most recent call last):
        ...
        flexlink.bondgraph.expr.ExpressionError: division by zero in expression '1/(x-1)'
        """
        if self._const is not None:
            return self._const
        values = values or {}
        env: dict[str, float] = {}
        for name in self.names:
            if name not in values:
                raise ExpressionError(
                    f"undefined parameter {name!r} in expression {_q(self.text)}",
                    expression=self.text,
                )
            env[name] = _as_number(values[name], name, self.text)
        return _eval(self._tree, env, self.text)

    def to_sympy(self, symbols: Mapping[str, Any] | None = None) -> Any:
        """The expression in SymPy.

        Parameters
        ----------
        symbols : mapping, optional
            Parameter name -> SymPy expression (usually a ``Symbol``) or number. By
            default each name becomes ``sympy.Symbol(name, real=True)``.

        Examples
        --------
        >>> import sympy
        >>> parse_expression("2*pi*sqrt(k/m)").to_sympy({"k": sympy.Integer(4), "m": 1})
        4*pi
        """
        import sympy

        if symbols is None:
            env = {n: sympy.Symbol(n, real=True) for n in self.names}
        else:
            env = {}
            for n in self.names:
                if n not in symbols:
                    raise ExpressionError(
                        f"undefined parameter {n!r} in expression {_q(self.text)}",
                        expression=self.text,
                    )
                v = symbols[n]
                env[n] = sympy.sympify(v) if isinstance(v, int | float) else v
        return _to_sympy(self._tree, env, _sympy_funcs())


def _as_number(value: Any, name: str, text: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        try:
            import numpy as np

            if isinstance(value, np.integer | np.floating) and not isinstance(value, bool):
                value = float(value)
            else:
                raise TypeError
        except TypeError:
            raise ExpressionError(
                f"parameter {name!r} = {value!r} is not a number, in expression {_q(text)}",
                expression=text,
            ) from None
    v = float(value)
    if not math.isfinite(v):
        raise ExpressionError(
            f"parameter {name!r} = {v!r} is not finite, in expression {_q(text)}",
            expression=text,
        )
    return v


def _fail(what: str, seg: str, text: str) -> ExpressionError:
    part = "" if seg == text else f" in {_q(seg)}"
    return ExpressionError(f"{what}{part} in expression {_q(text)}", expression=text)


def _eval(node: tuple, env: Mapping[str, float], text: str) -> float:
    kind = node[0]
    if kind == "num":
        return node[1]
    if kind == "name":
        return env[node[1]]
    if kind == "pi":
        return math.pi
    if kind == "neg":
        return -_eval(node[1], env, text)
    if kind == "bin":
        _, op, a, b, seg = node
        x = _eval(a, env, text)
        y = _eval(b, env, text)
        if op == "/" and y == 0.0:
            raise _fail("division by zero", seg, text)
        try:
            if op == "+":
                r = x + y
            elif op == "-":
                r = x - y
            elif op == "*":
                r = x * y
            elif op == "/":
                r = x / y
            else:
                # math.pow: real result or ValueError (Python's ** would give a complex)
                r = math.pow(x, y)
        except OverflowError:
            raise _fail("overflow", seg, text) from None
        except ValueError:
            raise _fail("math domain error", seg, text) from None
    else:  # call
        _, fname, args, seg = node
        vals = [_eval(a, env, text) for a in args]
        try:
            r = float(_FLOAT_FUNCS[fname](*vals))
        except OverflowError:
            raise _fail("overflow", seg, text) from None
        except ValueError:
            raise _fail("math domain error", seg, text) from None
    if not math.isfinite(r):
        raise _fail(f"non-finite result {r!r}", seg, text)
    return r


def _to_sympy(node: tuple, env: Mapping[str, Any], funcs: Mapping[str, Any]) -> Any:
    import sympy

    kind = node[0]
    if kind == "num":
        v = node[1]
        if len(node) > 2 and node[2]:  # integer literal
            return sympy.Integer(int(v))
        return sympy.Float(v)
    if kind == "name":
        return env[node[1]]
    if kind == "pi":
        return sympy.pi
    if kind == "neg":
        return -_to_sympy(node[1], env, funcs)
    if kind == "bin":
        _, op, a, b, _seg = node
        x = _to_sympy(a, env, funcs)
        y = _to_sympy(b, env, funcs)
        if op == "+":
            return x + y
        if op == "-":
            return x - y
        if op == "*":
            return x * y
        if op == "/":
            return x / y
        return x**y
    _, fname, args, _seg = node
    return funcs[fname](*[_to_sympy(a, env, funcs) for a in args])


class _Builder:
    """Translate a Python AST into the internal tree, rejecting everything not whitelisted."""

    def __init__(self, text: str, max_depth: int, max_exponent: float):
        self.text = text
        self.max_depth = max_depth
        self.max_exponent = max_exponent
        self.names: set[str] = set()

    def seg(self, node: ast.AST) -> str:
        s = ast.get_source_segment(self.text, node)
        return s if s is not None else type(node).__name__

    def reject(self, what: str, node: ast.AST) -> ExpressionError:
        return ExpressionError(
            f"{what} {_q(self.seg(node))} is not allowed in expression {_q(self.text)}",
            expression=self.text,
        )

    def build(self, node: ast.AST, depth: int = 0) -> tuple[tuple, float | None]:
        """Return (tree, constant value or None)."""
        if depth > self.max_depth:
            raise ExpressionError(
                f"expression {_q(self.text)} is nested too deeply (more than "
                f"{self.max_depth} levels)",
                expression=self.text,
            )
        text = self.text
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise self.reject("constant", node)
            try:
                f = float(v)
            except OverflowError:
                raise self.reject("number too large:", node) from None
            if not math.isfinite(f):  # literals like 1e999 parse as inf
                raise self.reject("non-finite number", node)
            return ("num", f, isinstance(v, int)), f
        if isinstance(node, ast.Name):
            name = node.id
            if name in CONSTANTS:
                return ("pi",), CONSTANTS[name]
            if name in FUNCTIONS:
                raise ExpressionError(
                    f"function {name!r} used without arguments in expression {_q(text)}",
                    expression=text,
                )
            if not _NAME_RE.match(name):
                raise self.reject("name", node)
            self.names.add(name)
            return ("name", name), None
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                t, c = self.build(node.operand, depth + 1)
                return ("neg", t), (None if c is None else -c)
            if isinstance(node.op, ast.UAdd):
                return self.build(node.operand, depth + 1)
            raise self.reject("operator", node)
        if isinstance(node, ast.BinOp):
            op = _BINOPS.get(type(node.op))
            if op is None:
                raise self.reject("operator", node)
            a, ca = self.build(node.left, depth + 1)
            b, cb = self.build(node.right, depth + 1)
            seg = self.seg(node)
            if op == "**" and cb is not None and abs(cb) > self.max_exponent:
                raise ExpressionError(
                    f"exponent {cb:g} in {_q(seg)} exceeds the limit {self.max_exponent:g} "
                    f"in expression {_q(text)}",
                    expression=text,
                )
            t = ("bin", op, a, b, seg)
            const = None
            if ca is not None and cb is not None:
                # fold constants now: errors surface at parse time, and SymPy later
                # only sees constant subtrees whose intermediate values fit in a float
                const = _eval(t, {}, text)
            return t, const
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                fname = node.func.id if isinstance(node.func, ast.Name) else self.seg(node.func)
                raise ExpressionError(
                    f"call of {fname!r} is not allowed in expression {_q(text)}; "
                    f"allowed functions: {', '.join(sorted(FUNCTIONS))}",
                    expression=text,
                )
            fname = node.func.id
            if node.keywords:
                raise self.reject("keyword argument in", node)
            lo, hi = FUNCTIONS[fname]
            n = len(node.args)
            if n < lo or (hi is not None and n > hi):
                want = f"{lo}" if lo == hi else f"at least {lo}"
                raise ExpressionError(
                    f"{fname}() takes {want} argument(s), got {n}, in {_q(self.seg(node))} "
                    f"in expression {_q(text)}",
                    expression=text,
                )
            args = []
            consts = []
            for a in node.args:
                if isinstance(a, ast.Starred):
                    raise self.reject("starred argument", a)
                t, c = self.build(a, depth + 1)
                args.append(t)
                consts.append(c)
            t = ("call", fname, tuple(args), self.seg(node))
            const = _eval(t, {}, text) if all(c is not None for c in consts) else None
            return t, const
        what = {
            ast.Attribute: "attribute access",
            ast.Subscript: "subscript",
            ast.Lambda: "lambda",
            ast.JoinedStr: "f-string",
            ast.Compare: "comparison",
            ast.BoolOp: "boolean operator",
            ast.IfExp: "conditional",
            ast.NamedExpr: "assignment",
            ast.ListComp: "comprehension",
            ast.SetComp: "comprehension",
            ast.DictComp: "comprehension",
            ast.GeneratorExp: "comprehension",
        }.get(type(node), "syntax")
        raise self.reject(what, node)


@lru_cache(maxsize=4096)
def _parse_cached(text: str, max_length: int, max_depth: int, max_exponent: float) -> Expression:
    src = text.strip()
    if not src:
        raise ExpressionError("empty expression", expression=text)
    if len(src) > max_length:
        raise ExpressionError(
            f"expression {_q(src)} is too long ({len(src)} characters; limit {max_length})",
            expression=text,
        )
    try:
        with warnings.catch_warnings():  # e.g. "1if" warns; we reject it ourselves
            warnings.simplefilter("ignore", SyntaxWarning)
            tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:  # includes IndentationError
        raise ExpressionError(
            f"syntax error in expression {_q(src)}: {exc.msg}", expression=text
        ) from None
    except (ValueError, RecursionError, MemoryError):
        raise ExpressionError(f"cannot parse expression {_q(src)}", expression=text) from None
    builder = _Builder(src, max_depth, max_exponent)
    try:
        t, const = builder.build(tree.body)
    except RecursionError:  # pragma: no cover - max_depth keeps us far below the limit
        raise ExpressionError(
            f"expression {_q(src)} is nested too deeply", expression=text
        ) from None
    return Expression(src, frozenset(builder.names), t, const)


def parse_expression(
    text: str,
    *,
    max_length: int = 1000,
    max_depth: int = 100,
    max_exponent: float = 1000.0,
) -> Expression:
    """Parse and validate ``text``.

    Parameters
    ----------
    text : str
        The expression.
    max_length : int, default 1000
        Maximum number of characters.
    max_depth : int, default 100
        Maximum nesting depth of the expression tree.
    max_exponent : float, default 1000
        Maximum magnitude of a constant exponent (``x**1e6`` is refused).

    Returns
    -------
    Expression

    Raises
    ------
    ExpressionError
        Malformed, too long or too deep, or using anything outside the whitelist.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"an expression must be a string, not {type(text).__name__} {text!r}")
    return _parse_cached(text, int(max_length), int(max_depth), float(max_exponent))


def evaluate(text: str | float | Expression, values: Mapping[str, float] | None = None) -> float:
    """Evaluate an expression (or pass a finite number through) as a float.

    Examples
    --------
    >>> evaluate("mtot/N", {"mtot": 1.0, "N": 4})
    0.25
    >>> evaluate(2, {})
    2.0
    >>> evaluate("1e308*10")
    Traceback (most recent call last):
    ...
    flexlink.bondgraph.expr.ExpressionError: non-finite result inf in expression '1e308*10'
    """
    if isinstance(text, Expression):
        return text.evaluate(values)
    if isinstance(text, bool):
        raise ExpressionError(f"expected a number or an expression, not {text!r}")
    if isinstance(text, int | float):
        try:
            v = float(text)
        except OverflowError:
            raise ExpressionError(f"number {text!r} is too large") from None
        if not math.isfinite(v):
            raise ExpressionError(f"value {v!r} is not finite")
        return v
    return parse_expression(text).evaluate(values)
