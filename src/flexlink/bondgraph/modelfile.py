"""The declarative TOML model-file format (``format_version = 1``).

A model file describes a bond graph: typed parameters, derived quantities,
elements, bonds, capsules (reusable sub-models) and their instances (one line
makes a chain of ``N`` copies), outputs and roles. Values are numbers or
restricted expressions (:mod:`flexlink.bondgraph.expr`), so a model file can never
execute code. The loader builds a :class:`~flexlink.bondgraph.graph.BondGraph`
through its public API only: everything a file says can also be written in Python.
The format is documented in ``docs/model-format.md``.

Every problem raises a :class:`~flexlink.errors.ModelError` subclass whose message
names the file and, where it can be found, the line, and the element or parameter.
Loading is atomic: it returns a new object or raises, and changes nothing else.

Examples
--------
>>> text = '''
... format_version = 1
... name = "rc"
... [parameters]
... R = { value = 1000.0, unit = "ohm", gt = 0 }
... C = { value = 1e-6, unit = "F", gt = 0 }
... [[elements]]
... name = "V"
... kind = "Se"
... effort = { input = "V" }
... [[elements]]
... name = "j"
... kind = "1"
... [[elements]]
... name = "R"
... kind = "R"
... R = "R"
... [[elements]]
... name = "Cap"
... kind = "C"
... C = "C"
... [[bonds]]
... from = "V"
... to = "j"
... [[bonds]]
... from = "j"
... to = "R"
... [[bonds]]
... from = "j"
... to = "Cap"
... '''
>>> mf = parse_model_text(text, source="rc.toml")
>>> mf.name, mf.parameters.names()
('rc', ['R', 'C'])
>>> g = mf.build({"R": 2000.0})
>>> sorted(g.params.items())
[('C', 1e-06), ('R', 2000.0)]
>>> parse_model_text(text.replace('kind = "C"', 'kind = "Q"'), source="rc.toml")
... # doctest: +ELLIPSIS
Traceback (most recent call last):
...
flexlink.errors.ModelFileError: rc.toml:20: element 'Cap': unknown element kind 'Q'; ...
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import ModelError, ModelFileError, ParameterError
from .elements import KINDS, Input
from .expr import RESERVED_NAMES, Expression, ExpressionError, parse_expression
from .params import Parameter, ParameterSet

__all__ = [
    "FORMAT_VERSION",
    "ModelFile",
    "load_model_file",
    "parse_model_text",
    "parse_model_bytes",
]

#: the format version this loader reads
FORMAT_VERSION = 1

_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_TOP_KEYS = (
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
)
_PARAM_KEYS = ("value", "unit", "description", "type", "min", "max", "gt", "lt", "choices")
_CAPSULE_KEYS = (
    "description",
    "ports",
    "parameters",
    "elements",
    "bonds",
    "instances",
    "expose",
    "outputs",
)
_ELEMENT_BASE_KEYS = ("name", "kind", "description", "when")
_INSTANCE_KEYS = ("capsule", "name", "repeat", "link", "params", "when", "description")
_OUTPUT_VARIABLES = ("e", "f", "state", "q", "p")
#: source and modulus parameters may depend on time ``t``
_TIME_PARAMS = {("Se", "effort"), ("Sf", "flow"), ("MTF", "n"), ("MGY", "r")}
_INPUT_PARAMS = {("Se", "effort"), ("Sf", "flow")}
_MATRIX_PARAMS = {("CF", "K"), ("CF", "C"), ("IF", "M"), ("RF", "R")}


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


# ---------------------------------------------------------------------------
# line numbers


class _Lines:
    """Find 1-based line numbers in the raw text (best effort)."""

    def __init__(self, text: str):
        self.lines = text.splitlines()

    def find(self, pattern: str, start: int = 1, stop: int | None = None) -> int | None:
        rx = re.compile(pattern)
        end = len(self.lines) if stop is None else min(stop, len(self.lines))
        for i in range(max(start, 1) - 1, end):
            if rx.search(self.lines[i]):
                return i + 1
        return None

    def header(self, dotted: str, start: int = 1) -> int | None:
        parts = [re.escape(p) for p in dotted.split(".")]
        rx = r"^\s*\[\[?\s*" + r"\s*\.\s*".join(parts) + r"\s*\]\]?"
        return self.find(rx, start)

    def named(self, name: str, start: int = 1) -> int | None:
        q = re.escape(name)
        return self.find(rf"""\bname\s*=\s*["']{q}["']""", start) or (
            self.find(rf"""\bname\s*=\s*["']{q}["']""") if start > 1 else None
        )

    def key(self, key: str, start: int | None) -> int | None:
        """Line of ``key =`` at or after ``start``, before the next table header."""
        if start is None:
            return None
        q = re.escape(key)
        rx = re.compile(rf"""(^|[\s{{,])["']?{q}["']?\s*=""")
        for i in range(start - 1, len(self.lines)):
            line = self.lines[i]
            if i > start - 1 and re.match(r"^\s*\[", line):
                break
            if rx.search(line):
                return i + 1
        return start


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
    element: str
    variable: str
    when: _When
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


# ---------------------------------------------------------------------------
# the public object


