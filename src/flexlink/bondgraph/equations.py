"""The numeric path: linear ``A, B, C, D`` assembled directly with sparse matrices.

Method (no symbolic algebra, linear in the size of the graph for chain-like models):

1. Every bond has an effort and a flow variable. After causality assignment each
   variable is set by exactly one element, as a linear combination of other
   variables (matrix ``G``) and of *sources* (matrix ``H``): the energy variables
   ``z`` of every storage port (formal states), the inputs ``u`` and, for storage
   ports in derivative causality, the derivatives ``d = dz/dt``.
2. ``Z = (I - G)^-1 H`` gives every variable in terms of the sources. Without an
   algebraic loop ``G`` is nilpotent and ``Z`` is the finite sum of ``G^k H``; with a
   loop (through linear R elements) the sparse system is solved by LU, and a
   singular loop is reported by name.
3. Integral storage ports give ``dz_int/dt``; derivative ports give algebraic
   constraints ``Phi z = 0`` which are solved for ``z_dep = S z_int``: the
   dependent storage is merged into the independent ones, whose state becomes the
   generalised momentum (or displacement) ``(I - P_d S) z_int``.
4. Storage ports that integrate the same variable (C ports on one 1-junction, I
   ports on one 0-junction) are merged into one state.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import blas, lapack

from ..core.linear import LinearModel
from ..errors import CausalityError, ModelError
from .causality import Causality, assign_causality
from .diagnostics import Diagnostic
from .elements import Input
from .flat import FlatGraph, merge_groups, natural_key, no_gc
from .laws import (
    LAWS,
    SOURCES,
    STORAGE,
    Junction,
    field_matrix,
    is_zero_source,
    linear_one_ports,
    source_value,
    state_name,
)

__all__ = [
    "linearize",
    "linearize_flat",
    "element_diagnostics",
    "negative_elements",
    "Assembly",
    "assemble",
]


@dataclass
class Assembly:
    """Everything the numeric path computed (kept for outputs and diagnostics)."""

    flat: FlatGraph
    causality: Causality
    ports: list[tuple[str, str]]  # storage ports, formal-state order
    port_index: dict[tuple[str, str], int]
    inputs: list[str]
    input_sources: list[str]
    Z: Any  # variables x [z | u | d]: a CSR matrix or a _Product (read by _z_rows)
    n_z: int
    n_u: int
    algebraic_loops: list[list[str]]
    time_varying: list[str] = field(default_factory=list)  # two-ports linearised at t = 0
    # formal variables y (the columns of Z) and energy variables: z = T y; T is the
    # identity except on inertias in flow coordinates (blocks of their mass matrices)
    T: Any = None
    flow_coords: frozenset[str] = frozenset()
    port_elements: list[Any] = field(default_factory=list)  # the element of each port


class _LinearContext:
    """What a law's ``linear`` method writes into: the sparse ``G`` and ``H`` triplets."""

    def __init__(
        self,
        caus: Causality,
        pidx: dict,
        input_cols: dict[str, int],
        col_d: int,
        flow_coords: frozenset[str] = frozenset(),
    ):
        by = caus.effort_by.tolist()
        els = caus.graph.elements

        def sets(element: str, port: str) -> bool:
            # the element is the bond's tail when its port's sign is -1
            el = els[element]
            return by[el.bonds[port]] == (1 if el.signs[port] < 0 else 2)

        self.sets = sets
        self.effort_by = caus.effort_by
        self.flow_coords = flow_coords
        self.pidx = pidx
        self._input_cols = input_cols
        self.col_d = col_d
        self.inv_cache: dict = {}
        self.gr: list[int] = []
        self.gc: list[int] = []
        self.gv: list[float] = []
        self.hr: list[int] = []
        self.hc: list[int] = []
        self.hv: list[float] = []
        self.g_blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.h_blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.g_dense: list[_Block] = []
        self.time_varying: list[str] = []

    def input_column(self, source: str) -> int | None:
        return self._input_cols.get(source)

    def G(self, row: int, col: int, val: float) -> None:  # noqa: N802
        if val != 0.0:
            self.gr.append(row)
            self.gc.append(col)
            self.gv.append(val)

    def G_block(self, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray) -> None:  # noqa: N802
        if vals.size:
            r, c = np.broadcast_arrays(rows, cols)
            keep = vals != 0.0
            self.g_blocks.append((r[keep], c[keep], vals[keep]))

    def G_dense(self, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray) -> None:  # noqa: N802
        """A dense block ``G[rows[i], cols[j]] = vals[i, j]`` (distinct ``rows``, ``cols``),
        kept as such: entered into ``G`` in one operation, without index triplets."""
        if vals.size:
            self.g_dense.append(_Block(rows, cols, vals))

    def H_block(self, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray) -> None:  # noqa: N802
        if vals.size:
            keep = vals != 0.0
            self.h_blocks.append((rows[keep], cols[keep], vals[keep]))

    def H(self, row: int, col: int, val: float) -> None:  # noqa: N802
        if val != 0.0:
            self.hr.append(row)
            self.hc.append(col)
            self.hv.append(val)

    def note_modulus(self, el: Any) -> None:
        """Record a two-port whose modulus varies with time (linearised at t = 0)."""
        v = el.params["n" if el.kind in ("TF", "MTF") else "r"]
        if callable(v) and not isinstance(v, Input) and not getattr(v, "state_dependent", False):
            self.time_varying.append(el.name)


def assemble(flat: FlatGraph, caus: Causality | None = None) -> Assembly:
    """Steps 1-2 of the method: every bond variable in terms of the sources."""
    if caus is None:
        caus = assign_causality(flat)
    els = flat.elements
    bonds = flat.bonds
    nb = len(bonds)
    nv = 2 * nb
    ordered = flat.in_order()
    ports: list[tuple[str, str]] = []
    port_elements = []
    for el in ordered:
        if el.kind in STORAGE:
            if len(el.ports) == 1:
                ports.append((el.name, el.ports[0]))
                port_elements.append(el)
            else:
                ports.extend((el.name, p) for p in el.ports)
                port_elements.extend([el] * len(el.ports))
    pidx = dict(zip(ports, range(len(ports)), strict=True))
    s = len(ports)
    # a source of constant value 0 is a constraint (a clamp, a free end), not an input
    input_sources = [el.name for el in ordered if el.kind in SOURCES and not is_zero_source(el)]
    inputs = []
    for n in input_sources:
        v = els[n].params.get("effort", els[n].params.get("flow"))
        inputs.append(v.name if isinstance(v, Input) else n)
    if len(set(inputs)) != len(inputs):
        dup = sorted({x for x in inputs if inputs.count(x) > 1})
        raise ModelError(f"input name(s) {dup} used by more than one source")
    m = len(inputs)
    ncol = 2 * s + m
    col_u = s
    col_d = s + m

    flow_coords = _flow_coordinate_elements(flat, caus)
    ctx = _LinearContext(
        caus, pidx, {n: col_u + i for i, n in enumerate(input_sources)}, col_d, flow_coords
    )
    _write_laws(flat, ctx)
    # the dense blocks of a wide field stay dense (its outputs are crossed once, as one
    # block, by _neumann); narrow ones join the sparse G
    wide = [b for b in ctx.g_dense if len(b.cols) > _WIDE_ROW]
    narrow = [b for b in ctx.g_dense if len(b.cols) <= _WIDE_ROW]
    Gm = _triplets(ctx.gr, ctx.gc, ctx.gv, ctx.g_blocks, (nv, nv), narrow)
    Hm = _triplets(ctx.hr, ctx.hc, ctx.hv, ctx.h_blocks, (nv, ncol))
    loops = _algebraic_loops(Gm, flat, caus, wide)
    if not loops:
        Z = _neumann(Gm, Hm, factored=True, dense=wide)
    else:
        Gm = _with_blocks(Gm, wide)
        Msys = (sp.identity(nv, format="csc") - Gm.tocsc()).tocsc()
        try:
            lu = spla.splu(Msys)
        except RuntimeError as exc:
            names_ = "; ".join(", ".join(lp) for lp in loops)
            raise CausalityError(
                f"algebraic loop cannot be solved (singular): elements {names_}"
            ) from exc
        Zd = lu.solve(Hm.toarray()) if ncol else np.zeros((nv, 0))
        if not np.all(np.isfinite(Zd)):
            names_ = "; ".join(", ".join(lp) for lp in loops)
            raise CausalityError(f"algebraic loop cannot be solved: elements {names_}")
        Z = sp.csr_matrix(Zd)
    return Assembly(
        flat,
        caus,
        ports,
        pidx,
        inputs,
        input_sources,
        Z if isinstance(Z, _Product) else Z.tocsr(),
        s,
        m,
        loops,
        ctx.time_varying,
        _energy_map(els, pidx, s, flow_coords),
        flow_coords,
        port_elements,
    )


def _write_laws(flat: FlatGraph, ctx: _LinearContext) -> None:
    """Every element's causal relations into ``ctx``: junctions and plain C, I and R
    one-ports on arrays, the others one by one (in name order)."""
    junctions, others = [], []
    one_ports: dict[tuple[str, str], tuple[list, list[int]]] = {}
    flow_coords = ctx.flow_coords
    ordered = flat.in_order()
    col = 0  # the formal-state column of each storage element's first port
    for el in ordered:
        k = el.kind
        if k == "0" or k == "1":
            junctions.append(el)
            continue
        key = _ONE_PORT_PARAM.get(k)
        if key is not None:
            p = el.params
            if k == "C" and "K" in p:
                key = "K"
            if type(p.get(key)) is float and el.name not in flow_coords:
                group = one_ports.get((k, key))
                if group is None:
                    group = one_ports[k, key] = ([], [])
                group[0].append(el)
                group[1].append(col)
                if k != "R":
                    col += 1
                continue
        others.append(el)
        if k in STORAGE:
            col += len(el.ports)
    if not linear_one_ports(one_ports, ctx):  # one of them is faulty: report the first
        others = [el for el in ordered if el.kind not in ("0", "1")]
    for el in others:
        LAWS[el.kind].linear(el, ctx)
    Junction.linear_all(junctions, ctx.effort_by, ctx)


