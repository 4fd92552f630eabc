"""Nonlinear state equations: the causal computation evaluated numerically.

For models with nonlinear constitutive laws (``C`` with ``law=e(q)``, ``I`` with
``law=f(p)``, ``R`` with ``law=e(f)`` in resistance causality), time-varying
sources and modulated two-ports (``MTF``/``MGY`` with a modulus ``n(t)``), the
engine builds ``dx/dt = F(t, x, u)`` by evaluating every bond variable in causal
order. Storage must be in integral causality (no derivative causality) and the
graph free of algebraic loops: both are reported by name otherwise. States are
the same as the linear path's (merged where ports integrate the same variable).

Examples
--------
A mass on a hardening spring, ``m x'' = -k x - k3 x^3``:

>>> from flexlink.bondgraph import BondGraph
>>> g = BondGraph("duffing")
>>> for kind, name, kw in [("1", "v", {}), ("I", "m", {"I": 2.0}),
...                        ("C", "k", {"law": lambda q: 4.0 * q + q**3})]:
...     _ = g.add(kind, name, **kw)
>>> _ = g.bond("v", "m"); _ = g.bond("v", "k")
>>> sysn = NonlinearSystem(g)
>>> sysn.states
['k.q', 'm.p']
>>> [float(v) for v in sysn.rhs(0.0, [1.0, 0.0])]  # q' = p/m, p' = -(4 q + q^3)
[0.0, -5.0]
"""

from __future__ import annotations

import graphlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import CausalityError, ModelError
from .causality import assign_causality
from .elements import Input
from .equations import _field_matrix, _is_zero_source, _state_name, merge_groups
from .graph import natural_key

__all__ = ["NonlinearSystem"]


