"""Causality assignment: the sequential causality assignment procedure (SCAP).

Order of assignment, each step propagated through junctions, transformers and
gyrators before the next:

1. sources (fixed causality), in name order;
2. storage ports (C, I and the ports of C- and I-fields, port by port), in name
   order, each given its preferred *integral* causality; if that contradicts the
   constraints it gets derivative causality;
3. R ports (and R-field ports), resistance causality where free;
4. any bond still free (junction-to-junction loops).

Element and port order comes from sorted names, never from the order in which
bonds were added, so causality does not depend on how the graph was written.
A causal conflict (two flow sources on one 1-junction, two effort sources on one
0-junction, an over- or under-determined junction) raises
:class:`~flexlink.errors.CausalityError` naming the elements.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import CausalityError
from .flat import FlatGraph, no_gc

__all__ = ["Causality", "assign_causality"]

_FREE, _TAIL, _HEAD = 0, 1, 2
_CONSTRAINED = frozenset(("0", "1", "TF", "MTF", "GY", "MGY", "Se", "MSe", "Sf", "MSf"))


class _Conflict(Exception):
    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


@dataclass
class Causality:
    """The causal assignment of a flattened graph.

    Attributes
    ----------
    graph : FlatGraph
    effort_by : ndarray of int8
        Per bond: 1 if the tail element sets the effort, 2 if the head does.
    integral, derivative : list of (element, port)
        Storage ports in integral and in derivative causality.
    """

    graph: FlatGraph
    effort_by: np.ndarray
    integral: list[tuple[str, str]] = field(default_factory=list)
    derivative: list[tuple[str, str]] = field(default_factory=list)

    def sets_effort(self, element: str, port: str) -> bool:
        """Whether ``element`` imposes the effort on the bond at ``port``."""
        by_list = self.__dict__.get("_by")
        if by_list is None or len(by_list) != len(self.effort_by):
            by_list = self.__dict__["_by"] = self.effort_by.tolist()  # fast to index
        b = self.graph.bonds[self.graph.elements[element].bonds[port]]
        by = by_list[b.index]
        return (by == _TAIL and b.tail == (element, port)) or (
            by == _HEAD and b.head == (element, port)
        )

    def table(self) -> list[dict[str, str]]:
        """One row per bond: tail, head, and which end sets the effort."""
        rows = []
        for b in self.graph.bonds:
            t = (
                f"{b.tail[0]}:{b.tail[1]}"
                if b.tail[1] and not b.tail[1].startswith("#")
                else b.tail[0]
            )
            h = (
                f"{b.head[0]}:{b.head[1]}"
                if b.head[1] and not b.head[1].startswith("#")
                else b.head[0]
            )
            setter = t if self.effort_by[b.index] == _TAIL else h
            rows.append({"bond": str(b.index), "from": t, "to": h, "effort_set_by": setter})
        return rows

    def storage_table(self) -> list[dict[str, str]]:
        rows = []
        integral = set(self.integral)
        for el, port in sorted(self.integral + self.derivative):
            kind = "integral" if (el, port) in integral else "derivative"
            rows.append({"element": el, "port": port, "causality": kind})
        return rows


def _zero_resistance(el: object, i: int) -> bool:
    """Whether port ``i`` of an R or R-field has a zero diagonal resistance."""
    p = el.params  # type: ignore[attr-defined]
    if "law" in p:
        return False
    try:
        if el.kind == "R":  # type: ignore[attr-defined]
            return float(p["R"]) == 0.0
        return float(np.asarray(p["R"], float)[i, i]) == 0.0
    except (TypeError, ValueError):  # symbolic values
        return False


def _label(g: FlatGraph, b: int, end: str) -> str:
    bond = g.bonds[b]
    el, port = bond.tail if end == "t" else bond.head
    if port and not port.startswith("#"):
        return f"{el}:{port}"
    return el


def assign_causality(g: FlatGraph) -> Causality:
    """Run SCAP on ``g`` and return the :class:`Causality`."""
    with no_gc():
        return _assign(g)


def _assign(g: FlatGraph) -> Causality:
    nb = len(g.bonds)
    cause = bytearray(nb)  # _FREE / _TAIL / _HEAD per bond (a bytearray: fast to index)
    els = g.elements
    bonds = g.bonds
    tails = [bd.tail for bd in bonds]
    kinds = {n: el.kind for n, el in els.items()}
    # only junctions, two-ports and sources constrain causality: only they are queued
    tail_el = [t[0] if kinds[t[0]] in _CONSTRAINED else None for t in tails]
    head_el = [bd.head[0] if kinds[bd.head[0]] in _CONSTRAINED else None for bd in bonds]
    # per element: (port, bond, whether the element is the bond's tail), in bond order
    ends = {
        n: [(p, b, tails[b] == (n, p)) for p, b in el.bonds.items()]
        for n, el in els.items()
        if el.kind in _CONSTRAINED
    }
    log: list[int] = []
    queue: list[str] = []

    def is_setter(b: int, elem: str, port: str) -> bool | None:
        c = cause[b]
        if c == _FREE:
            return None
        if tails[b] == (elem, port):
            return c == _TAIL
        return c == _HEAD

    def assign_end(b: int, at_tail: bool, elem: str, sets: bool) -> None:
        want = _TAIL if (at_tail == sets) else _HEAD
        c = cause[b]
        if c != _FREE:
            if c != want:
                raise _Conflict(_explain(b, elem, sets))
            return
        cause[b] = want
        log.append(b)
        t, h = tail_el[b], head_el[b]
        if t is not None:
            queue.append(t)
        if h is not None:
            queue.append(h)

    def assign(b: int, elem: str, port: str, sets: bool) -> None:
        assign_end(b, tails[b] == (elem, port), elem, sets)

    def _explain(b: int, elem: str, sets: bool) -> str:
        bond = bonds[b]
        other = bond.head[0] if bond.tail[0] == elem else bond.tail[0]
        for j in (other, elem):
            jk = els[j].kind
            if jk in ("0", "1"):
                # who imposes the junction's common variable
                imposers = [
                    others(j, bb)
                    for pp, bb in els[j].bonds.items()
                    if is_setter(bb, j, pp) is (jk == "1")
                ]
                who = sorted(set(imposers + [elem if j != elem else other]))
                what = "effort" if jk == "0" else "flow"
                return (
                    f"{jk}-junction {j!r}: {', '.join(repr(w) for w in who)} all impose the {what}"
                )
        return (
            f"{elem!r} cannot {'impose' if sets else 'accept'} the effort on bond "
            f"{_label(g, b, 't')} -> {_label(g, b, 'h')}: {other!r} already decides it"
        )

    def others(elem: str, b: int) -> str:
        bond = bonds[b]
        return _label(g, b, "h") if bond.tail[0] == elem else _label(g, b, "t")

    def check(elem: str) -> None:
        k = kinds[elem]
        if k == "0" or k == "1":
            one = k == "1"
            n_special = n_free = 0
            for _p, b, at in ends[elem]:
                c = cause[b]
                if c == _FREE:
                    n_free += 1
                elif ((c == _TAIL) == at) is one:
                    n_special += 1
            if n_special == 1 and not n_free:
                return  # settled (most calls): nothing to assign, nothing to report
            special = []
            free = []
            for end in ends[elem]:
                c = cause[end[1]]
                if c == _FREE:
                    free.append(end)
                elif ((c == _TAIL) if end[2] else (c == _HEAD)) is one:
                    special.append(end)
            # 0: junction must NOT set effort on exactly one bond; 1: must set on exactly one
            if len(special) > 1:
                names = ", ".join(repr(others(elem, b)) for _, b, _ in special)
                what = "impose the effort" if k == "0" else "impose the flow"
                raise _Conflict(f"{k}-junction {elem!r}: {names} all {what}")
            if len(special) == 1:
                for _p, b, at in free:
                    assign_end(b, at, elem, not one)
            elif len(free) == 1:
                _p, b, at = free[0]
                assign_end(b, at, elem, one)
            elif not free:
                what = "effort" if k == "0" else "flow"
                names = ", ".join(repr(others(elem, b)) for _, b, _ in ends[elem])
                raise _Conflict(f"{k}-junction {elem!r}: nothing imposes the {what} ({names})")
        elif k in ("TF", "MTF", "GY", "MGY"):
            el = els[elem]
            (p1, b1), (p2, b2) = (
                (el.ports[0], el.bonds[el.ports[0]]),
                (
                    el.ports[1],
                    el.bonds[el.ports[1]],
                ),
            )
            s1, s2 = is_setter(b1, elem, p1), is_setter(b2, elem, p2)
            same = k in ("GY", "MGY")
            if s1 is not None and s2 is None:
                assign(b2, elem, p2, s1 if same else not s1)
            elif s2 is not None and s1 is None:
                assign(b1, elem, p1, s2 if same else not s2)
            elif s1 is not None and s2 is not None and ((s1 == s2) != same):
                raise _Conflict(f"{k} {elem!r}: causality of its two ports is inconsistent")
        elif k in ("Se", "MSe"):
            p, b, at = ends[elem][0]
            assign_end(b, at, elem, True)
        elif k in ("Sf", "MSf"):
            p, b, at = ends[elem][0]
            assign_end(b, at, elem, False)

    def run() -> None:
        while queue:
            check(queue.pop())

    def attempt(b: int, elem: str, port: str, sets: bool) -> bool:
        mark = len(log)
        try:
            assign(b, elem, port, sets)
            run()
            return True
        except _Conflict:
            for bb in log[mark:]:
                cause[bb] = _FREE
            del log[mark:]
            queue.clear()
            return False

    names = g.names
    # 1. sources
    for name in names:
        if els[name].kind in ("Se", "Sf", "MSe", "MSf"):
            queue.append(name)
            try:
                run()
            except _Conflict as exc:
                raise CausalityError(f"causal conflict: {exc.message}") from exc
    # junction/TF/GY propagation of anything already forced
    try:
        queue.extend(n for n in names if els[n].kind in ("0", "1", "TF", "GY", "MTF", "MGY"))
        run()
    except _Conflict as exc:
        raise CausalityError(f"causal conflict: {exc.message}") from exc
    # 2. storage, preferred integral causality
    for name in names:
        el = els[name]
        if el.kind not in ("C", "I", "CF", "IF"):
            continue
        integral_sets = el.kind in ("C", "CF")  # C sets effort; I sets flow
        for port in el.ports:
            b = el.bonds[port]
            if cause[b] != _FREE:
                continue
            if not attempt(b, name, port, integral_sets) and not attempt(
                b, name, port, not integral_sets
            ):
                raise CausalityError(
                    f"causal conflict at storage port {name}:{port}: neither causality fits"
                )
    # 3. resistors: ports whose law cannot be inverted (zero resistance) first, since
    # they need resistance causality; then the others in name order
    r_ports = []
    for name in names:
        el = els[name]
        if el.kind not in ("R", "RF"):
            continue
        for i, port in enumerate(el.ports):
            r_ports.append((0 if _zero_resistance(el, i) else 1, len(r_ports), name, port))
    r_ports.sort()
    for _, _, name, port in r_ports:
        b = els[name].bonds[port]
        if cause[b] != _FREE:
            continue
        if not attempt(b, name, port, True) and not attempt(b, name, port, False):
            raise CausalityError(f"causal conflict at resistor port {name}:{port}")
    # 4. anything left (junction structure loops)
    for b in range(nb):
        if cause[b] != _FREE:
            continue
        el, port = bonds[b].tail
        if not attempt(b, el, port, True) and not attempt(b, el, port, False):
            raise CausalityError(
                f"causal conflict on bond {_label(g, b, 't')} -> {_label(g, b, 'h')}"
            )
    # final consistency check of every constrained element
    try:
        for name in names:
            if kinds[name] in _CONSTRAINED:
                check(name)
    except _Conflict as exc:
        raise CausalityError(f"causal conflict: {exc.message}") from exc

    result = Causality(g, np.frombuffer(bytes(cause), dtype=np.int8).copy())
    for name in names:
        el = els[name]
        if el.kind not in ("C", "I", "CF", "IF"):
            continue
        for port in el.ports:
            # the element is the bond's tail when its port's sign is -1
            sets = cause[el.bonds[port]] == (_TAIL if el.signs[port] < 0 else _HEAD)
            integral = sets if el.kind in ("C", "CF") else not sets
            (result.integral if integral else result.derivative).append((name, port))
    return result
