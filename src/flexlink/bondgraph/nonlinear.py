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

from ..core.linear import LinearModel
from ..errors import CausalityError, ModelError
from .causality import assign_causality
from .elements import Input
from .flat import merge_groups, natural_key
from .laws import LAWS, SOURCES, STORAGE, field_matrix, is_zero_source, source_value, state_name

__all__ = ["NonlinearSystem"]


class _CausalContext:
    """What a law's ``causal`` method writes into: one operation per variable it sets."""

    def __init__(self, caus: Any, pidx: dict, inputs: list[str], d_slots: dict):
        self.sets = caus.sets_effort
        self.pidx = pidx
        self.inputs = inputs
        self.integral = set(caus.integral)
        self._d_slots = d_slots
        self.ops: dict[int, tuple[list[int], Callable[..., float]]] = {}

    def d_slot(self, name: str, port: str) -> int:
        """Where the derivative of a dependent storage port's energy variable is held."""
        return self._d_slots[(name, port)]

    def define(self, var: int, deps: list[int], fn: Callable[..., float]) -> None:
        self.ops[var] = (deps, fn)

    def modulus(self, el: Any) -> Callable[[float, Any, Any], float]:
        """The modulus of a two-port as a function ``m(t, z, u)``."""
        mod = el.params["n" if el.kind in ("TF", "MTF") else "r"]
        if getattr(mod, "state_dependent", False):
            return mod.value
        if callable(mod):
            return lambda t, z, u, fn=mod: fn(t)
        return lambda t, z, u, c=float(mod): c