class NonlinearSystem:
    """``dx/dt = F(t, x, u)``, ``y = G(t, x, u)`` of a bond graph, evaluated numerically.

    Parameters
    ----------
    graph : BondGraph
        The model; nonlinear laws and time functions are Python callables.

    Attributes
    ----------
    states, inputs, outputs : list of str
        As on the linear path (inputs: sources given as ``Input``).
    """

    def __init__(self, graph: Any):
        flat = graph.flatten()
        caus = assign_causality(flat)
        if caus.derivative:
            who = ", ".join(f"{e}:{p}" if p else e for e, p in caus.derivative)
            raise CausalityError(
                "the nonlinear path needs every storage element in integral causality; "
                f"derivative causality at {who} (linearise, or merge these inertias by hand)"
            )
        self.flat = flat
        els = flat.elements
        names = sorted(els, key=natural_key)
        ports = [
            (n, p) for n in names if els[n].kind in ("C", "I", "CF", "IF") for p in els[n].ports
        ]
        integ = ports  # all integral
        group_of, reps, usign = merge_groups(flat, integ)
        self._group = [group_of[a] for a in range(len(integ))]
        self._usign = [usign[a] for a in range(len(integ))]
        self.states = [
            _state_name(
                els[integ[a][0]].kind, integ[a][0], integ[a][1], len(els[integ[a][0]].ports) == 1
            )
            for a in reps
        ]
        self._reps = reps
        pidx = {p: i for i, p in enumerate(integ)}
        self._inputs_src = [
            n for n in names if els[n].kind in ("Se", "Sf") and not _is_zero_source(els[n])
        ]
        self.inputs = []
        for n in self._inputs_src:
            v = els[n].params.get("effort", els[n].params.get("flow"))
            if isinstance(v, Input):
                self.inputs.append(v.name)
        sets = caus.sets_effort
        ops: dict[int, tuple[list[int], Callable[..., float]]] = {}

        def define(var: int, deps: list[int], fn: Callable[..., float]) -> None:
            ops[var] = (deps, fn)

        for n in names:
            el = els[n]
            k = el.kind
            if k in ("De", "Df"):
                continue
            if k in ("Se", "Sf"):
                p = el.ports[0]
                var = 2 * el.bonds[p] + (0 if k == "Se" else 1)
                v = el.params.get("effort", el.params.get("flow"))
                if isinstance(v, Input):
                    ui = self.inputs.index(v.name)
                    define(var, [], lambda env, t, z, u, ui=ui: float(u[ui]))
                elif callable(v):
                    define(var, [], lambda env, t, z, u, fn=v: float(fn(t)))
                else:
                    define(var, [], lambda env, t, z, u, c=float(v): c)
            elif k in ("C", "I"):
                p = el.ports[0]
                b = el.bonds[p]
                j = pidx[(n, p)]
                sg = el.signs[p]
                law = el.params.get("law")
                if law is None:
                    coef = float(_field_matrix(el)[0, 0])
                    law = lambda x, c=coef: c * x  # noqa: E731
                if k == "C":
                    define(2 * b, [], lambda env, t, z, u, j=j, law=law: float(law(z[j])))
                else:
                    define(
                        2 * b + 1,
                        [],
                        lambda env, t, z, u, j=j, law=law, sg=sg: sg * float(law(z[j])),
                    )
            elif k in ("CF", "IF"):
                Km = _field_matrix(el)
                cols = [pidx[(n, p)] for p in el.ports]
                for i, p in enumerate(el.ports):
                    b = el.bonds[p]
                    row = Km[i].copy()
                    if k == "CF":
                        define(
                            2 * b, [], lambda env, t, z, u, row=row, cols=cols: float(row @ z[cols])
                        )
                    else:
                        sg = el.signs[p]
                        define(
                            2 * b + 1,
                            [],
                            lambda env, t, z, u, row=row, cols=cols, sg=sg: (
                                sg * float(row @ z[cols])
                            ),
                        )
            elif k == "R":
                p = el.ports[0]
                b = el.bonds[p]
                sg = el.signs[p]
                law = el.params.get("law")
                if sets(n, p):
                    if law is None:
                        r = float(el.params["R"])
                        law = lambda x, r=r: r * x  # noqa: E731
                    define(
                        2 * b,
                        [2 * b + 1],
                        lambda env, t, z, u, fb=2 * b + 1, sg=sg, law=law: float(law(sg * env[fb])),
                    )
                else:
                    if law is not None:
                        raise CausalityError(
                            f"nonlinear resistor {n!r} is in conductance causality: give its law "
                            "as f(e) by writing the model with the resistor in resistance causality"
                        )
                    r = float(el.params["R"])
                    define(
                        2 * b + 1,
                        [2 * b],
                        lambda env, t, z, u, eb=2 * b, sg=sg, r=r: sg * env[eb] / r,
                    )
            elif k == "RF":
                Rm = _field_matrix(el)
                if not all(sets(n, p) for p in el.ports):
                    raise CausalityError(
                        f"R-field {n!r} in mixed causality is not supported on the nonlinear path"
                    )
                bs = [el.bonds[p] for p in el.ports]
                sgs = [el.signs[p] for p in el.ports]
                for i, p in enumerate(el.ports):
                    row = Rm[i].copy()
                    define(
                        2 * el.bonds[p],
                        [2 * b + 1 for b in bs],
                        lambda env, t, z, u, row=row, bs=bs, sgs=sgs: float(
                            sum(row[j] * sgs[j] * env[2 * bs[j] + 1] for j in range(len(bs)))
                        ),
                    )
            elif k in ("TF", "MTF", "GY", "MGY"):
                p1, p2 = el.ports
                b1, b2 = el.bonds[p1], el.bonds[p2]
                s1, s2 = el.signs[p1], el.signs[p2]
                key = "n" if k in ("TF", "MTF") else "r"
                mod = el.params[key]
                modf = mod if callable(mod) else (lambda t, c=float(mod): c)
                if k in ("TF", "MTF"):
                    if sets(n, p1):
                        define(
                            2 * b1, [2 * b2], lambda env, t, z, u, m=modf, v=2 * b2: m(t) * env[v]
                        )
                        define(
                            2 * b2 + 1,
                            [2 * b1 + 1],
                            lambda env, t, z, u, m=modf, v=2 * b1 + 1, c=-s2 * s1: (
                                c * m(t) * env[v]
                            ),
                        )
                    else:
                        define(
                            2 * b2, [2 * b1], lambda env, t, z, u, m=modf, v=2 * b1: env[v] / m(t)
                        )
                        define(
                            2 * b1 + 1,
                            [2 * b2 + 1],
                            lambda env, t, z, u, m=modf, v=2 * b2 + 1, c=-s1 * s2: (
                                c * env[v] / m(t)
                            ),
                        )
                else:
                    if sets(n, p1):
                        define(
                            2 * b1,
                            [2 * b2 + 1],
                            lambda env, t, z, u, m=modf, v=2 * b2 + 1, c=-s2: c * m(t) * env[v],
                        )
                        define(
                            2 * b2,
                            [2 * b1 + 1],
                            lambda env, t, z, u, m=modf, v=2 * b1 + 1, c=s1: c * m(t) * env[v],
                        )
                    else:
                        define(
                            2 * b2 + 1,
                            [2 * b1],
                            lambda env, t, z, u, m=modf, v=2 * b1, c=-s2: c * env[v] / m(t),
                        )
                        define(
                            2 * b1 + 1,
                            [2 * b2],
                            lambda env, t, z, u, m=modf, v=2 * b2, c=s1: c * env[v] / m(t),
                        )
            elif k in ("0", "1"):
                items = list(el.bonds.items())
                strong = [(p, b) for p, b in items if sets(n, p) == (k == "1")]
                ps, bs_ = strong[0]
                ss = el.signs[ps]
                rest = [(p, b) for p, b in items if b != bs_]
                if k == "0":
                    for _p, b in rest:
                        define(2 * b, [2 * bs_], lambda env, t, z, u, v=2 * bs_: env[v])
                    coefs = [(-el.signs[p] / ss, 2 * b + 1) for p, b in rest]
                    define(
                        2 * bs_ + 1,
                        [v for _, v in coefs],
                        lambda env, t, z, u, cs=coefs: sum(c * env[v] for c, v in cs),
                    )
                else:
                    for _p, b in rest:
                        define(2 * b + 1, [2 * bs_ + 1], lambda env, t, z, u, v=2 * bs_ + 1: env[v])
                    coefs = [(-el.signs[p] / ss, 2 * b) for p, b in rest]
                    define(
                        2 * bs_,
                        [v for _, v in coefs],
                        lambda env, t, z, u, cs=coefs: sum(c * env[v] for c, v in cs),
                    )
        ts = graphlib.TopologicalSorter({v: deps for v, (deps, _) in ops.items()})
        try:
            order = list(ts.static_order())
        except graphlib.CycleError as exc:
            cyc = exc.args[1]
            who = sorted(
                {x for v in cyc for x in (flat.bonds[v // 2].tail[0], flat.bonds[v // 2].head[0])}
            )
            raise CausalityError(
                f"algebraic loop on the nonlinear path (solve it by adding storage): {', '.join(who)}"
            ) from None
        self._order = [(v, ops[v][1]) for v in order if v in ops]
        self._read = []
        for p in integ:
            el = els[p[0]]
            b = el.bonds[p[1]]
            if el.kind in ("C", "CF"):
                self._read.append((2 * b + 1, float(el.signs[p[1]])))
            else:
                self._read.append((2 * b, 1.0))
        self._nvar = 2 * len(flat.bonds)
        self.outputs = sorted(flat.detectors, key=natural_key) + list(flat.outputs)
        self._out: list[Callable[[np.ndarray, np.ndarray], float]] = []
        for oname in self.outputs:
            if oname in flat.detectors:
                j = els[flat.detectors[oname]]
                b = next(iter(j.bonds.values()))
                idx = 2 * b + (0 if els[oname].kind == "De" else 1)
                self._out.append(lambda env, z, idx=idx: env[idx])
            else:
                elname, var = flat.outputs[oname]
                el = els[elname]
                if var in ("q", "p", "state") or var.startswith(("q[", "p[")):
                    port = el.ports[0] if "[" not in var else var[var.index("[") + 1 : -1]
                    j = pidx[(elname, port)]
                    self._out.append(lambda env, z, j=j: z[j])
                else:
                    v, _, port = var.partition(":")
                    if el.kind in ("0", "1"):
                        b = next(iter(el.bonds.values()))
                        sg = 1.0
                    else:
                        port = port or el.ports[0]
                        b = el.bonds[port]
                        sg = float(el.signs[port]) if v == "f" else 1.0
                    idx = 2 * b + (0 if v == "e" else 1)
                    self._out.append(lambda env, z, idx=idx, sg=sg: sg * env[idx])

    def _eval(
        self, t: float, x: Sequence[float], u: Sequence[float] | None
    ) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        if x.shape != (len(self.states),):
            raise ModelError(f"state vector has shape {x.shape}; expected ({len(self.states)},)")
        uu = np.zeros(len(self.inputs)) if u is None else np.asarray(u, dtype=float)
        if uu.shape != (len(self.inputs),):
            raise ModelError(f"input vector has shape {uu.shape}; expected ({len(self.inputs)},)")
        z = np.array([self._usign[a] * x[self._group[a]] for a in range(len(self._group))])
        env = np.zeros(self._nvar)
        for v, fn in self._order:
            env[v] = fn(env, t, z, uu)
        return env, z

    def rhs(self, t: float, x: Sequence[float], u: Sequence[float] | None = None) -> np.ndarray:
        """``dx/dt`` at time ``t``, state ``x`` and input ``u``."""
        env, _ = self._eval(t, x, u)
        return np.array([self._read[a][1] * env[self._read[a][0]] for a in self._reps])

    def output(self, t: float, x: Sequence[float], u: Sequence[float] | None = None) -> np.ndarray:
        """The outputs (detectors, then declared outputs) at ``t``, ``x``, ``u``."""
        env, z = self._eval(t, x, u)
        return np.array([f(env, z) for f in self._out])

    def simulate(
        self,
        t_end: float,
        *,
        x0: Sequence[float] | None = None,
        u: Callable[[float], Sequence[float]]
        | Mapping[str, Callable[[float], float]]
        | None = None,
        dt: float = 1e-3,
        rtol: float = 1e-8,
        atol: float = 1e-10,
        method: str = "LSODA",
    ) -> dict[str, np.ndarray]:
        """Integrate with :func:`scipy.integrate.solve_ivp`; return ``t``, ``x``, ``y`` on a ``dt`` grid.

        Parameters
        ----------
        t_end : float
            End time (s).
        x0 : sequence, optional
            Initial state (default zero).
        u : callable or mapping, optional
            ``u(t) -> inputs`` or ``{input name: f(t)}`` (default zero).
        dt : float, default 1e-3
            Output grid step (s); the grid includes ``t = 0``.
        rtol, atol : float
            Integrator tolerances.
        method : str, default "LSODA"
            Any :func:`~scipy.integrate.solve_ivp` method (stiff-capable by default).
        """
        from scipy.integrate import solve_ivp

        if not (t_end > 0 and np.isfinite(t_end)):
            raise ModelError(f"t_end must be a positive finite time, not {t_end!r}")
        n = len(self.states)
        x0a = np.zeros(n) if x0 is None else np.asarray(x0, float)
        if isinstance(u, Mapping):
            unknown = set(u) - set(self.inputs)
            if unknown:
                raise ModelError(f"unknown input(s) {sorted(unknown)}; inputs are {self.inputs}")
            fns = [u.get(name, lambda t: 0.0) for name in self.inputs]
            ufun = lambda t: [f(t) for f in fns]  # noqa: E731
        elif u is None:
            ufun = lambda t: np.zeros(len(self.inputs))  # noqa: E731
        else:
            ufun = u
        t_eval = np.arange(0.0, t_end + 0.5 * dt, dt)
        sol = solve_ivp(
            lambda t, x: self.rhs(t, x, ufun(t)),
            (0.0, float(t_eval[-1])),
            x0a,
            t_eval=t_eval,
            rtol=rtol,
            atol=atol,
            method=method,
        )
        if not sol.success:
            raise ModelError(f"integration failed: {sol.message}")
        X = sol.y.T
        Y = np.array([self.output(t, x, ufun(t)) for t, x in zip(sol.t, X, strict=True)])
        return {"t": sol.t, "x": X, "y": Y.reshape(len(sol.t), len(self.outputs))}
