"""Bond graphs and capsules: building, instantiating and flattening.

A :class:`BondGraph` holds elements, bonds and capsule instances. A :class:`Capsule`
is a reusable sub-model with named external ports; it can be instantiated many
times, nested, and chained (``N`` copies in series in one call). Element names are
hierarchical (``beam.3.C``) and appear in every message.

Parameter values may be numbers, :class:`~flexlink.bondgraph.elements.Input`
markers (sources), callables of time (sources, modulated two-ports, nonlinear
laws), or strings: restricted expressions over the enclosing capsule's parameters
and the graph's parameters (see :mod:`flexlink.bondgraph.expr`). For the symbolic
path, graph parameters become SymPy symbols.

Examples
--------
A series RLC circuit driven by a voltage input:

>>> g = BondGraph("rlc")
>>> g.param("R", 10.0); g.param("L", 0.5); g.param("C", 0.02)
>>> _ = g.add("Se", "V", effort=Input("V"))
>>> _ = g.add("1", "j")
>>> _ = g.add("R", "R", R="R"); _ = g.add("I", "L", I="L"); _ = g.add("C", "C", C="C")
>>> for a, b in [("V", "j"), ("j", "R"), ("j", "L"), ("j", "C")]:
...     _ = g.bond(a, b)
>>> lin = g.linearize()
>>> lin.states
['C.q', 'L.p']
>>> [round(float(v), 6) for v in sorted(abs(lin.eigenvalues()))]
[10.0, 10.0]
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConnectionError_, ModelError, ParameterError
from .elements import FIELDS, KINDS, Input

__all__ = ["BondGraph", "Capsule", "Input", "FlatGraph", "FlatElement", "Bond", "natural_key"]


# ---------------------------------------------------------------------------
# building blocks


@dataclass
class _ElementDef:
    kind: str
    name: str
    params: dict[str, Any]
    n_ports: int | None = None
    port_names: tuple[str, ...] = ()


@dataclass
class _InstanceDef:
    capsule: Capsule
    name: str
    params: dict[str, Any]


def _split_ref(ref: str) -> tuple[str, str | None]:
    if not isinstance(ref, str) or not ref:
        raise ConnectionError_(f"bond end must be 'element' or 'element:port', not {ref!r}")
    if ":" in ref:
        name, port = ref.rsplit(":", 1)
        return name, port
    return ref, None


class _Container:
    """Common builder of :class:`BondGraph` and :class:`Capsule`."""

    def __init__(self, name: str):
        if not isinstance(name, str) or not name:
            raise ModelError(f"a bond graph or capsule needs a non-empty name, not {name!r}")
        self.name = name
        self._elements: dict[str, _ElementDef] = {}
        self._instances: dict[str, _InstanceDef] = {}
        self._bonds: list[tuple[str, str]] = []
        self._outputs: dict[str, tuple[str, str]] = {}

    # -- elements ------------------------------------------------------------
    def add(self, kind: str, name: str, **params: Any) -> str:
        """Add an element of ``kind`` called ``name``; return its name.

        Parameters
        ----------
        kind : str
            One of ``Se Sf R C I TF GY MTF MGY 0 1 CF IF RF De Df``.
        name : str
            Unique within this graph or capsule (no ``.`` or ``:``).
        **params
            Element parameters (see :mod:`flexlink.bondgraph.elements`). Fields take a
            square matrix (``K``, ``C``, ``M`` or ``R``) and optionally ``ports``: a
            count or a list of port names (default ``"1" .. "n"``).
        """
        if kind not in KINDS:
            raise ModelError(
                f"element {self._qual(name)!r}: unknown element kind {kind!r}; "
                f"known kinds: {', '.join(KINDS)}"
            )
        self._check_new_name(name, allow_dot=True)
        spec = KINDS[kind]
        for p in params:
            if p not in spec.params:
                raise ParameterError(
                    f"element {self._qual(name)!r} ({kind}) has no parameter {p!r}; "
                    f"it takes {', '.join(spec.params) or 'none'}"
                )
        for group in spec.required:
            given = [p for p in group if p in params]
            if len(given) != 1:
                raise ParameterError(
                    f"element {self._qual(name)!r} ({kind}) needs exactly one of {', '.join(group)}"
                )
        port_names: tuple[str, ...] = spec.ports
        n_ports = len(spec.ports) if spec.ports else None
        if kind in FIELDS:
            mat_key = next(k for k in ("K", "C", "M", "R") if k in params)
            mat = params[mat_key]
            rows = _matrix_rows(mat, f"element {self._qual(name)!r}", mat_key)
            n = len(rows)
            ports = params.pop("ports", None)
            if ports is None:
                port_names = tuple(str(i + 1) for i in range(n))
            elif isinstance(ports, int) and not isinstance(ports, bool):
                port_names = tuple(str(i + 1) for i in range(ports))
            else:
                port_names = tuple(str(p) for p in ports)
            if len(port_names) != n:
                raise ParameterError(
                    f"element {self._qual(name)!r}: {mat_key} is {n} x {n} but the field has "
                    f"{len(port_names)} ports"
                )
            if len(set(port_names)) != len(port_names):
                raise ParameterError(f"element {self._qual(name)!r}: duplicate port names")
            n_ports = n
        self._elements[name] = _ElementDef(kind, name, dict(params), n_ports, port_names)
        return name

    def bond(self, a: str, b: str) -> int:
        """Bond ``a`` to ``b`` with power flowing from ``a`` to ``b``.

        ``a`` and ``b`` are ``"element"`` or ``"element:port"`` (``"instance:port"``
        for a capsule instance's external port). Returns the bond's index.
        """
        for ref in (a, b):
            name, _ = _split_ref(ref)
            if name not in self._elements and name not in self._instances:
                raise ConnectionError_(
                    f"bond {a!r} -> {b!r} in {self.name!r}: unknown element {self._qual(name)!r}"
                )
        self._bonds.append((a, b))
        return len(self._bonds) - 1

    def add_capsule(self, capsule: Capsule, name: str, **params: Any) -> str:
        """Instantiate ``capsule`` as ``name`` with parameter overrides; return ``name``."""
        if not isinstance(capsule, Capsule):
            raise ModelError(f"add_capsule({name!r}): expected a Capsule, got {capsule!r}")
        self._check_new_name(name, allow_dot=True)
        for p in params:
            if p not in capsule.params:
                raise ParameterError(
                    f"capsule instance {self._qual(name)!r} ({capsule.name}): unknown "
                    f"parameter {p!r}; it takes {', '.join(capsule.params) or 'none'}"
                )
        self._instances[name] = _InstanceDef(capsule, name, dict(params))
        return name

    def chain(
        self,
        capsule: Capsule,
        name: str,
        n: int,
        *,
        link: tuple[str, str] | None = None,
        **params: Any,
    ) -> list[str]:
        """Instantiate ``n`` copies ``name.1 .. name.n`` joined in series.

        Port ``link[0]`` of copy ``k`` is bonded to port ``link[1]`` of copy ``k+1``
        (power from ``k`` to ``k+1``); by default ``link`` is ``(last port, first
        port)``. Parameters may be callables ``f(k)`` giving a per-copy value.
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ParameterError(f"chain {self._qual(name)!r}: n must be an integer >= 1, not {n}")
        if link is None:
            if len(capsule.ports) < 2:
                raise ModelError(f"chain {name!r}: capsule {capsule.name!r} has fewer than 2 ports")
            link = (capsule.ports[-1], capsule.ports[0])
        for port in link:
            if port not in capsule.ports:
                raise ConnectionError_(
                    f"chain {self._qual(name)!r}: capsule {capsule.name!r} has no port {port!r}"
                )
        names = []
        for k in range(1, int(n) + 1):
            inst = f"{name}.{k}"
            kp = {key: (v(k) if callable(v) else v) for key, v in params.items()}
            self.add_capsule(capsule, inst, **kp)
            names.append(inst)
        for k in range(len(names) - 1):
            self.bond(f"{names[k]}:{link[0]}", f"{names[k + 1]}:{link[1]}")
        return names

    def output(self, name: str, element: str, variable: str) -> None:
        """Declare an output ``name`` = ``variable`` of ``element``.

        ``variable`` is ``"e"`` or ``"f"`` (effort or flow at a one-port, or
        ``"e:port"``/``"f:port"``), ``"state"`` (the element's energy variable) or
        ``"q"``/``"p"`` (``"q[port]"`` for a field).
        """
        self._outputs[name] = (element, variable)

    # -- helpers ---------------------------------------------------------------
    def _qual(self, name: str) -> str:
        return name

    def _check_new_name(self, name: str, allow_dot: bool = False) -> None:
        if not isinstance(name, str) or not name or ":" in name or (not allow_dot and "." in name):
            raise ModelError(f"invalid element name {name!r} (no '.' or ':' allowed)")
        if name in self._elements or name in self._instances:
            raise ModelError(f"duplicate element name {self._qual(name)!r} in {self.name!r}")


def _matrix_rows(mat: Any, where: str, key: str) -> list[list[Any]]:
    if hasattr(mat, "tolist"):
        mat = mat.tolist()
    if not isinstance(mat, list | tuple) or not mat:
        raise ParameterError(f"{where}: {key} must be a non-empty square matrix")
    rows = [list(r) if isinstance(r, list | tuple) else None for r in mat]
    n = len(rows)
    if any(r is None or len(r) != n for r in rows):
        raise ParameterError(f"{where}: {key} must be a square matrix (list of {n} rows of {n})")
    return rows  # type: ignore[return-value]


class Capsule(_Container):
    """A reusable sub-model with named external ports.

    Parameters
    ----------
    name : str
        The capsule's type name (e.g. ``"rayleigh"``).
    ports : sequence of str
        External port names, exposed with :meth:`expose`.
    params : mapping, optional
        The capsule's parameters and their defaults; element parameters inside may
        be expressions over them.
    """

    def __init__(self, name: str, ports: Iterable[str], params: Mapping[str, Any] | None = None):
        super().__init__(name)
        self.ports: tuple[str, ...] = tuple(ports)
        if len(set(self.ports)) != len(self.ports):
            raise ModelError(f"capsule {name!r}: duplicate port names")
        self.params: dict[str, Any] = dict(params or {})
        self._exposed: dict[str, str] = {}

    def expose(self, port: str, target: str) -> None:
        """Make internal ``target`` (``"element"`` or ``"element:port"``) the external ``port``.

        Outside, a bond to ``"instance:port"`` becomes a bond to ``target``.
        """
        if port not in self.ports:
            raise ConnectionError_(f"capsule {self.name!r} has no port {port!r}")
        name, _ = _split_ref(target)
        if name not in self._elements and name not in self._instances:
            raise ConnectionError_(
                f"capsule {self.name!r}: port {port!r} exposes unknown element {name!r}"
            )
        self._exposed[port] = target


# ---------------------------------------------------------------------------
# flattened graph


@dataclass
class Bond:
    """A bond from ``tail`` (element, port) to ``head``: power flows tail -> head."""

    index: int
    tail: tuple[str, str]
    head: tuple[str, str]


@dataclass
class FlatElement:
    """An element of the flattened graph with resolved parameter values."""

    name: str
    kind: str
    params: dict[str, Any]
    ports: list[str]
    bonds: dict[str, int] = field(default_factory=dict)  # port -> bond index
    signs: dict[str, int] = field(default_factory=dict)  # port -> +1 (bond into) / -1

    def port_list(self) -> list[str]:
        return list(self.bonds) if self.kind in ("0", "1") else list(self.ports)


@dataclass
class FlatGraph:
    """A flattened bond graph: every capsule expanded, every value resolved."""

    name: str
    elements: dict[str, FlatElement]
    bonds: list[Bond]
    detectors: dict[str, str]  # detector name -> junction name
    outputs: dict[str, tuple[str, str]]
    symbolic: bool = False

    def other_end(self, bond: Bond, element: str) -> tuple[str, str]:
        return bond.head if bond.tail[0] == element else bond.tail


class BondGraph(_Container):
    """A bond graph: the top-level container, with parameters and equations.

    Parameters
    ----------
    name : str
        The model's name.
    """

    def __init__(self, name: str = "model"):
        super().__init__(name)
        self._params: dict[str, Any] = {}
        self.source_file: str | None = None

    def param(self, name: str, value: Any) -> None:
        """Define a graph parameter usable in element expressions (a symbol on the symbolic path)."""
        if not isinstance(name, str) or not name.isidentifier():
            raise ParameterError(f"invalid parameter name {name!r}")
        self._params[name] = value

    @property
    def params(self) -> dict[str, Any]:
        return dict(self._params)

    # -- flattening -----------------------------------------------------------
    def flatten(self, *, symbolic: bool = False) -> FlatGraph:
        """Expand capsules and resolve every value (floats, or SymPy on the symbolic path)."""
        if symbolic:
            import sympy

            scope: dict[str, Any] = {}
            for k, v in self._params.items():
                scope[k] = sympy.Symbol(k, positive=True) if _is_number(v) else v
        else:
            scope = {}
            for k, v in self._params.items():
                scope[k] = _resolve(v, scope, f"parameter {k!r}", symbolic=False)
        elements: dict[str, FlatElement] = {}
        bonds_raw: list[tuple[tuple[str, str | None], tuple[str, str | None], str]] = []
        outputs: dict[str, tuple[str, str]] = {}
        self._flatten_into(self, "", scope, elements, bonds_raw, outputs, symbolic, depth=0)
        return _connect(self.name, elements, bonds_raw, outputs, symbolic)

    def _flatten_into(
        self,
        cont: _Container,
        prefix: str,
        scope: dict[str, Any],
        elements: dict[str, FlatElement],
        bonds_raw: list,
        outputs: dict,
        symbolic: bool,
        depth: int,
    ) -> None:
        if depth > 50:
            raise ModelError(
                f"capsules nested more than 50 deep at {prefix!r} (recursive capsule?)"
            )
        for name, ed in cont._elements.items():
            full = prefix + name
            params = {
                k: _resolve(v, scope, f"element {full!r} parameter {k!r}", symbolic)
                for k, v in ed.params.items()
            }
            ports = list(ed.port_names)
            if full in elements:
                raise ModelError(f"duplicate element name {full!r} after expanding capsules")
            elements[full] = FlatElement(full, ed.kind, params, ports)
        for iname, inst in cont._instances.items():
            cap = inst.capsule
            sub: dict[str, Any] = dict(scope)
            for k, v in cap.params.items():
                val = inst.params.get(k, v)
                src_scope = scope if k in inst.params else sub
                sub[k] = _resolve(
                    val, src_scope, f"capsule {prefix + iname!r} parameter {k!r}", symbolic
                )
            self._flatten_into(
                cap, prefix + iname + ".", sub, elements, bonds_raw, outputs, symbolic, depth + 1
            )
        for a, b in cont._bonds:
            bonds_raw.append(
                (self._resolve_end(cont, prefix, a), self._resolve_end(cont, prefix, b), cont.name)
            )
        for oname, (el, var) in cont._outputs.items():
            outputs[prefix + oname] = (prefix + el, var)

    def _resolve_end(self, cont: _Container, prefix: str, ref: str) -> tuple[str, str | None]:
        name, port = _split_ref(ref)
        if name in cont._instances:
            cap = cont._instances[name].capsule
            if port is None:
                raise ConnectionError_(
                    f"bond to capsule instance {prefix + name!r} must name a port "
                    f"({', '.join(cap.ports)})"
                )
            if port not in cap.ports:
                raise ConnectionError_(
                    f"capsule instance {prefix + name!r} ({cap.name}) has no port {port!r}; "
                    f"ports: {', '.join(cap.ports)}"
                )
            if port not in cap._exposed:
                raise ConnectionError_(
                    f"capsule {cap.name!r}: port {port!r} is not exposed to an internal element"
                )
            return self._resolve_end(cap, prefix + name + ".", cap._exposed[port])
        return prefix + name, port

    # -- equations --------------------------------------------------------------
    def causality(self) -> Any:
        """Assign causality (SCAP); return the :class:`~flexlink.bondgraph.causality.Causality`."""
        from .causality import assign_causality

        return assign_causality(self.flatten())

    def linearize(self, *, outputs: Mapping[str, tuple[str, str]] | None = None) -> Any:
        """Linear state-space model through the numeric (sparse) path."""
        from .equations import linearize

        return linearize(self, outputs=outputs)

    def symbolic(self) -> Any:
        """Symbolic state equations (SymPy), parameters as symbols."""
        from .symbolic import symbolic_equations

        return symbolic_equations(self)

    def element_diagnostics(self) -> list[Any]:
        """Non-physical parameters: zero or negative R, C, I (and field matrices)."""
        from .equations import element_diagnostics

        return element_diagnostics(self.flatten())


def natural_key(name: str) -> tuple:
    """Sort key comparing digit runs numerically (``beam.9`` before ``beam.10``)."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name))


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _resolve(value: Any, scope: Mapping[str, Any], where: str, symbolic: bool) -> Any:
    """Resolve a parameter value: numbers, expressions, matrices, inputs, callables."""
    if isinstance(value, Input) or callable(value):
        return value
    if isinstance(value, bool):
        raise ParameterError(f"{where}: a boolean is not a valid value")
    if _is_number(value):
        f = float(value)
        if not math.isfinite(f):
            raise ParameterError(f"{where} = {value!r} is not finite")
        return f
    if isinstance(value, str):
        from .expr import parse_expression

        expr = parse_expression(value)
        try:
            if symbolic:
                return expr.to_sympy(dict(scope))
            return expr.evaluate(dict(scope))
        except ModelError as exc:
            raise ParameterError(f"{where}: {exc}") from None
    if isinstance(value, np.ndarray) and value.dtype.kind in "fiu":
        # a numeric matrix (an FE element, a modal damping field): no per-entry parsing
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f"{where} has non-finite entries")
        return arr.tolist() if symbolic else arr.copy()
    if isinstance(value, list | tuple) or hasattr(value, "tolist"):
        rows = value.tolist() if hasattr(value, "tolist") else value
        out = []
        for r in rows:
            if isinstance(r, list | tuple):
                out.append([_resolve(x, scope, where, symbolic) for x in r])
            else:
                out.append(_resolve(r, scope, where, symbolic))
        if symbolic:
            return out
        return np.array(out, dtype=float)
    if symbolic:
        return value  # a SymPy expression
    raise ParameterError(f"{where}: unsupported value {value!r}")


def _connect(
    name: str,
    elements: dict[str, FlatElement],
    bonds_raw: list,
    outputs: dict,
    symbolic: bool,
) -> FlatGraph:
    bonds: list[Bond] = []
    detectors: dict[str, str] = {}
    used: dict[tuple[str, str], int] = {}

    def port_of(elem: str, port: str | None, bond_txt: str) -> tuple[str, str] | None:
        if elem not in elements:
            raise ConnectionError_(f"bond {bond_txt}: unknown element {elem!r}")
        el = elements[elem]
        if el.kind in ("0", "1"):
            if port is not None and port != "":
                raise ConnectionError_(
                    f"bond {bond_txt}: junction {elem!r} has no named ports (got {port!r})"
                )
            return None  # a new junction port
        if port is None:
            free = [p for p in el.ports if (elem, p) not in used]
            if len(el.ports) == 1:
                port = el.ports[0]
            elif not free:
                raise ConnectionError_(f"bond {bond_txt}: every port of {elem!r} is already bonded")
            else:
                raise ConnectionError_(
                    f"bond {bond_txt}: element {elem!r} ({el.kind}) has several ports "
                    f"({', '.join(el.ports)}): name one as '{elem}:PORT'"
                )
        if port not in el.ports:
            raise ConnectionError_(
                f"bond {bond_txt}: element {elem!r} ({el.kind}) has no port {port!r}; "
                f"ports: {', '.join(p or '(single)' for p in el.ports)}"
            )
        if (elem, port) in used:
            where = f"{elem}:{port}" if port else elem
            raise ConnectionError_(f"port {where!r} is bonded twice (bond {bond_txt})")
        return elem, port

    for (te, tp), (he, hp), _owner in bonds_raw:
        txt = f"{te}{':' + tp if tp else ''} -> {he}{':' + hp if hp else ''}"
        # detectors attach to junctions without power
        for det, other in ((te, he), (he, te)):
            if det in elements and elements[det].kind in ("De", "Df"):
                if other not in elements:
                    raise ConnectionError_(f"bond {txt}: unknown element {other!r}")
                okind = elements[other].kind
                want = "0" if elements[det].kind == "De" else "1"
                if okind != want:
                    raise ConnectionError_(
                        f"detector {det!r} ({elements[det].kind}) must be bonded to a "
                        f"{want}-junction, not to {other!r} ({okind})"
                    )
                if det in detectors:
                    raise ConnectionError_(f"detector {det!r} is bonded twice (bond {txt})")
                detectors[det] = other
                break
        else:
            idx = len(bonds)
            t = port_of(te, tp, txt)
            h = port_of(he, hp, txt)
            if t is None:
                t = (te, f"#{idx}")
            if h is None:
                h = (he, f"#{idx}")
            used[t] = idx
            used[h] = idx
            bonds.append(Bond(idx, t, h))
            elements[t[0]].bonds[t[1]] = idx
            elements[t[0]].signs[t[1]] = -1
            elements[h[0]].bonds[h[1]] = idx
            elements[h[0]].signs[h[1]] = +1
    for el in elements.values():
        if el.kind in ("De", "Df"):
            if el.name not in detectors:
                raise ConnectionError_(f"detector {el.name!r} is not bonded to a junction")
            continue
        if el.kind in ("0", "1"):
            if not el.bonds:
                raise ConnectionError_(f"junction {el.name!r} has no bonds (dangling)")
            continue
        missing = [p for p in el.ports if p not in el.bonds]
        if missing:
            where = ", ".join(f"{el.name}:{p}" if p else el.name for p in missing)
            raise ConnectionError_(f"dangling port(s) {where} ({el.kind} is not bonded)")
    for oname, (el, _var) in outputs.items():
        if el not in elements:
            raise ModelError(f"output {oname!r} refers to unknown element {el!r}")
    return FlatGraph(name, elements, bonds, detectors, outputs, symbolic)
