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
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConnectionError_, ModelError, ParameterError
from .causality import Causality, assign_causality
from .elements import FIELDS, KINDS, Input
from .equations import element_diagnostics, linearize
from .flat import (
    FlatElement,
    FlatGraph,
    connect,
    is_number,
    natural_key,
    no_gc,
    resolve_value,
)
from .signals import StateFunction
from .symbolic import symbolic_equations

__all__ = ["BondGraph", "Capsule", "Input"]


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


def _plain_values(params: Mapping[str, Any]) -> bool:
    """Whether resolved values can be shared by copies (numbers and input markers)."""
    return all(isinstance(v, float | Input) for v in params.values())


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
        self._version = 0  # bumped by every change (the flattening cache's key)
        self._gains: dict[str, float] = {}
        self._output_exprs: dict[str, str] = {}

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
            n = _matrix_size(mat, f"element {self._qual(name)!r}", mat_key)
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
        self._version += 1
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
        self._version += 1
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
        self._version += 1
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

    def output(
        self,
        name: str,
        element: str | None = None,
        variable: str = "state",
        *,
        gain: float = 1.0,
        expr: str | None = None,
    ) -> None:
        """Declare an output ``name`` = ``gain`` x ``variable`` of ``element``, or an expression.

        ``variable`` is ``"e"`` or ``"f"`` (effort or flow at a one-port, or
        ``"e:port"``/``"f:port"``), ``"state"`` (the element's energy variable) or
        ``"q"``/``"p"`` (``"q[port]"`` for a field). ``expr`` (a bond graph's top
        level only, instead of ``element``) is an expression of parameters, state
        symbols (:meth:`BondGraph.state`), inputs, ``t`` and the other declared
        outputs, e.g. ``"L1*cos(q1) + L2*cos(q1 + q2)"``; it is linearised about the
        operating point on the linear path.
        """
        if (element is None) == (expr is None):
            raise ModelError(f"output {name!r}: give an element or an expression (expr), not both")
        if expr is not None:
            if not isinstance(self, BondGraph):
                raise ModelError(f"output {name!r}: expressions are for a bond graph's top level")
            self._output_exprs[name] = expr
        else:
            self._outputs[name] = (element, variable)
        if gain != 1.0:
            self._gains[name] = float(gain)
        self._version += 1

    # -- helpers ---------------------------------------------------------------
    def _qual(self, name: str) -> str:
        return name

    def _check_new_name(self, name: str, allow_dot: bool = False) -> None:
        if not isinstance(name, str) or not name or ":" in name or (not allow_dot and "." in name):
            raise ModelError(f"invalid element name {name!r} (no '.' or ':' allowed)")
        if name in self._elements or name in self._instances:
            raise ModelError(f"duplicate element name {self._qual(name)!r} in {self.name!r}")


_SIGNAL_PARAMS = {("MTF", "n"), ("MGY", "r"), ("MSe", "effort"), ("MSf", "flow")}


