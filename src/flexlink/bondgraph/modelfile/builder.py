"""The builder: a validated model file made into a :class:`~flexlink.bondgraph.graph.BondGraph`.

:class:`ModelFile` holds what the loader validated; :meth:`ModelFile.build` turns
it into a bond graph for a set of parameter values through the engine's public
API only (everything a file says can be written in Python), after checking the
model's estimated cost against the limit.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from ...core.linear import LinearModel
from ...errors import ModelError, ModelFileError, ParameterError
from ..causality import assign_causality
from ..elements import Input
from ..equations import linearize_flat
from ..expr import Expression
from ..graph import BondGraph, Capsule
from ..params import ParameterSet
from .schema import (
    MAX_ELIMINATION,
    NAME_RE,
    _attach,
    _ContainerSpec,
    _InstanceSpec,
    _r,
    _Value,
)
from .source import LineIndex

__all__ = ["ModelFile"]


class ModelFile:
    """A loaded, validated model file.

    Attributes
    ----------
    path : str
        The file (or the ``source`` label of text).
    name, description : str
    parameters : ParameterSet
        The file's typed parameters.
    values : dict
        Parameter values resolved from the defaults and the overrides given at load.
    roles : dict
        Physical roles -> state or output names (``[roles]``).
    """

    def __init__(
        self,
        *,
        path: str,
        name: str,
        description: str,
        parameters: ParameterSet,
        derived: list[tuple[str, _Value, int | None]],
        top: _ContainerSpec,
        capsules: dict[str, _ContainerSpec],
        capsule_order: list[str],
        roles: dict[str, tuple[str, int | None]],
        signals: tuple[list[str], list[Any], dict[str, tuple[Any, int | None]]],
        lines: LineIndex,
        max_elements: int,
    ):
        self.path = path
        self.name = name
        self.description = description
        self.parameters = parameters
        self._derived = derived
        self._top = top
        self._capsules = capsules
        self._capsule_order = capsule_order
        self._roles = roles
        self._inputs, self._states, self._initial = signals
        self._lines = lines
        self._max_elements = max_elements
        self.values: dict[str, Any] = parameters.defaults()

    @property
    def roles(self) -> dict[str, str]:
        return {k: v for k, (v, _line) in self._roles.items()}

    def __repr__(self) -> str:
        return f"ModelFile({self.path!r}, name={self.name!r})"

    # ------------------------------------------------------------------
    def error(self, exc: ModelError, line: int | None = None) -> ModelError:
        """``exc`` with this file (and a line, guessed from the message if not given)."""
        return _attach(exc, self.path, line if line is not None else self._guess_line(exc))

    def _guess_line(self, exc: ModelError) -> int | None:
        if exc.line is not None:
            return exc.line
        tokens = re.findall(r"'([^']+)'", exc.detail) + re.findall(r"[\w.:]+", exc.detail)
        for token in tokens:
            base = token.split(":", 1)[0]
            for cand in (base, base.split(".")[-1], base.split(".")[0]):
                if cand and NAME_RE.match(cand):
                    ln = self._lines.named(cand)
                    if ln is not None:
                        return ln
        return None

    def resolve(self, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Parameter values: defaults updated by ``overrides``, each validated."""
        try:
            return self.parameters.resolve(overrides)
        except ModelError as exc:
            raise _attach(exc, self.path, exc.line) from exc

    def numeric_values(self, values: Mapping[str, Any]) -> dict[str, float]:
        """Numeric parameters and derived quantities as floats."""
        env: dict[str, float] = {}
        for p in self.parameters:
            if p.kind != "choice":
                env[p.name] = float(values[p.name])
        for name, val, line in self._derived:
            try:
                env[name] = _num(val, env)
            except ModelError as exc:
                raise _attach(exc, self.path, line, f"derived quantity {_r(name)}: ") from exc
        return env

    def build(self, values: Mapping[str, Any] | None = None) -> Any:
        """Build the :class:`~flexlink.bondgraph.graph.BondGraph` for ``values``.

        Parameters
        ----------
        values : mapping, optional
            Parameter values or overrides (validated); default: :attr:`values`.

        Returns
        -------
        BondGraph
            Flattened once to check its connections.
        """
        vals = self.resolve(self.values if values is None else {**self.values, **values})
        checked, self._checked = getattr(self, "_checked", None), None
        if checked is not None and checked[0] == vals:
            return checked[1]  # the graph the load-time check built, handed out once
        try:
            return self._build(vals)
        except ModelError as exc:
            raise self.error(exc) from exc
        except (RecursionError, MemoryError, OverflowError) as exc:
            raise ModelFileError(
                f"model too large or too deeply nested ({type(exc).__name__})", file=self.path
            ) from exc

    def linearize(self, graph: BondGraph) -> LinearModel:
        """Linearise ``graph`` (built from this file), within the elimination limit.

        After causality assignment the storage ports in derivative causality are
        counted: eliminating ``n_d`` of them across ``n_b`` bonds costs up to
        ``n_d * n_b``, and a model above :data:`MAX_ELIMINATION` is refused before
        the work starts. Errors name this file.
        """
        try:
            flat = graph.flatten()
            caus = assign_causality(flat)
            cost = len(caus.derivative) * len(flat.bonds)
            if cost > MAX_ELIMINATION:
                raise ModelFileError(
                    f"{len(caus.derivative)} storage ports in derivative causality across "
                    f"{len(flat.bonds)} bonds: eliminating them costs about {cost:.3g}, more than "
                    f"the limit {MAX_ELIMINATION:.3g} (give the rigidly joined inertias as one)",
                    file=self.path,
                )
            return linearize_flat(flat, caus)
        except ModelError as exc:  # causality conflicts etc.: name the file
            raise self.error(exc) from exc

    def check(self) -> None:
        """Build once with :attr:`values` (connection errors surface at load)."""
        g = self.build()
        self._checked = (dict(self.values), g)

    # ------------------------------------------------------------------
    def _build(self, vals: dict[str, Any]) -> Any:
        env = self.numeric_values(vals)
        counts = _RepeatCounter(self, env, vals)
        total = counts.total(self._top)
        if total > self._max_elements:
            raise ModelFileError(
                f"the model would have an estimated cost of {total} (elements, bonds and "
                f"field-matrix entries after expanding capsules), more than the limit "
                f"{self._max_elements}",
                file=self.path,
            )
        g = BondGraph(self.name)
        g.source_file = self.path
        for p in self.parameters:
            if p.kind != "choice":
                g.param(p.name, vals[p.name])
        for name, val, _line in self._derived:
            g.param(name, val.data.text if val.kind == "expr" else val.data)
        caps: dict[str, Any] = {}
        for cname in self._capsule_order:
            cs = self._capsules[cname]
            defaults = {k: _engine_value(v, env, cs) for k, v in cs.cparams.items()}
            cap = Capsule(cname, cs.ports, defaults)
            self._fill(cap, cs, env, vals, caps, counts)
            for port in cs.ports:
                target = self._resolve_ref(cs, cs.expose[port], counts, vals, None)
                cap.expose(port, target)
            caps[cname] = cap
        for name in self._inputs:
            g.input(name)
        self._fill(g, self._top, env, vals, caps, counts, outputs=False)
        for st in self._states:
            try:
                if st.angle is not None:
                    g.angle(
                        st.symbol, self._resolve_path(self._top, st.angle, counts, vals, st.line)
                    )
                else:
                    el = self._resolve_path(self._top, st.element, counts, vals, st.line)
                    g.state(st.symbol, el, st.port)
            except ModelError as exc:
                raise self.error(exc, st.line) from exc
        for key, (val, line) in self._initial.items():
            try:
                g.initial(key, _num(val, env))
            except ModelError as exc:
                raise self.error(exc, line) from exc
        self._fill_outputs(g, self._top, env, vals, counts)
        g.flatten()  # connection checks: dangling ports, doubly bonded ports, ...
        return g

    def _fill(
        self,
        cont: Any,
        cs: _ContainerSpec,
        env: dict[str, float],
        vals: dict[str, Any],
        caps: dict[str, Any],
        counts: _RepeatCounter,
        *,
        outputs: bool = True,
    ) -> None:
        for es in cs.elements:
            if not es.when.holds(vals):
                continue
            params = {k: _engine_value(v, env, cs) for k, v in es.params.items()}
            try:
                cont.add(es.kind, es.name, **params)
            except ModelError as exc:
                raise self.error(exc, es.line) from exc
        for ins in cs.instances:
            if not ins.when.holds(vals):
                continue
            params = {k: _engine_value(v, env, cs) for k, v in ins.params.items()}
            try:
                if ins.repeat is None:
                    cont.add_capsule(caps[ins.capsule], ins.name, **params)
                else:
                    n = counts.count(ins)
                    cont.chain(caps[ins.capsule], ins.name, n, link=ins.link, **params)
            except ModelError as exc:
                raise self.error(exc, ins.line) from exc
        for bs in cs.bonds:
            if not bs.when.holds(vals):
                continue
            a = self._resolve_ref(cs, bs.a, counts, vals, bs.line)
            b = self._resolve_ref(cs, bs.b, counts, vals, bs.line)
            try:
                cont.bond(a, b)
            except ModelError as exc:
                raise self.error(exc, bs.line) from exc
        if outputs:
            self._fill_outputs(cont, cs, env, vals, counts)

    def _fill_outputs(
        self,
        cont: Any,
        cs: _ContainerSpec,
        env: dict[str, float],
        vals: dict[str, Any],
        counts: _RepeatCounter,
    ) -> None:
        for os_ in cs.outputs:
            if not os_.when.holds(vals):
                continue
            gain = 1.0 if os_.gain is None else _num(os_.gain, env)
            try:
                if os_.expr is not None:
                    cont.output(os_.name, expr=os_.expr, gain=gain)
                    continue
                el = self._resolve_path(cs, os_.element, counts, vals, os_.line)
                cont.output(os_.name, el, os_.variable, gain=gain)
            except ModelError as exc:
                raise self.error(exc, os_.line) from exc

    def _resolve_path(
        self,
        cs: _ContainerSpec,
        path: str,
        counts: _RepeatCounter,
        vals: Mapping[str, Any],
        line: int | None,
    ) -> str:
        """Replace ``first``/``last`` copy aliases of chained instances in a dotted path."""
        parts = path.split(".")
        out: list[str] = []
        cur: _ContainerSpec | None = cs
        i = 0
        while i < len(parts):
            comp = parts[i]
            out.append(comp)
            ins = cur.instance(comp) if cur is not None else None
            i += 1
            if ins is None:
                cur = None
                continue
            if ins.repeat is not None and i < len(parts):
                n = counts.count(ins)
                idx = parts[i]
                if idx == "first":
                    idx = "1"
                elif idx == "last":
                    idx = str(n)
                if not idx.isdigit() or not 1 <= int(idx) <= n:
                    raise ModelFileError(
                        f"{path!r}: instance {comp!r} has copies 1..{n} (or 'first', 'last'), "
                        f"not {parts[i]!r}",
                        file=self.path,
                        line=line,
                    )
                out.append(idx)
                i += 1
            cur = self._capsules.get(ins.capsule)
        return ".".join(out)

    def _resolve_ref(
        self,
        cs: _ContainerSpec,
        ref: str,
        counts: _RepeatCounter,
        vals: Mapping[str, Any],
        line: int | None,
    ) -> str:
        name, sep, port = ref.partition(":")
        ins = cs.instance(name)
        if ins is not None and ins.repeat is not None:
            # a bond to the whole chain: its free end ports
            cap = self._capsules[ins.capsule]
            link = ins.link or (cap.ports[-1], cap.ports[0])
            n = counts.count(ins)
            if port == link[1]:
                return f"{name}.1:{port}"
            if port == link[0]:
                return f"{name}.{n}:{port}"
            raise ModelFileError(
                f"bond end {ref!r}: chain {_r(name)} exposes port {link[1]!r} of its first copy "
                f"and {link[0]!r} of its last; name a copy for other ports "
                f"('{name}.first:{port}', '{name}.3:{port}', '{name}.last:{port}')",
                file=self.path,
                line=line,
            )
        return self._resolve_path(cs, name, counts, vals, line) + sep + port


