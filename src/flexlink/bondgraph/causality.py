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
from .flat import FlatElement, FlatGraph, no_gc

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


class _Scap:
    """The state of one SCAP run: per-bond causality, the queue and the undo log.

    Only junctions, two-ports and sources constrain causality, so only they are
    queued and checked, by their index in name order. A junction end is stored as
    ``(bond, special)``: ``special`` is the causality value with which the bond
    imposes the junction's common variable (the flow of a 1-junction, the effort of
    a 0-junction), so checking a junction is counting, per end, a free bond or that
    value.
    """

    def __init__(self, g: FlatGraph, ordered: list[FlatElement]):
        bonds = g.bonds
        nb = len(bonds)
        self.g = g
        self.cause = bytearray(nb)  # _FREE / _TAIL / _HEAD per bond
        self.tails = tails = [bd.tail for bd in bonds]
        self.cons = cons = [el for el in ordered if el.kind in _CONSTRAINED]
        self.names = [el.name for el in cons]
        # the constrained element at each bond's tail and head (-1: none)
        self.tail_c = tail_c = [-1] * nb
        self.head_c = head_c = [-1] * nb
        # per constrained element: its junction ends [(bond, special)] in bond order
        # (None for a two-port or a source)
        self.jends: list[list[tuple[int, int]] | None] = [None] * len(cons)
        self.jone: list[bool] = [False] * len(cons)
        for i, el in enumerate(cons):
            n = el.name
            for p, b in el.bonds.items():
                if tails[b] == (n, p):
                    tail_c[b] = i
                else:
                    head_c[b] = i
            if el.kind == "1" or el.kind == "0":
                one = self.jone[i] = el.kind == "1"
                at, away = (_TAIL, _HEAD) if one else (_HEAD, _TAIL)
                self.jends[i] = [
                    (b, at if tails[b] == (n, p) else away) for p, b in el.bonds.items()
                ]
        for b, bd in enumerate(bonds):  # an element bonded to itself is at both ends
            if bd.tail[0] == bd.head[0] and tail_c[b] >= 0:
                head_c[b] = tail_c[b]
        self.log: list[int] = []
        self.queue: list[int] = []

    # -- assigning -------------------------------------------------------------
    def is_setter(self, b: int, elem: str, port: str) -> bool | None:
        c = self.cause[b]
        if c == _FREE:
            return None
        if self.tails[b] == (elem, port):
            return c == _TAIL
        return c == _HEAD

    def set(self, b: int, want: int) -> None:
        """Give the free bond ``b`` the causality ``want``; queue its constrained ends."""
        self.cause[b] = want
        self.log.append(b)
        t, h = self.tail_c[b], self.head_c[b]
        if t >= 0:
            self.queue.append(t)
        if h >= 0:
            self.queue.append(h)

    def assign_end(self, b: int, at_tail: bool, elem: str, sets: bool) -> None:
        want = _TAIL if (at_tail == sets) else _HEAD
        c = self.cause[b]
        if c != _FREE:
            if c != want:
                raise _Conflict(self.explain(b, elem, sets))
            return
        self.set(b, want)

    def assign(self, b: int, elem: str, port: str, sets: bool) -> None:
        self.assign_end(b, self.tails[b] == (elem, port), elem, sets)

    def run(self) -> None:
        queue, check = self.queue, self.check
        while queue:
            check(queue.pop())

    def attempt(self, b: int, elem: str, port: str, sets: bool) -> bool:
        """Assign and propagate; on a conflict undo everything and return False."""
        log = self.log
        mark = len(log)
        try:
            self.assign(b, elem, port, sets)
            self.run()
            return True
        except _Conflict:
            cause = self.cause
            for bb in log[mark:]:
                cause[bb] = _FREE
            del log[mark:]
            self.queue.clear()
            return False

    # -- checking --------------------------------------------------------------
    def check(self, i: int) -> None:
        """Check constrained element ``i``: propagate what it forces, or raise a conflict."""
        ends = self.jends[i]
        if ends is None:
            self.check_other(i)
            return
        cause = self.cause
        n_special = n_free = 0
        for b, sp in ends:
            c = cause[b]
            if c == _FREE:
                n_free += 1
            elif c == sp:
                n_special += 1
        if n_special == 1:
            if n_free:  # every other bond takes the junction's common variable
                log, queue, tail_c, head_c = self.log, self.queue, self.tail_c, self.head_c
                for b, sp in ends:
                    if cause[b] == _FREE:  # self.set(b, _TAIL + _HEAD - sp), inlined
                        cause[b] = _TAIL + _HEAD - sp
                        log.append(b)
                        t, h = tail_c[b], head_c[b]
                        if t >= 0:
                            queue.append(t)
                        if h >= 0:
                            queue.append(h)
            return
        if n_special == 0:
            if n_free == 1:  # the last free bond must impose it
                for b, sp in ends:
                    if cause[b] == _FREE:
                        self.set(b, sp)
                        return
            if n_free:
                return
        self.junction_conflict(i, n_special)

    def junction_conflict(self, i: int, n_special: int) -> None:
        elem, ends, cause = self.names[i], self.jends[i] or [], self.cause
        k = "1" if self.jone[i] else "0"
        if n_special == 0:
            what = "effort" if k == "0" else "flow"
            names = ", ".join(repr(self.others(elem, b)) for b, _ in ends)
            raise _Conflict(f"{k}-junction {elem!r}: nothing imposes the {what} ({names})")
        names = ", ".join(repr(self.others(elem, b)) for b, sp in ends if cause[b] == sp)
        what = "impose the effort" if k == "0" else "impose the flow"
        raise _Conflict(f"{k}-junction {elem!r}: {names} all {what}")

    def may_act(self, i: int) -> bool:
        """Whether checking ``i`` before any of its bonds is assigned could do anything
        (a junction with one bond only: that bond imposes its variable)."""
        ends = self.jends[i]
        return ends is not None and len(ends) == 1

    def check_other(self, i: int) -> None:
        """Check a two-port or a source."""
        el = self.cons[i]
        elem = el.name
        k = el.kind
        if k in ("TF", "MTF", "GY", "MGY"):
            p1, p2 = el.ports[0], el.ports[1]
            b1, b2 = el.bonds[p1], el.bonds[p2]
            s1, s2 = self.is_setter(b1, elem, p1), self.is_setter(b2, elem, p2)
            same = k in ("GY", "MGY")
            if s1 is not None and s2 is None:
                self.assign(b2, elem, p2, s1 if same else not s1)
            elif s2 is not None and s1 is None:
                self.assign(b1, elem, p1, s2 if same else not s2)
            elif s1 is not None and s2 is not None and ((s1 == s2) != same):
                raise _Conflict(f"{k} {elem!r}: causality of its two ports is inconsistent")
        elif k in ("Se", "MSe", "Sf", "MSf"):
            p, b = next(iter(el.bonds.items()))
            self.assign_end(b, self.tails[b] == (elem, p), elem, k in ("Se", "MSe"))

    # -- messages --------------------------------------------------------------
    def others(self, elem: str, b: int) -> str:
        bond = self.g.bonds[b]
        return _label(self.g, b, "h") if bond.tail[0] == elem else _label(self.g, b, "t")

    def explain(self, b: int, elem: str, sets: bool) -> str:
        els = self.g.elements
        bond = self.g.bonds[b]
        other = bond.head[0] if bond.tail[0] == elem else bond.tail[0]
        for j in (other, elem):
            jk = els[j].kind
            if jk in ("0", "1"):
                # who imposes the junction's common variable
                imposers = [
                    self.others(j, bb)
                    for pp, bb in els[j].bonds.items()
                    if self.is_setter(bb, j, pp) is (jk == "1")
                ]
                who = sorted(set(imposers + [elem if j != elem else other]))
                what = "effort" if jk == "0" else "flow"
                return (
                    f"{jk}-junction {j!r}: {', '.join(repr(w) for w in who)} all impose the {what}"
                )
        return (
            f"{elem!r} cannot {'impose' if sets else 'accept'} the effort on bond "
            f"{_label(self.g, b, 't')} -> {_label(self.g, b, 'h')}: {other!r} already decides it"
        )

    def junctions_settled(self) -> bool:
        """Whether every junction has exactly one bond imposing its common variable.

        Counted on arrays over the bonds' ends. A junction bonded to itself (one port,
        both ends) is left to the element-by-element check (returns False).
        """
        nc = len(self.cons)
        if nc == 0:
            return True
        is_j = np.array([e is not None for e in self.jends] + [False])  # [-1]: no element
        one = np.array(self.jone + [False])
        tc = np.asarray(self.tail_c, dtype=np.int64)
        hc = np.asarray(self.head_c, dtype=np.int64)
        if np.any((tc >= 0) & (tc == hc)):
            return False
        cause = np.frombuffer(self.cause, dtype=np.uint8)
        count = np.zeros(nc + 1, dtype=np.int64)
        for ends, at_tail in ((tc, True), (hc, False)):
            on = is_j[ends]
            j, c = ends[on], cause[on]
            # a bond imposes a 1-junction's flow when the junction sets its effort
            special = np.where(one[j] == at_tail, _TAIL, _HEAD)
            count += np.bincount(j, weights=c == special, minlength=nc + 1).astype(np.int64)
        return bool(np.all(count[:nc][is_j[:nc]] == 1) and not np.any(cause == _FREE))