class NonlinearSystem:
    """``dx/dt = F(t, x, u)``, ``y = G(t, x, u)`` of a bond graph, evaluated numerically.

    Storage in derivative causality (inertias rigidly joined to others, e.g. the
    point masses of a rigid arm seen through state-modulated transformers) is
    eliminated at every evaluation: the causal computation is linear in the
    derivatives ``d`` of the dependent energy variables, each dependent port's
    received co-energy variable ``r(t, x)`` does not involve them, and
    ``d = M dr/dt`` with ``dr/dt = dr/dt|_x + (dr/dx) dx/dt`` (derivatives by
    complex step through the compiled program) closes a small linear system.

    Parameters
    ----------
    graph : BondGraph or FlatGraph
        The model; nonlinear laws and time functions are Python callables, state-
        and input-dependent moduli and sources expressions (see
        :mod:`~flexlink.bondgraph.signals`).

    Attributes
    ----------
    states, inputs, outputs : list of str
        As on the linear path (inputs: sources given as ``Input``, then the declared
        inputs).
    x0 : ndarray
        The initial state (the graph's initial conditions, default zero).
    """

    def __init__(self, graph: Any):
        flat = graph.flatten() if hasattr(graph, "flatten") else graph
        caus = assign_causality(flat)
        self.flat = flat
        els = flat.elements
        names = flat.names
        ports = [(n, p) for n in names if els[n].kind in STORAGE for p in els[n].ports]
        integral = set(caus.integral)
        integ = [p for p in ports if p in integral]
        dep = [p for p in ports if p not in integral]
        group_of, reps, usign = merge_groups(flat, integ)
        self._group = np.array([group_of[a] for a in range(len(integ))], dtype=int)
        self._usign = np.array([usign[a] for a in range(len(integ))], dtype=float)
        self._reps = np.array(reps, dtype=int)
        self.states = [
            state_name(els[integ[a][0]].kind, *integ[a], len(els[integ[a][0]].ports) == 1)
            for a in reps
        ]
        pidx = {p: i for i, p in enumerate(integ)}
        self._pidx = pidx
        self.inputs = _inputs(flat, names)
        nvar = 2 * len(flat.bonds)
        self._d_slots = {p: nvar + k for k, p in enumerate(dep)}
        self._dep = dep
        for el in els.values():
            for v in el.params.values():
                if getattr(v, "state_dependent", False):
                    v.bind(pidx, self.inputs)
        ctx = _CausalContext(caus, pidx, self.inputs, self._d_slots)
        for n in names:
            LAWS[els[n].kind].causal(els[n], ctx)
        self._order = _causal_order(ctx.ops, flat)
        self._read_var, self._read_sign = _rate_reads(els, integ)
        self._nvar = nvar
        if dep:
            self._dep_var, self._dep_sign = _rate_reads(els, dep, co_energy=True)
            self._dep_law = _dependent_laws(els, dep)
        self._time_funcs = any(
            callable(v)
            and not isinstance(v, Input)
            and not getattr(v, "state_dependent", False)
            or getattr(v, "uses_time", False)
            for el in els.values()
            for v in el.params.values()
        )
        self._outputs_setup(flat, pidx)
        self.x0 = self._initial_state(flat)

    # -- set-up helpers ---------------------------------------------------------
    def _outputs_setup(self, flat: Any, pidx: dict) -> None:
        els = flat.elements
        self.outputs = sorted(flat.detectors, key=natural_key) + list(flat.outputs)
        self._out: list[Callable[[np.ndarray, np.ndarray], Any]] = []
        for oname in self.outputs:
            g = flat.gains.get(oname, 1.0)
            if oname in flat.detectors:
                j = els[flat.detectors[oname]]
                b = next(iter(j.bonds.values()))
                idx = 2 * b + (0 if els[oname].kind == "De" else 1)
                self._out.append(lambda env, z, idx=idx, g=g: g * env[idx])
                continue
            elname, var = flat.outputs[oname]
            el = els[elname]
            if var in ("q", "p", "state") or var.startswith(("q[", "p[")):
                port = el.ports[0] if "[" not in var else var[var.index("[") + 1 : -1]
                if (elname, port) not in pidx:
                    raise ModelError(
                        f"output {oname!r}: {elname!r} is in derivative causality (not a state)"
                    )
                j = pidx[(elname, port)]
                self._out.append(lambda env, z, j=j, g=g: g * z[j])
                continue
            v, _, port = var.partition(":")
            if el.kind in ("0", "1"):
                b = next(iter(el.bonds.values()))
                sg = 1.0
            else:
                port = port or el.ports[0]
                b = el.bonds[port]
                sg = float(el.signs[port]) if v == "f" else 1.0
            idx = 2 * b + (0 if v == "e" else 1)
            self._out.append(lambda env, z, idx=idx, c=g * sg: c * env[idx])
        self._out_exprs = []
        for oname, fn in flat.output_exprs.items():
            fn.bind(pidx, self.inputs)
            sig = [self.outputs.index(s) for s in fn.signals]
            self._out_exprs.append((fn, sig, flat.gains.get(oname, 1.0)))
            self.outputs.append(oname)

    def _initial_state(self, flat: Any) -> np.ndarray:
        x0 = np.zeros(len(self.states))
        sym_of = {f"{el}": s for s, (el, _p) in flat.state_symbols.items()}
        for key, value in flat.initial.items():
            name = key
            if key in flat.state_symbols:
                el, port = flat.state_symbols[key]
                fe = flat.elements[el]
                name = state_name(fe.kind, el, port, len(fe.ports) == 1)
            if name not in self.states:
                raise ModelError(
                    f"initial value for {key!r}: not a state ({', '.join(self.states)})"
                    + ("" if key not in sym_of else "")
                )
            x0[self.states.index(name)] = value
        return x0

    # -- evaluation ---------------------------------------------------------------
    def _program(self, t: Any, z: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Every bond variable, one column per point (``z``, ``u``, ``d``: one column each)."""
        env = np.zeros((self._nvar + d.shape[0], z.shape[1]), dtype=np.result_type(z, u, d))
        env[self._nvar :] = d
        for v, fn in self._order:
            env[v] = fn(env, t, z, u)
        return env

    def _check(
        self, x: Sequence[float], u: Sequence[float] | None
    ) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        if x.shape != (len(self.states),):
            raise ModelError(f"state vector has shape {x.shape}; expected ({len(self.states)},)")
        uu = np.zeros(len(self.inputs)) if u is None else np.asarray(u, dtype=float)
        if uu.shape != (len(self.inputs),):
            raise ModelError(f"input vector has shape {uu.shape}; expected ({len(self.inputs)},)")
        return x, uu

    def _z(self, x: np.ndarray) -> np.ndarray:
        """Formal states of the integral ports from the states (columns of ``x``)."""
        return self._usign[:, None] * x[self._group]

    def _solve(self, t: float, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bond variables and the state derivative at one point."""
        nd = len(self._dep)
        n = len(self.states)
        z = self._z(x[:, None])
        uc = u[:, None]
        if not nd:
            env = self._program(t, z, uc, np.zeros((0, 1)))
            return env[:, 0], (self._read_sign * env[self._read_var, 0])[self._reps]
        # columns: d = 0, then d = e_k (the program is linear in d)
        D = np.concatenate([np.zeros((nd, 1)), np.eye(nd)], axis=1)
        env = self._program(t, np.repeat(z, nd + 1, axis=1), np.repeat(uc, nd + 1, axis=1), D)
        rates = (self._read_sign[:, None] * env[self._read_var])[self._reps]
        a, Ad = rates[:, 0], rates[:, 1:] - rates[:, :1]
        r = self._dep_sign[:, None] * env[self._dep_var]
        if np.any(np.abs(r[:, 1:] - r[:, :1]) > 1e-12 * (1.0 + np.abs(r[:, :1]))):
            raise CausalityError(
                "storage elements in derivative causality coupled to each other cannot be "
                f"eliminated on the nonlinear path: {', '.join(sorted({p[0] for p in self._dep}))}"
            )
        # dr/dx and dr/du by complex step (the compiled program takes complex numbers)
        h = 1e-30
        m = len(u)
        X = np.concatenate([x[:, None] + 1j * h * np.eye(n), np.repeat(x[:, None], m, 1)], 1)
        U = np.concatenate([np.repeat(uc, n, axis=1), uc + 1j * h * np.eye(m)], axis=1)
        envc = self._program(t, self._z(X), U, np.zeros((nd, n + m)))
        J = (self._dep_sign[:, None] * envc[self._dep_var]).imag / h
        Jx = J[:, :n]
        if m and np.any(np.abs(J[:, n:]) > 1e-12 * (1.0 + np.abs(Jx).max(initial=0.0))):
            who = sorted({self._dep[i][0] for i in np.nonzero(np.abs(J[:, n:]).max(1))[0]})
            raise CausalityError(
                "storage in derivative causality driven directly by a source (its state "
                f"would need the derivative of an input): {', '.join(who)}"
            )
        Jt = np.zeros(nd)
        if self._time_funcs:
            dt = 1e-6 * max(1.0, abs(t))
            zz, u2, d2 = np.repeat(z, 2, axis=1), np.repeat(uc, 2, axis=1), np.zeros((nd, 2))
            rp = self._program(t + dt, zz[:, :1], u2[:, :1], d2[:, :1])[self._dep_var, 0]
            rm = self._program(t - dt, zz[:, :1], u2[:, :1], d2[:, :1])[self._dep_var, 0]
            Jt = self._dep_sign * (rp - rm) / (2 * dt)
        # d = M (Jt + Jx (a + Ad d))
        M = self._dep_law
        lhs = np.eye(nd) - M @ Jx @ Ad
        d = np.linalg.solve(lhs, M @ (Jt + Jx @ a))
        xdot = a + Ad @ d
        env_d = env[:, 0] + (env[:, 1:] - env[:, :1]) @ d
        return np.real(env_d), np.real(xdot)

    def rhs(self, t: float, x: Sequence[float], u: Sequence[float] | None = None) -> np.ndarray:
        """``dx/dt`` at time ``t``, state ``x`` and input ``u``."""
        xa, uu = self._check(x, u)
        return self._solve(t, xa, uu)[1]

    def output(self, t: float, x: Sequence[float], u: Sequence[float] | None = None) -> np.ndarray:
        """The outputs (detectors, declared outputs, then output expressions) at ``t``, ``x``, ``u``."""
        xa, uu = self._check(x, u)
        env, _ = self._solve(t, xa, uu)
        z = self._z(xa[:, None])[:, 0]
        y = [float(np.real(f(env, z))) for f in self._out]
        for fn, sig, g in self._out_exprs:
            y.append(g * float(np.real(fn.value(t, z, uu, [y[i] for i in sig]))))
        return np.array(y)

    def linearize(
        self,
        x0: Sequence[float] | None = None,
        u0: Sequence[float] | None = None,
        *,
        t: float = 0.0,
        name: str | None = None,
    ) -> LinearModel:
        """The linear model about ``(x0, u0)`` (default: the initial state, zero input).

        ``A = dF/dx``, ``B = dF/du``, ``C = dG/dx``, ``D = dG/du`` by fourth-order central
        differences (steps ``1e-3 (1 + |x_i|)``; truncation and round-off both of
        order 1e-12 relative). Entries below ``1e-10`` of their matrix's largest are
        zero to that accuracy and are set to zero (a rigid-body mode stays exactly
        singular).
        """
        x = self.x0.copy() if x0 is None else np.asarray(x0, dtype=float)
        u = np.zeros(len(self.inputs)) if u0 is None else np.asarray(u0, dtype=float)
        self._check(x, u)

        def jac(f: Callable[[np.ndarray, np.ndarray], np.ndarray], wrt_x: bool) -> np.ndarray:
            v0 = x if wrt_x else u
            cols = []
            for i in range(len(v0)):
                h = 1e-3 * (1.0 + abs(v0[i]))
                e = np.zeros(len(v0))
                e[i] = h

                def at(k: float, e: np.ndarray = e) -> np.ndarray:
                    return f(x + k * e, u) if wrt_x else f(x, u + k * e)

                cols.append((8 * (at(1) - at(-1)) - (at(2) - at(-2))) / (12 * h))
            n_out = len(f(x, u))
            J = np.array(cols).T if cols else np.zeros((n_out, 0))
            if J.size:
                J[np.abs(J) < 1e-10 * np.abs(J).max()] = 0.0
            return J

        F = lambda xx, uu: self.rhs(t, xx, uu)  # noqa: E731
        G = lambda xx, uu: self.output(t, xx, uu)  # noqa: E731
        meta = {"operating_point": {"x": x.tolist(), "u": u.tolist(), "t": t}, "nonlinear": True}
        return LinearModel(
            jac(F, True),
            jac(F, False),
            jac(G, True).reshape(len(self.outputs), len(self.states)),
            jac(G, False).reshape(len(self.outputs), len(self.inputs)),
            states=self.states,
            inputs=self.inputs,
            outputs=self.outputs,
            name=name or self.flat.name,
            meta=meta,
        )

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
        x0a = self.x0.copy() if x0 is None else np.asarray(x0, float)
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


def _inputs(flat: Any, names: list[str]) -> list[str]:
    """Sources given as ``Input`` (in name order), then the declared inputs."""
    out = []
    for n in names:
        el = flat.elements[n]
        if el.kind in SOURCES and not is_zero_source(el):
            v = source_value(el)
            if isinstance(v, Input):
                out.append(v.name)
    for n in flat.declared_inputs:
        if n in out:
            raise ModelError(f"input {n!r} is both declared and given by a source")
        out.append(n)
    if len(set(out)) != len(out):
        dup = sorted({x for x in out if out.count(x) > 1})
        raise ModelError(f"input name(s) {dup} used by more than one source")
    return out


def _causal_order(ops: dict, flat: Any) -> list[tuple[int, Callable[..., Any]]]:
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
        ) from exc
    return [(v, ops[v][1]) for v in order if v in ops]


