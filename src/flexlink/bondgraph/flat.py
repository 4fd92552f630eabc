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
from typing import Any, NoReturn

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


@dataclass(slots=True)
class Bond:
    """A bond from ``tail`` (element, port) to ``head``: power flows tail -> head."""

    index: int
    tail: tuple[str, str]
    head: tuple[str, str]


@dataclass(slots=True)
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
        return [el.name for el in self.in_order()]

    def in_order(self) -> list[FlatElement]:
        """The elements in the natural order of their names, computed once (a copy).

        Iterating these beats looking each name up: in a graph of 500,000 elements the
        lookups miss the cache about ten times slower than the iteration.
        """
        cached = self.__dict__.get("_in_order")
        if cached is None or len(cached) != len(self.elements):
            elements = list(self.elements.values())
            keys = self.__dict__.get("_name_keys")
            if keys is None or len(keys) != len(elements):
                keys = [natural_key(el.name) for el in elements]
            order = sorted(range(len(elements)), key=keys.__getitem__)
            cached = self.__dict__["_in_order"] = [elements[i] for i in order]
        return list(cached)

    def set_name_keys(self, keys: list[str]) -> None:
        """Give the :func:`natural_key` of every element name, in the order of
        :attr:`elements` (the builder composes them from its capsules' names instead of
        parsing each flat name)."""
        self.__dict__["_name_keys"] = keys

    @property
    def state_dependent(self) -> bool:
        """Whether an element or an output is an expression of states or inputs (nonlinear)."""
        if self.output_exprs or self.declared_inputs:
            return True
        return any(
            type(v) is not float and getattr(v, "state_dependent", False)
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

    On exit the objects made meanwhile are moved straight to the oldest generation
    (``gc.freeze()`` then ``gc.unfreeze()``, which also resets the young generation's
    count): otherwise the first allocation after ``gc.enable()`` would start a
    young-generation collection walking every one of them (about 1 s after the
    build of a 100,000-stage chain). Nothing is kept alive: the objects are
    collected by the next full collection as usual.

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
            gc.freeze()
            gc.unfreeze()
            gc.enable()


_DIGITS = re.compile(r"\d+")


def _digit_run(m: re.Match) -> str:
    digits = m.group().lstrip("0") or "0"
    return "\x00" + chr(len(digits)) + digits


def natural_key(name: str) -> str:
    """Sort key comparing digit runs numerically (``beam.9`` before ``beam.10``).

    A string whose plain order is that order: each digit run becomes ``NUL``, its
    length (without leading zeros) as one character, and its digits, so that a run
    sorts before any other character and a shorter number before a longer one. It
    orders like the tuple of text and integer parts for every name without a
    ``NUL`` character, and is compared about twice as fast.

    Examples
    --------
    >>> sorted(["b10", "b9", "a", "b9x", "b09"], key=natural_key)
    ['a', 'b9', 'b09', 'b9x', 'b10']
    """
    return _DIGITS.sub(_digit_run, name)


def is_number(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _frozen(arr: np.ndarray) -> bool:
    """Whether nothing can write to ``arr``: it and every array it views are read-only."""
    while isinstance(arr, np.ndarray):
        if arr.flags.writeable:
            return False
        arr = arr.base
    return arr is None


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
        if symbolic:
            return arr.tolist()
        return arr if arr is value and _frozen(arr) else arr.copy()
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


def _end_port(
    elements: dict[str, FlatElement], el: FlatElement | None, name: str, port: str | None,
    idx: int, raw_t: Any, raw_h: Any,
) -> str:  # fmt: skip
    """The port of bond ``idx`` at element ``el`` (``name``): a junction's new port
    ``#idx``, the named free port, or an element's single port. The common cases are
    checked without building messages; :func:`_bad_end` explains the others."""
    if el is None:
        _bad_end(elements, name, port, raw_t, raw_h)
    if el.kind in ("0", "1") and (port is None or port == ""):
        return f"#{idx}"
    if port is None and len(el.ports) == 1:
        port = el.ports[0]
    if port is None or port not in el.ports or port in el.bonds:
        _bad_end(elements, name, port, raw_t, raw_h)
    return port


def connect(
    name: str,
    elements: dict[str, FlatElement],
    bonds_raw: list,
    outputs: dict,
    symbolic: bool,
) -> FlatGraph:
    """The :class:`FlatGraph` of ``elements`` joined by ``bonds_raw``, every connection checked.

    ``bonds_raw`` holds ``((tail element, port or None), (head element, port or None),
    owner, tail FlatElement or None, head FlatElement or None)`` (the elements as
    looked up in ``elements``); a junction gets one new port (``#index``) per bond.
    """
    bonds: list[Bond] = []
    detectors: dict[str, str] = {}
    dets = {n for n, el in elements.items() if el.kind in ("De", "Df")}
    junction = ("0", "1")
    for raw_t, raw_h, _owner, tel, hel in bonds_raw:
        te, tp = raw_t
        he, hp = raw_h
        if (
            dets
            and (te in dets or he in dets)
            and _detector_bond(elements, detectors, raw_t, raw_h)
        ):
            continue
        idx = len(bonds)
        tp = _end_port(elements, tel, te, tp, idx, raw_t, raw_h)
        hp = _end_port(elements, hel, he, hp, idx, raw_t, raw_h)
        bonds.append(Bond(idx, (te, tp), (he, hp)))
        tel.bonds[tp] = idx
        tel.signs[tp] = -1
        hel.bonds[hp] = idx
        hel.signs[hp] = +1
    for el in elements.values():
        if el.kind in junction:
            if not el.bonds:
                raise ConnectionError_(f"junction {el.name!r} has no bonds (dangling)")
        elif el.kind in ("De", "Df"):
            if el.name not in detectors:
                raise ConnectionError_(f"detector {el.name!r} is not bonded to a junction")
        elif len(el.bonds) != len(el.ports):
            missing = [p for p in el.ports if p not in el.bonds]
            where = ", ".join(f"{el.name}:{p}" if p else el.name for p in missing)
            raise ConnectionError_(f"dangling port(s) {where} ({el.kind} is not bonded)")
    for oname, (el, _var) in outputs.items():
        if el not in elements:
            raise ModelError(f"output {oname!r} refers to unknown element {el!r}")
    return FlatGraph(name, elements, bonds, detectors, outputs, symbolic)


def _bond_text(raw_t: tuple, raw_h: tuple) -> str:
    (te, tp), (he, hp) = raw_t, raw_h
    return f"{te}{':' + tp if tp else ''} -> {he}{':' + hp if hp else ''}"


def _detector_bond(
    elements: dict[str, FlatElement], detectors: dict[str, str], raw_t: tuple, raw_h: tuple
) -> bool:
    """Attach a detector at one end of a bond to the junction at the other (no power).

    Returns False when neither end is a detector (an ordinary bond).
    """
    te, he = raw_t[0], raw_h[0]
    for det, other in ((te, he), (he, te)):
        if det in elements and elements[det].kind in ("De", "Df"):
            txt = _bond_text(raw_t, raw_h)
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
            return True
    return False


def _bad_end(
    elements: dict[str, FlatElement], elem: str, port: str | None, raw_t: tuple, raw_h: tuple
) -> NoReturn:
    """Raise the :class:`~flexlink.errors.ConnectionError_` of a bond end that does not fit."""
    bond_txt = _bond_text(raw_t, raw_h)
    if elem not in elements:
        raise ConnectionError_(f"bond {bond_txt}: unknown element {elem!r}")
    el = elements[elem]
    if el.kind in ("0", "1"):
        raise ConnectionError_(
            f"bond {bond_txt}: junction {elem!r} has no named ports (got {port!r})"
        )
    if port is None:
        free = [p for p in el.ports if p not in el.bonds]
        if not free:
            raise ConnectionError_(f"bond {bond_txt}: every port of {elem!r} is already bonded")
        raise ConnectionError_(
            f"bond {bond_txt}: element {elem!r} ({el.kind}) has several ports "
            f"({', '.join(el.ports)}): name one as '{elem}:PORT'"
        )
    if port not in el.ports:
        raise ConnectionError_(
            f"bond {bond_txt}: element {elem!r} ({el.kind}) has no port {port!r}; "
            f"ports: {', '.join(p or '(single)' for p in el.ports)}"
        )
    where = f"{elem}:{port}" if port else elem
    raise ConnectionError_(f"port {where!r} is bonded twice (bond {bond_txt})")


def merge_groups(
    flat: FlatGraph, integ: list[tuple[str, str]], elements: list[FlatElement] | None = None
) -> tuple[dict[int, int], list[int], dict[int, float]]:
    """Group integral storage ports that integrate the same variable.

    C ports on one 1-junction (same flow) and I ports on one 0-junction (same
    effort) are merged; directly bonded junctions of the same kind act as one
    junction (common flow across 1-1 bonds, common effort across 0-0 bonds).
    Returns the group of each port, the representative port of each group and the
    sign relating each port's state to its representative's. ``elements``, when
    given, are the ports' elements (saves looking each name up).
    """
    els = flat.elements
    bonds = flat.bonds
    if elements is None:
        elements = [els[name] for name, _ in integ]
    # the kind of junction on each bond, if any: a storage port's bond has at most
    # one, at its far end
    on_junction = bytearray(len(bonds))
    for el in els.values():
        if el.kind == "1" or el.kind == "0":
            mark = 1 if el.kind == "1" else 2
            for b in el.bonds.values():
                on_junction[b] = mark
    candidates = []  # ports on a 1-junction (C) or a 0-junction (I): merge candidates
    for a, ((name, port), el) in enumerate(zip(integ, elements, strict=True)):
        b = el.bonds[port]
        j = on_junction[b]
        if (j == 1 and el.kind in ("C", "CF")) or (j == 2 and el.kind in ("I", "IF")):
            bond = bonds[b]
            candidates.append((a, bond.head[0] if bond.tail[0] == name else bond.tail[0]))
    n = len(integ)
    if not candidates:  # nothing to merge: one group per port
        return (
            dict(zip(range(n), range(n), strict=True)),
            list(range(n)),
            dict.fromkeys(range(n), 1.0),
        )
    jroot = junction_classes(flat)
    key_of = {
        a: ("C" if els[integ[a][0]].kind in ("C", "CF") else "I", jroot[other])
        for a, other in candidates
    }
    group_of: dict[int, int] = {}
    reps: list[int] = []
    usign: dict[int, float] = {}
    key_to_group: dict[tuple[str, str], int] = {}
    for a, p in enumerate(integ):
        key = key_of.get(a)
        if key is not None and key in key_to_group:
            g = key_to_group[key]
            group_of[a] = g
            r = reps[g]
            el = els[p[0]]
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