_ONE_PORT_PARAM = {"C": "C", "I": "I", "R": "R"}


def _triplets(
    rows: list, cols: list, vals: list, blocks: list, shape: tuple, dense: list = ()
) -> sp.csr_matrix:
    """A CSR matrix (duplicates summed) of scalar triplets, blocks of them and ``dense``
    blocks ``(rows, cols, values)`` (see :meth:`_LinearContext.G_dense`)."""
    if blocks:
        rows = np.concatenate([np.asarray(rows, dtype=np.int64)] + [b[0] for b in blocks])
        cols = np.concatenate([np.asarray(cols, dtype=np.int64)] + [b[1] for b in blocks])
        vals = np.concatenate([np.asarray(vals, dtype=float)] + [b[2] for b in blocks])
    out = sp.csr_matrix((vals, (rows, cols)), shape=shape)
    out.sum_duplicates()
    return _with_blocks(out, dense)


def _with_blocks(M: sp.csr_matrix, blocks: Any) -> sp.csr_matrix:  # noqa: N803
    """``M`` plus the dense blocks ``(rows, cols, values)`` (see :func:`_dense_block_csr`)."""
    for b in _blocks(blocks):
        M = M + _dense_block_csr(b.rows, b.cols, b.array(), M.shape)
    return M.tocsr()


def _dense_block_csr(
    rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape: tuple
) -> sp.csr_matrix:
    """The CSR matrix with ``vals[i, j]`` at ``(rows[i], cols[j])`` (distinct indices),
    its exact zeros left out, built directly (no COO triplets, no sort of the entries;
    its data may be a view of ``vals``)."""
    ro, co = np.argsort(rows, kind="stable"), np.argsort(cols, kind="stable")
    r_sorted, c_sorted = rows[ro], cols[co]
    in_order = np.array_equal(ro, np.arange(len(ro))) and np.array_equal(co, np.arange(len(co)))
    V = np.ascontiguousarray(vals if in_order else vals[np.ix_(ro, co)], dtype=float)
    idx_type = np.int32 if max(shape) < 2**31 - 1 and V.size < 2**31 - 1 else np.int64
    counts = np.zeros(shape[0], dtype=np.int64)
    nonzero = V != 0.0
    if nonzero.all():
        counts[r_sorted] = V.shape[1]
        data = V.ravel()
        indices = np.tile(c_sorted.astype(idx_type), V.shape[0])
    else:
        counts[r_sorted] = nonzero.sum(axis=1)
        data = V[nonzero]
        indices = np.broadcast_to(c_sorted.astype(idx_type), V.shape)[nonzero]
    indptr = np.zeros(shape[0] + 1, dtype=idx_type)
    np.cumsum(counts, out=indptr[1:])
    return sp.csr_matrix((data, indices, indptr), shape=shape)


def _flow_coordinate_elements(flat: FlatGraph, caus: Causality) -> frozenset[str]:
    """Inertias (I, IF) with a port in derivative causality, formulated in port flows.

    Their formal variables are their port flows ``phi`` (momenta ``z = M phi``), so the
    constraints of their dependent ports read ``phi_dep = (flows of other ports)``,
    sparse and exact, instead of a cascade through inverse element mass matrices
    (which, for the FE beam, amplifies geometrically along the link). An inertia on a
    0-junction keeps its momentum (it may share a state with another one there).
    """
    els = flat.elements
    out = set()
    for name in {n for n, _ in caus.derivative}:
        el = els[name]
        if el.kind not in ("I", "IF") or "law" in el.params:
            continue
        if all(els[flat.other_end(flat.bonds[b], name)[0]].kind != "0" for b in el.bonds.values()):
            out.add(name)
    return frozenset(out)


def _energy_map(
    els: Mapping[str, Any], pidx: dict, s: int, flow_coords: frozenset[str]
) -> sp.csr_matrix:
    """``T`` with ``z = T y``: identity, and the mass matrix of each inertia in flow coordinates."""
    diag = np.ones(s)
    rows, cols, vals = [], [], []
    cache: dict = {}
    for name in sorted(flow_coords):
        el = els[name]
        field_matrix(el, cache)  # a zero or singular mass is reported here, by name
        idx = np.array([pidx[(name, p)] for p in el.ports], dtype=np.int64)
        M = np.atleast_2d(np.asarray(el.params["M"] if el.kind == "IF" else el.params["I"], float))
        diag[idx] = 0.0
        r, c = np.meshgrid(idx, idx, indexing="ij")
        rows.append(r.ravel())
        cols.append(c.ravel())
        vals.append(M.ravel())
    keep = np.nonzero(diag)[0]
    rows.append(keep)
    cols.append(keep)
    vals.append(diag[keep])
    T = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(s, s)
    )
    T.eliminate_zeros()
    return T


#: a row of ``G`` with more entries than this is *wide* (the outputs of a dense multiport
#: field, e.g. the beam's modal damping): :func:`_neumann` takes such rows out of the
#: path enumeration and crosses them once, as one block
_WIDE_ROW = 64


class _Block(NamedTuple):
    """A dense block: ``scale * values[i, j]`` at ``(rows[i], cols[j])``.

    The ``scale`` lets a signed selection (the junction structure's ``-1`` around a
    field) relabel a block without a negated copy of its values (32 MiB for the beam's
    2001 x 2001 modal damping); ``values`` may be the field's own read-only matrix.
    """

    rows: np.ndarray
    cols: np.ndarray
    values: np.ndarray
    scale: float = 1.0

    def array(self) -> np.ndarray:
        """``scale * values`` (``values`` itself for the scale 1)."""
        return self.values if self.scale == 1.0 else self.scale * self.values

    def add_to(self, out: np.ndarray, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray) -> None:
        """``out[rows x cols] += scale * vals`` (``vals``: some of this block's values)."""
        ix = np.ix_(rows, cols)
        if self.scale == 1.0:
            out[ix] += vals
        elif self.scale == -1.0:
            out[ix] -= vals
        else:
            out[ix] += self.scale * vals


def _blocks(blocks: Any) -> list[_Block]:
    """Dense blocks as :class:`_Block` (plain ``(rows, cols, values)`` tuples accepted)."""
    return [b if isinstance(b, _Block) else _Block(*b) for b in blocks]


class _Split:
    """A matrix kept as a sparse part and dense blocks: ``S + sum_b P_b``.

    Each :class:`_Block` puts ``scale * vals[i, j]`` at ``(rows[i], cols[j])`` (``rows``
    distinct, ``cols`` distinct, in any order; blocks may overlap and then add). A
    product with a signed selection (the junction structure around a field) relabels a
    block's rows or columns and multiplies its scale instead of copying it. The rows
    of a dense field's outputs (the beam's modal damping: 2001 x 2001) stay a dense
    array through the rates, the column map and ``X W^-1`` instead of a CSR matrix of
    millions of entries formed and multiplied at every step.
    """

    def __init__(self, S: sp.csr_matrix, blocks: list) -> None:  # noqa: N803
        self.S = S.tocsr()
        self.blocks = _blocks(blocks)
        self.shape = S.shape

    @staticmethod
    def of(S: sp.csr_matrix, blocks: list) -> sp.csr_matrix | _Split:  # noqa: N803
        """``S`` itself when no block is left, else the :class:`_Split`."""
        blocks = [b for b in _blocks(blocks) if b.values.size]
        return _Split(S, blocks) if blocks else S.tocsr()

    def tocsr(self) -> sp.csr_matrix:
        return _with_blocks(self.S, self.blocks)

    def toarray(self) -> np.ndarray:
        out = self.S.toarray()
        for b in self.blocks:
            b.add_to(out, b.rows, b.cols, b.values)
        return out

    def __matmul__(self, E: sp.spmatrix) -> sp.csr_matrix | _Split:  # noqa: N803
        """``X E`` for a sparse ``E``; each block keeps only the columns it reaches."""
        E = sp.csr_matrix(E)
        out = []
        for r, c, v, f in self.blocks:
            cols, w, g = _dense_times(v, E[c])
            if cols.size:
                out.append(_Block(r, cols, w, f * g))
        return _Split.of(self.S @ E, out)

    def columns(self, lo: int, hi: int) -> sp.csr_matrix:
        """The columns ``lo:hi`` as CSR."""
        out = []
        for r, c, v, f in self.blocks:
            k = np.flatnonzero((c >= lo) & (c < hi))
            if k.size:
                out.append(_Block(r, c[k] - lo, v[:, k], f))
        return _with_blocks(self.S[:, lo:hi].tocsr(), out)

    def eliminate_zeros(self) -> None:
        self.S.eliminate_zeros()

    def rows_with_entries(self) -> np.ndarray:
        """Which rows have a non-zero entry."""
        has = np.diff(self.S.indptr) > 0
        for b in self.blocks:
            has[b.rows[np.any(b.values != 0.0, axis=1)]] = True
        return has

    def take_rows(self, keep: np.ndarray) -> _Split:
        """The rows ``keep`` (increasing; the other rows must be empty)."""
        S = _drop_empty_rows(self.S, keep)
        out = []
        for r, c, v, f in self.blocks:
            at = np.searchsorted(keep, r)
            ok = (at < len(keep)) & (keep[np.minimum(at, len(keep) - 1)] == r)
            out.append(_Block(at[ok], c, v[ok], f) if not ok.all() else _Block(at, c, v, f))
        return _Split(S, out)


def _as_csr(X: Any) -> sp.csr_matrix:  # noqa: N803
    """A :class:`_Split` or sparse matrix as CSR."""
    return X.tocsr() if isinstance(X, _Split) else sp.csr_matrix(X)


