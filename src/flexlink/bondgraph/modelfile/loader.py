"""The loader: a parsed TOML document validated into the schema's specifications.

:class:`Loader` checks every key, name, value and reference of a document against
:mod:`~flexlink.bondgraph.modelfile.schema` and produces a
:class:`~flexlink.bondgraph.modelfile.builder.ModelFile`; every problem is a
:class:`~flexlink.errors.ModelError` naming the file, the line and the element or
parameter. Look-ups of names and lines are dictionary look-ups, so loading is
linear in the size of the file.
"""

from __future__ import annotations

import math
import os
import re
from typing import Any

from ...errors import ModelError, ModelFileError, ParameterError
from ..elements import KINDS
from ..expr import RESERVED_NAMES, Expression, ExpressionError, parse_expression
from ..params import Parameter, ParameterSet
from .builder import ModelFile
from .schema import (
    CAPSULE_KEYS,
    ELEMENT_BASE_KEYS,
    FORMAT_VERSION,
    INPUT_PARAMS,
    INSTANCE_KEYS,
    MATRIX_PARAMS,
    NAME_RE,
    OUTPUT_KEYS,
    OUTPUT_VARIABLES,
    PARAM_KEYS,
    SIGNAL_PARAMS,
    STATE_KEYS,
    TIME_PARAMS,
    TOP_KEYS,
    _attach,
    _BondSpec,
    _conn_error,
    _ContainerSpec,
    _ElementSpec,
    _InstanceSpec,
    _misplaced_hint,
    _OutputSpec,
    _r,
    _StateSpec,
    _toml_type,
    _Value,
    _When,
)
from .source import LineIndex

__all__ = ["Loader"]


def _as_float(v: int | float) -> float | None:
    """``float(v)``, or None for an integer too large for a float."""
    try:
        return float(v)
    except OverflowError:
        return None