def _raise_conflicts(scap: _Scap, elems: list[int]) -> None:
    """Propagate from the constrained elements ``elems``; a conflict is a
    :class:`CausalityError`."""
    try:
        scap.queue.extend(elems)
        scap.run()
    except _Conflict as exc:
        raise CausalityError(f"causal conflict: {exc.message}") from exc


def _assign(g: FlatGraph) -> Causality:
    ordered = g.in_order()
    els = g.elements
    scap = _Scap(g, ordered)
    cause = scap.cause
    storage = [el for el in ordered if el.kind in ("C", "I", "CF", "IF")]
    # 1. sources, one by one; then junction/TF/GY propagation of anything already
    # forced (an element none of whose bonds is assigned has nothing to propagate)
    for i, el in enumerate(scap.cons):
        if el.kind in ("Se", "Sf", "MSe", "MSf"):
            _raise_conflicts(scap, [i])
    touched = {scap.tail_c[b] for b in scap.log} | {scap.head_c[b] for b in scap.log}
    _raise_conflicts(
        scap,
        [
            i
            for i, el in enumerate(scap.cons)
            if el.kind in ("0", "1", "TF", "GY", "MTF", "MGY") and (i in touched or scap.may_act(i))
        ],
    )
    # 2. storage, preferred integral causality
    for el in storage:
        name = el.name
        integral_sets = el.kind in ("C", "CF")  # C sets effort; I sets flow
        for port in el.ports:
            b = el.bonds[port]
            if cause[b] != _FREE:
                continue
            if not scap.attempt(b, name, port, integral_sets) and not scap.attempt(
                b, name, port, not integral_sets
            ):
                raise CausalityError(
                    f"causal conflict at storage port {name}:{port}: neither causality fits"
                )
    # 3. resistors: ports whose law cannot be inverted (zero resistance) first, since
    # they need resistance causality; then the others in name order
    zero_r, other_r = [], []
    for el in ordered:
        if el.kind == "R" or el.kind == "RF":
            for i, port in enumerate(el.ports):
                (zero_r if _zero_resistance(el, i) else other_r).append((el.name, port))
    for name, port in zero_r + other_r:
        b = els[name].bonds[port]
        if cause[b] != _FREE:
            continue
        if not scap.attempt(b, name, port, True) and not scap.attempt(b, name, port, False):
            raise CausalityError(f"causal conflict at resistor port {name}:{port}")
    # 4. anything left (junction structure loops)
    b = cause.find(_FREE)
    while b >= 0:
        elem, port = g.bonds[b].tail
        if not scap.attempt(b, elem, port, True) and not scap.attempt(b, elem, port, False):
            raise CausalityError(
                f"causal conflict on bond {_label(g, b, 't')} -> {_label(g, b, 'h')}"
            )
        b = cause.find(_FREE, b + 1)
    # final consistency check of every constrained element (the junctions at once:
    # element by element, in name order, only to name a conflict)
    nc = len(scap.cons)
    if scap.junctions_settled():
        _raise_conflicts(scap, [i for i in reversed(range(nc)) if scap.jends[i] is None])
    else:
        for i in range(nc):
            _raise_conflicts(scap, [i])
    return _result(g, storage, cause)


def _result(g: FlatGraph, storage: list[FlatElement], cause: bytearray) -> Causality:
    result = Causality(g, np.frombuffer(bytes(cause), dtype=np.int8).copy())
    integral, derivative = result.integral, result.derivative
    for el in storage:
        capacitive = el.kind in ("C", "CF")
        for port in el.ports:
            # the element is the bond's tail when its port's sign is -1
            sets = cause[el.bonds[port]] == (_TAIL if el.signs[port] < 0 else _HEAD)
            (integral if sets == capacitive else derivative).append((el.name, port))
    return result