def _dense_times(V: np.ndarray, S: Any) -> tuple[np.ndarray, np.ndarray, float]:  # noqa: N803
    """``V S`` for a dense ``V`` (``r x k``) and a sparse ``S`` (``k x m``), over the
    columns of ``S`` with an entry: ``(cols, W, f)``, ``f W[:, j]`` being column
    ``cols[j]``.

    A signed selection ``S`` (one entry per used column, at most one per row) picks
    (and scales) columns of ``V``; when it is a permutation with one common factor
    ``f``, ``W`` is ``V`` itself with its columns relabelled (no copy). Otherwise
    ``f = 1``.
    """
    S = sp.csc_matrix(S)
    S.eliminate_zeros()
    used = np.flatnonzero(np.diff(S.indptr))
    if not used.size:
        return used, np.zeros((V.shape[0], 0)), 1.0
    Su = S[:, used]
    if Su.nnz == used.size and np.bincount(Su.indices, minlength=S.shape[0]).max() <= 1:
        src, f = Su.indices, Su.data
        if used.size == V.shape[1] and np.all(f == f[0]):  # a permutation: relabel
            cols = np.empty(used.size, dtype=np.int64)
            cols[src] = used
            return cols, V, float(f[0])
        W = V[:, src]
        W *= f[None, :]
        return used, W, 1.0
    return used, np.asarray(V @ Su), 1.0


def _times_dense(
    S: Any,  # noqa: N803
    V: np.ndarray,  # noqa: N803
    rows: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float]:
    """``S V`` for a sparse ``S`` whose rows all have an entry and a dense ``V``, as
    ``(rows', W, f)`` with ``f W[i]`` the row ``rows'[i]`` (``rows``: the labels of the
    rows of ``S``): :func:`_dense_times` on the transposes (a signed selection picks and
    scales rows of ``V``; a permutation with one common factor ``f`` relabels them, no
    copy)."""
    Vt = V.T
    at, Wt, f = _dense_times(Vt, sp.csr_matrix(S).T)
    return rows[at], V if Wt is Vt else Wt.T, f


class _Product:
    """``Z = L R`` kept as its two factors: a row selection ``sel @ Z`` is formed as
    ``(sel L) R``, and ``Z[i]`` as ``L[i] R`` (the same sums in the same order as in
    ``L R``; the rows nobody reads are never formed).

    ``blocks``: dense blocks of ``R`` besides its sparse part (see :class:`_Split`);
    a selection reaching them is returned as a :class:`_Split`.
    """

    def __init__(self, L: sp.csr_matrix, R: sp.csr_matrix, blocks: list | None = None):  # noqa: N803
        self.L, self.R = L.tocsr(), R.tocsr()
        self.blocks = _blocks(blocks or [])
        self.shape = (L.shape[0], R.shape[1])

    def __getitem__(self, i: int) -> sp.csr_matrix:
        sel = sp.csr_matrix(([1.0], ([0], [i])), shape=(1, self.L.shape[0]))
        return _as_csr(self.select(sel))

    def select(self, sel: sp.csr_matrix, cols: Any = None) -> sp.csr_matrix | _Split:
        """``sel @ Z`` (only the columns ``cols`` when given)."""
        R = self.R if cols is None else self.R[:, cols]
        SL = (sel @ self.L).tocsr()
        out = (SL @ R).tocsr()
        if not self.blocks:
            return out
        if cols is not None:
            where = np.full(self.shape[1], -1)
            where[np.asarray(cols)] = np.arange(len(cols))
        SLc = SL.tocsc()
        parts = []
        for r, c, v, f in self.blocks:
            Sb = SLc[:, r].tocsr()
            Sb.eliminate_zeros()
            rows = np.flatnonzero(np.diff(Sb.indptr))
            if not rows.size:
                continue
            if cols is not None:
                k = np.flatnonzero(where[c] >= 0)
                if not k.size:
                    continue
                c, v = where[c[k]], v[:, k]
            rows, w, g = _times_dense(Sb[rows], v, rows)
            parts.append(_Block(rows, c, w, f * g))
        return _Split.of(out, parts)

    def toarray(self) -> np.ndarray:
        return (self.L @ _with_blocks(self.R, self.blocks)).toarray()


def _z_rows(sel: sp.csr_matrix, Z: Any, cols: Any = None) -> sp.csr_matrix | _Split:  # noqa: N803
    """``sel @ Z`` (only the columns ``cols`` when given) for a CSR ``Z`` or a
    :class:`_Product` (whose right factor is then cut to those columns first)."""
    if isinstance(Z, _Product):
        return Z.select(sel, cols)
    out = (sel @ Z).tocsr()
    return out if cols is None else out[:, cols].tocsr()


def _neumann(
    Gm: sp.csr_matrix, Hm: sp.csr_matrix, factored: bool = False, dense: Any = ()
) -> sp.csr_matrix | _Product:
    """``Z = (I - G)^-1 H = sum_k G^k H`` for a nilpotent ``G`` (no algebraic loop).

    Rows of ``G`` with more than ``_WIDE_ROW`` entries (a dense field's outputs ``E``) are
    split off, ``G = G_s + S_E G_E``: with ``N = (I - G_s)^-1`` (paths avoiding the wide
    rows), ``Z = N H + N S_E W`` where ``W = G_E Z`` solves ``W = G_E N H + Psi W``,
    ``Psi = G_E N S_E`` (the paths from ``E`` back to ``E``; nilpotent, zero for a
    dense field, so ``W = G_E N H``). Each sum is a finite sum of path products (exact,
    as before); the dense block is multiplied once instead of once per path length.
    With ``factored``, that last product is not formed: ``Z`` is returned as the
    :class:`_Product` of ``[N H | N S_E]`` and ``[I; W]`` (the rows of a dense field's
    ``Z`` that are read are a fraction of its entries).

    ``dense``: blocks ``(rows, cols, values)`` of ``G`` besides ``Gm`` (a dense field's
    outputs); their rows are wide. Their part of ``W``, ``V (N H)[cols]``, is kept dense
    in the :class:`_Product` (with ``factored``; a dense field's ``N H`` rows are a
    signed selection, so it is ``V`` with its columns moved).

    Examples
    --------
    >>> G = sp.csr_matrix(np.array([[0.0, 0.0], [2.0, 0.0]]))
    >>> _neumann(G, sp.csr_matrix(np.eye(2))).toarray().tolist()
    [[1.0, 0.0], [2.0, 1.0]]
    """
    dense = _blocks(dense)
    counts = np.diff(Gm.indptr)
    wide_rows = counts > _WIDE_ROW
    for b in dense:
        wide_rows[b.rows] = True
    wide = np.flatnonzero(wide_rows)
    if wide.size == 0:
        return _path_sum(Gm, Hm)
    nv, ncol = Hm.shape
    ne = wide.size
    Gs, B = _split_rows(Gm, wide, ncol)
    SE = sp.csr_matrix((np.ones(ne), (wide, np.arange(ne))), shape=(nv, ne))
    NHS = _path_sum(Gs, sp.hstack([Hm, SE], format="csr"))  # [N H | N S_E]
    eye = sp.identity(ncol, format="csr")
    # X = [I; W0] with W0 = G_E N H, and Psi = G_E N S_E, from B = diag(I, G_E)
    X = (B @ sp.vstack([eye, NHS[:, :ncol]], format="csr")).tocsr()
    Psi = (B @ sp.vstack([sp.csr_matrix((ncol, ne)), NHS[:, ncol:]], format="csr")).tocsr()
    blocks, back = _dense_rows_of_w(dense, wide, NHS, ncol)
    if back is not None:
        Psi = Psi + back
    Psi.eliminate_zeros()
    if Psi.nnz or not factored:  # W = (I - Psi)^-1 W0 on the sparse path
        X = _with_blocks(X, blocks)
        blocks = []
    if Psi.nnz:  # paths from the wide rows back to them: W = (I - Psi)^-1 W0
        W = _path_sum(Psi[ncol:].tocsr(), X[ncol:].tocsr())
        X = sp.vstack([eye, W], format="csr")
    if factored:
        return _Product(NHS, X, blocks)
    Z = NHS @ X  # Z = N H + N S_E W in one product (each big array touched once)
    Z.eliminate_zeros()
    return Z


def _dense_rows_of_w(
    dense: Any,
    wide: np.ndarray,
    NHS: sp.csr_matrix,
    ncol: int,  # noqa: N803
) -> tuple[list, sp.csr_matrix | None]:
    """The dense blocks' parts of ``[I; W0]`` (rows ``ncol + k`` for the ``k``-th wide
    row) and of ``Psi`` (CSR, ``None`` when they reach no wide row)."""
    if not len(dense):
        return [], None
    ne = wide.size
    at = np.full(NHS.shape[0], -1)
    at[wide] = np.arange(ne)
    blocks, back = [], None
    for r, c, v, f in dense:
        Nc = NHS[c]
        NS = Nc[:, ncol:].tocsc()
        cols, w, g = _dense_times(v, Nc[:, :ncol])
        if cols.size:
            blocks.append(_Block(ncol + at[r], cols, w, f * g))
        used_s = np.flatnonzero(np.diff(NS.indptr))
        if used_s.size:
            part = _dense_block_csr(
                ncol + at[r], used_s, f * np.asarray(v @ NS[:, used_s]), (ncol + ne, ne)
            )
            back = part if back is None else back + part
    return blocks, back


