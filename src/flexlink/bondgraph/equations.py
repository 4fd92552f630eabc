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
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import CausalityError, ModelError
from .causality import Causality, assign_causality
from .diagnostics import Diagnostic
from .elements import Input
from .graph import FlatGraph, natural_key
from .linear import LinearModel

__all__ = ["linearize", "linearize_flat", "element_diagnostics", "Assembly", "assemble"]


def _state_name(kind: str, el: str, port: str, single: bool) -> str:
    letter = "q" if kind in ("C", "CF") else "p"
    return f"{el}.{letter}" if single else f"{el}.{letter}[{port}]"


@dataclass
class Assembly:
    """Everything the numeric path computed (kept for outputs and diagnostics)."""

    flat: FlatGraph
    causality: Causality
    ports: list[tuple[str, str]]  # storage ports, formal-state order
    port_index: dict[tuple[str, str], int]
    inputs: list[str]
    input_sources: list[str]
    Z: sp.csr_matrix  # variables x [z | u | d]
    n_z: int
    n_u: int
    algebraic_loops: list[list[str]]


def _field_matrix(el: Any, cache: dict | None = None) -> np.ndarray:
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
        except np.linalg.LinAlgError:
            what = "compliance" if k == "CF" else "mass"
            raise ModelError(f"field {el.name!r}: singular {what} matrix") from None
        if cache is not None:
            cache[key] = out
        return out
    raise ModelError(f"element {el.name!r}: no matrix for kind {k}")


def _is_zero_source(el: Any) -> bool:
    v = el.params.get("effort", el.params.get("flow"))
    return isinstance(v, float | int) and not isinstance(v, bool) and float(v) == 0.0


def _const(v: Any, where: str) -> float:
    if callable(v) and not isinstance(v, Input):
        v = v(0.0)
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ModelError(f"{where}: expected a number, got {v!r}") from None
    if not np.isfinite(f):
        raise ModelError(f"{where} is not finite")
    return f


