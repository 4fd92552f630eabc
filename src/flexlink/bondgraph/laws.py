"""The law table: one constitutive description per element kind.

Every element kind has one :class:`Law` object in :data:`LAWS`. It states the
kind's constitutive relations once, in the causal form each equation path needs:

``linear(el, ctx)``
    the numeric (sparse) path: each variable the element sets, as a linear
    combination of other bond variables (``ctx.G``) and of sources -- states,
    inputs, derivatives of dependent storage (``ctx.H``);
``symbolic(el, ctx)``
    the symbolic path: acausal equations ``expr = 0`` in SymPy;
``causal(el, ctx)``
    the nonlinear path: for each variable the element sets, the variables it
    depends on and a function computing it (``ctx.define``).

Adding an element kind is one :class:`Law` subclass registered in :data:`LAWS`
(and its parameters in :data:`~flexlink.bondgraph.elements.KINDS`).

Variables are numbered per bond ``b``: effort ``2 b``, flow ``2 b + 1``. Ports are
read in power-in orientation ``phi = s f`` (``s`` the port's sign, see
:mod:`~flexlink.bondgraph.elements`).

Examples
--------
>>> sorted(LAWS) == sorted(KINDS)
True
>>> LAWS["TF"].description
'transformer: e1 = n e2, phi2 = -n phi1'
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import chain
from operator import attrgetter, itemgetter
from typing import Any

import numpy as np

from ..errors import CausalityError, ModelError
from .elements import KINDS, Input

__all__ = [
    "LAWS",
    "Law",
    "field_matrix",
    "is_zero_source",
    "state_name",
    "source_value",
    "modulus_value",
    "apply_law",
    "linear_one_ports",
    "STORAGE",
    "SOURCES",
]

STORAGE = ("C", "I", "CF", "IF")
SOURCES = ("Se", "Sf", "MSe", "MSf")


def E(b: int) -> int:  # noqa: N802 - the effort variable of bond b
    return 2 * b


def F(b: int) -> int:  # noqa: N802 - the flow variable of bond b
    return 2 * b + 1


def state_name(kind: str, el: str, port: str, single: bool) -> str:
    """``el.q`` / ``el.p`` (``el.q[port]`` for a field port)."""
    letter = "q" if kind in ("C", "CF") else "p"
    return f"{el}.{letter}" if single else f"{el}.{letter}[{port}]"


def source_value(el: Any) -> Any:
    """The value of a source (``effort`` or ``flow``)."""
    return el.params.get("effort", el.params.get("flow"))


def is_zero_source(el: Any) -> bool:
    """A source of constant value 0 is a constraint (a clamp, a free end), not an input."""
    v = source_value(el)
    return isinstance(v, float | int) and not isinstance(v, bool) and float(v) == 0.0


def modulus_value(el: Any, where: str) -> float:
    """The (constant, or value at t = 0) modulus ``n`` / ``r`` of a two-port."""
    v = el.params["n" if el.kind in ("TF", "MTF") else "r"]
    if getattr(v, "state_dependent", False):
        v = v.at_operating_point()
    elif callable(v) and not isinstance(v, Input):
        v = v(0.0)
    try:
        f = float(v)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{where}: expected a number, got {v!r}") from exc
    if not np.isfinite(f):
        raise ModelError(f"{where} is not finite")
    return f


def field_matrix(el: Any, cache: dict | None = None) -> np.ndarray:
    """Stiffness (C), inverse mass (I) or resistance (R) matrix of a storage/R element.

    ``cache`` (keyed by the matrix's bytes) avoids inverting the same mass matrix once
    per element when a capsule is repeated.
    """
    k = el.kind
    p = el.params
    if k == "C":
        if "K" in p:
            return np.array([[float(p["K"])]])
        if float(p["C"]) == 0.0:
            raise ModelError(f"element {el.name!r}: C = 0 (a rigid link is no storage; remove it)")
        return np.array([[1.0 / float(p["C"])]])
    if k == "I":
        if float(p["I"]) == 0.0:
            raise ModelError(f"element {el.name!r}: I = 0 (no inertia is no storage; remove it)")
        return np.array([[1.0 / float(p["I"])]])
    if k == "R":
        return np.array([[float(p["R"])]])
    if k == "RF":
        return np.asarray(p["R"], float)
    if k == "CF" and "K" in p:
        return np.asarray(p["K"], float)
    if k in ("CF", "IF"):
        src = np.ascontiguousarray(p["C"] if k == "CF" else p["M"], dtype=float)
        key = (k, src.shape, src.tobytes())
        if cache is not None and key in cache:
            return cache[key]
        try:
            out = np.linalg.inv(src)
        except np.linalg.LinAlgError as exc:
            what = "compliance" if k == "CF" else "mass"
            raise ModelError(f"field {el.name!r}: singular {what} matrix") from exc
        if cache is not None:
            cache[key] = out
        return out
    raise ModelError(f"element {el.name!r}: no matrix for kind {k}")


def sym_matrix(el: Any) -> Any:
    """The SymPy version of :func:`field_matrix`."""
    import sympy

    k = el.kind
    p = el.params
    s = sympy.sympify
    if k == "C":
        return sympy.Matrix([[s(p["K"])]]) if "K" in p else sympy.Matrix([[1 / s(p["C"])]])
    if k == "I":
        return sympy.Matrix([[1 / s(p["I"])]])
    if k == "R":
        return sympy.Matrix([[s(p["R"])]])
    if k == "CF":
        if "K" in p:
            return sympy.Matrix(p["K"]).applyfunc(s)
        return sympy.Matrix(p["C"]).applyfunc(s).inv()
    if k == "IF":
        return sympy.Matrix(p["M"]).applyfunc(s).inv()
    if k == "RF":
        return sympy.Matrix(p["R"]).applyfunc(s)
    raise ModelError(f"element {el.name!r}: no matrix for kind {k}")


Op = Callable[..., float]


def apply_law(law: Callable[[Any], Any], x: Any) -> Any:
    """A nonlinear law applied to a value or an array of values.

    Laws written with NumPy take arrays; one written with :mod:`math` is applied
    entry by entry.
    """
    if np.ndim(x) == 0:
        return law(x)
    try:
        out = np.asarray(law(x))
        if out.shape == np.shape(x):
            return out
    except TypeError:
        pass
    return np.array([law(v if np.iscomplexobj(x) else float(v)) for v in x])


class Law:
    """The constitutive description of one element kind (see the module docstring)."""

    description = ""

    def linear(self, el: Any, ctx: Any) -> None:
        """Emit the element's causal relations into the numeric path's ``G``/``H``."""

    def symbolic(self, el: Any, ctx: Any) -> list[Any]:
        """The element's acausal equations (SymPy expressions equal to zero)."""
        return []

    def causal(self, el: Any, ctx: Any) -> None:
        """Define the variables the element sets on the nonlinear path."""


class Detector(Law):
    description = "detector: no power, reads the junction's effort or flow"


class Source(Law):
    """Se (``e = u``) and Sf (``f = u``)."""

    def __init__(self, effort: bool):
        self.effort = effort
        self.description = "effort source: e = u" if effort else "flow source: f = u"

    def _var(self, el: Any) -> int:
        b = el.bonds[el.ports[0]]
        return E(b) if self.effort else F(b)

    def linear(self, el: Any, ctx: Any) -> None:
        col = ctx.input_column(el.name)
        if col is not None:
            ctx.H(self._var(el), col, 1.0)

    def symbolic(self, el: Any, ctx: Any) -> list[Any]:
        return [ctx.var(self._var(el)) - ctx.input_symbol(el.name)]

    def causal(self, el: Any, ctx: Any) -> None:
        v = source_value(el)
        var = self._var(el)
        if isinstance(v, Input):
            ui = ctx.inputs.index(v.name)
            ctx.define(var, [], lambda env, t, z, u, ui=ui: u[ui])
        elif getattr(v, "state_dependent", False):
            ctx.define(var, [], lambda env, t, z, u, fn=v: fn.value(t, z, u))
        elif callable(v):
            ctx.define(var, [], lambda env, t, z, u, fn=v: fn(t))
        else:
            ctx.define(var, [], lambda env, t, z, u, c=float(v): c)


class Storage(Law):
    """C, I and the C-/I-fields: ``e = K q`` (C) or ``f = M^-1 p`` (I), either causality."""

    def __init__(self, capacitive: bool, description: str):
        self.capacitive = capacitive
        self.description = description

    def linear(self, el: Any, ctx: Any) -> None:
        cols = [ctx.pidx[(el.name, p)] for p in el.ports]
        if not self.capacitive and el.name in ctx.flow_coords:
            # formal variables are the port flows (z = M phi): no inverse mass
            for i, p in enumerate(el.ports):
                b = el.bonds[p]
                if ctx.sets(el.name, p):  # derivative: e = dz/dt
                    ctx.H(E(b), ctx.col_d + cols[i], 1.0)
                else:  # integral: f = s * phi
                    ctx.H(F(b), cols[i], float(el.signs[p]))
            return
        Kmat = field_matrix(el, ctx.inv_cache)
        for i, p in enumerate(el.ports):
            b = el.bonds[p]
            sets = ctx.sets(el.name, p)
            if self.capacitive:
                if sets:  # integral: e = (K z)_i
                    for j, c in enumerate(cols):
                        ctx.H(E(b), c, float(Kmat[i, j]))
                else:  # derivative: phi = dz/dt
                    ctx.H(F(b), ctx.col_d + cols[i], float(el.signs[p]))
            elif not sets:  # integral: phi = (M^-1 z)_i ; f = s * phi
                for j, c in enumerate(cols):
                    ctx.H(F(b), c, float(el.signs[p] * Kmat[i, j]))
            else:  # derivative: e = dz/dt
                ctx.H(E(b), ctx.col_d + cols[i], 1.0)

    def symbolic(self, el: Any, ctx: Any) -> list[Any]:
        import sympy

        Km = sym_matrix(el)
        zv = sympy.Matrix([ctx.z(el.name, p) for p in el.ports])
        co = Km * zv
        eqs = []
        for i, p in enumerate(el.ports):
            integral = (el.name, p) in ctx.integral
            if self.capacitive:
                eqs.append(
                    ctx.eff(el, p) - co[i] if integral else ctx.phi(el, p) - ctx.d(el.name, p)
                )
            else:
                eqs.append(
                    ctx.phi(el, p) - co[i] if integral else ctx.eff(el, p) - ctx.d(el.name, p)
                )
        return eqs

    def causal(self, el: Any, ctx: Any) -> None:
        n = el.name
        for p in el.ports:  # derivative causality: the port sets d = dz/dt (solved for)
            if (n, p) not in ctx.integral:
                b, k = el.bonds[p], ctx.d_slot(n, p)
                if self.capacitive:  # phi = d, f = s phi
                    ctx.define(F(b), [], lambda env, t, z, u, k=k, sg=el.signs[p]: sg * env[k])
                else:  # e = d
                    ctx.define(E(b), [], lambda env, t, z, u, k=k: env[k])
        if not all((n, p) in ctx.integral for p in el.ports):
            if any((n, p) in ctx.integral for p in el.ports):
                raise CausalityError(
                    f"field {n!r} in mixed integral and derivative causality is not supported "
                    "on the nonlinear path"
                )
            return
        if el.kind in ("C", "I"):
            p = el.ports[0]
            b = el.bonds[p]
            j = ctx.pidx[(n, p)]
            sg = el.signs[p]
            law = el.params.get("law")
            if law is None:
                c = float(field_matrix(el)[0, 0])
                if self.capacitive:
                    ctx.define(E(b), [], lambda env, t, z, u, j=j, c=c: c * z[j])
                else:
                    ctx.define(F(b), [], lambda env, t, z, u, j=j, c=sg * c: c * z[j])
            elif self.capacitive:
                ctx.define(E(b), [], lambda env, t, z, u, j=j, law=law: apply_law(law, z[j]))
            else:
                ctx.define(
                    F(b), [], lambda env, t, z, u, j=j, law=law, sg=sg: sg * apply_law(law, z[j])
                )
            return
        Km = field_matrix(el)
        cols = [ctx.pidx[(n, p)] for p in el.ports]
        for i, p in enumerate(el.ports):
            b = el.bonds[p]
            row = Km[i].copy() * (1.0 if self.capacitive else el.signs[p])
            var = E(b) if self.capacitive else F(b)
            ctx.define(var, [], lambda env, t, z, u, row=row, cols=cols: row @ z[cols])


class Resistor(Law):
    """R and the R-field: ``e = R phi``, in resistance or conductance causality per port."""

    def __init__(self, description: str):
        self.description = description

    def linear(self, el: Any, ctx: Any) -> None:
        n = el.name
        if el.kind == "R":  # one port: e = R phi, or phi = e / R
            p = el.ports[0]
            b, sg, r = el.bonds[p], float(el.signs[p]), float(el.params["R"])
            if ctx.sets(n, p):
                ctx.G(E(b), F(b), r * sg)
            elif r == 0.0:
                raise CausalityError(
                    f"resistor {n!r} in conductance causality has a singular resistance "
                    "(R = 0 cannot give a flow from an effort)"
                )
            else:
                ctx.G(F(b), E(b), sg / r)
            return
        Rm = field_matrix(el)
        P = list(el.ports)
        Eset = [i for i, p in enumerate(P) if ctx.sets(n, p)]
        Fset = [i for i, p in enumerate(P) if not ctx.sets(n, p)]
        # vectorised: a dense R-field (modal damping of a fine beam) has n^2 entries,
        # entered as dense blocks of G
        bE = np.array([el.bonds[P[i]] for i in Eset], dtype=np.int64)
        sE = np.array([el.signs[P[i]] for i in Eset], dtype=float)
        if not Fset:  # resistance causality throughout: e = R phi
            REE = Rm if len(Eset) == len(P) else Rm[np.ix_(Eset, Eset)]
            ctx.G_dense(2 * bE, 2 * bE + 1, REE if np.all(sE == 1.0) else REE * sE[None, :])
            return
        try:
            RFFi = np.linalg.inv(Rm[np.ix_(Fset, Fset)])
        except np.linalg.LinAlgError as exc:
            raise CausalityError(
                f"resistor {n!r} in conductance causality has a singular resistance "
                "(R = 0 cannot give a flow from an effort)"
            ) from exc
        REE = Rm[np.ix_(Eset, Eset)]
        REF = Rm[np.ix_(Eset, Fset)]
        RFE = Rm[np.ix_(Fset, Eset)]
        # phi_F = RFFi (e_F - RFE phi_E); e_E = (REE - REF RFFi RFE) phi_E + REF RFFi e_F
        Ke = REE - REF @ RFFi @ RFE
        Kf = REF @ RFFi
        Fe = RFFi
        Ff = -RFFi @ RFE
        bF = np.array([el.bonds[P[i]] for i in Fset], dtype=np.int64)
        sF = np.array([el.signs[P[i]] for i in Fset], dtype=float)
        ctx.G_dense(2 * bE, 2 * bE + 1, Ke * sE[None, :])
        ctx.G_dense(2 * bE, 2 * bF, Kf)
        ctx.G_dense(2 * bF + 1, 2 * bF, sF[:, None] * Fe)
        ctx.G_dense(2 * bF + 1, 2 * bE + 1, sF[:, None] * Ff * sE[None, :])

    def symbolic(self, el: Any, ctx: Any) -> list[Any]:
        import sympy

        Rm = sym_matrix(el)
        ph = sympy.Matrix([ctx.phi(el, p) for p in el.ports])
        ev = sympy.Matrix([ctx.eff(el, p) for p in el.ports])
        return list(ev - Rm * ph)

    def causal(self, el: Any, ctx: Any) -> None:
        n = el.name
        if el.kind == "R":
            p = el.ports[0]
            b = el.bonds[p]
            sg = el.signs[p]
            law = el.params.get("law")
            if ctx.sets(n, p):
                if law is None:
                    r = float(el.params["R"])
                    ctx.define(
                        E(b), [F(b)], lambda env, t, z, u, fb=2 * b + 1, c=sg * r: c * env[fb]
                    )
                    return
                ctx.define(
                    E(b),
                    [F(b)],
                    lambda env, t, z, u, fb=2 * b + 1, sg=sg, law=law: apply_law(law, sg * env[fb]),
                )
            else:
                if law is not None:
                    raise CausalityError(
                        f"nonlinear resistor {n!r} is in conductance causality: give its law "
                        "as f(e) by writing the model with the resistor in resistance causality"
                    )
                r = float(el.params["R"])
                ctx.define(
                    F(b), [E(b)], lambda env, t, z, u, eb=2 * b, sg=sg, r=r: sg * env[eb] / r
                )
            return
        Rm = field_matrix(el)
        if not all(ctx.sets(n, p) for p in el.ports):
            raise CausalityError(
                f"R-field {n!r} in mixed causality is not supported on the nonlinear path"
            )
        bs = [el.bonds[p] for p in el.ports]
        sgs = np.array([el.signs[p] for p in el.ports], dtype=float)
        fvars = [F(b) for b in bs]
        for i, p in enumerate(el.ports):
            row = Rm[i] * sgs
            ctx.define(
                E(el.bonds[p]),
                fvars,
                lambda env, t, z, u, row=row, fv=fvars: row @ env[fv],
            )


class TwoPort(Law):
    """TF/MTF (``e1 = n e2``, ``phi2 = -n phi1``) and GY/MGY (``e1 = -r phi2``, ``e2 = r phi1``)."""

    def __init__(self, gyrator: bool, description: str):
        self.gyrator = gyrator
        self.description = description

    def _setup(self, el: Any) -> tuple[str, str, int, int, int, int]:
        p1, p2 = el.ports
        return p1, p2, el.bonds[p1], el.bonds[p2], el.signs[p1], el.signs[p2]

    def linear(self, el: Any, ctx: Any) -> None:
        n = el.name
        p1, _p2, b1, b2, s1, s2 = self._setup(el)
        key = "r" if self.gyrator else "n"
        mod = modulus_value(el, f"element {n!r} modulus {key}")
        ctx.note_modulus(el)
        if mod == 0.0:
            what = "gyrator" if self.gyrator else "transformer"
            raise ModelError(f"{what} {n!r} has modulus 0")
        if not self.gyrator:
            if ctx.sets(n, p1):
                ctx.G(E(b1), E(b2), mod)
                ctx.G(F(b2), F(b1), -s2 * mod * s1)
            else:
                ctx.G(E(b2), E(b1), 1.0 / mod)
                ctx.G(F(b1), F(b2), -s1 * s2 / mod)
        elif ctx.sets(n, p1):
            ctx.G(E(b1), F(b2), -mod * s2)
            ctx.G(E(b2), F(b1), mod * s1)
        else:  # phi2 = -e1 / r ; phi1 = e2 / r
            ctx.G(F(b2), E(b1), -s2 / mod)
            ctx.G(F(b1), E(b2), s1 / mod)

    def symbolic(self, el: Any, ctx: Any) -> list[Any]:
        import sympy

        p1, p2 = el.ports
        mod = el.params["r" if self.gyrator else "n"]
        if getattr(mod, "state_dependent", False):
            mod = mod.at_operating_point()
        elif callable(mod) and not isinstance(mod, Input):
            mod = mod(0.0)
        mod = sympy.sympify(mod)
        if not self.gyrator:
            return [
                ctx.eff(el, p1) - mod * ctx.eff(el, p2),
                ctx.phi(el, p2) + mod * ctx.phi(el, p1),
            ]
        return [ctx.eff(el, p1) + mod * ctx.phi(el, p2), ctx.eff(el, p2) - mod * ctx.phi(el, p1)]

    def causal(self, el: Any, ctx: Any) -> None:
        n = el.name
        p1, _p2, b1, b2, s1, s2 = self._setup(el)
        m = ctx.modulus(el)
        d = ctx.define
        if not self.gyrator:
            if ctx.sets(n, p1):
                d(E(b1), [E(b2)], lambda env, t, z, u, v=2 * b2: m(t, z, u) * env[v])
                c = -s2 * s1
                d(F(b2), [F(b1)], lambda env, t, z, u, v=2 * b1 + 1, c=c: c * m(t, z, u) * env[v])
            else:
                d(E(b2), [E(b1)], lambda env, t, z, u, v=2 * b1: env[v] / m(t, z, u))
                c = -s1 * s2
                d(F(b1), [F(b2)], lambda env, t, z, u, v=2 * b2 + 1, c=c: c * env[v] / m(t, z, u))
        elif ctx.sets(n, p1):
            d(E(b1), [F(b2)], lambda env, t, z, u, v=2 * b2 + 1, c=-s2: c * m(t, z, u) * env[v])
            d(E(b2), [F(b1)], lambda env, t, z, u, v=2 * b1 + 1, c=s1: c * m(t, z, u) * env[v])
        else:
            d(F(b2), [E(b1)], lambda env, t, z, u, v=2 * b1, c=-s2: c * env[v] / m(t, z, u))
            d(F(b1), [E(b2)], lambda env, t, z, u, v=2 * b2, c=s1: c * env[v] / m(t, z, u))


def linear_one_ports(groups: dict[tuple[str, str], tuple[list[Any], list[int]]], ctx: Any) -> bool:
    """:meth:`Law.linear` of many C, I and R one-ports at once, on arrays.

    ``groups`` maps (kind, parameter) -- ``("C", "K")``, ``("C", "C")``, ``("I", "I")``
    or ``("R", "R")`` -- to the elements whose parameter is a float (no inertia in flow
    coordinates) and their formal-state columns (unused for R). Returns False,
    emitting nothing, when one of them would raise (a zero capacity or inertia, a zero
    resistance in conductance causality): the caller then writes the elements one by
    one, so that the first faulty element in name order is the one reported.
    """
    arrays = {}
    for (kind, key), (elements, cols) in groups.items():
        n = len(elements)
        # a one-port's only port is "" (see KINDS)
        b = np.fromiter(map(itemgetter(""), map(attrgetter("bonds"), elements)), np.int64, n)
        sg = np.fromiter(map(itemgetter(""), map(attrgetter("signs"), elements)), float, n)
        val = np.fromiter(map(itemgetter(key), map(attrgetter("params"), elements)), float, n)
        by = ctx.effort_by[b]
        sets = np.where(sg < 0, by == 1, by == 2)  # the element is the bond's tail when sg < 0
        if key in ("C", "I") and np.any(val == 0.0) or kind == "R" and np.any(~sets & (val == 0.0)):
            return False
        arrays[kind, key] = (b, sg, val, sets, np.asarray(cols, dtype=np.int64))
    for (kind, key), (b, sg, val, sets, col) in arrays.items():
        E, F = 2 * b, 2 * b + 1
        if kind == "C":  # integral: e = K z (K = 1 / C); derivative: phi = dz/dt
            coef = val if key == "K" else 1.0 / val
            ctx.H_block(E[sets], col[sets], coef[sets])
            ctx.H_block(F[~sets], ctx.col_d + col[~sets], sg[~sets])
        elif kind == "I":  # integral: f = s z / I; derivative: e = dz/dt
            coef = 1.0 / val
            ctx.H_block(F[~sets], col[~sets], sg[~sets] * coef[~sets])
            ctx.H_block(E[sets], ctx.col_d + col[sets], np.ones(int(sets.sum())))
        else:  # R: e = R phi (resistance causality) or phi = e / R (conductance)
            ctx.G_block(E[sets], F[sets], val[sets] * sg[sets])
            ctx.G_block(F[~sets], E[~sets], sg[~sets] / val[~sets])
    return True


class Junction(Law):
    """0 (common effort, ``sum s_i f_i = 0``) and 1 (common flow, ``sum s_i e_i = 0``)."""

    def __init__(self, zero: bool, description: str):
        self.zero = zero
        self.description = description

    def _strong(self, el: Any, ctx: Any) -> tuple[int, int, list[tuple[str, int]]]:
        """The bond that sets the junction's common variable, its sign, and the others."""
        items = list(el.bonds.items())
        strong = [(p, b) for p, b in items if ctx.sets(el.name, p) != self.zero]
        ps, bs = strong[0]
        return bs, el.signs[ps], [(p, b) for p, b in items if b != bs]

    def linear(self, el: Any, ctx: Any) -> None:
        bs, ss, rest = self._strong(el, ctx)
        common, summed = (E, F) if self.zero else (F, E)
        for p, b in rest:
            ctx.G(common(b), common(bs), 1.0)
            ctx.G(summed(bs), summed(b), -el.signs[p] / ss)

    @staticmethod
    def linear_all(junctions: list[Any], effort_by: np.ndarray, ctx: Any) -> None:
        """:meth:`linear` of every junction at once, on arrays (the junction structure).

        ``effort_by`` is the causality's per-bond setter (1: tail, 2: head). A junction
        port's sign is -1 when the junction is the bond's tail.
        """
        if not junctions:
            return
        # an element's bonds and signs share their keys, in the same order
        deg = np.fromiter((len(el.bonds) for el in junctions), np.int64, len(junctions))
        jid_a = np.repeat(np.arange(len(junctions), dtype=np.int64), deg)
        b_a = np.fromiter(chain.from_iterable(el.bonds.values() for el in junctions), np.int64)
        s_a = np.fromiter(chain.from_iterable(el.signs.values() for el in junctions), float)
        by = effort_by[b_a]
        sets = ((by == 1) & (s_a < 0)) | ((by == 2) & (s_a > 0))
        zero = np.array([el.kind == "0" for el in junctions])[jid_a]
        strong = sets != zero  # the bond imposing the common variable (first one)
        idx = np.nonzero(strong)[0]
        owners, at = np.unique(jid_a[idx], return_index=True)  # first strong port of each
        if len(owners) != len(junctions):  # pragma: no cover - causality guarantees one each
            raise CausalityError("a junction has no bond imposing its common variable")
        first = idx[at]
        f = first[jid_a]
        rest = np.arange(len(jid_a)) != f
        b, bs = b_a[rest], b_a[f[rest]]
        sb, ss, z = s_a[rest], s_a[f[rest]], zero[rest]
        # 0: common effort, summed flow; 1: common flow, summed effort (E = 2b, F = 2b + 1)
        common, csrc = 2 * b + (~z), 2 * bs + (~z)
        summed, ssrc = 2 * bs + z, 2 * b + z
        ctx.G_block(common, csrc, np.ones(len(b)))
        ctx.G_block(summed, ssrc, -sb / ss)

    def symbolic(self, el: Any, ctx: Any) -> list[Any]:
        bs = list(el.bonds.items())
        _p0, b0 = bs[0]
        common, summed = (E, F) if self.zero else (F, E)
        eqs = [ctx.var(common(b)) - ctx.var(common(b0)) for _p, b in bs[1:]]
        eqs.append(sum(el.signs[p] * ctx.var(summed(b)) for p, b in bs))
        return eqs

    def causal(self, el: Any, ctx: Any) -> None:
        bs, ss, rest = self._strong(el, ctx)
        common, summed = (E, F) if self.zero else (F, E)
        cv = common(bs)
        for _p, b in rest:
            ctx.define(common(b), [cv], lambda env, t, z, u, v=cv: env[v])
        coefs = [(-el.signs[p] / ss, summed(b)) for p, b in rest]
        ctx.define(
            summed(bs),
            [v for _, v in coefs],
            lambda env, t, z, u, cs=coefs: sum(c * env[v] for c, v in cs),
        )


LAWS: dict[str, Law] = {
    "Se": Source(effort=True),
    "Sf": Source(effort=False),
    "MSe": Source(effort=True),
    "MSf": Source(effort=False),
    "C": Storage(True, "capacitor / spring: e = q / C = K q, dq/dt = f"),
    "I": Storage(False, "inertia / inductor: f = p / I, dp/dt = e"),
    "CF": Storage(True, "C-field: e = K q"),
    "IF": Storage(False, "I-field: f = M^-1 p"),
    "R": Resistor("resistor: e = R f"),
    "RF": Resistor("R-field: e = R f"),
    "TF": TwoPort(False, "transformer: e1 = n e2, phi2 = -n phi1"),
    "MTF": TwoPort(False, "modulated transformer: e1 = n e2, phi2 = -n phi1"),
    "GY": TwoPort(True, "gyrator: e1 = -r phi2, e2 = r phi1"),
    "MGY": TwoPort(True, "modulated gyrator: e1 = -r phi2, e2 = r phi1"),
    "0": Junction(True, "0-junction: common effort, sum of flows zero"),
    "1": Junction(False, "1-junction: common flow, sum of efforts zero"),
    "De": Detector(),
    "Df": Detector(),
}

if set(LAWS) != set(KINDS):  # pragma: no cover - a kind added to one table only
    raise ModelError(f"law table and element kinds differ: {sorted(set(LAWS) ^ set(KINDS))}")
