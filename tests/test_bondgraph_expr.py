"""Tests of the restricted expression parser (flexlink.bondgraph.expr)."""

from __future__ import annotations

import math
import pickle

import pytest
import sympy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexlink.bondgraph.expr import (
    RESERVED_NAMES,
    ExpressionError,
    evaluate,
    parse_expression,
)
from flexlink.errors import ModelError


@pytest.mark.parametrize(
    "text, values, expected",
    [
        ("1", {}, 1.0),
        ("1e-3", {}, 1e-3),
        ("2.5E+2", {}, 250.0),
        ("1 + 2*3", {}, 7.0),
        ("(1 + 2)*3", {}, 9.0),
        ("2**3**2", {}, 512.0),  # right associative, as Python
        ("-2**2", {}, -4.0),  # unary minus binds looser than **, as Python
        ("--3", {}, 3.0),
        ("+3", {}, 3.0),
        ("7/2", {}, 3.5),
        ("2*L0", {"L0": 0.25}, 0.5),
        ("mtot/N", {"mtot": 1.0, "N": 4}, 0.25),
        ("sqrt(k/m)", {"k": 16.0, "m": 4.0}, 2.0),
        ("exp(0) + log(1)", {}, 1.0),
        ("sin(pi/2) + cos(0) + tan(0)", {}, 2.0),
        ("abs(-x)", {"x": 2.0}, 2.0),
        ("min(3, x, 5)", {"x": 4.0}, 3.0),
        ("max(3, x, 5)", {"x": 4.0}, 5.0),
        ("max(x)", {"x": 4.0}, 4.0),
        ("2*pi", {}, 2 * math.pi),
        ("  R  ", {"R": 10.0}, 10.0),
    ],
)
def test_evaluate_values(text, values, expected):
    # expected values are hand-computed
    assert evaluate(text, values) == pytest.approx(expected, rel=1e-15)


def test_names_and_text():
    e = parse_expression("a*b + sqrt(c) - pi")
    assert e.names == frozenset({"a", "b", "c"})
    assert e.text == "a*b + sqrt(c) - pi"
    assert not e.is_constant
    assert parse_expression("2*pi").is_constant


def test_numbers_pass_through():
    assert evaluate(3) == 3.0
    assert evaluate(2.5, {}) == 2.5
    with pytest.raises(ExpressionError):
        evaluate(float("nan"))
    with pytest.raises(ExpressionError):
        evaluate(float("inf"))
    with pytest.raises(ExpressionError):
        evaluate(True)


def test_error_is_model_error_and_value_error():
    assert issubclass(ExpressionError, ModelError)
    assert issubclass(ExpressionError, ValueError)


def test_undefined_parameter_message():
    with pytest.raises(ExpressionError) as ei:
        evaluate("Kx*2", {"K": 1.0})
    assert str(ei.value) == "undefined parameter 'Kx' in expression 'Kx*2'"


def test_non_number_parameter_rejected():
    with pytest.raises(ExpressionError, match="'hub'.*not a number"):
        evaluate("hub*2", {"hub": "motor"})
    with pytest.raises(ExpressionError, match="not a number"):
        evaluate("b*2", {"b": True})
    with pytest.raises(ExpressionError, match="not finite"):
        evaluate("x*2", {"x": float("nan")})


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os')",
        "__import__('os').system('true')",
        "os.system",
        "x.real",
        "(1).__class__",
        "().__class__.__bases__[0].__subclasses__()",
        "a[0]",
        "lambda: 1",
        "f'{x}'",
        "'abc'",
        "b'abc'",
        "[1, 2]",
        "(1, 2)",
        "{1: 2}",
        "{1}",
        "[x for x in y]",
        "(x for x in y)",
        "x if y else z",
        "x < y",
        "x and y",
        "not x",
        "~x",
        "x % 2",
        "x // 2",
        "x @ y",
        "x << 2",
        "x ^ 2",
        "(x := 3)",
        "eval('1')",
        "exec('1')",
        "open('f')",
        "getattr(x, 'y')",
        "sqrt(x=1)",
        "sqrt(*a)",
        "sqrt",
        "sqrt()",
        "sqrt(1, 2)",
        "min()",
        "True",
        "None",
        "1j",
        "...",
        "x = 1",
        "import os",
        "1; 2",
        "",
        "   ",
        "1 +",
        "(",
        "\x00",
        "1e5000",
        "9" * 400,
    ],
)
def test_rejected(text):
    with pytest.raises(ExpressionError):
        parse_expression(text).evaluate({"x": 1.0, "y": 2.0, "z": 3.0, "a": 1.0, "b": 1.0})


def test_non_string_rejected():
    for bad in (None, 1.0, ["x"], b"x"):
        with pytest.raises(ExpressionError):
            parse_expression(bad)  # type: ignore[arg-type]