class Loader:
    def __init__(self, text: str, path: str, max_elements: int):
        self.text = text
        self.path = path
        self.lines = LineIndex(text)
        self.max_elements = max_elements
        self.params: ParameterSet = ParameterSet()
        self.numeric: set[str] = set()  # numeric parameters and derived names
        self.choices: dict[str, tuple[str, ...]] = {}
        self.capsule_specs: dict[str, _ContainerSpec] = {}
        self.capsule_raw: dict[str, dict[str, Any]] = {}
        self.inputs: list[str] = []
        self.states: dict[str, _StateSpec] = {}

    def fail(self, message: str, line: int | None = None, cls: type = ModelFileError) -> ModelError:
        return cls(message, file=self.path, line=line)

    # -- entry ---------------------------------------------------------------
    def load(self, doc: dict[str, Any]) -> ModelFile:
        if not doc:
            raise self.fail("empty model file (expected format_version, elements and bonds)")
        for key in doc:
            if key not in TOP_KEYS:
                raise self.fail(
                    f"unknown top-level key {key!r}; expected one of {', '.join(TOP_KEYS)}",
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
        self.inputs = self._inputs(doc.get("inputs", []))
        self.states = self._states(doc.get("states", {}))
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
        initial = self._initial(doc.get("initial", {}))
        self._check_states(top)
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
            signals=(self.inputs, list(self.states.values()), initial),
            lines=self.lines,
            max_elements=self.max_elements,
        )

    # -- helpers ----------------------------------------------------------------
    def _string(self, v: Any, what: str, line: int | None) -> str:
        if not isinstance(v, str):
            raise self.fail(f"{what} must be a string, not {_toml_type(v)} {_r(v)}", line)
        return v

    def _ident(self, v: Any, what: str, line: int | None) -> str:
        if not isinstance(v, str) or not NAME_RE.match(v):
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
            raise _attach(exc, self.path, line, f"{what}: ") from exc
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
            f = _as_float(v)
            if f is None:
                raise self.fail(f"{what} = {_r(v)} is too large for a float", line, ParameterError)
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
            line = self.lines.key(pname, sec) if sec else self.lines.first_key(pname)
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
                if k not in PARAM_KEYS:
                    raise self.fail(
                        f"parameter {pname!r}: unknown key {k!r}; expected {', '.join(PARAM_KEYS)}",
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
                if _as_float(value) is None:
                    raise self.fail(
                        f"parameter {pname!r} = {_r(value)} is too large for a float",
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
                            or _as_float(b) is None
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
                raise _attach(exc, self.path, line) from exc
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
        line = self.lines.header(f"capsules.{cname}") or self.lines.first_key(cname)
        self._ident(cname, "a capsule name", line)
        craw = self._table(craw, f"capsule {cname!r}", line)
        for k in craw:
            if k not in CAPSULE_KEYS:
                raise self.fail(
                    f"capsule {cname!r}: unknown key {k!r}; expected {', '.join(CAPSULE_KEYS)}",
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
            cs.add_element(es)
        instances = self._array(raw.get("instances", []), f"{where}instances", start)
        for i, ir in enumerate(instances):
            ins = self._instance(ir, i, s, scope, where, is_top)
            if ins.name in names:
                raise self.fail(f"{where}duplicate element or instance name {ins.name!r}", ins.line)
            names.add(ins.name)
            cs.add_instance(ins)
        bonds = self._array(raw.get("bonds", []), f"{where}bonds", start)
        bonds_line = self.lines.header("bonds") if is_top else self.lines.key("bonds", start)
        for i, br in enumerate(bonds):
            cs.bonds.append(self._bond(cs, br, i, bonds_line, where))
        outputs = self._table(raw.get("outputs", {}), f"{where}outputs", start)
        out_line = self.lines.header("outputs") if is_top else self.lines.key("outputs", start)
        self._output_names = set(outputs) if is_top else set()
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
            if key in ELEMENT_BASE_KEYS:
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
            elif (kind, key) in MATRIX_PARAMS:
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
            elif (kind, key) in INPUT_PARAMS and isinstance(v, dict):
                if set(v) != {"input"}:
                    raise self.fail(
                        f'{pw}: a table value must be {{ input = "NAME" }}, not {_r(v)}', kl
                    )
                params[key] = _Value("input", self._ident(v["input"], f"{pw} input", kl))
            elif (kind, key) in SIGNAL_PARAMS and isinstance(v, str) and self._is_signal(v):
                dyn = set(self.states) | set(self.inputs) | {"t"}
                params[key] = _Value("expr", self._expr(v, scope | dyn, pw, kl, allow_t=True))
            else:
                allow_t = (kind, key) in TIME_PARAMS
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
            if k not in INSTANCE_KEYS:
                raise self.fail(
                    f"{what}: unknown key {k!r}; expected {', '.join(INSTANCE_KEYS)}",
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
        if cs.has_element(first):
            if "." in name:
                raise self.fail(f"{what}: element {first!r} has no parts ({ref!r})", line)
            return
        ins = cs.instance(first)
        if ins is not None:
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
        line = self.lines.bond_line(a, b, start or 1)
        what = f"{where}bond {a!r} -> {_r(b)}"
        self._check_ref(cs, a, what, line)
        self._check_ref(cs, b, what, line)
        return _BondSpec(a, b, self._when(when, what, line), line)

    def _output(
        self, cs: _ContainerSpec, oname: str, orow: Any, start: int | None, where: str
    ) -> _OutputSpec:
        line = self.lines.key(oname, start) if start else None
        self._ident(oname, f"{where}output name", line)
        what = f"{where}output {oname!r}"
        if not isinstance(orow, dict):
            raise self.fail(
                f'{what} must be {{ element = "NAME", variable = "e|f|state|q|p" }} '
                '(or { expr = "..." })',
                line,
            )
        for k in orow:
            if k not in OUTPUT_KEYS:
                raise self.fail(f"{what}: unknown key {k!r} ({', '.join(OUTPUT_KEYS)})", line)
        gain = None
        if "gain" in orow:
            gain = self._value(orow["gain"], set(self.numeric), f"{what} gain", line)
        when = self._when(orow.get("when"), what, line)
        if "expr" in orow:
            if where or "element" in orow:
                raise self.fail(
                    f"{what}: an expression output (expr) is for the file's top level, "
                    "instead of element/variable",
                    line,
                )
            text = self._string(orow["expr"], f"{what} expr", line)
            dyn = set(self.states) | set(self.inputs) | {"t"}
            self._expr(text, self.numeric | dyn | self._output_names, what, line, allow_t=True)
            return _OutputSpec(oname, None, "", when, line, gain, text)
        el = orow.get("element")
        var = orow.get("variable", "state")
        if not isinstance(el, str) or not el:
            raise self.fail(f'{what} needs element = "NAME" (or expr = "...")', line)
        if not isinstance(var, str) or var.split(":")[0].split("[")[0] not in OUTPUT_VARIABLES:
            raise self.fail(
                f"{what}: variable must be one of {', '.join(OUTPUT_VARIABLES)} "
                f"(or 'e:PORT', 'f:PORT', 'q[PORT]'), not {var!r}",
                line,
            )
        first = el.split(".")[0]
        angle = not where and first in self.states and self.states[first].angle is not None
        if not cs.has_element(first) and cs.instance(first) is None and not angle:
            raise self.fail(f"{what}: unknown element {el!r}", line, _conn_error())
        return _OutputSpec(oname, el, var, when, line, gain)

    # -- states, inputs, initial values ----------------------------------------------
    def _is_signal(self, text: str) -> bool:
        """Whether an expression names a state symbol or a declared input."""
        try:
            names = parse_expression(text).names
        except ExpressionError:
            return False
        return bool(names & (set(self.states) | set(self.inputs)))

    def _inputs(self, raw: Any) -> list[str]:
        line = self.lines.first_key("inputs")
        raw = self._array(raw, "inputs", line)
        out = []
        for n in raw:
            self._ident(n, "an input name", line)
            if n in self.numeric or n in self.choices or n in RESERVED_NAMES or n == "t":
                raise self.fail(f"input {n!r} is already a parameter or reserved", line)
            if n in out:
                raise self.fail(f"input {n!r} is declared twice", line)
            out.append(n)
        return out

    def _states(self, raw: Any) -> dict[str, _StateSpec]:
        sec = self.lines.header("states")
        raw = self._table(raw, "[states]", sec)
        out: dict[str, _StateSpec] = {}
        for sym, spec in raw.items():
            line = self.lines.key(sym, sec) if sec else self.lines.first_key(sym)
            self._ident(sym, "a state symbol", line)
            if sym in self.numeric or sym in self.choices or sym in self.inputs:
                raise self.fail(f"state symbol {sym!r} is already a parameter or an input", line)
            if sym in RESERVED_NAMES or sym == "t":
                raise self.fail(f"state symbol {sym!r} is reserved", line)
            if isinstance(spec, str):
                spec = {"element": spec}
            spec = self._table(spec, f"state {sym!r}", line)
            for k in spec:
                if k not in STATE_KEYS:
                    raise self.fail(
                        f"state {sym!r}: unknown key {k!r} ({', '.join(STATE_KEYS)})", line
                    )
            if ("element" in spec) == ("angle" in spec):
                raise self.fail(
                    f'state {sym!r}: give element = "STORAGE" or angle = "JUNCTION"', line
                )
            el = spec.get("element")
            ang = spec.get("angle")
            port = spec.get("port")
            for v, what in ((el, "element"), (ang, "angle"), (port, "port")):
                if v is not None:
                    self._string(v, f"state {sym!r} {what}", line)
            out[sym] = _StateSpec(sym, el, port, ang, line)
        return out

    def _check_states(self, top: _ContainerSpec) -> None:
        for st in self.states.values():
            ref = st.element or st.angle
            first = ref.split(".")[0]
            if st.angle is not None and top.has_element(st.symbol):
                raise self.fail(
                    f"angle state {st.symbol!r} would add an element of that name, "
                    "which the model already has",
                    st.line,
                )
            if not top.has_element(first) and top.instance(first) is None:
                raise self.fail(
                    f"state {st.symbol!r}: unknown element {ref!r}", st.line, _conn_error()
                )

    def _initial(self, raw: Any) -> dict[str, tuple[float, int | None]]:
        sec = self.lines.header("initial")
        raw = self._table(raw, "[initial]", sec)
        out = {}
        for key, v in raw.items():
            line = self.lines.key(key, sec) if sec else self.lines.first_key(key)
            val = self._value(v, set(self.numeric), f"initial value of {key!r}", line)
            out[key] = (val, line)
        return out

    def _roles(self, raw: Any) -> dict[str, tuple[str, int | None]]:
        sec = self.lines.header("roles")
        raw = self._table(raw, "[roles]", sec)
        out = {}
        for role, target in raw.items():
            line = self.lines.key(role, sec) if sec else None
            self._ident(role, "a role name", line)
            out[role] = (self._string(target, f"role {role!r}", line), line)
        return out