class ModelFile:
    """A loaded, validated model file.

    Attributes
    ----------
    path : str
        The file (or the ``source`` label of text).
    name, description : str
    parameters : ParameterSet
        The file's typed parameters.
    values : dict
        Parameter values resolved from the defaults and the overrides given at load.
    roles : dict
        Physical roles -> state or output names (``[roles]``).
    """

    def __init__(
        self,
        *,
        path: str,
        name: str,
        description: str,
        parameters: ParameterSet,
        derived: list[tuple[str, _Value, int | None]],
        top: _ContainerSpec,
        capsules: dict[str, _ContainerSpec],
        capsule_order: list[str],
        roles: dict[str, tuple[str, int | None]],
        lines: _Lines,
        max_elements: int,
    ):
        self.path = path
        self.name = name
        self.description = description
        self.parameters = parameters
        self._derived = derived
        self._top = top
        self._capsules = capsules
        self._capsule_order = capsule_order
        self._roles = roles
        self._lines = lines
        self._max_elements = max_elements
        self.values: dict[str, Any] = parameters.defaults()

    @property
    def roles(self) -> dict[str, str]:
        return {k: v for k, (v, _line) in self._roles.items()}

    def __repr__(self) -> str:
        return f"ModelFile({self.path!r}, name={self.name!r})"

    # ------------------------------------------------------------------
    def error(self, exc: ModelError, line: int | None = None) -> ModelError:
        """``exc`` with this file (and a line, guessed from the message if not given)."""
        return _attach(exc, self.path, line if line is not None else self._guess_line(exc))

    def _guess_line(self, exc: ModelError) -> int | None:
        if exc.line is not None:
            return exc.line
        tokens = re.findall(r"'([^']+)'", exc.detail) + re.findall(r"[\w.:]+", exc.detail)
        for token in tokens:
            base = token.split(":", 1)[0]
            for cand in (base, base.split(".")[-1], base.split(".")[0]):
                if cand and _NAME_RE.match(cand):
                    ln = self._lines.named(cand)
                    if ln is not None:
                        return ln
        return None

    def resolve(self, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Parameter values: defaults updated by ``overrides``, each validated."""
        try:
            return self.parameters.resolve(overrides)
        except ModelError as exc:
            raise _attach(exc, self.path, exc.line) from None

    def numeric_values(self, values: Mapping[str, Any]) -> dict[str, float]:
        """Numeric parameters and derived quantities as floats."""
        env: dict[str, float] = {}
        for p in self.parameters:
            if p.kind != "choice":
                env[p.name] = float(values[p.name])
        for name, val, line in self._derived:
            try:
                env[name] = _num(val, env)
            except ModelError as exc:
                raise _attach(exc, self.path, line, f"derived quantity {_r(name)}: ") from None
        return env

    def build(self, values: Mapping[str, Any] | None = None) -> Any:
        """Build the :class:`~flexlink.bondgraph.graph.BondGraph` for ``values``.

        Parameters
        ----------
        values : mapping, optional
            Parameter values or overrides (validated); default: :attr:`values`.

        Returns
        -------
        BondGraph
            Flattened once to check its connections.
        """
        vals = self.resolve(self.values if values is None else {**self.values, **values})
        try:
            return self._build(vals)
        except ModelError as exc:
            raise self.error(exc) from None
        except (RecursionError, MemoryError, OverflowError) as exc:
            raise ModelFileError(
                f"model too large or too deeply nested ({type(exc).__name__})", file=self.path
            ) from None

    # ------------------------------------------------------------------
    def _build(self, vals: dict[str, Any]) -> Any:
        from .graph import BondGraph, Capsule

        env = self.numeric_values(vals)
        counts = _RepeatCounter(self, env, vals)
        total = counts.total(self._top)
        if total > self._max_elements:
            raise ModelFileError(
                f"the model would have {total} elements, more than the limit {self._max_elements}",
                file=self.path,
            )
        g = BondGraph(self.name)
        g.source_file = self.path
        for p in self.parameters:
            if p.kind != "choice":
                g.param(p.name, vals[p.name])
        for name, val, _line in self._derived:
            g.param(name, val.data.text if val.kind == "expr" else val.data)
        caps: dict[str, Any] = {}
        for cname in self._capsule_order:
            cs = self._capsules[cname]
            defaults = {k: _engine_value(v, env, cs) for k, v in cs.cparams.items()}
            cap = Capsule(cname, cs.ports, defaults)
            self._fill(cap, cs, env, vals, caps, counts)
            for port in cs.ports:
                target = self._resolve_ref(cs, cs.expose[port], counts, vals, None)
                cap.expose(port, target)
            caps[cname] = cap
        self._fill(g, self._top, env, vals, caps, counts)
        g.flatten()  # connection checks: dangling ports, doubly bonded ports, ...
        return g

    def _fill(
        self,
        cont: Any,
        cs: _ContainerSpec,
        env: dict[str, float],
        vals: dict[str, Any],
        caps: dict[str, Any],
        counts: _RepeatCounter,
    ) -> None:
        for es in cs.elements:
            if not es.when.holds(vals):
                continue
            params = {k: _engine_value(v, env, cs) for k, v in es.params.items()}
            try:
                cont.add(es.kind, es.name, **params)
            except ModelError as exc:
                raise self.error(exc, es.line) from None
        for ins in cs.instances:
            if not ins.when.holds(vals):
                continue
            params = {k: _engine_value(v, env, cs) for k, v in ins.params.items()}
            try:
                if ins.repeat is None:
                    cont.add_capsule(caps[ins.capsule], ins.name, **params)
                else:
                    n = counts.count(ins)
                    cont.chain(caps[ins.capsule], ins.name, n, link=ins.link, **params)
            except ModelError as exc:
                raise self.error(exc, ins.line) from None
        for bs in cs.bonds:
            if not bs.when.holds(vals):
                continue
            a = self._resolve_ref(cs, bs.a, counts, vals, bs.line)
            b = self._resolve_ref(cs, bs.b, counts, vals, bs.line)
            try:
                cont.bond(a, b)
            except ModelError as exc:
                raise self.error(exc, bs.line) from None
        for os_ in cs.outputs:
            if not os_.when.holds(vals):
                continue
            el = self._resolve_path(cs, os_.element, counts, vals, os_.line)
            try:
                cont.output(os_.name, el, os_.variable)
            except ModelError as exc:
                raise self.error(exc, os_.line) from None

    def _instance(self, cs: _ContainerSpec, name: str) -> _InstanceSpec | None:
        for ins in cs.instances:
            if ins.name == name:
                return ins
        return None

    def _resolve_path(
        self,
        cs: _ContainerSpec,
        path: str,
        counts: _RepeatCounter,
        vals: Mapping[str, Any],
        line: int | None,
    ) -> str:
        """Replace ``first``/``last`` copy aliases of chained instances in a dotted path."""
        parts = path.split(".")
        out: list[str] = []
        cur: _ContainerSpec | None = cs
        i = 0
        while i < len(parts):
            comp = parts[i]
            out.append(comp)
            ins = self._instance(cur, comp) if cur is not None else None
            i += 1
            if ins is None:
                cur = None
                continue
            if ins.repeat is not None and i < len(parts):
                n = counts.count(ins)
                idx = parts[i]
                if idx == "first":
                    idx = "1"
                elif idx == "last":
                    idx = str(n)
                if not idx.isdigit() or not 1 <= int(idx) <= n:
                    raise ModelFileError(
                        f"{path!r}: instance {comp!r} has copies 1..{n} (or 'first', 'last'), "
                        f"not {parts[i]!r}",
                        file=self.path,
                        line=line,
                    )
                out.append(idx)
                i += 1
            cur = self._capsules.get(ins.capsule)
        return ".".join(out)

    def _resolve_ref(
        self,
        cs: _ContainerSpec,
        ref: str,
        counts: _RepeatCounter,
        vals: Mapping[str, Any],
        line: int | None,
    ) -> str:
        name, sep, port = ref.partition(":")
        ins = self._instance(cs, name)
        if ins is not None and ins.repeat is not None:
            # a bond to the whole chain: its free end ports
            cap = self._capsules[ins.capsule]
            link = ins.link or (cap.ports[-1], cap.ports[0])
            n = counts.count(ins)
            if port == link[1]:
                return f"{name}.1:{port}"
            if port == link[0]:
                return f"{name}.{n}:{port}"
            raise ModelFileError(
                f"bond end {ref!r}: chain {_r(name)} exposes port {link[1]!r} of its first copy "
                f"and {link[0]!r} of its last; name a copy for other ports "
                f"('{name}.first:{port}', '{name}.3:{port}', '{name}.last:{port}')",
                file=self.path,
                line=line,
            )
        return self._resolve_path(cs, name, counts, vals, line) + sep + port


class _RepeatCounter:
    """Evaluates repeat counts once per build, and the total element count."""

    def __init__(self, mf: ModelFile, env: dict[str, float], vals: dict[str, Any]):
        self.mf = mf
        self.env = env
        self.vals = vals
        self._cache: dict[int, int] = {}
        self._sizes: dict[str, int] = {}

    def count(self, ins: _InstanceSpec) -> int:
        key = id(ins)
        if key in self._cache:
            return self._cache[key]
        assert ins.repeat is not None  # noqa: S101 - internal invariant, not input checking
        try:
            v = ins.repeat.evaluate(self.env)
        except ModelError as exc:
            raise _attach(
                exc, self.mf.path, ins.repeat_line, f"instance {ins.name!r} repeat: "
            ) from None
        if v != int(v) or v < 1:
            raise ParameterError(
                f"instance {ins.name!r}: repeat = {ins.repeat.text!r} = {v:g} must be an "
                "integer >= 1",
                file=self.mf.path,
                line=ins.repeat_line,
            )
        if v > self.mf._max_elements:
            raise ParameterError(
                f"instance {ins.name!r}: repeat = {v:g} exceeds the limit {self.mf._max_elements}",
                file=self.mf.path,
                line=ins.repeat_line,
            )
        self._cache[key] = int(v)
        return int(v)

    def total(self, cs: _ContainerSpec) -> int:
        n = sum(1 for e in cs.elements if e.when.holds(self.vals))
        for ins in cs.instances:
            if not ins.when.holds(self.vals):
                continue
            reps = 1 if ins.repeat is None else self.count(ins)
            if ins.capsule not in self._sizes:
                self._sizes[ins.capsule] = self.total(self.mf._capsules[ins.capsule])
            n += reps * self._sizes[ins.capsule]
            if n > self.mf._max_elements:
                return n
        return n


def _num(val: _Value, env: Mapping[str, float]) -> float:
    if val.kind == "num":
        return float(val.data)
    return val.data.evaluate(env)


def _engine_value(val: _Value, env: Mapping[str, float], cs: _ContainerSpec) -> Any:
    """Convert a validated value to what BondGraph.add / add_capsule accept."""
    if val.kind == "num":
        return val.data
    if val.kind == "expr":
        return val.data.text  # the engine resolves it in scope (symbols on the symbolic path)
    if val.kind == "input":
        return Input(val.data)
    if val.kind == "time":
        expr: Expression = val.data
        base = {n: env[n] for n in expr.names if n != "t"}
        return _TimeFunction(expr, base)
    if val.kind == "matrix":
        return [[_engine_value(x, env, cs) for x in row] for row in val.data]
    return val.data


class _TimeFunction:
    """A source value or modulus given as an expression of time ``t``."""

    def __init__(self, expr: Expression, base: dict[str, float]):
        self.expr = expr
        self.base = base

    def __call__(self, t: float) -> float:
        return self.expr.evaluate({**self.base, "t": float(t)})

    def __repr__(self) -> str:
        return f"<function of t: {self.expr.text}>"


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


# ---------------------------------------------------------------------------
# loading and validation


class _Loader:
    def __init__(self, text: str, path: str, max_elements: int):
        self.text = text
        self.path = path
        self.lines = _Lines(text)
        self.max_elements = max_elements
        self.params: ParameterSet = ParameterSet()
        self.numeric: set[str] = set()  # numeric parameters and derived names
        self.choices: dict[str, tuple[str, ...]] = {}
        self.capsule_specs: dict[str, _ContainerSpec] = {}
        self.capsule_raw: dict[str, dict[str, Any]] = {}

    def fail(self, message: str, line: int | None = None, cls: type = ModelFileError) -> ModelError:
        return cls(message, file=self.path, line=line)

    # -- entry ---------------------------------------------------------------
    def load(self, doc: dict[str, Any]) -> ModelFile:
        if not doc:
            raise self.fail("empty model file (expected format_version, elements and bonds)")
        for key in doc:
            if key not in _TOP_KEYS:
                raise self.fail(
                    f"unknown top-level key {key!r}; expected one of {', '.join(_TOP_KEYS)}",
                    self.lines.find(rf"^\s*\[*\s*{re.escape(key)}\b"),
                )
        if "format_version" not in doc:
            raise self.fail(
                f"missing format_version (this loader reads format_version = {FORMAT_VERSION})", 1
            )
        fv = doc["format_version"]
        fv_line = self.lines.find(r"^\s*format_version\s*=")
        if isinstance(fv, bool) or not isinstance(fv, int):
            raise self.fail(f"format_version must be an integer, not {_r(fv)}", fv_line)
        if fv != FORMAT_VERSION:
            raise self.fail(
                f"unsupported format_version {fv}; this loader reads {FORMAT_VERSION}", fv_line
            )
        name = doc.get("name", os.path.splitext(os.path.basename(self.path))[0] or "model")
        if not isinstance(name, str) or not name.strip():
            raise self.fail(
                f"name must be a non-empty string, not {_r(name)}", self.lines.find(r"^\s*name\s*=")
            )
        desc = self._string(doc.get("description", ""), "description", None)
        self.params = self._parameters(doc.get("parameters", {}))
        derived = self._derived(doc.get("derived", {}))
        # capsules: first collect names and ports (instances may refer to later capsules)
        caps = doc.get("capsules", {})
        if not isinstance(caps, dict):
            raise self.fail(
                f"capsules must be a table of capsules, not {_toml_type(caps)}",
                self.lines.find(r"^\s*capsules\s*="),
            )
        for cname, craw in caps.items():
            self._capsule_header(cname, craw)
        for cname, craw in caps.items():
            self._capsule_body(self.capsule_specs[cname], craw)
        order = self._capsule_order()
        top = _ContainerSpec(name="<model>")
        self._container(top, doc, None, scope=self.numeric, where="")
        if not top.elements and not top.instances:
            raise self.fail("the model has no elements (add [[elements]] or [[instances]])")
        roles = self._roles(doc.get("roles", {}))
        meta = doc.get("meta", {})
        if not isinstance(meta, dict):
            raise self.fail("meta must be a table", self.lines.find(r"^\s*meta\s*="))
        return ModelFile(
            path=self.path,
            name=name.strip(),
            description=desc,
            parameters=self.params,
            derived=derived,
            top=top,
            capsules=self.capsule_specs,
            capsule_order=order,
            roles=roles,
            lines=self.lines,
            max_elements=self.max_elements,
        )

    # -- helpers ----------------------------------------------------------------
    def _string(self, v: Any, what: str, line: int | None) -> str:
        if not isinstance(v, str):
            raise self.fail(f"{what} must be a string, not {_toml_type(v)} {_r(v)}", line)
        return v

    def _ident(self, v: Any, what: str, line: int | None) -> str:
        if not isinstance(v, str) or not _NAME_RE.match(v):
            raise self.fail(
                f"{what} must be a name (letters, digits, '_', not starting with a digit), "
                f"not {_r(v)}",
                line,
            )
        return v

    def _table(self, v: Any, what: str, line: int | None) -> dict[str, Any]:
        if not isinstance(v, dict):
            raise self.fail(f"{what} must be a table, not {_toml_type(v)} {_r(v)}", line)
        return v

    def _array(self, v: Any, what: str, line: int | None) -> list[Any]:
        if not isinstance(v, list):
            raise self.fail(f"{what} must be an array, not {_toml_type(v)} {_r(v)}", line)
        return v

    def _expr(
        self, text: str, scope: set[str], what: str, line: int | None, allow_t: bool = False
    ) -> Expression:
        try:
            e = parse_expression(text)
        except ExpressionError as exc:
            raise _attach(exc, self.path, line, f"{what}: ") from None
        for n in sorted(e.names):
            if n == "t" and allow_t:
                continue
            if n in self.choices:
                raise self.fail(
                    f"{what}: choice parameter {n!r} cannot be used in an expression "
                    f'{e.text!r}; select elements with when = {{ {n} = "..." }}',
                    line,
                    ParameterError,
                )
            if n not in scope:
                hint = (
                    " (time 't' is only allowed in sources and modulated TF/GY)" if n == "t" else ""
                )
                raise self.fail(
                    f"{what}: undefined parameter {n!r} in expression {e.text!r}{hint}",
                    line,
                    ParameterError,
                )
        return e

    def _value(
        self, v: Any, scope: set[str], what: str, line: int | None, allow_t: bool = False
    ) -> _Value:
        if isinstance(v, bool):
            raise self.fail(f"{what} must be a number or an expression, not a boolean", line)
        if isinstance(v, int | float):
            f = float(v)
            if not math.isfinite(f):
                raise self.fail(f"{what} = {_r(v)} is not finite", line, ParameterError)
            return _Value("num", f)
        if isinstance(v, str):
            e = self._expr(v, scope, what, line, allow_t)
            if "t" in e.names:
                return _Value("time", e)
            return _Value("expr", e)
        raise self.fail(
            f"{what} must be a number or an expression string, not {_toml_type(v)} {_r(v)}", line
        )

    # -- parameters ---------------------------------------------------------------
    def _parameters(self, raw: Any) -> ParameterSet:
        sec = self.lines.header("parameters")
        raw = self._table(raw, "[parameters]", sec)
        params = []
        for pname, spec in raw.items():
            line = (
                self.lines.key(pname, sec) if sec else self.lines.find(rf"\b{re.escape(pname)}\s*=")
            )
            self._ident(pname, "a parameter name", line)
            if pname in RESERVED_NAMES or pname == "t":
                raise self.fail(
                    f"parameter name {pname!r} is reserved (a function, a constant or time)",
                    line,
                    ParameterError,
                )
            if not isinstance(spec, dict):
                spec = {"value": spec}
            for k in spec:
                if k not in _PARAM_KEYS:
                    raise self.fail(
                        f"parameter {pname!r}: unknown key {k!r}; "
                        f"expected {', '.join(_PARAM_KEYS)}",
                        line,
                        ParameterError,
                    )
            if "value" not in spec:
                raise self.fail(f"parameter {pname!r} has no value", line, ParameterError)
            value = spec["value"]
            kind = spec.get("type")
            if kind is None:
                kind = "choice" if isinstance(value, str) else "number"
            if kind not in ("number", "integer", "choice"):
                raise self.fail(
                    f"parameter {pname!r}: type must be number, integer or choice, not {_r(kind)}",
                    line,
                    ParameterError,
                )
            kw: dict[str, Any] = {
                "unit": self._string(spec.get("unit", ""), f"parameter {pname!r} unit", line),
                "description": self._string(
                    spec.get("description", ""), f"parameter {pname!r} description", line
                ),
                "kind": kind,
            }
            if kind == "choice":
                if any(k in spec for k in ("min", "max", "gt", "lt")):
                    raise self.fail(
                        f"choice parameter {pname!r} cannot have min/max/gt/lt",
                        line,
                        ParameterError,
                    )
                choices = spec.get("choices")
                if (
                    not isinstance(choices, list)
                    or not choices
                    or not all(isinstance(c, str) for c in choices)
                ):
                    raise self.fail(
                        f"choice parameter {pname!r} needs choices = a non-empty list of strings",
                        line,
                        ParameterError,
                    )
                if len(set(choices)) != len(choices):
                    raise self.fail(f"parameter {pname!r}: duplicate choices", line, ParameterError)
                kw["choices"] = tuple(choices)
                if not isinstance(value, str):
                    raise self.fail(
                        f"choice parameter {pname!r}: value must be one of {choices}, "
                        f"not {_r(value)}",
                        line,
                        ParameterError,
                    )
            else:
                if "choices" in spec:
                    raise self.fail(
                        f'parameter {pname!r}: choices need type = "choice"', line, ParameterError
                    )
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise self.fail(
                        f"parameter {pname!r} ({kind}) must have a numeric value, not "
                        f"{_toml_type(value)} {_r(value)}",
                        line,
                        ParameterError,
                    )
                if kind == "integer" and (isinstance(value, float) and value != int(value)):
                    raise self.fail(
                        f"integer parameter {pname!r} has the non-integer value {_r(value)}",
                        line,
                        ParameterError,
                    )
                if "min" in spec and "gt" in spec or "max" in spec and "lt" in spec:
                    raise self.fail(
                        f"parameter {pname!r}: give min or gt (max or lt), not both",
                        line,
                        ParameterError,
                    )
                for bound, attr, incl in (
                    ("min", "low", True),
                    ("gt", "low", False),
                    ("max", "high", True),
                    ("lt", "high", False),
                ):
                    if bound in spec:
                        b = spec[bound]
                        if (
                            isinstance(b, bool)
                            or not isinstance(b, int | float)
                            or not math.isfinite(b)
                        ):
                            raise self.fail(
                                f"parameter {pname!r}: {bound} must be a finite number, "
                                f"not {_r(b)}",
                                line,
                                ParameterError,
                            )
                        kw[attr] = float(b)
                        kw[attr + "_inclusive"] = incl
                if kind == "number":
                    value = float(value)
            try:
                params.append(Parameter(pname, value, **kw))
            except ModelError as exc:
                raise _attach(exc, self.path, line) from None
            if kind == "choice":
                self.choices[pname] = tuple(kw["choices"])
            else:
                self.numeric.add(pname)
        return ParameterSet(params)

    def _derived(self, raw: Any) -> list[tuple[str, _Value, int | None]]:
        sec = self.lines.header("derived")
        raw = self._table(raw, "[derived]", sec)
        out = []
        for dname, v in raw.items():
            line = self.lines.key(dname, sec) if sec else None
            self._ident(dname, "a derived quantity's name", line)
            if dname in RESERVED_NAMES or dname == "t":
                raise self.fail(f"derived name {dname!r} is reserved", line, ParameterError)
            if dname in self.params or dname in self.numeric:
                raise self.fail(
                    f"derived quantity {dname!r} is already defined", line, ParameterError
                )
            val = self._value(v, set(self.numeric), f"derived quantity {dname!r}", line)
            if val.kind == "time":  # pragma: no cover - 't' is rejected by _value above
                raise self.fail(f"derived quantity {dname!r} cannot depend on time", line)
            out.append((dname, val, line))
            self.numeric.add(dname)
        return out

    # -- capsules --------------------------------------------------------------------
    def _capsule_header(self, cname: str, craw: Any) -> None:
        line = self.lines.header(f"capsules.{cname}") or self.lines.find(
            rf"\b{re.escape(cname)}\s*="
        )
        self._ident(cname, "a capsule name", line)
        craw = self._table(craw, f"capsule {cname!r}", line)
        for k in craw:
            if k not in _CAPSULE_KEYS:
                raise self.fail(
                    f"capsule {cname!r}: unknown key {k!r}; expected {', '.join(_CAPSULE_KEYS)}",
                    self.lines.key(k, line) if line else line,
                )
        ports = self._array(craw.get("ports", []), f"capsule {cname!r} ports", line)
        if not ports:
            raise self.fail(f"capsule {cname!r} needs ports = [...] (its external ports)", line)
        for p in ports:
            self._ident(p, f"capsule {cname!r} port", line)
        if len(set(ports)) != len(ports):
            raise self.fail(f"capsule {cname!r}: duplicate port names", line)
        desc = self._string(craw.get("description", ""), f"capsule {cname!r} description", line)
        self.capsule_specs[cname] = _ContainerSpec(
            name=cname, ports=tuple(ports), description=desc, line=line
        )
        self.capsule_raw[cname] = craw

    def _capsule_body(self, cs: _ContainerSpec, craw: dict[str, Any]) -> None:
        where = f"capsule {cs.name!r}: "
        line = cs.line
        cp = self._table(craw.get("parameters", {}), f"capsule {cs.name!r} parameters", line)
        scope = set(self.numeric)
        for pname, v in cp.items():
            pl = self.lines.key(pname, line) if line else None
            self._ident(pname, f"capsule {cs.name!r} parameter name", pl)
            if pname in RESERVED_NAMES or pname == "t":
                raise self.fail(f"{where}parameter name {pname!r} is reserved", pl, ParameterError)
            if pname in self.choices:
                raise self.fail(
                    f"{where}parameter {pname!r} shadows a choice parameter", pl, ParameterError
                )
            if isinstance(v, dict):  # { value = ..., unit = ..., description = ... }
                for k in v:
                    if k not in ("value", "unit", "description"):
                        raise self.fail(
                            f"{where}parameter {pname!r}: unknown key {k!r}", pl, ParameterError
                        )
                if "value" not in v:
                    raise self.fail(f"{where}parameter {pname!r} has no value", pl, ParameterError)
                v = v["value"]
            val = self._value(v, scope, f"capsule {cs.name!r} parameter {pname!r}", pl)
            cs.cparams[pname] = val
            scope.add(pname)
        self._container(cs, craw, line, scope=scope, where=where)
        expose = self._table(craw.get("expose", {}), f"capsule {cs.name!r} expose", line)
        for port in cs.ports:
            if port not in expose:
                raise self.fail(
                    f"{where}port {port!r} is not exposed (add it to expose = {{ ... }})",
                    line,
                    _conn_error(),
                )
        for port, target in expose.items():
            el = self.lines.key(port, self.lines.key("expose", line) if line else None)
            if port not in cs.ports:
                raise self.fail(
                    f"{where}expose names {port!r}, which is not among its ports {list(cs.ports)}",
                    el,
                    _conn_error(),
                )
            target = self._string(target, f"{where}expose {port!r}", el)
            self._check_ref(cs, target, f"{where}expose {port!r}", el)
            cs.expose[port] = target

    def _capsule_order(self) -> list[str]:
        """Capsules in dependency order (a capsule after those it instantiates)."""
        order: list[str] = []
        state: dict[str, int] = {}

        def visit(name: str, stack: list[str]) -> None:
            st = state.get(name, 0)
            if st == 2:
                return
            if st == 1:
                cyc = " -> ".join([*stack[stack.index(name) :], name])
                raise self.fail(
                    f"capsule {_r(name)} contains itself ({cyc})", self.capsule_specs[name].line
                )
            state[name] = 1
            for ins in self.capsule_specs[name].instances:
                visit(ins.capsule, [*stack, name])
            state[name] = 2
            order.append(name)

        for name in self.capsule_specs:
            visit(name, [])
        return order

    # -- elements, instances, bonds, outputs -------------------------------------------
    def _container(
        self,
        cs: _ContainerSpec,
        raw: dict[str, Any],
        start: int | None,
        scope: set[str],
        where: str,
    ) -> None:
        is_top = start is None
        s = start or 1
        names: set[str] = set()
        elements = self._array(raw.get("elements", []), f"{where}elements", start)
        for i, er in enumerate(elements):
            es = self._element(er, i, s, scope, where, is_top)
            if es.name in names:
                raise self.fail(f"{where}duplicate element name {es.name!r}", es.line)
            names.add(es.name)
            cs.elements.append(es)
        instances = self._array(raw.get("instances", []), f"{where}instances", start)
        for i, ir in enumerate(instances):
            ins = self._instance(ir, i, s, scope, where, is_top)
            if ins.name in names:
                raise self.fail(f"{where}duplicate element or instance name {ins.name!r}", ins.line)
            names.add(ins.name)
            cs.instances.append(ins)
        bonds = self._array(raw.get("bonds", []), f"{where}bonds", start)
        bonds_line = self.lines.header("bonds") if is_top else self.lines.key("bonds", start)
        for i, br in enumerate(bonds):
            cs.bonds.append(self._bond(cs, br, i, bonds_line, where))
        outputs = self._table(raw.get("outputs", {}), f"{where}outputs", start)
        out_line = self.lines.header("outputs") if is_top else self.lines.key("outputs", start)
        for oname, orow in outputs.items():
            cs.outputs.append(self._output(cs, oname, orow, out_line, where))

    def _when(self, raw: Any, what: str, line: int | None) -> _When:
        if raw is None:
            return _When()
        raw = self._table(raw, f"{what} when", line)
        conds = {}
        for pname, allowed in raw.items():
            if pname not in self.choices:
                raise self.fail(
                    f"{what}: when = {{ {pname} = ... }} must name a choice parameter; "
                    f"choice parameters: {', '.join(self.choices) or 'none'}",
                    line,
                    ParameterError,
                )
            vals = [allowed] if isinstance(allowed, str) else allowed
            if not isinstance(vals, list) or not vals or not all(isinstance(v, str) for v in vals):
                raise self.fail(
                    f"{what}: when {pname} must be a choice or a list of choices",
                    line,
                    ParameterError,
                )
            for v in vals:
                if v not in self.choices[pname]:
                    raise self.fail(
                        f"{what}: when {pname} = {_r(v)} is not among the choices "
                        f"{list(self.choices[pname])}",
                        line,
                        ParameterError,
                    )
            conds[pname] = tuple(vals)
        return _When(conds)

    def _element(
        self, er: Any, i: int, start: int, scope: set[str], where: str, is_top: bool
    ) -> _ElementSpec:
        if not isinstance(er, dict):
            raise self.fail(
                f"{where}element #{i + 1} must be a table, not {_toml_type(er)} {_r(er)}", start
            )
        name = er.get("name")
        line = self.lines.named(name, start) if isinstance(name, str) else None
        if name is None:
            raise self.fail(f"{where}element #{i + 1} has no name", start)
        self._ident(name, f"{where}element #{i + 1} name", line)
        what = f"{where}element {_r(name)}"
        kind = er.get("kind")
        if kind is None:
            raise self.fail(f"{what} has no kind", line)
        if isinstance(kind, int) and not isinstance(kind, bool) and kind in (0, 1):
            kind = str(kind)  # kind = 1 written without quotes
        if not isinstance(kind, str) or kind not in KINDS:
            raise self.fail(
                f"{what}: unknown element kind {_r(kind)}; known kinds: {', '.join(KINDS)}",
                self.lines.key("kind", line),
            )
        spec = KINDS[kind]
        allowed = set(spec.params) - {"law"}
        params: dict[str, _Value] = {}
        for key, v in er.items():
            if key in _ELEMENT_BASE_KEYS:
                continue
            kl = self.lines.key(key, line)
            if key == "law" and "law" in spec.params:
                raise self.fail(
                    f"{what}: nonlinear laws ('law') can only be given in Python "
                    "(BondGraph.add(..., law=callable)); a model file gives a linear parameter",
                    kl,
                )
            if key not in allowed:
                hint = _misplaced_hint(key)
                raise self.fail(
                    f"{what} ({kind}) has no parameter {key!r}; it takes "
                    f"{', '.join(sorted(allowed)) or 'none'}{hint}",
                    kl,
                    ParameterError,
                )
            pw = f"{what} parameter {key!r}"
            if key == "ports":
                if isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 10000:
                    params[key] = _Value("raw", v)
                elif isinstance(v, list) and v and all(isinstance(p, str) for p in v):
                    for p in v:
                        self._ident(p, f"{pw} entry", kl)
                    params[key] = _Value("raw", list(v))
                else:
                    raise self.fail(
                        f"{pw} must be a port count or a list of port names, not {_r(v)}", kl
                    )
            elif (kind, key) in _MATRIX_PARAMS:
                rows = self._array(v, pw, kl)
                n = len(rows)
                if (
                    n == 0
                    or n > 10000
                    or not all(isinstance(r, list) and len(r) == n for r in rows)
                ):
                    raise self.fail(f"{pw} must be a square matrix (a list of {n} rows of {n})", kl)
                params[key] = _Value(
                    "matrix",
                    [[self._value(x, scope, pw, kl) for x in r] for r in rows],
                )
            elif (kind, key) in _INPUT_PARAMS and isinstance(v, dict):
                if set(v) != {"input"}:
                    raise self.fail(
                        f'{pw}: a table value must be {{ input = "NAME" }}, not {_r(v)}', kl
                    )
                params[key] = _Value("input", self._ident(v["input"], f"{pw} input", kl))
            else:
                allow_t = (kind, key) in _TIME_PARAMS
                if allow_t and not is_top and isinstance(v, str):
                    # time functions are evaluated with file-level values only
                    val = self._value(v, scope, pw, kl, allow_t=True)
                    if val.kind == "time" and not val.data.names <= (self.numeric | {"t"}):
                        raise self.fail(
                            f"{pw}: a function of time inside a capsule may use only the file's "
                            "parameters, not the capsule's",
                            kl,
                            ParameterError,
                        )
                else:
                    val = self._value(v, scope, pw, kl, allow_t=allow_t)
                params[key] = val
        for group in spec.required:
            given = [p for p in group if p in params and p != "law"]
            options = [p for p in group if p != "law"]
            if len(given) != 1:
                raise self.fail(
                    f"{what} ({kind}) needs exactly one of {', '.join(options)}",
                    line,
                    ParameterError,
                )
        if "description" in er:
            self._string(er["description"], f"{what} description", line)
        when = self._when(er.get("when"), what, self.lines.key("when", line))
        return _ElementSpec(name, kind, params, when, line)

    def _instance(
        self, ir: Any, i: int, start: int, scope: set[str], where: str, is_top: bool
    ) -> _InstanceSpec:
        if not isinstance(ir, dict):
            raise self.fail(f"{where}instance #{i + 1} must be a table, not {_r(ir)}", start)
        name = ir.get("name")
        line = self.lines.named(name, start) if isinstance(name, str) else None
        if name is None:
            raise self.fail(f"{where}instance #{i + 1} has no name", start)
        self._ident(name, f"{where}instance #{i + 1} name", line)
        what = f"{where}instance {_r(name)}"
        for k in ir:
            if k not in _INSTANCE_KEYS:
                raise self.fail(
                    f"{what}: unknown key {k!r}; expected {', '.join(_INSTANCE_KEYS)}",
                    self.lines.key(k, line),
                )
        cname = ir.get("capsule")
        if not isinstance(cname, str) or cname not in self.capsule_specs:
            raise self.fail(
                f"{what}: unknown capsule {cname!r}; defined capsules: "
                f"{', '.join(self.capsule_specs) or 'none'}",
                self.lines.key("capsule", line),
            )
        cap = self.capsule_specs[cname]
        repeat = None
        if "repeat" in ir:
            rl = self.lines.key("repeat", line)
            r = ir["repeat"]
            if isinstance(r, bool) or not isinstance(r, int | str):
                raise self.fail(
                    f"{what}: repeat must be an integer or an expression, not {_r(r)}", rl
                )
            if isinstance(r, int):
                if not 1 <= r <= self.max_elements:
                    raise self.fail(
                        f"{what}: repeat = {r} must be between 1 and {self.max_elements}",
                        rl,
                        ParameterError,
                    )
                r = str(r)
            repeat = self._expr(r, set(self.numeric), f"{what} repeat", rl)
        link = None
        if "link" in ir:
            ll = self.lines.key("link", line)
            lk = ir["link"]
            if repeat is None:
                raise self.fail(f"{what}: link needs repeat", ll)
            if not (isinstance(lk, list) and len(lk) == 2 and all(isinstance(p, str) for p in lk)):
                raise self.fail(f'{what}: link must be ["OUT_PORT", "IN_PORT"], not {_r(lk)}', ll)
            for p in lk:
                if p not in cap.ports:
                    raise self.fail(
                        f"{what}: link port {p!r} is not a port of capsule {cname!r} "
                        f"({', '.join(cap.ports)})",
                        ll,
                        _conn_error(),
                    )
            link = (lk[0], lk[1])
        elif repeat is not None and len(cap.ports) < 2:
            raise self.fail(f"{what}: a chain needs a capsule with at least two ports", line)
        praw = self._table(ir.get("params", {}), f"{what} params", line)
        params = {}
        for k, v in praw.items():
            pl = self.lines.key(k, self.lines.key("params", line))
            if k not in cap.cparams:
                raise self.fail(
                    f"{what}: capsule {cname!r} has no parameter {k!r}; it takes "
                    f"{', '.join(cap.cparams) or 'none'}",
                    pl,
                    ParameterError,
                )
            params[k] = self._value(v, scope, f"{what} parameter {k!r}", pl)
        if "description" in ir:
            self._string(ir["description"], f"{what} description", line)
        when = self._when(ir.get("when"), what, self.lines.key("when", line))
        rline = self.lines.key("repeat", line) if repeat is not None else None
        return _InstanceSpec(name, cname, repeat, link, params, when, line, rline)

    def _check_ref(self, cs: _ContainerSpec, ref: str, what: str, line: int | None) -> None:
        if not ref or ref.count(":") > 1:
            raise self.fail(
                f"{what}: bad reference {ref!r} (use 'element' or 'element:port')", line
            )
        name, _, port = ref.partition(":")
        first = name.split(".")[0]
        known = {e.name: e for e in cs.elements}
        insts = {i.name: i for i in cs.instances}
        if first in known:
            if "." in name:
                raise self.fail(f"{what}: element {first!r} has no parts ({ref!r})", line)
            return
        if first in insts:
            ins = insts[first]
            cap = self.capsule_specs[ins.capsule]
            rest = name.split(".")[1:]
            if ins.repeat is not None and rest:
                rest = rest[1:]  # the copy index, checked at build
            if not rest and not port:
                raise self.fail(
                    f"{what}: a bond to capsule instance {first!r} must name a port "
                    f"({', '.join(cap.ports)}), e.g. '{first}:{cap.ports[0]}'",
                    line,
                    _conn_error(),
                )
            if not rest and port not in cap.ports:
                raise self.fail(
                    f"{what}: capsule instance {first!r} ({ins.capsule}) has no port {port!r}; "
                    f"ports: {', '.join(cap.ports)}",
                    line,
                    _conn_error(),
                )
            return
        raise self.fail(f"{what}: unknown element {first!r}", line, _conn_error())

    def _bond(
        self, cs: _ContainerSpec, br: Any, i: int, start: int | None, where: str
    ) -> _BondSpec:
        when = None
        if isinstance(br, list) and len(br) == 2 and all(isinstance(x, str) for x in br):
            a, b = br
        elif isinstance(br, dict):
            for k in br:
                if k not in ("from", "to", "when"):
                    raise self.fail(
                        f"{where}bond #{i + 1}: unknown key {k!r} (from, to, when)"
                        + _misplaced_hint(k),
                        start,
                    )
            a, b = br.get("from"), br.get("to")
            if not isinstance(a, str) or not isinstance(b, str):
                raise self.fail(
                    f'{where}bond #{i + 1} needs from = "ELEMENT[:PORT]" and to = "..."', start
                )
            when = br.get("when")
        else:
            raise self.fail(
                f'{where}bond #{i + 1} must be ["FROM", "TO"] or {{ from = ..., to = ... }}, '
                f"not {_r(br)}",
                start,
            )
        line = self._bond_line(a, b, start or 1)
        what = f"{where}bond {a!r} -> {_r(b)}"
        self._check_ref(cs, a, what, line)
        self._check_ref(cs, b, what, line)
        return _BondSpec(a, b, self._when(when, what, line), line)

    def _bond_line(self, a: str, b: str, start: int) -> int | None:
        qa, qb = re.escape(a), re.escape(b)
        pair = re.compile(rf"""["']{qa}["']\s*,\s*["']{qb}["']""")
        rx_from = re.compile(rf"""\bfrom\s*=\s*["']{qa}["']""")
        rx_to = re.compile(rf"""\bto\s*=\s*["']{qb}["']""")
        lines = self.lines.lines
        for i in range(max(start, 1) - 1, len(lines)):
            ln = lines[i]
            if pair.search(ln) or (rx_from.search(ln) and rx_to.search(ln)):
                return i + 1
            if rx_to.search(ln) and any(rx_from.search(x) for x in lines[max(0, i - 3) : i]):
                return i + 1
        return start

    def _output(
        self, cs: _ContainerSpec, oname: str, orow: Any, start: int | None, where: str
    ) -> _OutputSpec:
        line = self.lines.key(oname, start) if start else None
        self._ident(oname, f"{where}output name", line)
        what = f"{where}output {oname!r}"
        if not isinstance(orow, dict):
            raise self.fail(
                f'{what} must be {{ element = "NAME", variable = "e|f|state|q|p" }}', line
            )
        for k in orow:
            if k not in ("element", "variable", "when"):
                raise self.fail(f"{what}: unknown key {k!r} (element, variable, when)", line)
        el = orow.get("element")
        var = orow.get("variable", "state")
        if not isinstance(el, str) or not el:
            raise self.fail(f'{what} needs element = "NAME"', line)
        if not isinstance(var, str) or var.split(":")[0].split("[")[0] not in _OUTPUT_VARIABLES:
            raise self.fail(
                f"{what}: variable must be one of {', '.join(_OUTPUT_VARIABLES)} "
                f"(or 'e:PORT', 'f:PORT', 'q[PORT]'), not {var!r}",
                line,
            )
        first = el.split(".")[0]
        if first not in {e.name for e in cs.elements} | {i.name for i in cs.instances}:
            raise self.fail(f"{what}: unknown element {el!r}", line, _conn_error())
        return _OutputSpec(oname, el, var, self._when(orow.get("when"), what, line), line)

    def _roles(self, raw: Any) -> dict[str, tuple[str, int | None]]:
        sec = self.lines.header("roles")
        raw = self._table(raw, "[roles]", sec)
        out = {}
        for role, target in raw.items():
            line = self.lines.key(role, sec) if sec else None
            self._ident(role, "a role name", line)
            out[role] = (self._string(target, f"role {role!r}", line), line)
        return out


def _misplaced_hint(key: str) -> str:
    if key in _TOP_KEYS or key in _CAPSULE_KEYS:
        return (
            f" (in TOML, a plain '{key} = ...' after a [[table]] header belongs to "
            f"that table: move it above the first header, or use [[{key}]] tables)"
        )
    return ""


def _conn_error() -> type:
    from ..errors import ConnectionError_

    return ConnectionError_


# ---------------------------------------------------------------------------
# entry points


def _toml_error_line(msg: str, text: str) -> int | None:
    m = re.search(r"at line (\d+)", msg)
    if m:
        return int(m.group(1))
    if "end of document" in msg:
        return max(1, text.count("\n") + (0 if text.endswith("\n") else 1))
    return None


def parse_model_text(
    text: str,
    source: str = "<string>",
    overrides: Mapping[str, Any] | None = None,
    *,
    max_elements: int = 1_000_000,
    check: bool = True,
) -> ModelFile:
    """Parse and validate model-file ``text``.

    Parameters
    ----------
    text : str
        TOML text.
    source : str
        The name used in messages (the file path).
    overrides : mapping, optional
        Parameter values (numbers or strings as from ``--set``).
    max_elements : int, default 1_000_000
        Refuse models that would flatten to more elements.
    check : bool, default True
        Build the graph once with the resolved values, so that connection errors
        (dangling or doubly bonded ports, ...) are raised at load.
    """
    if not isinstance(text, str):
        raise ModelFileError(f"expected text, not {type(text).__name__}", file=source)
    if "\x00" in text:
        raise ModelFileError(
            "binary data (NUL byte) in model file",
            file=source,
            line=text[: text.index("\x00")].count("\n") + 1,
        )
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        raise ModelFileError(
            f"TOML syntax error: {re.sub(r' [(]at [^)]*[)]', '', msg)}",
            file=source,
            line=_toml_error_line(msg, text),
        ) from None
    except (RecursionError, MemoryError):
        raise ModelFileError("TOML nested too deeply", file=source) from None
    try:
        mf = _Loader(text, source, max_elements).load(doc)
    except RecursionError:
        raise ModelFileError("model file nested too deeply", file=source) from None
    mf.values = mf.resolve(overrides)
    if check:
        mf.build()
    return mf


def parse_model_bytes(
    data: bytes,
    source: str = "<bytes>",
    overrides: Mapping[str, Any] | None = None,
    **kwargs: Any,
) -> ModelFile:
    """Decode UTF-8 ``data`` and :func:`parse_model_text` it."""
    if not data.strip():
        raise ModelFileError("empty model file", file=source)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ModelFileError(
            f"not a UTF-8 text file (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "is it binary?",
            file=source,
            line=line,
        ) from None
    if text.startswith("\ufeff"):
        text = text[1:]
    return parse_model_text(text, source, overrides, **kwargs)


def load_model_file(
    path: str | os.PathLike[str],
    overrides: Mapping[str, Any] | None = None,
    *,
    max_bytes: int = 10_000_000,
    max_elements: int = 1_000_000,
    check: bool = True,
) -> ModelFile:
    """Load a TOML model file.

    Parameters
    ----------
    path : str or path-like
        The ``.toml`` file.
    overrides : mapping, optional
        Parameter values (numbers, or strings as given to ``--set``); validated.
    max_bytes : int, default 10_000_000
        Refuse larger files.
    max_elements : int, default 1_000_000
        Refuse models that would flatten to more elements.
    check : bool, default True
        Build the graph once so that connection errors are raised at load.

    Returns
    -------
    ModelFile

    Raises
    ------
    ModelFileError, ParameterError, ConnectionError_, ...
        Always a :class:`~flexlink.errors.ModelError` naming the file.
    """
    p = os.fspath(path)
    try:
        with open(p, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise ModelFileError("no such model file", file=p) from None
    except IsADirectoryError:
        raise ModelFileError("is a directory, not a model file", file=p) from None
    except OSError as exc:
        raise ModelFileError(f"cannot read model file: {exc.strerror or exc}", file=p) from None
    if len(data) > max_bytes:
        raise ModelFileError(f"model file larger than {max_bytes} bytes", file=p)
    return parse_model_bytes(data, p, overrides, max_elements=max_elements, check=check)
