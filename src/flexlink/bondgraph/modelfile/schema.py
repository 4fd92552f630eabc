"""The declarative schema of the model-file format: keys, value kinds, validated specs.

Which keys each table accepts, which element parameters may be functions of time
or external inputs, which are matrices, and the validated specification objects
the loader produces and the builder consumes. The limits on a file's size and
shape are here too, in one place.

Examples
--------
>>> "elements" in TOP_KEYS and "repeat" in INSTANCE_KEYS
True
>>> ("MTF", "n") in TIME_PARAMS
True
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ...errors import ConnectionError_, ModelError, ModelFileError
from ..expr import Expression, ExpressionError

#: the format version this loader reads
FORMAT_VERSION = 1

NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
TOP_KEYS = (
    "format_version",
    "name",
    "description",
    "parameters",
    "derived",
    "elements",
    "bonds",
    "capsules",
    "instances",
    "outputs",
    "roles",
    "meta",
    "inputs",
    "states",
    "initial",
)
PARAM_KEYS = ("value", "unit", "description", "type", "min", "max", "gt", "lt", "choices")
CAPSULE_KEYS = (
    "description",
    "ports",
    "parameters",
    "elements",
    "bonds",
    "instances",
    "expose",
    "outputs",
)
ELEMENT_BASE_KEYS = ("name", "kind", "description", "when")
INSTANCE_KEYS = ("capsule", "name", "repeat", "link", "params", "when", "description")
OUTPUT_VARIABLES = ("e", "f", "state", "q", "p")
#: source and modulus parameters may depend on time ``t``
TIME_PARAMS = {
    ("Se", "effort"),
    ("Sf", "flow"),
    ("MTF", "n"),
    ("MGY", "r"),
    ("MSe", "effort"),
    ("MSf", "flow"),
}
INPUT_PARAMS = {("Se", "effort"), ("Sf", "flow"), ("MSe", "effort"), ("MSf", "flow")}
#: parameters that may be expressions of state symbols and declared inputs
SIGNAL_PARAMS = {("MTF", "n"), ("MGY", "r"), ("MSe", "effort"), ("MSf", "flow")}
STATE_KEYS = ("element", "port", "angle")
OUTPUT_KEYS = ("element", "variable", "gain", "expr", "when")
MATRIX_PARAMS = {("CF", "K"), ("CF", "C"), ("IF", "M"), ("RF", "R")}


def _r(v: Any, limit: int = 60) -> str:
    """A short repr for messages (fuzzed input can be huge)."""
    text = repr(v)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _toml_type(v: Any) -> str:
    return {
        bool: "boolean",
        int: "integer",
        float: "float",
        str: "string",
        list: "array",
        dict: "table",
    }.get(type(v), type(v).__name__)


#: limits checked before and while loading (a hostile file ends quickly with an error)
MAX_BYTES = 1_000_000
#: estimated cost (elements + bonds + field-matrix entries) a model file may flatten to
MAX_COST = 50_000
#: (storage ports in derivative causality) x (bonds): the cost of eliminating them
MAX_ELIMINATION = 5_000_000
MAX_KEY_PARTS = 64
MAX_KEY_LENGTH = 1_000
MAX_NESTING = 32

# ---------------------------------------------------------------------------
# validated specification (built once at load, used by every build)


@dataclass
class _Value:
    """A parameter value of an element or an instance.

    kind: "num" (float), "expr" (Expression), "time" (Expression using ``t``),
    "input" (input name), "matrix" (rows of _Value), "raw" (passed as is).
    """

    kind: str
    data: Any


@dataclass
class _When:
    conds: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def holds(self, values: Mapping[str, Any]) -> bool:
        return all(values[k] in allowed for k, allowed in self.conds.items())


@dataclass
class _ElementSpec:
    name: str
    kind: str
    params: dict[str, _Value]
    when: _When
    line: int | None


@dataclass
class _InstanceSpec:
    name: str
    capsule: str
    repeat: Expression | None
    link: tuple[str, str] | None
    params: dict[str, _Value]
    when: _When
    line: int | None
    repeat_line: int | None = None


@dataclass
class _BondSpec:
    a: str
    b: str
    when: _When
    line: int | None


@dataclass
class _OutputSpec:
    name: str
    element: str | None
    variable: str
    when: _When
    line: int | None
    gain: _Value | None = None
    expr: str | None = None


@dataclass
class _StateSpec:
    """A state symbol: the energy variable of ``element`` (``port``), or a new angle state."""

    symbol: str
    element: str | None
    port: str | None
    angle: str | None  # the 1-junction whose flow an angle state integrates
    line: int | None


@dataclass
class _ContainerSpec:
    name: str
    elements: list[_ElementSpec] = field(default_factory=list)
    instances: list[_InstanceSpec] = field(default_factory=list)
    bonds: list[_BondSpec] = field(default_factory=list)
    outputs: list[_OutputSpec] = field(default_factory=list)
    # capsules only
    ports: tuple[str, ...] = ()
    cparams: dict[str, _Value] = field(default_factory=dict)
    expose: dict[str, str] = field(default_factory=dict)
    description: str = ""
    line: int | None = None
    _element_names: set[str] = field(default_factory=set, repr=False)
    _instance_index: dict[str, _InstanceSpec] = field(default_factory=dict, repr=False)

    def add_element(self, es: _ElementSpec) -> None:
        self.elements.append(es)
        self._element_names.add(es.name)

    def add_instance(self, ins: _InstanceSpec) -> None:
        self.instances.append(ins)
        self._instance_index[ins.name] = ins

    def has_element(self, name: str) -> bool:
        return name in self._element_names

    def instance(self, name: str) -> _InstanceSpec | None:
        """The instance called ``name`` (a dictionary look-up: loading stays linear)."""
        return self._instance_index.get(name)


def _attach(exc: ModelError, path: str, line: int | None, prefix: str = "") -> ModelError:
    """A copy of ``exc`` (same class) with the file and line attached."""
    if exc.file is not None and not prefix:
        return exc
    line = exc.line if line is None else line
    detail = prefix + exc.detail
    try:
        if isinstance(exc, ExpressionError):
            new: ModelError = ExpressionError(
                detail, expression=exc.expression, file=path, line=line
            )
        else:
            new = type(exc)(detail, file=path, line=line)
    except TypeError:  # a subclass with another signature
        new = ModelFileError(detail, file=path, line=line)
    return new


def _misplaced_hint(key: str) -> str:
    if key in TOP_KEYS or key in CAPSULE_KEYS:
        return (
            f" (in TOML, a plain '{key} = ...' after a [[table]] header belongs to "
            f"that table: move it above the first header, or use [[{key}]] tables)"
        )
    return ""


def _conn_error() -> type:
    return ConnectionError_
