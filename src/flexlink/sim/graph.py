"""Simulating a bond graph directly: linear by exact ZOH, nonlinear with ``solve_ivp``.

Examples
--------
A mass on a hardening spring released from 0.5 m:

>>> from flexlink.bondgraph import BondGraph
>>> g = BondGraph("duffing")
>>> for kind, name, kw in [("1", "v", {}), ("I", "m", {"I": 2.0}),
...                        ("C", "k", {"law": lambda q: 4.0 * q + q**3}), ("Df", "vel", {})]:
...     _ = g.add(kind, name, **kw)
>>> for a, b in [("v", "m"), ("v", "k"), ("v", "vel")]:
...     _ = g.bond(a, b)
>>> r = simulate_graph(g, t_end=1.0, x0=[0.5, 0.0])
>>> r.meta["method"], r.states, round(float(r.state("k.q")[0]), 3)
('solve_ivp', ['k.q', 'm.p'], 0.5)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .linear import simulate, simulate_nonlinear
from .results import SimResult

__all__ = ["simulate_graph", "is_nonlinear"]


def is_nonlinear(graph: Any) -> bool:
    """Whether ``graph`` needs the nonlinear path (laws, time-varying or state-dependent
    moduli, controlled sources, output expressions)."""
    flat = graph.flatten()
    if getattr(flat, "state_dependent", False):
        return True
    for el in flat.elements.values():
        p = el.params
        if "law" in p:
            return True
        if el.kind in ("MTF", "MGY") and callable(p.get("n", p.get("r"))):
            return True
    return False


def simulate_graph(
    graph: Any,
    u: Any = None,
    *,
    t_end: float = 5.0,
    dt: float = 1e-3,
    x0: Any = None,
    method: str | None = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
) -> SimResult:
    """Simulate a :class:`~flexlink.bondgraph.graph.BondGraph` on the grid ``0, dt, ..., t_end``.

    A linear graph is linearised and simulated exactly (zero-order hold); a graph
    with nonlinear laws or time-varying moduli is integrated with
    :func:`scipy.integrate.solve_ivp` through
    :class:`~flexlink.bondgraph.nonlinear.NonlinearSystem`. Sources with a constant or a
    function of time drive themselves; ``u`` gives the external inputs.

    Parameters
    ----------
    graph : BondGraph
    u : signal, float, callable or array, optional
        The external inputs (``Input`` sources), as for :func:`~flexlink.sim.simulate`.
    t_end, dt : float
        End time and output step (s).
    x0 : array_like, optional
        Initial state (energy variables, in the graph's state order).
    method : str, optional
        ``"zoh"`` (linear graphs, default for them) or a ``solve_ivp`` method
        (default ``"LSODA"`` for nonlinear graphs).
    rtol, atol : float
        Integrator tolerances (nonlinear path).
    """
    if not is_nonlinear(graph) and method in (None, "zoh", "foh"):
        lin = graph.linearize()
        r = simulate(lin, u, t_end=t_end, dt=dt, x0=x0, method=method or "zoh")
        r.meta["method"] = method or "zoh"
        return r
    from ..bondgraph.nonlinear import NonlinearSystem

    nl = NonlinearSystem(graph)
    x0v = nl.x0.copy() if x0 is None else np.asarray(x0, float)  # the graph's initial state
    if nl.inputs:
        rhs, out = nl.rhs, nl.output
    else:  # no external input: ignore the placeholder the simulator passes
        rhs = lambda t, x, _u: nl.rhs(t, x, None)  # noqa: E731
        out = lambda t, x, _u: nl.output(t, x, None)  # noqa: E731
    r = simulate_nonlinear(
        rhs,
        x0v,
        u,
        t_end=t_end,
        dt=dt,
        output=out,
        states=nl.states,
        outputs=nl.outputs,
        inputs=nl.inputs,
        method=method or "LSODA",
        rtol=rtol,
        atol=atol,
    )
    r.meta["method"] = "solve_ivp"
    return r