def _rate_reads(
    els: Mapping[str, Any], ports: list[tuple[str, str]], co_energy: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Variable and sign giving each port's rate (or, ``co_energy``, its received co-energy)."""
    var, sign = [], []
    for name, port in ports:
        el = els[name]
        b = el.bonds[port]
        if (el.kind in ("C", "CF")) != co_energy:  # a flow, signed
            var.append(2 * b + 1)
            sign.append(float(el.signs[port]))
        else:
            var.append(2 * b)
            sign.append(1.0)
    return np.array(var, dtype=int), np.array(sign)


def _dependent_laws(els: Mapping[str, Any], dep: list[tuple[str, str]]) -> np.ndarray:
    """``M`` with ``z_dep = M r``: the inverse constitutive law of the dependent ports."""
    nd = len(dep)
    M = np.zeros((nd, nd))
    at = {p: k for k, p in enumerate(dep)}
    for name in dict.fromkeys(p[0] for p in dep):
        el = els[name]
        if any(el.params.get("law") is not None for _ in [0]):
            raise CausalityError(
                f"{name!r}: a nonlinear law in derivative causality is not supported"
            )
        idx = [at[(name, p)] for p in el.ports]
        M[np.ix_(idx, idx)] = np.linalg.inv(field_matrix(el))
    return M