def assemble(flat: FlatGraph, caus: Causality | None = None) -> Assembly:
    """Steps 1-2 of the method: every bond variable in terms of the sources."""
    if caus is None:
        caus = assign_causality(flat)
    els = flat.elements
    bonds = flat.bonds
    nb = len(bonds)
    nv = 2 * nb
    names = sorted(els, key=natural_key)
    ports: list[tuple[str, str]] = []
    for n in names:
        el = els[n]
        if el.kind in ("C", "I", "CF", "IF"):
            ports.extend((n, p) for p in el.ports)
    pidx = {p: i for i, p in enumerate(ports)}
    s = len(ports)
    # a source of constant value 0 is a constraint (a clamp, a free end), not an input
    input_sources = [
        n for n in names if els[n].kind in ("Se", "Sf") and not _is_zero_source(els[n])
    ]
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

    gr: list[int] = []
    gc: list[int] = []
    gv: list[float] = []
    hr: list[int] = []
    hc: list[int] = []
    hv: list[float] = []

    def G(row: int, col: int, val: float) -> None:
        if val != 0.0:
            gr.append(row)
            gc.append(col)
            gv.append(val)

    g_blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def G_block(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray) -> None:  # noqa: N802
        if vals.size:
            r, c = np.broadcast_arrays(rows, cols)
            keep = vals != 0.0
            g_blocks.append((r[keep], c[keep], vals[keep]))

    def H(row: int, col: int, val: float) -> None:
        if val != 0.0:
            hr.append(row)
            hc.append(col)
            hv.append(val)

    def E(b: int) -> int:
        return 2 * b

    def F(b: int) -> int:
        return 2 * b + 1

    sets = caus.sets_effort
    inv_cache: dict = {}
    for n in names:
        el = els[n]
        k = el.kind
        if k in ("De", "Df"):
            continue
        if k in ("Se", "Sf"):
            if n in input_sources:
                p = el.ports[0]
                var = E(el.bonds[p]) if k == "Se" else F(el.bonds[p])
                H(var, col_u + input_sources.index(n), 1.0)
        elif k in ("C", "CF", "I", "IF"):
            Kmat = _field_matrix(el, inv_cache)
            cols = [pidx[(n, p)] for p in el.ports]
            for i, p in enumerate(el.ports):
                b = el.bonds[p]
                sg = el.signs[p]
                se = sets(n, p)
                if k in ("C", "CF"):
                    if se:  # integral: e = (K z)_i
                        for j, c in enumerate(cols):
                            H(E(b), c, float(Kmat[i, j]))
                    else:  # derivative: phi = dz/dt
                        H(F(b), col_d + cols[i], float(sg))
                else:
                    if not se:  # integral: phi = (M^-1 z)_i ; f = s * phi
                        for j, c in enumerate(cols):
                            H(F(b), c, float(sg * Kmat[i, j]))
                    else:  # derivative: e = dz/dt
                        H(E(b), col_d + cols[i], 1.0)
        elif k in ("R", "RF"):
            Rm = _field_matrix(el)
            P = list(el.ports)
            Eset = [i for i, p in enumerate(P) if sets(n, p)]
            Fset = [i for i, p in enumerate(P) if not sets(n, p)]
            if Fset:
                RFF = Rm[np.ix_(Fset, Fset)]
                try:
                    RFFi = np.linalg.inv(RFF)
                except np.linalg.LinAlgError:
                    raise CausalityError(
                        f"resistor {n!r} in conductance causality has a singular resistance "
                        "(R = 0 cannot give a flow from an effort)"
                    ) from None
            else:
                RFFi = np.zeros((0, 0))
            REE = Rm[np.ix_(Eset, Eset)]
            REF = Rm[np.ix_(Eset, Fset)]
            RFE = Rm[np.ix_(Fset, Eset)]
            # phi_F = RFFi (e_F - RFE phi_E); e_E = (REE - REF RFFi RFE) phi_E + REF RFFi e_F
            Ke = REE - REF @ RFFi @ RFE
            Kf = REF @ RFFi
            Fe = RFFi
            Ff = -RFFi @ RFE
            # vectorised: a dense R-field (modal damping of a fine beam) has n^2 entries
            bE = np.array([el.bonds[P[i]] for i in Eset], dtype=np.int64)
            sE = np.array([el.signs[P[i]] for i in Eset], dtype=float)
            bF = np.array([el.bonds[P[i]] for i in Fset], dtype=np.int64)
            sF = np.array([el.signs[P[i]] for i in Fset], dtype=float)
            G_block(2 * bE[:, None], 2 * bE[None, :] + 1, Ke * sE[None, :])
            G_block(2 * bE[:, None], 2 * bF[None, :], Kf)
            G_block(2 * bF[:, None] + 1, 2 * bF[None, :], sF[:, None] * Fe)
            G_block(2 * bF[:, None] + 1, 2 * bE[None, :] + 1, sF[:, None] * Ff * sE[None, :])
        elif k in ("TF", "MTF", "GY", "MGY"):
            p1, p2 = el.ports
            b1, b2 = el.bonds[p1], el.bonds[p2]
            s1, s2 = el.signs[p1], el.signs[p2]
            key = "n" if k in ("TF", "MTF") else "r"
            mod = _const(el.params[key], f"element {n!r} modulus {key}")
            if k in ("TF", "MTF"):
                if mod == 0.0:
                    raise ModelError(f"transformer {n!r} has modulus 0")
                # e1 = n e2 ; phi2 = -n phi1
                if sets(n, p1):
                    G(E(b1), E(b2), mod)
                    G(F(b2), F(b1), -s2 * mod * s1)
                else:
                    G(E(b2), E(b1), 1.0 / mod)
                    G(F(b1), F(b2), -s1 * s2 / mod)
            else:
                if mod == 0.0:
                    raise ModelError(f"gyrator {n!r} has modulus 0")
                # e1 = -r phi2 ; e2 = r phi1
                if sets(n, p1):
                    G(E(b1), F(b2), -mod * s2)
                    G(E(b2), F(b1), mod * s1)
                else:
                    # phi2 = -e1 / r ; phi1 = e2 / r
                    G(F(b2), E(b1), -s2 / mod)
                    G(F(b1), E(b2), s1 / mod)
        elif k in ("0", "1"):
            items = list(el.bonds.items())
            if k == "0":
                strong = [(p, b) for p, b in items if not sets(n, p)]
            else:
                strong = [(p, b) for p, b in items if sets(n, p)]
            ps, bs = strong[0]
            ss = el.signs[ps]  # +1 if the strong bond points into the junction
            for p, b in items:
                if b == bs:
                    continue
                if k == "0":
                    G(E(b), E(bs), 1.0)  # common effort
                    G(F(bs), F(b), -el.signs[p] / ss)  # sum s_i f_i = 0
                else:
                    G(F(b), F(bs), 1.0)  # common flow
                    G(E(bs), E(b), -el.signs[p] / ss)  # sum s_i e_i = 0
        else:  # pragma: no cover - kinds are validated on add
            raise ModelError(f"element {n!r}: unsupported kind {k}")

    if g_blocks:
        gr_a = np.concatenate([np.asarray(gr, dtype=np.int64)] + [b[0] for b in g_blocks])
        gc_a = np.concatenate([np.asarray(gc, dtype=np.int64)] + [b[1] for b in g_blocks])
        gv_a = np.concatenate([np.asarray(gv, dtype=float)] + [b[2] for b in g_blocks])
    else:
        gr_a, gc_a, gv_a = gr, gc, gv
    Gm = sp.csr_matrix((gv_a, (gr_a, gc_a)), shape=(nv, nv))
    Gm.sum_duplicates()
    Hm = sp.csr_matrix((hv, (hr, hc)), shape=(nv, ncol))
    Hm.sum_duplicates()
    loops = _algebraic_loops(Gm, flat, caus)
    if not loops:
        Z = Hm.copy()
        W = Hm
        for _ in range(nv + 1):
            W = Gm @ W
            W.eliminate_zeros()
            if W.nnz == 0:
                break
            Z = Z + W
        else:  # pragma: no cover - nilpotent G always terminates
            raise CausalityError("causal propagation did not terminate")
    else:
        Msys = (sp.identity(nv, format="csc") - Gm.tocsc()).tocsc()
        try:
            lu = spla.splu(Msys)
        except RuntimeError:
            names_ = "; ".join(", ".join(lp) for lp in loops)
            raise CausalityError(
                f"algebraic loop cannot be solved (singular): elements {names_}"
            ) from None
        Zd = lu.solve(Hm.toarray()) if ncol else np.zeros((nv, 0))
        if not np.all(np.isfinite(Zd)):
            names_ = "; ".join(", ".join(lp) for lp in loops)
            raise CausalityError(f"algebraic loop cannot be solved: elements {names_}")
        Z = sp.csr_matrix(Zd)
    return Assembly(flat, caus, ports, pidx, inputs, input_sources, Z.tocsr(), s, m, loops)


