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
from .flat import merge_groups, natural_key
from .laws import LAWS, is_zero_source, state_name

__all__ = ["NonlinearSystem"]


class _CausalContext:
    """What a law's ``causal`` method writes into: one operation per variable it sets."""

    def __init__(self, caus: Any, pidx: dict, inputs: list[str]):
        self.sets = caus.sets_effort
        self.pidx = pidx
        self.inputs = inputs
        self.ops: dict[int, tuple[list[int], Callable[..., float]]] = {}

    def define(self, var: int, deps: list[int], fn: Callable[..., float]) -> None:
        self.ops[var] = (deps, fn)

    def modulus(self, el: Any) -> Callable[[float, Any, Any], float]:
        """The modulus of a two-port as a function ``m(t, z, u)``."""
        mod = el.params["n" if el.kind in ("TF", "MTF") else "r"]
        if getattr(mod, "state_dependent", False):
            return mod.value
        if callable(mod):
            return lambda t, z, u, fn=mod: float(fn(t))
        return lambda t, z, u, c=float(mod): c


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
            state_name(
                els[integ[a][0]].kind, integ[a][0], integ[a][1], len(els[integ[a][0]].ports) == 1
            )
            for a in reps
        ]
        self._reps = reps
        pidx = {p: i for i, p in enumerate(integ)}
        self._inputs_src = [
            n for n in names if els[n].kind in ("Se", "Sf") and not is_zero_source(els[n])
        ]
        self.inputs = []
        for n in self._inputs_src:
            v = els[n].params.get("effort", els[n].params.get("flow"))
            if isinstance(v, Input):
                self.inputs.append(v.name)
        ctx = _CausalContext(caus, pidx, self.inputs)
        for n in names:
            LAWS[els[n].kind].causal(els[n], ctx)
        ops = ctx.ops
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