def _numbers(scope: Mapping[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in scope.items() if is_number(v)}


def _operating_point(
    fn: StateFunction, states: Mapping[str, tuple[str, str]], initial: Mapping[str, float], flat
) -> dict[str, float]:
    """Initial values of the symbols ``fn`` uses (state symbol or state name; default 0)."""
    out = {}
    for sym, (el, port) in states.items():
        fe = flat.elements[el]
        letter = "q" if fe.kind in ("C", "CF") else "p"
        name = f"{el}.{letter}" if len(fe.ports) == 1 else f"{el}.{letter}[{port}]"
        out[sym] = initial.get(sym, initial.get(name, 0.0))
    return out


def _matrix_size(mat: Any, where: str, key: str) -> int:
    """The size ``n`` of a field's square matrix ``mat`` (checked: square, finite numbers).

    A numeric array is checked with NumPy (a dense field of a fine FE model has millions
    of entries); nested lists, which may hold expressions, row by row.
    """
    if isinstance(mat, np.ndarray) and mat.dtype.kind in "biuf":
        if mat.ndim == 0 or mat.size == 0:
            raise ParameterError(f"{where}: {key} must be a non-empty square matrix")
        n = mat.shape[0]
        if mat.shape != (n, n):
            raise ParameterError(
                f"{where}: {key} must be a square matrix (list of {n} rows of {n})"
            )
        if mat.dtype.kind == "f" and not np.isfinite(mat).all():
            raise ParameterError(f"{where}: {key} has entries that are not finite")
        return n
    if hasattr(mat, "tolist"):
        mat = mat.tolist()
    if not isinstance(mat, list | tuple) or not mat:
        raise ParameterError(f"{where}: {key} must be a non-empty square matrix")
    rows = [list(r) if isinstance(r, list | tuple) else None for r in mat]
    n = len(rows)
    if any(r is None or len(r) != n for r in rows):
        raise ParameterError(f"{where}: {key} must be a square matrix (list of {n} rows of {n})")
    if any(isinstance(v, float) and not math.isfinite(v) for r in rows for v in r):
        raise ParameterError(f"{where}: {key} has entries that are not finite")
    return n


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
        self._version += 1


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
        self._states: dict[str, tuple[str, str | None]] = {}
        self._inputs: list[str] = []
        self._initial: dict[str, float] = {}
        self.source_file: str | None = None

    def param(self, name: str, value: Any) -> None:
        """Define a graph parameter usable in element expressions (a symbol on the symbolic path)."""
        if not isinstance(name, str) or not name.isidentifier():
            raise ParameterError(f"invalid parameter name {name!r}")
        self._params[name] = value
        self._version += 1

    @property
    def params(self) -> dict[str, Any]:
        return dict(self._params)

    # -- states, inputs and initial conditions ----------------------------------
    def state(self, symbol: str, element: str, port: str | None = None) -> None:
        """Name the energy variable of storage ``element`` ``symbol`` for expressions.

        ``symbol`` (an identifier) then stands for the displacement ``q`` of a C
        element or the momentum ``p`` of an I element in the expressions of MTF/MGY
        moduli, MSe/MSf sources and outputs (``n = "-L1*sin(q1)"``).
        """
        if not isinstance(symbol, str) or not symbol.isidentifier() or symbol == "t":
            raise ParameterError(f"invalid state symbol {symbol!r}")
        if symbol in self._params or symbol in self._inputs:
            raise ParameterError(f"state symbol {symbol!r} is already a parameter or an input")
        self._states[symbol] = (element, port)
        self._version += 1

    def angle(self, symbol: str, junction: str, *, initial: float = 0.0) -> str:
        """Add an angle (displacement) state ``symbol`` integrating ``junction``'s flow.

        A C element with ``K = 0`` (no stiffness) named ``symbol`` bonded to the
        1-junction ``junction``; its displacement is the state symbol ``symbol``.
        Returns the element's name.
        """
        self.add("C", symbol, K=0.0)
        self.bond(junction, symbol)
        self.state(symbol, symbol)
        if initial:
            self.initial(symbol, initial)
        return symbol

    def input(self, name: str) -> None:
        """Declare an external input ``name`` usable in MSe/MSf and MTF/MGY expressions."""
        if not isinstance(name, str) or not name.isidentifier() or name == "t":
            raise ParameterError(f"invalid input name {name!r}")
        if name in self._params or name in self._states:
            raise ParameterError(f"input {name!r} is already a parameter or a state symbol")
        if name not in self._inputs:
            self._inputs.append(name)
        self._version += 1

    def initial(self, state: str, value: float) -> None:
        """Initial value of a state (a state symbol, or a state name such as ``"m.p"``).

        The nonlinear path starts there; the linear path of a graph with
        state-dependent elements linearises about it.
        """
        v = float(value)
        if not np.isfinite(v):
            raise ParameterError(f"initial value of {state!r} is not finite")
        self._initial[state] = v
        self._version += 1

    @property
    def inputs(self) -> list[str]:
        """The declared inputs (:meth:`input`)."""
        return list(self._inputs)

    # -- flattening -----------------------------------------------------------
    def flatten(self, *, symbolic: bool = False) -> FlatGraph:
        """Expand capsules and resolve every value (floats, or SymPy on the symbolic path).

        The numeric result is cached until the graph or one of its capsules changes
        (causality, linearisation and diagnostics all start from it); treat it as
        read-only.
        """
        if symbolic:
            return self._flatten(symbolic=True)
        key = self._structure_key()
        cached = getattr(self, "_flat_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        with no_gc():
            flat = self._flatten(symbolic=False)
        self._flat_cache = (key, flat)
        return flat

    def _structure_key(self) -> tuple:
        """The versions of this graph and of every capsule it reaches."""
        seen: dict[int, int] = {}
        stack: list[_Container] = [self]
        while stack:
            c = stack.pop()
            for inst in c._instances.values():
                cap = inst.capsule
                if id(cap) not in seen:
                    seen[id(cap)] = cap._version
                    stack.append(cap)
        return (self._version, tuple(sorted(seen.items())))

    def _flatten(self, *, symbolic: bool) -> FlatGraph:
        if symbolic:
            import sympy

            scope: dict[str, Any] = {}
            for k, v in self._params.items():
                scope[k] = sympy.Symbol(k, positive=True) if is_number(v) else v
        else:
            scope = {}
            for k, v in self._params.items():
                scope[k] = resolve_value(v, scope, f"parameter {k!r}", symbolic=False)
        elements: dict[str, FlatElement] = {}
        bonds_raw: list[tuple] = []  # (tail, head, owner, tail element, head element)
        outputs: dict[str, tuple[str, str]] = {}
        keys: list[str] = []  # natural_key of each element, built piecewise
        self._all_gains: dict[str, float] = {}  # output gains, capsule outputs prefixed
        self._param_memo: dict[Any, list[dict[str, Any]]] = {}
        self._bond_memo: dict[int, list] = {}
        self._key_memo: dict[int, list] = {}
        self._port_memo: dict[tuple[int, str], tuple[str, str | None]] = {}
        self._signal_elements: list[FlatElement] = []
        try:
            self._flatten_into(
                self, "", "", scope, elements, keys, bonds_raw, outputs, symbolic, depth=0
            )
            signal_elements = self._signal_elements
        finally:
            self._param_memo, self._bond_memo, self._key_memo = {}, {}, {}
            self._port_memo = {}
            self._signal_elements = []
        flat = connect(self.name, elements, bonds_raw, outputs, symbolic)
        flat.set_name_keys(keys)
        self._flatten_signals(flat, scope, symbolic, signal_elements)
        return flat

    def _flatten_signals(
        self,
        flat: FlatGraph,
        scope: dict[str, Any],
        symbolic: bool,
        signal_elements: list[FlatElement],
    ) -> None:
        """State symbols, inputs, initial values, gains and output expressions of ``flat``.

        ``signal_elements`` are the elements with a parameter that may be a state
        function (the others hold only numbers and input markers).
        """
        states: dict[str, tuple[str, str]] = {}
        for sym, (el, port) in self._states.items():
            if el not in flat.elements or flat.elements[el].kind not in ("C", "I", "CF", "IF"):
                raise ModelError(f"state symbol {sym!r}: {el!r} is not a storage element")
            fe = flat.elements[el]
            if port is None:
                if len(fe.ports) != 1:
                    raise ModelError(f"state symbol {sym!r}: name a port of field {el!r}")
                port = fe.ports[0]
            states[sym] = (el, port)
        flat.state_symbols = states
        flat.declared_inputs = list(self._inputs)
        flat.initial = dict(self._initial)
        flat.gains = dict(self._all_gains)
        exprs = {}
        if self._output_exprs and not symbolic:
            signals = list(flat.outputs) + sorted(flat.detectors)
            for name, text in self._output_exprs.items():
                exprs[name] = StateFunction(
                    text,
                    _numbers(scope),
                    states=states,
                    inputs=self._inputs,
                    signals=signals,
                    where=f"output {name!r}",
                )
        flat.output_exprs = exprs
        for el in signal_elements:
            for v in el.params.values():
                if isinstance(v, StateFunction):
                    unknown = [n for n in v.states if n not in states]
                    if unknown:  # pragma: no cover - checked when the function is made
                        raise ModelError(f"{v.where}: unknown state symbol(s) {unknown}")
                    v.states = {n: states[n] for n in v.states}
                    v.operating_point = _operating_point(v, states, self._initial, flat)

    def _flatten_into(
        self,
        cont: _Container,
        prefix: str,
        kprefix: str,
        scope: dict[str, Any],
        elements: dict[str, FlatElement],
        keys: list[str],
        bonds_raw: list,
        outputs: dict,
        symbolic: bool,
        depth: int,
    ) -> None:
        """Expand ``cont`` with names ``prefix + name`` (natural sort keys ``kprefix + ...``)."""
        if depth > 50:
            raise ModelError(
                f"capsules nested more than 50 deep at {prefix!r} (recursive capsule?)"
            )
        self._flatten_elements(cont, prefix, kprefix, scope, elements, keys, symbolic, depth)
        for iname, inst in cont._instances.items():
            cap = inst.capsule
            sub: dict[str, Any] = dict(scope)
            for k, v in cap.params.items():
                val = inst.params.get(k, v)
                if type(val) is float and math.isfinite(val):  # the common case, no message
                    sub[k] = val
                    continue
                src_scope = scope if k in inst.params else sub
                sub[k] = resolve_value(
                    val, src_scope, f"capsule {prefix + iname!r} parameter {k!r}", symbolic
                )
            self._flatten_into(
                cap,
                prefix + iname + ".",
                kprefix + natural_key(iname) + ".",
                sub,
                elements,
                keys,
                bonds_raw,
                outputs,
                symbolic,
                depth + 1,
            )
        self._flatten_bonds(cont, prefix, elements, bonds_raw)
        for oname, (el, var) in cont._outputs.items():
            outputs[prefix + oname] = (prefix + el, var)
        for oname, gain in cont._gains.items():
            self._all_gains[prefix + oname] = gain

    def _flatten_elements(
        self,
        cont: _Container,
        prefix: str,
        kprefix: str,
        scope: dict[str, Any],
        elements: dict[str, FlatElement],
        keys: list[str],
        symbolic: bool,
        depth: int,
    ) -> None:
        """The flat elements of ``cont`` itself, with resolved parameter values."""
        # the resolved values of a capsule's elements depend only on the capsule and its
        # scope: copies in a chain with the same scope resolve them once
        memo_key = self._memo_key(cont, scope, symbolic, depth)
        memo = self._param_memo.get(memo_key) if memo_key is not None else None
        tmpl = self._key_memo.get(id(cont))
        if tmpl is None:  # name, definition, natural key of each element of cont
            tmpl = self._key_memo[id(cont)] = [
                (name, ed, natural_key(name)) for name, ed in cont._elements.items()
            ]
        if memo is not None:  # a copy of a capsule already expanded in the same scope
            for (name, ed, lkey), params in zip(tmpl, memo, strict=True):
                full = prefix + name
                if full in elements:
                    raise ModelError(f"duplicate element name {full!r} after expanding capsules")
                elements[full] = FlatElement(full, ed.kind, dict(params), list(ed.port_names))
                keys.append(kprefix + lkey)
            return
        resolved = []
        for name, ed, lkey in tmpl:
            full = prefix + name
            params = {
                k: self._element_value(ed.kind, k, v, scope, full, symbolic)
                for k, v in ed.params.items()
            }
            resolved.append(params)
            if full in elements:
                raise ModelError(f"duplicate element name {full!r} after expanding capsules")
            el = elements[full] = FlatElement(full, ed.kind, params, list(ed.port_names))
            keys.append(kprefix + lkey)
            if not _plain_values(params):
                self._signal_elements.append(el)
        if memo_key is not None and all(map(_plain_values, resolved)):
            self._param_memo[memo_key] = [dict(p) for p in resolved]

    def _flatten_bonds(
        self, cont: _Container, prefix: str, elements: dict[str, FlatElement], bonds_raw: list
    ) -> None:
        """The bonds of ``cont`` between flat element ports, with the end elements.

        A capsule's bond ends resolve to the same names under every prefix: they are
        resolved (and checked, with messages naming the instance) for its first copy.
        The end elements are looked up here, just after they were made, while the
        lookups still hit the cache (:func:`~flexlink.bondgraph.flat.connect` would
        look 500,000 names up cold in a large chain).
        """
        rel = self._bond_memo.get(id(cont))
        if rel is None:
            rel = []
            n = len(prefix)
            for a, b in cont._bonds:
                (ta, pa), (tb, pb) = (
                    self._resolve_end(cont, prefix, a),
                    self._resolve_end(cont, prefix, b),
                )
                rel.append((ta[n:], pa, tb[n:], pb))
            self._bond_memo[id(cont)] = rel
        owner = cont.name
        get = elements.get
        for ta, pa, tb, pb in rel:
            t, h = prefix + ta, prefix + tb
            bonds_raw.append(((t, pa), (h, pb), owner, get(t), get(h)))

    def _memo_key(self, cont: Any, scope: dict[str, Any], symbolic: bool, depth: int) -> Any:
        """The key under which ``cont``'s resolved element values are memoised, or None."""
        if symbolic or depth == 0 or not cont._elements:
            return None
        try:
            key = (id(cont), tuple(scope.items()))
            hash(key)
        except TypeError:  # a matrix-valued parameter: resolve each copy
            return None
        return key

    def _element_value(
        self, kind: str, key: str, v: Any, scope: dict[str, Any], full: str, symbolic: bool
    ) -> Any:
        """A parameter value; an expression of states, inputs or ``t`` in a modulus or a
        controlled source becomes a :class:`~flexlink.bondgraph.signals.StateFunction`."""
        where = f"element {full!r} parameter {key!r}"
        if (
            isinstance(v, str)
            and not symbolic
            and (kind, key) in _SIGNAL_PARAMS
            and (self._states or self._inputs or "t" in v)
        ):
            from .expr import parse_expression

            e = parse_expression(v)
            dynamic = set(self._states) | set(self._inputs) | {"t"}
            if e.names & dynamic:
                return StateFunction(
                    e, _numbers(scope), states=self._states, inputs=self._inputs, where=where
                )
        return resolve_value(v, scope, where, symbolic)

    def _resolve_end(self, cont: _Container, prefix: str, ref: str) -> tuple[str, str | None]:
        name, port = _split_ref(ref)
        if name in cont._instances:
            cap = cont._instances[name].capsule
            memo = getattr(self, "_port_memo", None)
            hit = memo.get((id(cap), port)) if memo is not None else None
            if hit is not None:  # the port resolved before (in another copy)
                return prefix + name + "." + hit[0], hit[1]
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
            inner = prefix + name + "."
            end = self._resolve_end(cap, inner, cap._exposed[port])
            if memo is not None:
                memo[(id(cap), port)] = (end[0][len(inner) :], end[1])
            return end
        return prefix + name, port

    # -- equations --------------------------------------------------------------
    def causality(self) -> Causality:
        """Assign causality (SCAP); return the :class:`~flexlink.bondgraph.causality.Causality`."""

        return assign_causality(self.flatten())

    def linearize(self, *, outputs: Mapping[str, tuple[str, str]] | None = None) -> Any:
        """Linear state-space model through the numeric (sparse) path."""
        return linearize(self, outputs=outputs)

    def symbolic(self) -> Any:
        """Symbolic state equations (SymPy), parameters as symbols."""
        return symbolic_equations(self)

    def element_diagnostics(self) -> list[Any]:
        """Non-physical parameters: zero or negative R, C, I (and field matrices)."""
        return element_diagnostics(self.flatten())