def _algebraic_loops(Gm: sp.csr_matrix, flat: FlatGraph, caus: Causality) -> list[list[str]]:
    from scipy.sparse.csgraph import connected_components

    nv = Gm.shape[0]
    if nv == 0 or Gm.nnz == 0:
        return []
    ncomp, labels = connected_components(Gm, directed=True, connection="strong")
    if ncomp == nv:
        return []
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
    """:func:`linearize` on an already flattened graph with its causality."""
    asm = assemble(flat, caus)
    s, m = asm.n_z, asm.n_u
    Z = asm.Z
    pidx = asm.port_index
    els = flat.elements
    integ = sorted(caus.integral, key=lambda p: pidx[p])
    dep = sorted(caus.derivative, key=lambda p: pidx[p])
    ii = np.array([pidx[p] for p in integ], dtype=int)
    di = np.array([pidx[p] for p in dep], dtype=int)
    ni, nd = len(ii), len(di)

    # rows reading dz/dt of integral ports, and the constraints of derivative ports

    if ni:
        rows_v, signs_v = [], []
        for p in integ:
            el = els[p[0]]
            b = el.bonds[p[1]]
            if el.kind in ("C", "CF"):
                rows_v.append(2 * b + 1)
                signs_v.append(float(el.signs[p[1]]))
            else:
                rows_v.append(2 * b)
                signs_v.append(1.0)
        sel = sp.csr_matrix((signs_v, (list(range(ni)), rows_v)), shape=(ni, Z.shape[0]))
        P = (sel @ Z).tocsc()
    else:
        P = sp.csc_matrix((0, 2 * s + m))
    P_zi = P[:, ii]
    P_zd = P[:, di]
    P_u = P[:, s : s + m]
    if nd:
        # Phi = (received co-energy of each dependent port) - (its constitutive law)
        sel_r, sel_c, sel_v = [], [], []
        law_r, law_c, law_v = [], [], []
        fm_cache: dict[str, np.ndarray] = {}
        inv_cache: dict = {}
        for r_i, p in enumerate(dep):
            el = els[p[0]]
            b = el.bonds[p[1]]
            if el.kind in ("C", "CF"):
                sel_r.append(r_i)
                sel_c.append(2 * b)
                sel_v.append(1.0)
            else:
                sel_r.append(r_i)
                sel_c.append(2 * b + 1)
                sel_v.append(float(el.signs[p[1]]))
            if p[0] not in fm_cache:
                fm_cache[p[0]] = _field_matrix(el, inv_cache)
            Kmat = fm_cache[p[0]]
            i = el.ports.index(p[1])
            for j, q in enumerate(el.ports):
                law_r.append(r_i)
                law_c.append(pidx[(p[0], q)])
                law_v.append(float(Kmat[i, j]))
        sel = sp.csr_matrix((sel_v, (sel_r, sel_c)), shape=(nd, Z.shape[0]))
        law = sp.csr_matrix((law_v, (law_r, law_c)), shape=(nd, 2 * s + m))
        Phi = (sel @ Z - law).tocsc()
        Phi.sum_duplicates()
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
        Phi_i = Phi[:, ii].tocsc()
        Phi_d = Phi[:, di].tocsc()
        try:
            lu = spla.splu(Phi_d)
            # only the columns of Phi_i that are not empty (the independent inertias,
            # not the C ports) need a solve
            used = np.nonzero(np.diff(Phi_i.indptr))[0]
            S_used = -lu.solve(Phi_i[:, used].toarray()) if len(used) else np.zeros((nd, 0))
        except RuntimeError:
            who = sorted({p[0] for p in dep})
            raise CausalityError(
                "storage elements in derivative causality cannot be eliminated "
                f"(singular constraint): {', '.join(who)}"
            ) from None
        # z_dep = S z_int with S nonzero only in the columns `used` (dense S_used)
        P_dd = P[:, [s + m + int(j) for j in di]].tocsr()
        P_zd = P_zd.tocsr()
    else:
        used = np.zeros(0, dtype=int)

    group_of, reps, usign = merge_groups(flat, integ)
    nw = len(reps)
    U = sp.csr_matrix(
        ([usign[a] for a in range(ni)], (list(range(ni)), [group_of[a] for a in range(ni)])),
        shape=(ni, nw),
    )
    Rsel = sp.csr_matrix(([1.0] * nw, (list(range(nw)), reps)), shape=(nw, ni))
    base = (Rsel @ P_zi @ U).tocsr()
    winv = None
    if not nd or len(used) == 0:
        A = base
    else:
        # W0 = R (I - P_d S) U differs from the identity only in the columns `pc` of the
        # independent inertias' states: W0 = [[W11, 0], [W21, I]] after permutation, so
        # W0^-1 = [[W11^-1, 0], [-W21 W11^-1, I]]
        Uu = U[used].tocsc()
        pc = np.nonzero(np.diff(Uu.indptr))[0]
        npc_mask = np.ones(nw, dtype=bool)
        npc_mask[pc] = False
        notpc = np.nonzero(npc_mask)[0]
        Uu_pc = Uu[:, pc]
        # R (P_d S) U and R (P_zd S) U: the sparse factors first, then one dense product
        # each with S (the corrections live in the columns `used`)
        S_used = np.ascontiguousarray(S_used)
        X = _times_selection((Rsel @ P_dd).tocsr() @ S_used, Uu_pc)  # nw x npc
        W = -X
        W[pc, np.arange(len(pc))] += 1.0
        W11 = W[pc]
        W21 = W[notpc]
        try:
            W11inv = np.linalg.inv(W11)
        except np.linalg.LinAlgError:
            raise CausalityError("merged storage has a singular generalised inertia") from None
        winv = _BlockInverse(pc, notpc, W11inv, W21, nw)
        Y = _times_selection((Rsel @ P_zd).tocsr() @ S_used, Uu_pc)  # nw x npc
        A = base.toarray()
        A[:, pc] += Y
        winv.right_inplace(A)
    B = (Rsel @ P_u).tocsr()

    state_names = []
    merged: dict[str, list[str]] = {}
    members_of: dict[int, list[tuple[str, str]]] = {}
    for x in range(ni):
        if reps[group_of[x]] != x:
            members_of.setdefault(group_of[x], []).append(integ[x])
    for g, a in enumerate(reps):
        p = integ[a]
        el = els[p[0]]
        nm = _state_name(el.kind, p[0], p[1], len(el.ports) == 1)
        state_names.append(nm)
        members = members_of.get(g, [])
        if members:
            merged[nm] = [
                _state_name(els[q[0]].kind, q[0], q[1], len(els[q[0]].ports) == 1) for q in members
            ]
    absorbed = [_state_name(els[q[0]].kind, q[0], q[1], len(els[q[0]].ports) == 1) for q in dep]

    # outputs
    out_spec: dict[str, tuple[str, str]] = {}
    for det in sorted(flat.detectors, key=natural_key):
        out_spec[det] = (det, "")
    out_spec.update(flat.outputs)
    out_spec.update(dict(outputs or {}))

    def to_x(rows_int: Any) -> Any:
        """Rows over z_int -> rows over x (z_int = U W0^-1 x)."""
        r = sp.csr_matrix(rows_int) @ U
        return sp.csr_matrix(winv.right(r.toarray())) if winv is not None else r

    def dep_to_x(rows_dep: Any) -> Any:
        """Rows over z_dep -> rows over x (z_dep = S z_int)."""
        r = sp.csr_matrix(rows_dep)
        dense = np.zeros((r.shape[0], ni))
        if len(used):
            dense[:, used] = r @ S_used
        return to_x(dense)

    Ad = A if sp.issparse(A) else sp.csr_matrix(A)
    out_rows_C = []
    out_rows_D = []
    out_names = []
    for oname, (elname, var) in out_spec.items():
        if var in ("q", "p", "state") or var.startswith(("q[", "p[")):
            el = els.get(elname)
            if el is None or el.kind not in ("C", "I", "CF", "IF"):
                raise ModelError(f"output {oname!r}: {elname!r} is not a storage element")
            port = el.ports[0]
            if "[" in var:
                port = var[var.index("[") + 1 : -1]
            p = (elname, port)
            if p in set(integ):
                e_row = np.zeros((1, ni))
                e_row[0, integ.index(p)] = 1.0
                row = to_x(e_row)
            else:
                e_row = np.zeros((1, nd))
                e_row[0, dep.index(p)] = 1.0
                row = dep_to_x(e_row)
            out_rows_C.append(sp.csr_matrix(row))
            out_rows_D.append(sp.csr_matrix((1, m)))
        else:
            r, _ = _var_row(asm, elname, var)
            rz_i = r[:, ii] if ni else sp.csr_matrix((1, 0))
            Crow = to_x(rz_i)
            Drow = r[:, s : s + m]
            if nd:
                Crow = Crow + dep_to_x(r[:, di])
                rd = r[:, [s + m + int(j) for j in di]]
                SZ = dep_to_x(rd)  # d = dz_dep/dt = S dz_int/dt -> rows over x_dot
                Crow = Crow + SZ @ Ad
                Drow = Drow + SZ @ B
            out_rows_C.append(sp.csr_matrix(Crow))
            out_rows_D.append(sp.csr_matrix(Drow))
        out_names.append(oname)
    C = sp.vstack(out_rows_C, format="csr") if out_rows_C else sp.csr_matrix((0, nw))
    D = sp.vstack(out_rows_D, format="csr") if out_rows_D else sp.csr_matrix((0, m))
    # states that never change (a C port on a junction whose flow is a zero source, as
    # a pinned node) are constants: drop them rather than leave spurious zero modes
    if sp.issparse(A):
        Acsr = sp.csr_matrix(A)
        Acsr.eliminate_zeros()
        zero_a = np.diff(Acsr.indptr) == 0
    else:
        zero_a = ~np.any(A != 0.0, axis=1)
    Bcsr = sp.csr_matrix(B)
    Bcsr.eliminate_zeros()
    const = zero_a & (np.diff(Bcsr.indptr) == 0)
    constant_states = [state_names[i] for i in np.nonzero(const)[0]]
    if const.any():
        keep = np.nonzero(~const)[0]
        A = Acsr[keep][:, keep] if sp.issparse(A) else A[np.ix_(keep, keep)]
        B = Bcsr[keep]
        C = sp.csr_matrix(C)[:, keep]
        state_names = [state_names[i] for i in keep]
        nw = len(keep)
    # small models dense; large ones sparse unless the elimination made A dense anyway
    if nw <= 400 or not sp.issparse(A):
        A = np.asarray(A.toarray() if sp.issparse(A) else A)
        B, C, D = sp.csr_matrix(B).toarray(), sp.csr_matrix(C).toarray(), sp.csr_matrix(D).toarray()
    else:
        A = sp.csr_matrix(A)
    meta = {
        "merged_states": merged,
        "derivative_causality": absorbed,
        "constant_states": constant_states,
        "algebraic_loops": asm.algebraic_loops,
        "n_bonds": len(flat.bonds),
        "n_elements": len(flat.elements),
        "causality": caus,
        "source_values": {
            nm: els[src].params.get("effort", els[src].params.get("flow"))
            for nm, src in zip(asm.inputs, asm.input_sources, strict=True)
        },
    }
    return LinearModel(
        A,
        B,
        C,
        D,
        states=state_names,
        inputs=asm.inputs,
        outputs=out_names,
        name=flat.name,
        meta=meta,
    )