class _RepeatCounter:
    """Evaluates repeat counts once per build, and the total element count."""

    def __init__(self, mf: ModelFile, env: dict[str, float], vals: dict[str, Any]):
        self.mf = mf
        self.env = env
        self.vals = vals
        self._cache: dict[int, int] = {}
        self._sizes: dict[str, int] = {}

    def count(self, ins: _InstanceSpec) -> int:
        key = id(ins)
        if key in self._cache:
            return self._cache[key]
        assert ins.repeat is not None  # noqa: S101 - internal invariant, not input checking
        try:
            v = ins.repeat.evaluate(self.env)
        except ModelError as exc:
            raise _attach(
                exc, self.mf.path, ins.repeat_line, f"instance {ins.name!r} repeat: "
            ) from exc
        if v != int(v) or v < 1:
            raise ParameterError(
                f"instance {ins.name!r}: repeat = {ins.repeat.text!r} = {v:g} must be an "
                "integer >= 1",
                file=self.mf.path,
                line=ins.repeat_line,
            )
        if v > self.mf._max_elements:
            raise ParameterError(
                f"instance {ins.name!r}: repeat = {v:g} exceeds the limit {self.mf._max_elements}",
                file=self.mf.path,
                line=ins.repeat_line,
            )
        self._cache[key] = int(v)
        return int(v)

    def total(self, cs: _ContainerSpec) -> int:
        """Estimated cost of ``cs`` expanded: elements, bonds and field-matrix entries.

        The cost of flattening, causality and assembly grows with these counts, so
        a model is refused on its cost, not only on its number of elements.
        """
        n = sum(_element_cost(e) for e in cs.elements if e.when.holds(self.vals))
        n += sum(1 for b in cs.bonds if b.when.holds(self.vals))
        for ins in cs.instances:
            if not ins.when.holds(self.vals):
                continue
            reps = 1 if ins.repeat is None else self.count(ins)
            if ins.capsule not in self._sizes:
                self._sizes[ins.capsule] = self.total(self.mf._capsules[ins.capsule])
            n += reps * self._sizes[ins.capsule] + (reps - 1)  # the bonds joining the copies
            if n > self.mf._max_elements:
                return n
        return n


