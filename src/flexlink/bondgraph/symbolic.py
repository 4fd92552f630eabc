"""The symbolic path: state equations with SymPy, parameters as symbols.

This path is deliberately independent of the numeric one: instead of following
the causal computation order it writes every element's constitutive law and every
junction's balance as an acausal linear equation in all bond efforts and flows,
and lets SymPy solve the whole set for the bond variables in terms of the storage
energy variables, the inputs and (for storage in derivative causality) the
derivatives of their energy variables. Causality is only used to decide which
storage ports are independent. Reduction and merging follow the same rules as the
numeric path, so the two give the same ``A, B, C, D`` (tests check this).

Use it for small models (a few dozen bonds): it is exact and shows the
parameters, but SymPy's cost grows quickly with the size.

Examples
--------
>>> from flexlink.bondgraph import BondGraph, Input
>>> g = BondGraph("rc")
>>> g.param("R", 2.0); g.param("C", 0.5)
>>> for kind, name, kw in [("Se", "V", {"effort": Input("V")}), ("1", "j", {}),
...                        ("R", "R", {"R": "R"}), ("C", "C", {"C": "C"})]:
...     _ = g.add(kind, name, **kw)
>>> for a, b in [("V", "j"), ("j", "R"), ("j", "C")]:
...     _ = g.bond(a, b)
>>> sym = g.symbolic()
>>> sym.A, sym.B
(Matrix([[-1/(C*R)]]), Matrix([[1/R]]))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.linear import LinearModel
from ..errors import CausalityError, ModelError
from .causality import assign_causality
from .elements import Input
from .flat import merge_groups, natural_key
from .laws import LAWS, SOURCES, is_zero_source, state_name, sym_matrix

__all__ = ["SymbolicModel", "symbolic_equations"]


class _SymbolicContext:
    """The SymPy symbols a law's ``symbolic`` method writes its equations in."""

    def __init__(self, els, e, f, usym, zsym, dsym, pidx, integral):  # noqa: ANN001
        self._els, self._e, self._f, self._u = els, e, f, usym
        self._z, self._d, self._pidx = zsym, dsym, pidx
        self.integral = integral

    def var(self, v: int) -> Any:
        """Bond variable ``v`` (effort ``2 b``, flow ``2 b + 1``)."""
        return self._f[v // 2] if v % 2 else self._e[v // 2]

    def eff(self, el: Any, port: str) -> Any:
        return self._e[el.bonds[port]]

    def phi(self, el: Any, port: str) -> Any:
        return el.signs[port] * self._f[el.bonds[port]]

    def z(self, name: str, port: str) -> Any:
        return self._z[self._pidx[(name, port)]]

    def d(self, name: str, port: str) -> Any:
        return self._d[self._pidx[(name, port)]]

    def input_symbol(self, source: str) -> Any:
        return self._u.get(source, 0)


@dataclass
class SymbolicModel:
    """Symbolic state equations ``dx/dt = A x + B u``, ``y = C x + D u``.

    Attributes
    ----------
    A, B, C, D : sympy.Matrix
    states, inputs, outputs : list of str
    symbols : dict of str to sympy.Symbol
        The graph's parameters.
    values : dict of str to float
        The numeric values the graph gave its parameters.
    """

    A: Any
    B: Any
    C: Any
    D: Any
    states: list[str]
    inputs: list[str]
    outputs: list[str]
    symbols: dict[str, Any] = field(default_factory=dict)
    values: dict[str, float] = field(default_factory=dict)
    name: str = "model"

    def numeric(self, values: dict[str, float] | None = None) -> LinearModel:
        """Substitute parameter values (default: the graph's) and return a :class:`LinearModel`."""
        import sympy

        vals = dict(self.values)
        vals.update(values or {})
        subs = {self.symbols[k]: v for k, v in vals.items() if k in self.symbols}

        def num(M: Any) -> np.ndarray:
            if M.shape[0] == 0 or M.shape[1] == 0:
                return np.zeros(M.shape)
            return np.array(sympy.Matrix(M).subs(subs).evalf(), dtype=float)

        return LinearModel(
            num(self.A),
            num(self.B),
            num(self.C),
            num(self.D),
            states=self.states,
            inputs=self.inputs,
            outputs=self.outputs,
            name=self.name,
        )


def _sparse_solve(eqs: list[Any], unknowns: list[Any], name: str) -> dict[Any, Any]:
    """Solve linear equations for ``unknowns`` by sparse symbolic elimination.

    Each equation is kept as a dict ``{unknown: coefficient}`` plus a remainder in
    the other symbols. Pivots are chosen Markowitz-style (fewest fill-ins, numeric
    coefficients first), which keeps the chain-like systems of bond graphs sparse;
    SymPy's dense ``LUsolve`` on the same system is orders of magnitude slower.
    """
    import sympy

    uset = set(unknowns)
    rows: list[tuple[dict[Any, Any], Any]] = []
    for eq in eqs:
        eq = sympy.expand(eq)
        coeffs: dict[Any, Any] = {}
        rest = sympy.Integer(0)
        for term in sympy.Add.make_args(eq):
            sym = [x for x in term.free_symbols if x in uset]
            if not sym:
                rest += term
                continue
            if len(sym) > 1:
                raise ModelError(f"equations of {name!r} are not linear")
            x = sym[0]
            c = term / x
            if c.has(x):
                raise ModelError(f"equations of {name!r} are not linear")
            coeffs[x] = coeffs.get(x, 0) + c
        coeffs = {k: v for k, v in coeffs.items() if v != 0}
        rows.append((coeffs, rest))
    where: dict[Any, set[int]] = {x: set() for x in unknowns}
    for i, (c, _) in enumerate(rows):
        for x in c:
            where[x].add(i)
    alive = set(range(len(rows)))
    order: list[tuple[Any, dict[Any, Any], Any]] = []  # x = (-rest - sum c_y y) / c_x
    remaining = set(unknowns)
    while remaining:
        best = None
        for i in alive:
            c, _ = rows[i]
            for x in c:
                cost = (len(c) - 1) * (len(where[x]) - 1)
                key = (cost, 0 if c[x].is_number else 1)
                if best is None or key < best[0]:
                    best = (key, i, x)
            if best is not None and best[0] == (0, 0):
                break
        if best is None:
            raise CausalityError(
                f"the junction structure of {name!r} has no unique solution (singular)"
            )
        _, i, x = best
        c, rest = rows[i]
        cx = c[x]
        others = {y: v for y, v in c.items() if y != x}
        alive.discard(i)
        for y in c:
            where[y].discard(i)
        remaining.discard(x)
        order.append((x, {y: -v / cx for y, v in others.items()}, -rest / cx))
        for j in list(where[x]):
            cj, rj = rows[j]
            f_ = cj.pop(x)
            where[x].discard(j)
            for y, v in others.items():
                nv = sympy.cancel(cj.get(y, 0) - f_ * v / cx)
                if nv == 0:
                    if y in cj:
                        del cj[y]
                        where[y].discard(j)
                else:
                    cj[y] = nv
                    where[y].add(j)
            rows[j] = (cj, rj - f_ * rest / cx)
    for i in alive:
        c, rest = rows[i]
        if sympy.simplify(rest) != 0:
            raise CausalityError(f"the junction structure of {name!r} is inconsistent")
    value: dict[Any, Any] = {}
    for x, deps, const in reversed(order):
        value[x] = sympy.expand(const + sum(v * value[y] for y, v in deps.items()))
    return value


def symbolic_equations(graph: Any) -> SymbolicModel:
    """Symbolic state equations of a :class:`~flexlink.bondgraph.graph.BondGraph`."""
    import sympy

    if getattr(graph, "_states", None) or getattr(graph, "_inputs", None):
        raise ModelError(
            f"{graph.name!r}: the symbolic path is for linear graphs; this one has state "
            "symbols or declared inputs (use linearize() about an operating point)"
        )
    flat = graph.flatten(symbolic=True)
    caus = assign_causality(flat)
    els = flat.elements
    names = flat.names
    nb = len(flat.bonds)
    e = sympy.symbols(f"e0:{nb}") if nb else ()
    f = sympy.symbols(f"f0:{nb}") if nb else ()
    ports = [(n, p) for n in names if els[n].kind in ("C", "I", "CF", "IF") for p in els[n].ports]
    pidx = {p: i for i, p in enumerate(ports)}
    zsym = [sympy.Symbol(f"z_{i}") for i in range(len(ports))]
    dsym = [sympy.Symbol(f"d_{i}") for i in range(len(ports))]
    sources = [n for n in names if els[n].kind in SOURCES and not is_zero_source(els[n])]
    inputs = []
    for n in sources:
        v = els[n].params.get("effort", els[n].params.get("flow"))
        inputs.append(v.name if isinstance(v, Input) else n)
    usym = [sympy.Symbol(f"u_{i}") for i in range(len(sources))]
    integral = set(caus.integral)

    ctx = _SymbolicContext(
        els, e, f, {n: usym[i] for i, n in enumerate(sources)}, zsym, dsym, pidx, integral
    )
    eqs = []
    for n in names:
        eqs.extend(LAWS[els[n].kind].symbolic(els[n], ctx))
    unknowns = list(e) + list(f)
    value = _sparse_solve(eqs, unknowns, flat.name) if unknowns else {}

    integ = [p for p in ports if p in integral]
    dep = [p for p in ports if p not in integral]

    def read(p: tuple[str, str]) -> Any:
        el = els[p[0]]
        b = el.bonds[p[1]]
        if el.kind in ("C", "CF"):
            return el.signs[p[1]] * value[f[b]]
        return value[e[b]]

    zi = [zsym[pidx[p]] for p in integ]
    zd = [zsym[pidx[p]] for p in dep]
    dd = [dsym[pidx[p]] for p in dep]
    Pexpr = sympy.Matrix([read(p) for p in integ]) if integ else sympy.zeros(0, 1)
    subs_dep: dict[Any, Any] = {}
    if dep:
        cons = []
        for p in dep:
            el = els[p[0]]
            Km = sym_matrix(el)
            i = el.ports.index(p[1])
            zv = sympy.Matrix([zsym[pidx[(p[0], q)]] for q in el.ports])
            b = el.bonds[p[1]]
            recv = value[e[b]] if el.kind in ("C", "CF") else el.signs[p[1]] * value[f[b]]
            cons.append(sympy.expand(recv - (Km * zv)[i]))
        for c in cons:
            if any(c.has(x) for x in usym) or any(c.has(x) for x in dsym):
                raise CausalityError(
                    "storage in derivative causality that depends on inputs or on other "
                    "derivatives cannot be eliminated"
                )
        solz = sympy.solve(cons, zd, dict=True)
        if not solz:
            raise CausalityError("storage elements in derivative causality cannot be eliminated")
        subs_dep = {k: sympy.simplify(v) for k, v in solz[0].items()}
        # z_dep = S z_int  =>  d = S dz_int/dt
        Smat = sympy.Matrix([subs_dep[z] for z in zd]).jacobian(zi)
    else:
        Smat = sympy.zeros(0, len(zi))
    Pz = Pexpr.subs(subs_dep)
    Ahat = Pz.jacobian(zi) if zi else sympy.zeros(len(integ), 0)
    Pu = Pz.jacobian(usym) if usym else sympy.zeros(len(integ), 0)
    if dep:
        Pd = Pz.jacobian(dd)
        Mg = sympy.eye(len(integ)) - Pd * Smat
    else:
        Mg = sympy.eye(len(integ))
    group_of, reps, usign = merge_groups(flat, integ)
    nw = len(reps)
    U = sympy.zeros(len(integ), nw)
    for a in range(len(integ)):
        U[a, group_of[a]] = int(usign[a])
    Rsel = sympy.zeros(nw, len(integ))
    for g, a in enumerate(reps):
        Rsel[g, a] = 1
    W0 = Rsel * Mg * U
    Winv = W0.inv() if nw else W0
    A = (Rsel * Ahat * U * Winv).applyfunc(sympy.simplify)
    B = (Rsel * Pu).applyfunc(sympy.simplify)
    states = [
        state_name(
            els[integ[a][0]].kind, integ[a][0], integ[a][1], len(els[integ[a][0]].ports) == 1
        )
        for a in reps
    ]
    # outputs: detectors and declared variables
    xs = sympy.symbols(f"x0:{nw}") if nw else ()
    zint_x = U * Winv * sympy.Matrix(xs) if nw else sympy.zeros(len(integ), 1)
    subs_x = {zi[a]: zint_x[a] for a in range(len(integ))}
    xdot = A * sympy.Matrix(xs) + B * sympy.Matrix(usym) if nw else sympy.zeros(0, 1)
    if dep:
        zdot_int = U * Winv * xdot
        for j in range(len(dep)):
            subs_x[zd[j]] = (Smat[j, :] * sympy.Matrix(zi))[0].subs(subs_x)
            subs_x[dd[j]] = (Smat[j, :] * zdot_int)[0]
    out_names, out_exprs = [], []
    spec = {det: (det, "") for det in sorted(flat.detectors, key=natural_key)}
    spec.update(flat.outputs)
    for oname, (elname, var) in spec.items():
        el = els[elname]
        if el.kind in ("De", "Df"):
            j = els[flat.detectors[elname]]
            b = next(iter(j.bonds.values()))
            ex = value[e[b]] if el.kind == "De" else value[f[b]]
        elif var in ("q", "p", "state") or var.startswith(("q[", "p[")):
            port = el.ports[0] if "[" not in var else var[var.index("[") + 1 : -1]
            ex = zsym[pidx[(elname, port)]]
        else:
            v, _, port = var.partition(":")
            if el.kind in ("0", "1"):
                b = next(iter(el.bonds.values()))
                ex = value[e[b]] if v == "e" else value[f[b]]
            else:
                port = port or el.ports[0]
                b = el.bonds[port]
                ex = value[e[b]] if v == "e" else el.signs[port] * value[f[b]]
        out_exprs.append(sympy.expand(sympy.sympify(ex).subs(subs_x)))
        out_names.append(oname)
    if out_exprs:
        ym = sympy.Matrix(out_exprs)
        C = ym.jacobian(xs) if nw else sympy.zeros(len(out_exprs), 0)
        D = ym.jacobian(usym) if usym else sympy.zeros(len(out_exprs), 0)
        C = C.applyfunc(sympy.simplify)
        D = D.applyfunc(sympy.simplify)
    else:
        C = sympy.zeros(0, nw)
        D = sympy.zeros(0, len(usym))
    symbols = {}
    values = {}
    for k, v in graph.params.items():
        if isinstance(v, int | float) and not isinstance(v, bool):
            symbols[k] = sympy.Symbol(k, positive=True)
            values[k] = float(v)
    return SymbolicModel(A, B, C, D, states, inputs, out_names, symbols, values, flat.name)