def merge_groups(
    flat: FlatGraph, integ: list[tuple[str, str]]
) -> tuple[dict[int, int], list[int], dict[int, float]]:
    """Group integral storage ports that integrate the same variable.

    C ports on one 1-junction (same flow) and I ports on one 0-junction (same
    effort) are merged; directly bonded junctions of the same kind act as one
    junction (common flow across 1-1 bonds, common effort across 0-0 bonds).
    Returns the group of each port, the representative port of each group and the
    sign relating each port's state to its representative's.
    """
    els = flat.elements
    jroot = _junction_classes(flat)
    group_of: dict[int, int] = {}
    reps: list[int] = []
    usign: dict[int, float] = {}
    key_to_group: dict[tuple[str, str], int] = {}
    for a, p in enumerate(integ):
        el = els[p[0]]
        b = flat.bonds[el.bonds[p[1]]]
        other = flat.other_end(b, p[0])[0]
        okind = els[other].kind
        key = None
        if el.kind in ("C", "CF") and okind == "1":
            key = ("C", jroot[other])
        elif el.kind in ("I", "IF") and okind == "0":
            key = ("I", jroot[other])
        if key is not None and key in key_to_group:
            g = key_to_group[key]
            group_of[a] = g
            r = reps[g]
            if el.kind in ("C", "CF"):
                sr = els[integ[r][0]].signs[integ[r][1]]
                usign[a] = float(el.signs[p[1]] * sr)
            else:
                usign[a] = 1.0
        else:
            g = len(reps)
            reps.append(a)
            group_of[a] = g
            usign[a] = 1.0
            if key is not None:
                key_to_group[key] = g
    return group_of, reps, usign