def _element_cost(es: Any) -> int:
    """One per element, plus the entries of a field's matrix."""
    cost = 1
    for v in es.params.values():
        if v.kind == "matrix":
            cost += len(v.data) ** 2
    return cost


def _num(val: _Value, env: Mapping[str, float]) -> float:
    if val.kind == "num":
        return float(val.data)
    return val.data.evaluate(env)


def _engine_value(val: _Value, env: Mapping[str, float], cs: _ContainerSpec) -> Any:
    """Convert a validated value to what BondGraph.add / add_capsule accept."""
    if val.kind == "num":
        return val.data
    if val.kind == "expr":
        return val.data.text  # the engine resolves it in scope (symbols on the symbolic path)
    if val.kind == "input":
        return Input(val.data)
    if val.kind == "time":
        expr: Expression = val.data
        base = {n: env[n] for n in expr.names if n != "t"}
        return _TimeFunction(expr, base)
    if val.kind == "matrix":
        return [[_engine_value(x, env, cs) for x in row] for row in val.data]
    return val.data


class _TimeFunction:
    """A source value or modulus given as an expression of time ``t``."""

    def __init__(self, expr: Expression, base: dict[str, float]):
        self.expr = expr
        self.base = base

    def __call__(self, t: float) -> float:
        return self.expr.evaluate({**self.base, "t": float(t)})

    def __repr__(self) -> str:
        return f"<function of t: {self.expr.text}>"