def test_offending_part_named():
    with pytest.raises(ExpressionError, match=r"attribute access 'x.real'"):
        parse_expression("2*x.real")
    with pytest.raises(ExpressionError, match=r"call of 'foo'"):
        parse_expression("1 + foo(2)")
    with pytest.raises(ExpressionError, match=r"division by zero in '1/\(x-1\)'"):
        evaluate("2 + 1/(x-1)", {"x": 1.0})
    with pytest.raises(ExpressionError, match=r"math domain error in 'sqrt\(x\)'"):
        evaluate("1 + sqrt(x)", {"x": -1.0})


@pytest.mark.parametrize(
    "text, values",
    [
        ("1/0", {}),
        ("1/x", {"x": 0.0}),
        ("sqrt(-1)", {}),
        ("log(0)", {}),
        ("log(-x)", {"x": 1.0}),
        ("(-8)**(1/3)", {}),  # Python would give a complex number
        ("x**0.5", {"x": -4.0}),
        ("0**-1", {}),
        ("exp(1000)", {}),
        ("exp(x)", {"x": 1000.0}),
        ("10.0**400", {}),
        ("1e308*10", {}),
        ("x*x", {"x": 1e200}),
        ("x**y", {"x": 10.0, "y": 400.0}),
        ("1e308 + 1e308", {}),
    ],
)
def test_arithmetic_errors(text, values):
    with pytest.raises(ExpressionError):
        evaluate(text, values)


def test_dos_guards():
    with pytest.raises(ExpressionError, match="too long"):
        parse_expression("1+" * 600 + "1")
    with pytest.raises(ExpressionError, match="too deeply"):
        parse_expression("-" * 500 + "1")
    with pytest.raises(ExpressionError):
        parse_expression("(" * 300 + "1" + ")" * 300)
    with pytest.raises(ExpressionError, match="exponent"):
        parse_expression("x**100000")
    with pytest.raises(ExpressionError):
        parse_expression("10**10**10")  # overflow or exponent limit, never a huge integer
    with pytest.raises(ExpressionError):
        parse_expression("9**9**9").to_sympy()
    # limits are keyword parameters
    assert parse_expression("x**2000", max_exponent=1e4).evaluate({"x": 1.0}) == 1.0
    with pytest.raises(ExpressionError, match="too long"):
        parse_expression("1+1", max_length=2)


def test_to_sympy_default_symbols():
    e = parse_expression("2*L0 + R/3")
    s = e.to_sympy()
    L0, R = sympy.symbols("L0 R", real=True)
    assert sympy.simplify(s - (2 * L0 + R / 3)) == 0


def test_to_sympy_given_symbols_and_functions():
    k, m = sympy.symbols("k m", positive=True)
    e = parse_expression("sqrt(k/m)/(2*pi) + abs(-k) + min(k, m) + max(k, m) + exp(log(m))")
    s = e.to_sympy({"k": k, "m": m})
    ref = sympy.sqrt(k / m) / (2 * sympy.pi) + k + sympy.Min(k, m) + sympy.Max(k, m) + m
    assert sympy.simplify(s - ref) == 0
    # numbers substituted for symbols
    v = parse_expression("a*b").to_sympy({"a": 2, "b": 3.5})
    assert float(v) == 7.0
    with pytest.raises(ExpressionError, match="undefined parameter 'b'"):
        parse_expression("a*b").to_sympy({"a": k})


def test_to_sympy_agrees_with_evaluate():
    text = "sin(a)**2 + cos(a)**2 + a**3/b - tan(b)*exp(-a) + sqrt(b)"
    vals = {"a": 0.7, "b": 1.9}
    e = parse_expression(text)
    num = e.evaluate(vals)
    sym = float(e.to_sympy().subs({sympy.Symbol(n, real=True): v for n, v in vals.items()}))
    # independent reference: plain Python math
    a, b = vals["a"], vals["b"]
    ref = math.sin(a) ** 2 + math.cos(a) ** 2 + a**3 / b - math.tan(b) * math.exp(-a) + math.sqrt(b)
    assert num == pytest.approx(ref, rel=1e-14)
    assert sym == pytest.approx(ref, rel=1e-12)


def test_reserved_names():
    assert {"pi", "sqrt", "min"} <= RESERVED_NAMES


def test_error_pickles():
    with pytest.raises(ExpressionError) as ei:
        evaluate("q", {})
    e2 = pickle.loads(pickle.dumps(ei.value))
    assert str(e2) == str(ei.value) and isinstance(e2, ExpressionError)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=60))
def test_fuzz_random_text_only_expression_error(text):
    try:
        v = evaluate(text, {"x": 1.5, "y": -2.0})
    except ExpressionError:
        return
    assert math.isfinite(v)


_ALPHABET = "xy0123456789.e+-*/() ,piqrtsncoabmlgd_"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(alphabet=_ALPHABET, max_size=40))
def test_fuzz_arithmetic_text_only_expression_error(text):
    try:
        e = parse_expression(text)
        v = e.evaluate({"x": 1.5, "y": -2.0})
    except ExpressionError:
        return
    assert math.isfinite(v)