def _times_selection(X: np.ndarray, Usel: sp.spmatrix) -> np.ndarray:
    """``X @ Usel`` for a signed selection ``Usel`` (at most one entry per row).

    Column gathers instead of scipy's dense-times-sparse, which transposes and copies
    the dense operand (seconds for the FE beam at N = 1000).
    """
    coo = sp.coo_matrix(Usel)
    out = np.zeros((X.shape[0], Usel.shape[1]))
    if len(np.unique(coo.col)) == coo.nnz:
        out[:, coo.col] = X[:, coo.row] * coo.data
    else:  # merged columns: accumulate
        for r, c, v in zip(coo.row, coo.col, coo.data, strict=True):
            out[:, c] += v * X[:, r]
    return out


class _BlockInverse:
    """Right multiplication by ``W0^-1`` for ``W0 = [[W11, 0], [W21, I]]`` (permuted)."""

    def __init__(
        self, pc: np.ndarray, notpc: np.ndarray, W11inv: np.ndarray, W21: np.ndarray, n: int
    ):  # noqa: N803
        self.pc, self.notpc, self.W11inv, self.W21, self.n = pc, notpc, W11inv, W21, n

    def right(self, X: np.ndarray) -> np.ndarray:
        out = np.array(X, dtype=float)
        self.right_inplace(out)
        return out

    def right_inplace(self, X: np.ndarray) -> None:
        """``X <- X W0^-1``; rows that are zero in the columns ``pc`` are left alone."""
        Xpc = X[:, self.pc]
        if self.W21.size and np.any(self.W21):
            Xpc = Xpc - X[:, self.notpc] @ self.W21
        rows = np.nonzero(np.any(Xpc != 0.0, axis=1))[0]
        if len(rows) == X.shape[0]:
            X[:, self.pc] = Xpc @ self.W11inv
        elif len(rows):
            X[np.ix_(rows, self.pc)] = Xpc[rows] @ self.W11inv


def _junction_classes(flat: FlatGraph) -> dict[str, str]:
    """Union-find of junctions joined directly to a junction of the same kind."""
    parent = {n: n for n, el in flat.elements.items() if el.kind in ("0", "1")}

    def find(x: str) -> str:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for b in flat.bonds:
        t, h = b.tail[0], b.head[0]
        if t in parent and h in parent and flat.elements[t].kind == flat.elements[h].kind:
            rt, rh = find(t), find(h)
            if rt != rh:
                parent[max(rt, rh)] = min(rt, rh)
    return {n: find(n) for n in parent}


def element_diagnostics(flat: FlatGraph) -> list[Diagnostic]:
    """Flag zero or negative R, C, I and non-symmetric or indefinite field matrices."""
    out: list[Diagnostic] = []
    for n in sorted(flat.elements, key=natural_key):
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
