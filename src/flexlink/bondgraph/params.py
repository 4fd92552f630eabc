"""Typed parameters: numbers, integers and choices, each with unit, range and meaning.

Examples
--------
>>> ps = ParameterSet([
...     Parameter("N", 1, kind="integer", low=1, description="number of elements"),
...     Parameter("L", 0.42, unit="m", low=0.0, low_inclusive=False, description="length"),
...     Parameter("hub", "motor", kind="choice", choices=("motor", "free", "clamped")),
... ])
>>> ps.resolve({"N": "7", "hub": "clamped"})
{'N': 7, 'L': 0.42, 'hub': 'clamped'}
>>> ps.resolve({"N": "-3"})
Traceback (most recent call last):
...
flexlink.errors.ParameterError: parameter 'N' = -3 is out of range: must be >= 1
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import ParameterError

__all__ = ["Parameter", "ParameterSet", "parse_assignments"]

_KINDS = ("number", "integer", "choice")


@dataclass(frozen=True)
class Parameter:
    """One typed parameter.

    Parameters
    ----------
    name : str
        Identifier used in files, ``--set`` and Python.
    default : float, int or str
        The default value (SI units).
    unit : str
        SI unit ("" for dimensionless).
    description : str
        What the parameter means and where its value comes from.
    kind : {"number", "integer", "choice"}
        The type.
    low, high : float, optional
        Range limits (numbers and integers).
    low_inclusive, high_inclusive : bool
        Whether the limits themselves are allowed.
    choices : tuple of str
        Allowed values of a choice parameter.
    """

    name: str
    default: Any
    unit: str = ""
    description: str = ""
    kind: str = "number"
    low: float | None = None
    high: float | None = None
    low_inclusive: bool = True
    high_inclusive: bool = True
    choices: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ParameterError(
                f"parameter {self.name!r}: kind must be one of {_KINDS}, not {self.kind!r}"
            )
        if self.kind == "choice" and not self.choices:
            raise ParameterError(f"choice parameter {self.name!r} needs a list of choices")
        object.__setattr__(self, "choices", tuple(self.choices))
        # the default itself must be valid
        self.validate(self.default)

    # ------------------------------------------------------------------
    def convert(self, value: Any) -> Any:
        """Convert ``value`` (possibly a string from the command line) to this type."""
        name = self.name
        if self.kind == "choice":
            if not isinstance(value, str):
                raise ParameterError(
                    f"parameter {name!r} takes one of {list(self.choices)}, not {value!r}"
                )
            return value.strip()
        if isinstance(value, bool):
            raise ParameterError(f"parameter {name!r} must be a {self.kind}, not a boolean")
        if isinstance(value, str):
            text = value.strip()
            if not text:
                raise ParameterError(f"parameter {name!r} is empty")
            if self.kind == "integer":
                try:
                    value = int(text)
                except ValueError as not_int:
                    try:
                        f = float(text)
                    except ValueError as exc:
                        raise ParameterError(
                            f"parameter {name!r} must be an integer, not {text!r}"
                        ) from exc
                    if not math.isfinite(f) or f != int(f):
                        raise ParameterError(
                            f"parameter {name!r} must be an integer, not {text!r}"
                        ) from not_int
                    value = int(f)
            else:
                try:
                    value = float(text)
                except ValueError as exc:
                    raise ParameterError(
                        f"parameter {name!r} must be a number, not {text!r}"
                    ) from exc
        if self.kind == "integer":
            if isinstance(value, float):
                if not math.isfinite(value) or value != int(value):
                    raise ParameterError(f"parameter {name!r} must be an integer, not {value!r}")
                value = int(value)
            if not isinstance(value, int):
                raise ParameterError(f"parameter {name!r} must be an integer, not {value!r}")
            return value
        try:
            value = float(value)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"parameter {name!r} must be a number, not {value!r}") from exc
        return value

    def validate(self, value: Any) -> Any:
        """Convert and check ``value``; return it or raise :class:`ParameterError`."""
        value = self.convert(value)
        name = self.name
        if self.kind == "choice":
            if value not in self.choices:
                raise ParameterError(
                    f"parameter {name!r} = {value!r} is not among the choices {list(self.choices)}"
                )
            return value
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"parameter {name!r} = {value!r} is not finite")
        if self.low is not None:
            bad = value < self.low if self.low_inclusive else value <= self.low
            if bad:
                op = ">=" if self.low_inclusive else ">"
                raise ParameterError(
                    f"parameter {name!r} = {value:g} is out of range: must be {op} {self.low:g}"
                )
        if self.high is not None:
            bad = value > self.high if self.high_inclusive else value >= self.high
            if bad:
                op = "<=" if self.high_inclusive else "<"
                raise ParameterError(
                    f"parameter {name!r} = {value:g} is out of range: must be {op} {self.high:g}"
                )
        return value

    def range_text(self) -> str:
        """Human-readable range or choices."""
        if self.kind == "choice":
            return ", ".join(self.choices)
        lo = "(" if not self.low_inclusive else "["
        hi = ")" if not self.high_inclusive else "]"
        a = "-inf" if self.low is None else f"{self.low:g}"
        b = "inf" if self.high is None else f"{self.high:g}"
        if self.low is None:
            lo = "("
        if self.high is None:
            hi = ")"
        return f"{lo}{a}, {b}{hi}"

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name,
            "default": self.default,
            "unit": self.unit,
            "description": self.description,
            "kind": self.kind,
        }
        if self.kind == "choice":
            d["choices"] = list(self.choices)
        else:
            d["low"] = self.low
            d["high"] = self.high
        return d


class ParameterSet:
    """An ordered, immutable collection of :class:`Parameter`."""

    def __init__(self, params: Iterable[Parameter] = ()):
        self._params: dict[str, Parameter] = {}
        for p in params:
            if p.name in self._params:
                raise ParameterError(f"parameter {p.name!r} is defined twice")
            self._params[p.name] = p

    def __iter__(self) -> Iterator[Parameter]:
        return iter(self._params.values())

    def __len__(self) -> int:
        return len(self._params)

    def __contains__(self, name: object) -> bool:
        return name in self._params

    def __getitem__(self, name: str) -> Parameter:
        try:
            return self._params[name]
        except KeyError as exc:
            raise ParameterError(
                f"unknown parameter {name!r}; known parameters: {', '.join(self._params)}"
            ) from exc

    def names(self) -> list[str]:
        return list(self._params)

    def defaults(self) -> dict[str, Any]:
        return {n: p.default for n, p in self._params.items()}

    def resolve(self, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Defaults updated by ``overrides``, each validated. Unknown names are errors."""
        values = self.defaults()
        for name, raw in (overrides or {}).items():
            values[name] = self[name].validate(raw)
        return values

    def to_list(self) -> list[dict[str, Any]]:
        return [p.to_dict() for p in self]


def parse_assignments(items: Iterable[str] | None) -> dict[str, str]:
    """Parse ``NAME=VALUE`` strings (from ``--set``) into a dict of strings.

    Examples
    --------
    >>> parse_assignments(["N=7", "hub = clamped"])
    {'N': '7', 'hub': 'clamped'}
    >>> parse_assignments(["N"])
    Traceback (most recent call last):
    ...
    flexlink.errors.ParameterError: --set expects NAME=VALUE, got 'N'
    """
    out: dict[str, str] = {}
    for item in items or ():
        if "=" not in item:
            raise ParameterError(f"--set expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        name = name.strip()
        if not name.isidentifier():
            raise ParameterError(f"--set: {name!r} is not a parameter name")
        out[name] = value.strip()
    return out