def _split_rows(
    Gm: sp.csr_matrix, rows: np.ndarray, ncol: int
) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """``G_s`` (``G`` with the rows ``rows`` emptied) and ``B = diag(I_ncol, G[rows])``."""
    nv = Gm.shape[0]
    counts = np.diff(Gm.indptr)
    chosen = np.zeros(nv, dtype=bool)
    chosen[rows] = True
    sel = np.repeat(chosen, counts)
    rest_ptr = np.zeros(nv + 1, dtype=np.int64)
    np.cumsum(np.where(chosen, 0, counts), out=rest_ptr[1:])
    Gs = sp.csr_matrix((Gm.data[~sel], Gm.indices[~sel], rest_ptr), shape=Gm.shape)
    m = int(counts[rows].sum())
    ptr = np.empty(ncol + rows.size + 1, dtype=np.int64)
    ptr[: ncol + 1] = np.arange(ncol + 1)
    np.cumsum(counts[rows], out=ptr[ncol + 1 :])
    ptr[ncol + 1 :] += ncol
    idx = np.empty(ncol + m, dtype=np.int64 if nv + ncol > 2**31 - 1 else np.int32)
    idx[:ncol] = np.arange(ncol)
    np.compress(sel, Gm.indices, out=idx[ncol:])
    idx[ncol:] += ncol
    data = np.empty(ncol + m)
    data[:ncol] = 1.0
    np.compress(sel, Gm.data, out=data[ncol:])
    B = sp.csr_matrix((data, idx, ptr), shape=(ncol + rows.size, ncol + nv))
    return Gs, B


def _path_sum(Gm: sp.csr_matrix, Hm: sp.csr_matrix) -> sp.csr_matrix:
    """``sum_k G^k H`` for a nilpotent ``G``, term by term.

    The terms ``G^k H`` (the paths of length ``k``) are collected and summed once at
    the end, so the cost is the number of their entries, not (path length) x nnz(Z).
    """
    terms = [Hm.tocoo()]
    W = Hm
    for _ in range(Gm.shape[0] + 1):
        W = Gm @ W
        W.eliminate_zeros()
        if W.nnz == 0:
            break
        terms.append(W.tocoo())
    else:  # pragma: no cover - nilpotent G always terminates
        raise CausalityError("causal propagation did not terminate")
    rows = np.concatenate([t.row for t in terms])
    cols = np.concatenate([t.col for t in terms])
    vals = np.concatenate([t.data for t in terms])
    Z = sp.csr_matrix((vals, (rows, cols)), shape=Hm.shape)
    Z.sum_duplicates()
    return Z


