"""The flattened bond graph: every capsule expanded, every value resolved.

:class:`FlatGraph` is what causality assignment and every equation path work on;
:func:`connect` turns the flattened elements and raw bonds into it, checking the
connections (unknown elements, dangling or doubly bonded ports, detectors).
:func:`resolve_value` resolves a parameter value (number, expression, matrix,
input marker, callable) in a scope of parameters.

This module imports nothing else of the engine but the element kinds, so the
builder (:mod:`~flexlink.bondgraph.graph`) sits on top of the equation paths and
no import runs in a circle.

Examples
--------
>>> natural_key("beam.10") > natural_key("beam.9")
True
"""

from __future__ import annotations

import gc
import math
import re
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConnectionError_, ModelError, ParameterError
from .elements import Input

__all__ = [
    "Bond",
    "FlatElement",
    "FlatGraph",
    "natural_key",
    "resolve_value",
    "connect",
    "is_number",
    "merge_groups",
    "junction_classes",
    "no_gc",
]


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
    state_symbols: dict[str, tuple[str, str]] = field(default_factory=dict)
    declared_inputs: list[str] = field(default_factory=list)
    initial: dict[str, float] = field(default_factory=dict)  # state symbol or name -> value
    gains: dict[str, float] = field(default_factory=dict)  # output -> gain
    output_exprs: dict[str, Any] = field(default_factory=dict)  # output -> StateFunction

    @property
    def names(self) -> list[str]:
        """Element names in natural order (``beam.9`` before ``beam.10``), computed once."""
        cached = self.__dict__.get("_names")
        if cached is None or len(cached) != len(self.elements):
            cached = sorted(self.elements, key=natural_key)
            self.__dict__["_names"] = cached
        return list(cached)

    @property
    def state_dependent(self) -> bool:
        """Whether an element or an output is an expression of states or inputs (nonlinear)."""
        if self.output_exprs or self.declared_inputs:
            return True
        return any(
            getattr(v, "state_dependent", False)
            for el in self.elements.values()
            for v in el.params.values()
        )

    def other_end(self, bond: Bond, element: str) -> tuple[str, str]:
        return bond.head if bond.tail[0] == element else bond.tail


@contextmanager
def no_gc() -> Iterator[None]:
    """Pause Python's cyclic garbage collector while building a large graph.

    Flattening, causality and assembly create millions of small objects without
    reference cycles; each generation-2 collection walks all of them, which made a
    100,000-stage chain's build about 2.5 times slower. The collector's previous
    state is restored on exit (nesting is safe).

    Examples
    --------
    >>> with no_gc():
    ...     gc.isenabled()
    False
    >>> gc.isenabled()
    True
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


_DIGITS = re.compile(r"(\d+)")


def natural_key(name: str) -> tuple:
    """Sort key comparing digit runs numerically (``beam.9`` before ``beam.10``)."""
    parts: list = _DIGITS.split(name)  # digit runs at the odd positions
    parts[1::2] = map(int, parts[1::2])
    return tuple(parts)


def is_number(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def resolve_value(value: Any, scope: Mapping[str, Any], where: str, symbolic: bool) -> Any:
    """Resolve a parameter value: numbers, expressions, matrices, inputs, callables."""
    if isinstance(value, Input) or callable(value):
        return value
    if isinstance(value, bool):
        raise ParameterError(f"{where}: a boolean is not a valid value")
    if is_number(value):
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
            raise ParameterError(f"{where}: {exc}") from exc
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
                out.append([resolve_value(x, scope, where, symbolic) for x in r])
            else:
                out.append(resolve_value(r, scope, where, symbolic))
        if symbolic:
            return out
        return np.array(out, dtype=float)
    if symbolic:
        return value  # a SymPy expression
    raise ParameterError(f"{where}: unsupported value {value!r}")


def connect(
    name: str,
    elements: dict[str, FlatElement],
    bonds_raw: list,
    outputs: dict,
    symbolic: bool,
) -> FlatGraph:
    bonds: list[Bond] = []
    detectors: dict[str, str] = {}
    used: dict[tuple[str, str], int] = {}

    def port_of(elem: str, port: str | None, raw: tuple) -> tuple[str, str] | None:
        el = elements.get(elem)
        if el is not None:  # the common cases, checked without building messages
            if port is None and len(el.ports) == 1 and el.kind not in ("0", "1"):
                port = el.ports[0]
            if port is not None and port in el.ports and (elem, port) not in used:
                return elem, port
        if el is not None and el.kind in ("0", "1") and (port is None or port == ""):
            return None  # a new junction port
        (te, tp), (he, hp) = raw
        bond_txt = f"{te}{':' + tp if tp else ''} -> {he}{':' + hp if hp else ''}"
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

    dets = {n for n, el in elements.items() if el.kind in ("De", "Df")}
    for (te, tp), (he, hp), _owner in bonds_raw:
        raw = ((te, tp), (he, hp))
        # detectors attach to junctions without power
        for det, other in ((te, he), (he, te)) if (te in dets or he in dets) else ():
            txt = f"{te}{':' + tp if tp else ''} -> {he}{':' + hp if hp else ''}"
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
            t = port_of(te, tp, raw)
            h = port_of(he, hp, raw)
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


def merge_groups(
    flat: FlatGraph, integ: list[tuple[str, str]]
) -> tuple[dict[int, int], list[int], dict[int, float]]:
    """Group integral storage ports that integrate the same variable.

    C ports on one 1-junction (same flow) and I ports on one 0-junction (same
    effort) are merged; directly bonded junctions of the same kind act as one
    junction (common flow across 1-1 bonds, common effort across 0-0 bonds).
    Returns the group of each port, the representative port of each group and the
    sign relating each port's state to its representative's.
    """
    els = flat.elements
    jroot = junction_classes(flat)
    group_of: dict[int, int] = {}
    reps: list[int] = []
    usign: dict[int, float] = {}
    key_to_group: dict[tuple[str, str], int] = {}
    for a, p in enumerate(integ):
        el = els[p[0]]
        b = flat.bonds[el.bonds[p[1]]]
        other = flat.other_end(b, p[0])[0]
        okind = els[other].kind
        key = None
        if el.kind in ("C", "CF") and okind == "1":
            key = ("C", jroot[other])
        elif el.kind in ("I", "IF") and okind == "0":
            key = ("I", jroot[other])
        if key is not None and key in key_to_group:
            g = key_to_group[key]
            group_of[a] = g
            r = reps[g]
            if el.kind in ("C", "CF"):
                sr = els[integ[r][0]].signs[integ[r][1]]
                usign[a] = float(el.signs[p[1]] * sr)
            else:
                usign[a] = 1.0
        else:
            g = len(reps)
            reps.append(a)
            group_of[a] = g
            usign[a] = 1.0
            if key is not None:
                key_to_group[key] = g
    return group_of, reps, usign


def junction_classes(flat: FlatGraph) -> dict[str, str]:
    """Union-find of junctions joined directly to a junction of the same kind."""
    els = flat.elements
    same = [
        (b.tail[0], b.head[0])
        for b in flat.bonds
        if els[b.tail[0]].kind in ("0", "1") and els[b.tail[0]].kind == els[b.head[0]].kind
    ]
    parent = {n: n for n, el in els.items() if el.kind in ("0", "1")}
    if not same:  # no junction bonded to one of its kind: each is its own class
        return parent

    def find(x: str) -> str:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for t, h in same:
        rt, rh = find(t), find(h)
        if rt != rh:
            parent[max(rt, rh)] = min(rt, rh)
    return {n: find(n) for n in parent}