def _algebraic_loops(
    Gm: sp.csr_matrix, flat: FlatGraph, caus: Causality, dense: Any = ()
) -> list[list[str]]:
    """The algebraic loops of ``G`` (``Gm`` and the dense blocks ``dense``), by element."""
    from scipy.sparse.csgraph import connected_components

    nv = Gm.shape[0]
    if nv == 0 or (Gm.nnz == 0 and not len(dense)):
        return []
    graph = _loop_graph(Gm, dense)
    ncomp, labels = connected_components(graph, directed=True, connection="strong")
    if ncomp == graph.shape[0]:
        return []
    labels = labels[:nv]  # without the hubs of the dense blocks
    counts = np.bincount(labels)
    loops = []
    for comp in np.nonzero(counts > 1)[0]:
        vars_ = np.nonzero(labels == comp)[0]
        elems = set()
        for v in vars_:
            b = flat.bonds[v // 2]
            for end in (b.tail[0], b.head[0]):
                if flat.elements[end].kind in ("R", "RF"):
                    elems.add(end)
        if not elems:
            for v in vars_:
                b = flat.bonds[v // 2]
                elems.update((b.tail[0], b.head[0]))
        loops.append(sorted(elems))
    return loops


def _loop_graph(Gm: sp.csr_matrix, dense: Any) -> sp.csr_matrix:
    """``G``'s dependency graph with each dense block as a hub node: every column
    variable -> hub -> every row variable without a zero in the block (the same paths
    as the block's ``rows x cols`` edges, with ``rows + cols`` of them); the rows with
    a zero are entered entry by entry."""
    if not len(dense):
        return Gm
    nv = Gm.shape[0]
    n = nv + len(dense)
    C = Gm.tocoo()
    rows, cols = [C.row.astype(np.int64)], [C.col.astype(np.int64)]
    for h, (r, c, v, _f) in enumerate(_blocks(dense), start=nv):
        r, c = np.asarray(r, np.int64), np.asarray(c, np.int64)
        nz = v != 0.0
        full = nz.all(axis=1)
        rows += [r[full], np.full(len(c), h, dtype=np.int64)]
        cols += [np.full(int(full.sum()), h, dtype=np.int64), c]
        if not full.all():
            i, j = np.nonzero(nz & ~full[:, None])
            rows.append(r[i])
            cols.append(c[j])
    rr, cc = np.concatenate(rows), np.concatenate(cols)
    return sp.csr_matrix((np.ones(len(rr)), (rr, cc)), shape=(n, n))


def _var_row(asm: Assembly, element: str, variable: str) -> tuple[sp.csr_matrix, str]:
    """The row of Z giving ``variable`` of ``element``, and a description."""
    flat = asm.flat
    if element not in flat.elements:
        raise ModelError(f"unknown element {element!r} in output")
    el = flat.elements[element]
    if el.kind in ("De", "Df"):
        j = flat.elements[flat.detectors[element]]
        b = next(iter(j.bonds.values()))
        idx = 2 * b + (0 if el.kind == "De" else 1)
        return asm.Z[idx], "effort" if el.kind == "De" else "flow"
    var, _, port = variable.partition(":")
    if var not in ("e", "f"):
        raise ModelError(
            f"output of {element!r}: variable must be 'e', 'f', 'q' or 'p', not {variable!r}"
        )
    if el.kind in ("0", "1"):
        b = next(iter(el.bonds.values()))
        return asm.Z[2 * b + (0 if var == "e" else 1)], var
    if not port:
        if len(el.ports) != 1:
            raise ModelError(f"output of {element!r}: name a port ('{var}:PORT')")
        port = el.ports[0]
    if port not in el.bonds:
        raise ModelError(f"output of {element!r}: no port {port!r}")
    b = el.bonds[port]
    if var == "e":
        return asm.Z[2 * b], var
    return asm.Z[2 * b + 1] * el.signs[port], var


def linearize(graph: Any, *, outputs: Mapping[str, tuple[str, str]] | None = None) -> LinearModel:
    """Linear state-space model of a :class:`~flexlink.bondgraph.graph.BondGraph`.

    Parameters
    ----------
    graph : BondGraph
        The model.
    outputs : mapping, optional
        Output name -> (element, variable); added to the graph's declared outputs
        and its detectors. ``variable``: ``"e"``, ``"f"`` (``"e:PORT"``), or
        ``"q"``/``"p"``/``"state"`` (``"q[PORT]"``) for a storage element's state.
    """
    flat = graph.flatten()
    return linearize_flat(flat, assign_causality(flat), outputs=outputs)


def linearize_flat(
    flat: FlatGraph,
    caus: Causality,
    *,
    outputs: Mapping[str, tuple[str, str]] | None = None,
) -> LinearModel:
    """:func:`linearize` on an already flattened graph with its causality.

    The steps: :func:`assemble` (every bond variable in terms of the sources), the
    rates of the integral storage ports, the elimination of the storage in
    derivative causality, the merging of ports that integrate the same variable,
    the state matrices, the outputs, and the dropping of constant states.
    """
    if flat.state_dependent:  # moduli or sources of states/inputs: about the operating point
        from .nonlinear import NonlinearSystem

        if outputs:
            raise ModelError("extra outputs of a state-dependent graph: declare them on the graph")
        return NonlinearSystem(flat).linearize()
    with no_gc():
        return _linearize_linear(flat, caus, outputs)


def _linearize_linear(
    flat: FlatGraph, caus: Causality, outputs: Mapping[str, tuple[str, str]] | None
) -> LinearModel:
    asm = assemble(flat, caus)
    red = _Reduction.of(asm)
    _eliminate_dependent(asm, red)
    _merge(flat, red)
    A, B, keep = _state_matrices(asm, red)
    names, merged, absorbed = _state_names(asm, red)
    C, D, out_names = _outputs(asm, red, A, B, outputs, keep)
    A, B, C, names, constant = _drop_constant_states(A, B, C, names, keep)
    if len(names) <= 400 or not sp.issparse(A):  # small models dense
        A = np.asarray(A.toarray() if sp.issparse(A) else A)
        B, C, D = sp.csr_matrix(B).toarray(), sp.csr_matrix(C).toarray(), sp.csr_matrix(D).toarray()
    else:
        A = sp.csr_matrix(A)
    els = flat.elements
    meta = {
        "merged_states": merged,
        "derivative_causality": absorbed,
        "constant_states": constant,
        "algebraic_loops": asm.algebraic_loops,
        "n_bonds": len(flat.bonds),
        "n_elements": len(flat.elements),
        "causality": caus,
        "source_values": {
            nm: source_value(els[src])
            for nm, src in zip(asm.inputs, asm.input_sources, strict=True)
        },
    }
    if asm.time_varying:
        meta["time_varying_moduli"] = asm.time_varying
    return LinearModel(
        A, B, C, D, states=names, inputs=asm.inputs, outputs=out_names, name=flat.name, meta=meta
    )


@dataclass
class _Reduction:
    """The storage ports of an assembly and what the reduction made of them.

    Formal variables ``y`` (the columns of ``Z``; energy variables ``z = T y``), split
    into integral and dependent ports; the constraints give ``y_dep = S y_int``, so
    ``z_int = Qi y_int`` and ``z_dep = Qd y_int``; merging gives ``y_int = U w``; the
    states are ``x = W w`` (generalised momenta where inertias merged).
    """

    integ: list[tuple[str, str]]  # integral ports
    dep: list[tuple[str, str]]  # derivative ports
    ii: np.ndarray  # their formal-state indices
    di: np.ndarray
    S: Any = None  # y_dep = S y_int (sparse)
    Qi: Any = None  # z_int = Qi y_int (sparse)
    Qd: Any = None  # z_dep = Qd y_int (sparse)
    # merging
    group_of: dict[int, int] = field(default_factory=dict)
    reps: list[int] = field(default_factory=list)
    U: Any = None  # y_int = U w (signed selection)
    Rsel: Any = None  # w = Rsel y_int (representatives)
    winv: _BlockInverse | None = None  # right multiplication by W^-1 (x = W w)
    port_elements: list[Any] = field(default_factory=list)  # the element of each integ port

    @classmethod
    def of(cls, asm: Assembly) -> _Reduction:
        pidx = asm.port_index
        integ, ii = _in_port_order(asm.causality.integral, pidx)
        dep, di = _in_port_order(asm.causality.derivative, pidx)
        pel = asm.port_elements
        return cls(integ, dep, ii, di, port_elements=[pel[i] for i in ii.tolist()])

    def to_x(self, rows_int: Any) -> sp.spmatrix | np.ndarray:
        """Rows over y_int -> rows over x (y_int = U W^-1 x)."""
        r = sp.csr_matrix(rows_int) @ self.U
        return self.winv.right(r) if self.winv is not None else r

    def ydep_to_x(self, rows_dep: Any) -> sp.spmatrix | np.ndarray:
        """Rows over y_dep -> rows over x (y_dep = S y_int)."""
        return self.to_x(sp.csr_matrix(rows_dep) @ self.S)

    def zint_to_x(self, rows_int: Any) -> sp.spmatrix | np.ndarray:
        """Rows over the energy variables z_int -> rows over x."""
        r = sp.csr_matrix(rows_int)
        return self.to_x(r @ self.Qi if self.Qi is not None else r)

    def zdep_to_x(self, rows_dep: Any) -> sp.spmatrix | np.ndarray:
        """Rows over the energy variables z_dep -> rows over x."""
        return self.to_x(sp.csr_matrix(rows_dep) @ self.Qd)


def _in_port_order(
    ports: list[tuple[str, str]], pidx: dict[tuple[str, str], int]
) -> tuple[list[tuple[str, str]], np.ndarray]:
    """``ports`` sorted by formal-state index, and their indices."""
    idx = np.fromiter(map(pidx.__getitem__, ports), int, len(ports))
    if np.all(idx[1:] > idx[:-1]):  # already in order (the causality lists them so)
        return list(ports), idx
    order = np.argsort(idx, kind="stable")
    return [ports[i] for i in order], idx[order]


def _rate_selection(asm: Assembly, idx: np.ndarray, co: bool) -> sp.csr_matrix:
    """Rows selecting, per storage port ``idx`` (formal-state indices), the variable it
    receives (signed).

    ``co=False``: the rate of its energy variable (flow of a C port, effort of an I
    port) -- integral ports; ``co=True``: its received co-energy variable (effort
    of a C port, flow of an I port) -- derivative ports.
    """
    n = len(idx)
    pel, ports = asm.port_elements, asm.ports
    sel = [(pel[i], ports[i][1]) for i in idx.tolist()]
    b = np.fromiter((el.bonds[port] for el, port in sel), np.int64, n)
    sg = np.fromiter((el.signs[port] for el, port in sel), float, n)
    cap = np.fromiter((el.kind in ("C", "CF") for el, _ in sel), bool, n)
    flow = cap != co  # C rate: its flow; I co-energy: its flow (signed)
    cols = np.where(flow, 2 * b + 1, 2 * b)
    vals = np.where(flow, sg, 1.0)
    return sp.csr_matrix((vals, (np.arange(n), cols)), shape=(n, asm.Z.shape[0]))


def _integral_rates(
    asm: Assembly,
    red: _Reduction,
    left: sp.csr_matrix | None = None,
    cols: np.ndarray | None = None,
    split: bool = False,
) -> sp.csr_matrix | _Split:
    """``left P`` (all rows without ``left``; only the columns ``cols`` when given), where
    ``dz_int/dt = P [z | u | d]`` are the rates of the integral ports (with ``split``:
    a dense field's part may be left as a dense block, see :class:`_Split`)."""
    s, m = asm.n_z, asm.n_u
    if not red.integ:
        nc = 2 * s + m if cols is None else len(cols)
        return sp.csr_matrix((0 if left is None else left.shape[0], nc))
    sel = _rate_selection(asm, red.ii, co=False)
    out = _z_rows(sel if left is None else left @ sel, asm.Z, cols)
    return out if split else _as_csr(out)


def _eliminate_dependent(asm: Assembly, red: _Reduction) -> None:
    """Solve the constraints of the derivative ports for ``y_dep = S y_int``.

    ``Phi = (received co-energy variable) - (constitutive law)`` is zero for every
    dependent port; it must not involve inputs or derivatives (reported by name).
    For an inertia in flow coordinates the law is its own port flow, so ``Phi`` is
    minus the identity in the dependent columns and ``S`` is the (sparse, exact)
    junction structure; otherwise ``Phi_d`` is factorised by sparse LU.
    """
    if not red.dep:
        return
    s, m = asm.n_z, asm.n_u
    els = asm.flat.elements
    pidx = asm.port_index
    dep, nd = red.dep, len(red.dep)
    sel = _rate_selection(asm, red.di, co=True)
    law_r, law_c, law_v = [], [], []
    fm_cache: dict[str, np.ndarray] = {}
    inv_cache: dict = {}
    for r_i, (name, port) in enumerate(dep):
        el = els[name]
        if name in asm.flow_coords:  # phi = y
            law_r.append(r_i)
            law_c.append(pidx[(name, port)])
            law_v.append(1.0)
            continue
        if name not in fm_cache:
            fm_cache[name] = field_matrix(el, inv_cache)
        i = el.ports.index(port)
        for j, q in enumerate(el.ports):
            law_r.append(r_i)
            law_c.append(pidx[(name, q)])
            law_v.append(float(fm_cache[name][i, j]))
    law = sp.csr_matrix((law_v, (law_r, law_c)), shape=(nd, 2 * s + m))
    Phi = (_as_csr(_z_rows(sel, asm.Z)) - law).tocsc()
    Phi.sum_duplicates()
    _check_eliminable(Phi, dep, s, m)
    S = _solve_constraints(Phi[:, red.di].tocsc(), Phi[:, red.ii].tocsc(), dep)
    T = asm.T.tocsr()
    Ti, Td = T[red.ii], T[red.di]
    red.S = S
    red.Qi = (Ti[:, red.ii] + Ti[:, red.di] @ S).tocsr()
    red.Qd = (Td[:, red.ii] + Td[:, red.di] @ S).tocsr()


def _solve_constraints(
    Phi_d: sp.csc_matrix, Phi_i: sp.csc_matrix, dep: list[tuple[str, str]]
) -> sp.csr_matrix:
    """``S = -Phi_d^-1 Phi_i`` (sparse): a diagonal ``Phi_d`` directly, else sparse LU."""
    Phi_d = Phi_d.copy()
    Phi_d.eliminate_zeros()
    diag = Phi_d.diagonal()
    if Phi_d.nnz == np.count_nonzero(diag) == Phi_d.shape[0]:
        return (-(sp.diags(1.0 / diag) @ Phi_i)).tocsr()
    nd, ni = Phi_i.shape
    try:
        lu = spla.splu(Phi_d)
        # only the columns of Phi_i that are not empty (the independent inertias,
        # not the C ports) need a solve
        used = np.nonzero(np.diff(Phi_i.indptr))[0]
        S_used = -_lu_solve(lu, Phi_i[:, used].toarray()) if len(used) else np.zeros((nd, 0))
    except RuntimeError as exc:
        who = sorted({p[0] for p in dep})
        raise CausalityError(
            "storage elements in derivative causality cannot be eliminated "
            f"(singular constraint): {', '.join(who)}"
        ) from exc
    S = sp.coo_matrix(S_used)
    return sp.csr_matrix((S.data, (S.row, used[S.col])), shape=(nd, ni))


def _lu_solve(lu: Any, B: np.ndarray) -> np.ndarray:
    """``A^-1 B`` from SuperLU's sparse factors ``Pr A Pc = L U``, for many columns.

    SuperLU's own ``solve`` takes seconds for a few thousand right-hand sides (the
    merged inertias of a fine FE beam); substituting row by row through the sparse
    triangular factors, each row one vectorised operation over all columns, costs
    ``nnz(L + U)`` times the number of columns.
    """
    n = B.shape[0]
    Y = np.empty((n, B.shape[1]))
    Y[lu.perm_r] = B  # Pr B
    for T, rows in ((sp.csr_matrix(lu.L), range(n)), (sp.csr_matrix(lu.U), range(n - 1, -1, -1))):
        indptr, indices, data = T.indptr, T.indices, T.data
        for i in rows:
            a, b = indptr[i], indptr[i + 1]
            cols, vals = indices[a:b], data[a:b]
            diag = vals[cols == i]
            off = cols != i
            if off.any():
                Y[i] -= vals[off] @ Y[cols[off]]
            if diag.size and diag[0] != 1.0:
                Y[i] /= diag[0]
    X = np.empty_like(Y)
    X[np.argsort(lu.perm_c)] = Y  # Pc Y: X[i] = Y[perm_c^-1 ... ] (see the test)
    return X


def _check_eliminable(Phi: sp.csc_matrix, dep: list[tuple[str, str]], s: int, m: int) -> None:
    Phi_z = Phi[:, :s]
    scale = max(1.0, float(abs(Phi_z).max())) if s and Phi_z.nnz else 1.0
    bad_u = (abs(Phi[:, s : s + m]) > 1e-12 * scale).tocsr()
    bad_d = (abs(Phi[:, s + m :]) > 1e-12 * scale).tocsr()
    if bad_u.nnz:
        who = sorted({dep[i][0] for i in np.unique(bad_u.nonzero()[0])})
        raise CausalityError(
            "storage in derivative causality driven directly by a source (its state "
            f"would need the derivative of an input): {', '.join(who)}"
        )
    if bad_d.nnz:
        who = sorted({dep[i][0] for i in np.unique(bad_d.nonzero()[0])})
        raise CausalityError(
            "storage elements in derivative causality coupled to each other cannot be "
            f"eliminated: {', '.join(who)}"
        )


def _merge(flat: FlatGraph, red: _Reduction) -> None:
    """Group the integral ports that integrate the same variable (one state each)."""
    ni = len(red.integ)
    pel = red.port_elements
    group_of, reps, usign = merge_groups(flat, red.integ, pel)
    nw = len(reps)
    red.group_of, red.reps = group_of, reps
    sign = np.fromiter(map(usign.__getitem__, range(ni)), float, ni)
    group = np.fromiter(map(group_of.__getitem__, range(ni)), np.int64, ni)
    red.U = sp.csr_matrix((sign, (np.arange(ni), group)), shape=(ni, nw))
    red.Rsel = sp.csr_matrix(
        (np.ones(nw), (np.arange(nw), np.asarray(reps, dtype=np.int64))), shape=(nw, ni)
    )


def _state_matrices(asm: Assembly, red: _Reduction) -> tuple[Any, Any, np.ndarray | None]:
    """``A`` and ``B`` over the merged states (generalised momenta where inertias merged).

    With ``y_dep = S y_int``, ``d = dz_dep/dt = Qd dy_int/dt`` and the rates
    ``dz_int/dt = Qi dy_int/dt = P [y | u | d]``:
    ``(Qi - P_d Qd) dy_int/dt = (P_i + P_yd S) y_int + P_u u``. With ``y_int = U w``
    and the states ``x = W w``, ``W = R (Qi - P_d Qd) U`` (for the FE beam: the
    assembled, banded consistent mass matrix), ``A = R (P_i + P_yd S) U W^-1``:
    every factor sparse, ``W`` factorised by sparse LU (:class:`_BlockInverse`).
    Returns ``A``, ``B`` and, when ``W`` is not the identity, the states kept (``A`` is
    then over those only; ``B`` over all).
    """
    s, m = asm.n_z, asm.n_u
    ncol = 2 * s + m
    Rsel, U = red.Rsel, red.U
    # the representatives' rates R P in one product with Z (P itself is never formed:
    # with a dense field it has millions of entries)
    RP = _integral_rates(asm, red, left=Rsel, split=True)
    B = RP.columns(s, s + m) if isinstance(RP, _Split) else RP[:, s : s + m].tocsr()
    if not red.dep:
        return _as_csr(RP @ _column_map(ncol, red.ii, None, None, U)), B, None
    P_dd = _integral_rates(asm, red, cols=s + m + red.di)
    # N = R (P_i + P_yd S) U = (R P) E, E the (sparse) column map
    Nm = RP @ _column_map(ncol, red.ii, red.di, red.S, U)
    Nm = Nm if isinstance(Nm, _Split) else Nm.tocsr()
    del RP
    W = (Rsel @ (red.Qi - P_dd @ red.Qd) @ U).tocsr()
    red.winv = _BlockInverse.of(W)
    if red.winv is None:
        return _as_csr(Nm), B, None
    # states that never change (zero rates: a C port on a pinned node) are dropped
    # before the product, so a dense A is never copied to drop them
    Nm.eliminate_zeros()
    Bz = B.copy()
    Bz.eliminate_zeros()
    has = Nm.rows_with_entries() if isinstance(Nm, _Split) else np.diff(Nm.indptr) > 0
    keep = np.nonzero(has | (np.diff(Bz.indptr) > 0))[0]
    Nk = Nm.take_rows(keep) if isinstance(Nm, _Split) else _drop_empty_rows(Nm, keep)
    return red.winv.right(Nk, cols=keep), B, keep


def _column_map(
    ncol: int, ii: np.ndarray, di: np.ndarray | None, S: Any, U: sp.csr_matrix
) -> sp.csr_matrix:
    """``E`` with ``P E = (P_i + P_yd S) U`` (``P_i``, ``P_yd``: the columns ``ii``, ``di``
    of ``P``): the column selections, the constraints and the merging in one factor."""
    Ei = sp.csr_matrix((np.ones(len(ii)), (ii, np.arange(len(ii)))), shape=(ncol, len(ii)))
    if di is not None and len(di):
        Ed = sp.csr_matrix((np.ones(len(di)), (di, np.arange(len(di)))), shape=(ncol, len(di)))
        Ei = Ei + Ed @ S
    return (Ei @ U).tocsr()


def _drop_empty_rows(X: sp.csr_matrix, keep: np.ndarray) -> sp.csr_matrix:
    """``X[keep]`` for a CSR ``X`` whose other rows are empty, sharing its arrays."""
    if len(keep) == X.shape[0]:
        return X
    indptr = np.append(X.indptr[keep], X.indptr[-1]).astype(X.indptr.dtype)
    return sp.csr_matrix((X.data, X.indices, indptr), shape=(len(keep), X.shape[1]))


def _state_names(
    asm: Assembly, red: _Reduction
) -> tuple[list[str], dict[str, list[str]], list[str]]:
    """State names (the representative port of each group), merged and absorbed ports."""
    pel, pidx = asm.port_elements, asm.port_index

    def nm(p: tuple[str, str]) -> str:
        el = pel[pidx[p]]
        return state_name(el.kind, p[0], p[1], len(el.ports) == 1)

    members_of: dict[int, list[tuple[str, str]]] = {}
    if len(red.reps) != len(red.integ):  # some ports merged
        for x in range(len(red.integ)):
            if red.reps[red.group_of[x]] != x:
                members_of.setdefault(red.group_of[x], []).append(red.integ[x])
    integ, ii = red.integ, red.ii.tolist()
    names = []
    for a in red.reps:
        el, (name, port) = pel[ii[a]], integ[a]
        names.append(state_name(el.kind, name, port, len(el.ports) == 1))
    merged = {names[g]: [nm(q) for q in members] for g, members in sorted(members_of.items())}
    return names, merged, [nm(q) for q in red.dep]


def _outputs(
    asm: Assembly,
    red: _Reduction,
    A: Any,
    B: Any,
    outputs: Mapping[str, tuple[str, str]] | None,
    keep: np.ndarray | None = None,
) -> tuple[sp.csr_matrix, sp.csr_matrix, list[str]]:
    """``C`` and ``D``: detectors, then declared outputs, then ``outputs``.

    ``A`` is over the states ``keep`` only when given (the others have zero rates).
    """
    flat = asm.flat
    s, m = asm.n_z, asm.n_u
    nw = red.U.shape[1]
    spec: dict[str, tuple[str, str]] = {d: (d, "") for d in sorted(flat.detectors, key=natural_key)}
    spec.update(flat.outputs)
    spec.update(dict(outputs or {}))
    integ_idx: dict[tuple[str, str], int] = {}  # made for the first state output
    dep_idx: dict[tuple[str, str], int] = {}
    rows_C, rows_D, names = [], [], []
    for oname, (elname, var) in spec.items():
        if var in ("q", "p", "state") or var.startswith(("q[", "p[")):
            el = flat.elements.get(elname)
            if el is None or el.kind not in STORAGE:
                raise ModelError(f"output {oname!r}: {elname!r} is not a storage element")
            port = var[var.index("[") + 1 : -1] if "[" in var else el.ports[0]
            p = (elname, port)
            if not integ_idx and not dep_idx:
                integ_idx = {q: i for i, q in enumerate(red.integ)}
                dep_idx = {q: i for i, q in enumerate(red.dep)}
            if p in integ_idx:
                row = red.zint_to_x(
                    sp.csr_matrix(([1.0], ([0], [integ_idx[p]])), shape=(1, len(red.integ)))
                )
            else:
                row = red.zdep_to_x(
                    sp.csr_matrix(([1.0], ([0], [dep_idx[p]])), shape=(1, len(red.dep)))
                )
            rows_C.append(sp.csr_matrix(row))
            rows_D.append(sp.csr_matrix((1, m)))
        else:
            r, _ = _var_row(asm, elname, var)
            Crow = red.to_x(r[:, red.ii] if len(red.ii) else sp.csr_matrix((1, 0)))
            Drow = r[:, s : s + m]
            if red.dep:
                Crow = Crow + red.ydep_to_x(r[:, red.di])
                rd = r[:, s + m + red.di]
                if rd.nnz:  # d = dz_dep/dt = (row SZ over x) dx/dt
                    SZ = sp.csr_matrix(red.zdep_to_x(rd))
                    Crow = sp.csr_matrix(Crow) + _times_rates(SZ, A, keep, nw)
                    Drow = Drow + SZ @ B
            rows_C.append(sp.csr_matrix(Crow))
            rows_D.append(sp.csr_matrix(Drow))
        if oname in flat.gains:
            rows_C[-1] = rows_C[-1] * flat.gains[oname]
            rows_D[-1] = rows_D[-1] * flat.gains[oname]
        names.append(oname)
    C = sp.vstack(rows_C, format="csr") if rows_C else sp.csr_matrix((0, nw))
    D = sp.vstack(rows_D, format="csr") if rows_D else sp.csr_matrix((0, m))
    return C, D, names


def _times_rates(SZ: sp.csr_matrix, A: Any, keep: np.ndarray | None, nw: int) -> sp.csr_matrix:
    """``SZ @ A`` over all states, for an ``A`` over the states ``keep`` only."""
    if keep is None:
        return sp.csr_matrix(SZ @ A)
    r = sp.coo_matrix(sp.csr_matrix(SZ)[:, keep] @ A)
    return sp.csr_matrix((r.data, (r.row, keep[r.col])), shape=(SZ.shape[0], nw))


def _drop_constant_states(
    A: Any, B: Any, C: Any, names: list[str], keep: np.ndarray | None = None
) -> tuple[Any, Any, Any, list[str], list[str]]:
    """Drop states that never change (a C port on a pinned node): spurious zero modes.

    With ``keep`` given, ``A`` is already over the kept states only.
    """
    if keep is not None:
        const = np.ones(len(names), dtype=bool)
        const[keep] = False
        constant = [names[i] for i in np.nonzero(const)[0]]
        return (
            A,
            sp.csr_matrix(B)[keep],
            sp.csr_matrix(C)[:, keep],
            [names[i] for i in keep],
            constant,
        )
    if sp.issparse(A):
        Acsr = sp.csr_matrix(A)
        Acsr.eliminate_zeros()
        zero_a = np.diff(Acsr.indptr) == 0
    else:
        zero_a = ~np.any(A != 0.0, axis=1)
    Bcsr = sp.csr_matrix(B)
    Bcsr.eliminate_zeros()
    const = zero_a & (np.diff(Bcsr.indptr) == 0)
    constant = [names[i] for i in np.nonzero(const)[0]]
    if not const.any():
        return A, B, C, names, constant
    keep = np.nonzero(~const)[0]
    if sp.issparse(A):
        A = Acsr[keep][:, keep]
    elif len(keep) > 0.9 * len(names):  # a few pinned ports: cheaper than a fancy copy
        drop = np.nonzero(const)[0]
        A = np.delete(np.delete(A, drop, axis=0), drop, axis=1)
    else:
        A = A[np.ix_(keep, keep)]
    return A, Bcsr[keep], sp.csr_matrix(C)[:, keep], [names[i] for i in keep], constant


class _SparseLU:
    """``W^-1 B`` in place by SuperLU, a few columns at a time.

    SuperLU's solve slows down more than linearly with the number of right-hand sides
    (3.6 s for 2001 columns of the FE beam's 2001 x 2001 banded inertia, 0.2 s in
    blocks of 32).
    """

    def __init__(self, Wt: sp.csc_matrix):  # noqa: N803
        self.lu = spla.splu(Wt)

    def solve_in_place(self, B: np.ndarray, chunk: int = 32) -> None:
        """Overwrite the Fortran-ordered ``B`` by ``W^-1 B``."""
        for j in range(0, B.shape[1], chunk):
            B[:, j : j + chunk] = self.lu.solve(B[:, j : j + chunk])


class _BandedLU:
    """``W^-1 B`` in place by LAPACK's banded LU (``dgbtrf``/``dgbtrs``): for a narrow
    band (the assembled FE mass matrix: 3 off-diagonals) all right-hand sides in one
    call, ``O(n (kl + ku))`` operations each."""

    #: the widest band (``kl + ku``) factorised this way; wider ones go to SuperLU
    MAX_BAND = 32

    def __init__(self, Wt: sp.csc_matrix, kl: int, ku: int):  # noqa: N803
        n = Wt.shape[0]
        C = Wt.tocoo()
        ab = np.zeros((2 * kl + ku + 1, n), order="F")
        ab[kl + ku + C.row - C.col, C.col] = C.data
        self.lu, self.piv, info = lapack.dgbtrf(ab, kl, ku, overwrite_ab=1)
        if info > 0:
            raise RuntimeError("Factor is exactly singular")
        self.kl, self.ku = kl, ku

    def solve_in_place(self, B: np.ndarray) -> None:
        """Overwrite the Fortran-ordered ``B`` by ``W^-1 B``."""
        if B.shape[1]:
            x, info = lapack.dgbtrs(self.lu, self.kl, self.ku, B, self.piv, overwrite_b=1)
            if x is not B:  # pragma: no cover - B is Fortran-ordered float
                B[...] = x


class _BandedCholesky:
    """``W^-1 B`` in place for a symmetric positive definite banded ``W`` (the assembled
    FE mass matrix): LAPACK's banded Cholesky ``W = U^T U`` (``dpbtrf``), then the two
    triangular solves by diagonal blocks of ``BLOCK`` rows, each a BLAS-3 ``dtrsm`` over
    all right-hand sides, coupled to its neighbour by a ``u x u`` corner of ``U``.

    LAPACK's banded solves (``dgbtrs``, ``dpbtrs``) run one right-hand side at a time:
    for the 2001 x 2001 beam inertia and 4002 right-hand sides they take about 0.16 s,
    the blocks about 0.06 s.
    """

    BLOCK = 64

    def __init__(self, U: np.ndarray, u: int):  # noqa: N803
        n = U.shape[1]
        self.u = u
        self.blocks = []  # (i0, i1, dense upper-triangular U[i0:i1, i0:i1], corner)
        starts = list(range(0, n, self.BLOCK))
        if len(starts) > 1 and n - starts[-1] < u:  # every block at least u rows
            starts.pop()
        for i0, i1 in zip(starts, starts[1:] + [n], strict=True):
            Ud = np.zeros((i1 - i0, i1 - i0), order="F")
            for k in range(u + 1):  # band row u - k holds the k-th superdiagonal
                idx = np.arange(i1 - i0 - k)
                Ud[idx, idx + k] = U[u - k, i0 + k + idx]
            corner = None
            if i0 > 0:  # U[i0 - u + a, i0 + b] = band[u - (b + u - a), i0 + b], b <= a
                corner = np.zeros((u, u), order="F")
                for a in range(u):
                    for b in range(a + 1):
                        corner[a, b] = U[a - b, i0 + b]
            self.blocks.append((i0, i1, Ud, corner))

    @classmethod
    def of(cls, Wt: sp.csc_matrix, u: int) -> _BandedCholesky | None:  # noqa: N803
        """The factor of a symmetric ``Wt`` of half-bandwidth ``u``, or ``None`` when it
        is not positive definite (then the LU is used)."""
        n = Wt.shape[0]
        C = Wt.tocoo()
        up = C.row <= C.col
        ab = np.zeros((u + 1, n))
        ab[u + C.row[up] - C.col[up], C.col[up]] = C.data[up]
        U, info = lapack.dpbtrf(ab, lower=0, overwrite_ab=1)
        if info != 0:
            return None
        return cls(U, u)

    def solve_in_place(self, B: np.ndarray) -> None:
        """Overwrite ``B`` (``n x k``) by ``W^-1 B``: ``U^T Y = B``, then ``U X = Y``."""
        if not B.shape[1]:
            return
        u, blocks = self.u, self.blocks
        for i0, i1, Ud, corner in blocks:
            if corner is not None:
                B[i0 : i0 + u] -= corner.T @ B[i0 - u : i0]
            B[i0:i1] = blas.dtrsm(1.0, Ud, B[i0:i1], trans_a=1, lower=0)
        for j in range(len(blocks) - 1, -1, -1):
            i0, i1, Ud, _ = blocks[j]
            if j + 1 < len(blocks):
                B[i1 - u : i1] -= blocks[j + 1][3] @ B[i1 : i1 + u]
            B[i0:i1] = blas.dtrsm(1.0, Ud, B[i0:i1], trans_a=0, lower=0)


def _factorise(Wt: sp.csc_matrix) -> _SparseLU | _BandedLU | _BandedCholesky:  # noqa: N803
    """The factors of ``Wt``: for a narrow band, the banded Cholesky when ``Wt`` is
    symmetric (to rounding) and positive definite, else banded LAPACK LU; SuperLU for a
    wide band."""
    C = Wt.tocoo()
    off = C.row.astype(np.int64) - C.col
    kl, ku = (int(max(off.max(), 0)), int(max(-off.min(), 0))) if C.nnz else (0, 0)
    if Wt.shape[0] > 2 * (kl + ku) and kl + ku <= _BandedLU.MAX_BAND:
        if kl == ku and kl < _BandedCholesky.BLOCK and _symmetric(Wt):
            chol = _BandedCholesky.of(Wt, kl)
            if chol is not None:
                return chol
        return _BandedLU(Wt, kl, ku)
    return _SparseLU(Wt)


def _symmetric(W: sp.spmatrix) -> bool:  # noqa: N803
    """``W`` equals its transpose to a few units of rounding."""
    diff = abs(W - W.T)
    return not diff.nnz or float(diff.max()) <= 4.0 * np.finfo(float).eps * float(abs(W).max())


class _BlockInverse:
    """Right multiplication by ``W^-1`` for ``W = [[W11, 0], [W21, I]]`` (permuted).

    ``W`` differs from the identity only in the columns ``pc`` (the generalised
    momenta), so ``X W^-1 = [(X_pc - X_rest W21) W11^-1, X_rest]``. ``W11`` is
    scaled symmetrically by its diagonal (``D W11 D``, unit diagonal: the FE beam's
    translational and rotational masses differ by ``l^2``) and factorised by LU
    (:func:`_factorise`: LAPACK's banded LU for a narrow band, else SuperLU); nothing is
    inverted explicitly.
    """

    def __init__(self, pc: np.ndarray, notpc: np.ndarray, lu: Any, d: np.ndarray, W21: Any, n: int):
        self.pc, self.notpc, self.lu, self.d, self.W21, self.n = pc, notpc, lu, d, W21, n

    @classmethod
    def of(cls, W: sp.csr_matrix) -> _BlockInverse | None:
        """The inverse of ``W``, or ``None`` when ``W`` is the identity."""
        n = W.shape[0]
        Dm = (W - sp.identity(n, format="csr")).tocsc()
        Dm.eliminate_zeros()
        pc = np.nonzero(np.diff(Dm.indptr))[0]
        if not len(pc):
            return None
        mask = np.ones(n, dtype=bool)
        mask[pc] = False
        notpc = np.nonzero(mask)[0]
        W11 = W[pc][:, pc]
        diag = np.abs(W11.diagonal())
        d = np.where(diag > 0.0, 1.0 / np.sqrt(np.where(diag > 0.0, diag, 1.0)), 1.0)
        Dd = sp.diags(d)
        try:
            lu = _factorise((Dd @ W11 @ Dd).T.tocsc())
        except RuntimeError as exc:
            raise CausalityError("merged storage has a singular generalised inertia") from exc
        return cls(pc, notpc, lu, d, W[notpc][:, pc].tocsr(), n)

    #: rows of ``X`` per block of the dense product (a few MiB of work space)
    ROW_BLOCK = 256

    def _scaled_solve(self, Z: np.ndarray) -> None:
        """``Z <- D (D W11 D)^-T D Z`` in place (``W11^-T Z``, the factor of the scaled
        ``W11``); a non-finite result is a singular generalised inertia."""
        dcol = self.d[:, None]
        Z *= dcol
        self.lu.solve_in_place(Z)
        Z *= dcol
        if not np.isfinite(Z.sum()) and not np.all(np.isfinite(Z)):
            raise CausalityError("merged storage has a singular generalised inertia")

    def right(self, X: Any, cols: np.ndarray | None = None) -> sp.csr_matrix | np.ndarray:
        """``X W^-1`` (sparse, or dense when mostly non-zero), only the columns ``cols``.

        ``X`` may be a :class:`_Split`; its dense blocks are written straight into the
        dense result.
        """
        blocks: list = []
        if isinstance(X, _Split) and not self.W21.nnz and X.shape[0] > 64:
            X, blocks = X.S, X.blocks
        X = _as_csr(X)
        nr = X.shape[0]
        if nr > 64:
            n_out = self.n if cols is None else len(cols)
            pos = np.full(self.n, -1)
            pos[np.arange(self.n) if cols is None else cols] = np.arange(n_out)
            has_pc = _rows_with(X, self.pc, self.n)
            if self.W21.nnz:  # rows reaching pc through X_rest W21
                has_pc |= np.diff((X[:, self.notpc] @ self.W21).tocsr().indptr) > 0
            is_pc = np.zeros(self.n, dtype=bool)
            is_pc[self.pc] = True
            for b in blocks:
                has_pc[b.rows[(b.values != 0.0)[:, is_pc[b.cols]].any(axis=1)]] = True
            n_pc = int(np.count_nonzero(has_pc))
            if np.all(pos[self.pc] >= 0) and n_pc * len(self.pc) > 0.2 * nr * n_out:
                return self._right_dense(X, pos, n_out, has_pc, blocks)
        if blocks:
            X = _with_blocks(X, blocks)
        X_rest = X[:, self.notpc]
        Xpc = X[:, self.pc]
        if self.W21.nnz:
            Xpc = Xpc - X_rest @ self.W21
        Xpc = Xpc.tocsr()
        Xpc.eliminate_zeros()
        rows = np.nonzero(np.diff(Xpc.indptr))[0]
        # Y W11^-1 = (W11^-T Y^T)^T, W11^-1 = D (D W11 D)^-1 D; Zt (Fortran order) is
        # scaled and solved in place
        if len(rows) == nr:
            Zt = Xpc.toarray().T
        else:
            Zt = Xpc[rows].toarray().T if len(rows) else np.zeros((len(self.pc), 0), order="F")
        self._scaled_solve(Zt)
        # output column of each state (-1: not wanted)
        if cols is None:
            n_out, pos = self.n, np.arange(self.n)
        else:
            n_out, pos = len(cols), np.full(self.n, -1)
            pos[cols] = np.arange(len(cols))
        rest_pos, pc_pos = pos[self.notpc], pos[self.pc]
        Rc = X_rest.tocoo()
        rc_keep = rest_pos[Rc.col] >= 0
        r_row, r_col, r_val = Rc.row[rc_keep], rest_pos[Rc.col[rc_keep]], Rc.data[rc_keep]
        pc_keep = np.nonzero(pc_pos >= 0)[0]
        Zkeep = Zt.T if len(pc_keep) == len(self.pc) else Zt.T[:, pc_keep]
        if nr > 64 and len(rows) * len(pc_keep) > 0.2 * nr * n_out:
            out = np.zeros((nr, n_out))
            out[r_row, r_col] = r_val
            if len(rows) == nr:
                out[:, pc_pos[pc_keep]] = Zkeep
            else:
                out[np.ix_(rows, pc_pos[pc_keep])] = Zkeep
            return out
        Zc = sp.coo_matrix(Zkeep)
        return sp.csr_matrix(
            (
                np.concatenate([r_val, Zc.data]),
                (
                    np.concatenate([r_row, rows[Zc.row]]),
                    np.concatenate([r_col, pc_pos[pc_keep][Zc.col]]),
                ),
            ),
            shape=(nr, n_out),
        )

    def _right_dense(
        self,
        X: sp.csr_matrix,
        pos: np.ndarray,
        n_out: int,
        has_pc: np.ndarray,
        blocks: list = (),
    ) -> np.ndarray:
        """The dense ``X W^-1``, written once into the result: block by block of rows,
        ``X`` is expanded into its place in the result (column ``j`` to ``pos[j]``; ``-1``:
        not wanted, never a ``pc`` column), its ``pc`` columns solved in a reused work
        array and stored back (no full-size temporary besides the result; ``has_pc``: the
        rows with a non-zero there, the only ones solved). ``blocks``: dense blocks
        ``(rows, cols, values)`` added to ``X`` (see :class:`_Split`)."""
        placed = []
        for b in _blocks(blocks):
            k = np.flatnonzero(pos[b.cols] >= 0)
            v = b.values if len(k) == len(b.cols) else b.values[:, k]
            placed.append((b, pos[b.cols[k]], v))
        nr = X.shape[0]
        k = min(self.ROW_BLOCK, nr)
        out = np.empty((nr, n_out))
        buf = np.empty((len(self.pc), k), order="F")  # Y^T of a block, for the solve
        X_rest = X[:, self.notpc] if self.W21.nnz else None
        pc_out = pos[self.pc]
        for r0 in range(0, nr, k):
            r1 = min(nr, r0 + k)
            blk = out[r0:r1]
            Xb = X[r0:r1]
            col = pos[Xb.indices]
            wanted = col >= 0
            if wanted.all():
                data, ptr = Xb.data, Xb.indptr
            else:
                data, col = Xb.data[wanted], col[wanted]
                ptr = np.concatenate([[0], np.cumsum(wanted)])[Xb.indptr]
            sp.csr_matrix((data, col, ptr), shape=(r1 - r0, n_out)).toarray(out=blk)
            for b, c, v in placed:
                here = np.flatnonzero((b.rows >= r0) & (b.rows < r1))
                if here.size:
                    b.add_to(blk, b.rows[here] - r0, c, v[here])
            sub = None if has_pc[r0:r1].all() else np.nonzero(has_pc[r0:r1])[0]
            Y = buf[:, : r1 - r0 if sub is None else len(sub)]
            Yt = Y.T  # C-ordered view
            if sub is None:
                np.take(blk, pc_out, axis=1, out=Yt, mode="clip")
            else:
                Yt[...] = blk[np.ix_(sub, pc_out)]
            if X_rest is not None:
                corr = (X_rest[r0:r1] @ self.W21).toarray()
                Yt -= corr if sub is None else corr[sub]
            # Y W11^-1 = (W11^-T Y^T)^T, W11^-1 = D (D W11 D)^-1 D
            self._scaled_solve(Y)
            if sub is None:
                blk[:, pc_out] = Yt
            else:
                blk[np.ix_(sub, pc_out)] = Yt
        return out


def _rows_with(X: sp.csr_matrix, cols: np.ndarray, n: int) -> np.ndarray:
    """Which rows of ``X`` have a non-zero in the columns ``cols``."""
    if not X.nnz:
        return np.zeros(X.shape[0], dtype=bool)
    wanted = np.zeros(n, dtype=bool)
    wanted[cols] = True
    hit = wanted[X.indices] & (X.data != 0.0)
    start = np.minimum(X.indptr[:-1], X.nnz - 1)
    return np.logical_or.reduceat(hit, start) & (np.diff(X.indptr) > 0)


def negative_elements(flat: FlatGraph) -> list[Diagnostic]:
    """The R, C and I elements with a negative parameter (a non-physical sign).

    Examples
    --------
    >>> from flexlink.bondgraph import BondGraph
    >>> g = BondGraph("x")
    >>> for kind, name, kw in [("1", "j", {}), ("I", "m", {"I": -2.0}), ("R", "r", {"R": 1.0})]:
    ...     _ = g.add(kind, name, **kw)
    >>> _ = g.bond("j", "m"); _ = g.bond("j", "r")
    >>> [d.data["element"] for d in negative_elements(g.flatten())]
    ['m']
    """
    return [
        d
        for d in element_diagnostics(flat)
        if d.code == "non-physical-parameter" and d.data.get("value", 0.0) < 0.0
    ]


def element_diagnostics(flat: FlatGraph) -> list[Diagnostic]:
    """Flag zero or negative R, C, I and non-symmetric or indefinite field matrices."""
    out: list[Diagnostic] = []
    for n in flat.names:
        el = flat.elements[n]
        k = el.kind
        if k in ("R", "C", "I"):
            key = next((x for x in ("R", "C", "K", "I") if x in el.params), None)
            if key is None:
                continue
            v = el.params[key]
            if callable(v):
                continue
            v = float(v)
            if k == "C" and key == "K" and v == 0.0:
                continue  # no stiffness: a displacement or angle state (BondGraph.angle)
            if v <= 0.0:
                level = "warning" if (k == "R" and v == 0.0) else "flag"
                out.append(
                    Diagnostic(
                        level,
                        "non-physical-parameter",
                        f"element {n!r} ({k}) has {key} = {v:g}: "
                        + ("zero" if v == 0 else "negative")
                        + " is not physical",
                        {"element": n, "parameter": key, "value": v},
                    )
                )
        elif k in ("CF", "IF", "RF"):
            key = next(x for x in ("K", "C", "M", "R") if x in el.params)
            M = np.asarray(el.params[key], float)
            if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(M).max())):
                out.append(
                    Diagnostic(
                        "warning",
                        "non-symmetric-field",
                        f"field {n!r}: {key} is not symmetric (not reciprocal)",
                        {"element": n},
                    )
                )
            ev = np.linalg.eigvalsh(0.5 * (M + M.T))
            tol = 1e-12 * max(1.0, float(np.max(np.abs(ev))))
            if ev.min() < -tol:
                out.append(
                    Diagnostic(
                        "flag",
                        "non-physical-parameter",
                        f"field {n!r}: {key} is not positive semi-definite "
                        f"(smallest eigenvalue {ev.min():.3g})",
                        {"element": n, "min_eigenvalue": float(ev.min())},
                    )
                )
    return out
