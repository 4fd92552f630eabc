"""A wide field's dense blocks kept dense through the numeric path (:class:`_Split`).

The outputs of a dense multiport field (the beam's modal damping, 2001 x 2001) are not
entered into ``G`` as a CSR matrix of millions of entries: they stay dense blocks
through the Neumann sum, the rates, the column map and ``X W^-1``.

Independent references: numpy's dense inverse ``(I - G)^-1 H``, dense products and
``numpy.linalg.inv``; scipy's strongly connected components of the materialised
graph; and, for a 180-port R-field in mixed causality, the hand derivation of its
state equations (below).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from flexlink.bondgraph import BondGraph
from flexlink.bondgraph.equations import (
    _WIDE_ROW,
    _Block,
    _BlockInverse,
    _dense_times,
    _loop_graph,
    _neumann,
    _Product,
    _Split,
    _times_dense,
    _z_rows,
)


def _permuted(rng, G, blocks):
    """``G`` and its blocks in a random variable order (nilpotency kept)."""
    nv = G.shape[0]
    perm = rng.permutation(nv)
    inv = np.argsort(perm)
    Gp = G[np.ix_(perm, perm)]
    return Gp, [(inv[r], inv[c], v) for r, c, v in blocks]


def _dense_system(rng, back_paths):
    """A nilpotent sparse ``G`` (lower triangular before permutation) and dense blocks
    on its last 20 rows: two overlapping ones (they add) over early columns, and with
    ``back_paths`` a third whose rows read the first block's rows (paths from the
    field's outputs back to them). The first block has a few zeros."""
    nv = 300
    G = np.tril(rng.standard_normal((nv, nv)) * (rng.random((nv, nv)) < 0.02), -1)
    G[280:, 280:] = 0.0  # the field's outputs read no field output but through a block
    spec = [(np.arange(280, 290), np.arange(0, _WIDE_ROW + 10))]
    spec.append((np.arange(280, 300), np.arange(40, 40 + _WIDE_ROW + 5)))
    if back_paths:
        spec.append((np.arange(290, 300), np.r_[200:270, 280:290]))
    blocks = []
    for rows, cols in spec:
        assert cols.max() < rows.min() and len(cols) > _WIDE_ROW
        V = rng.standard_normal((len(rows), len(cols)))
        blocks.append((rows[::-1], cols, V[::-1]))  # rows in no particular order
    blocks[0][2][rng.random(blocks[0][2].shape) < 0.05] = 0.0
    return G, blocks


@pytest.mark.parametrize("back_paths", [False, True])
@pytest.mark.parametrize("factored", [True, False])
def test_neumann_with_dense_blocks_equals_dense_inverse(back_paths, factored):
    rng = np.random.default_rng(21 + back_paths)
    G, blocks = _permuted(rng, *_dense_system(rng, back_paths))
    nv, ncol = G.shape[0], 25
    ref_G = G.copy()
    for r, c, v in blocks:
        ref_G[np.ix_(r, c)] += v
    H = rng.standard_normal((nv, ncol)) * (rng.random((nv, ncol)) < 0.1)
    ref = np.linalg.solve(np.eye(nv) - ref_G, H)
    Z = _neumann(sp.csr_matrix(G), sp.csr_matrix(H), factored=factored, dense=blocks)
    scale = np.abs(ref).max()
    assert np.abs(Z.toarray() - ref).max() <= 1e-12 * scale
    if not factored:
        return
    assert isinstance(Z, _Product)
    assert bool(Z.blocks) is not back_paths  # back paths: W on the sparse path
    field_rows = np.concatenate([b[0] for b in blocks])
    sel = sp.csr_matrix(
        ([1.0, -2.0, 0.5], ([0, 1, 2], [field_rows[0], field_rows[-1], 7])), shape=(3, nv)
    )
    got = _z_rows(sel, Z)
    assert isinstance(got, _Split) is not back_paths
    assert np.abs(got.toarray() - sel @ ref).max() <= 1e-12 * scale
    cols = np.array([17, 3, 9, 0])
    got = _z_rows(sel, Z, cols)
    assert np.abs(got.toarray() - (sel @ ref)[:, cols]).max() <= 1e-12 * scale
    row = Z[field_rows[3]]
    assert sp.issparse(row)
    assert np.abs(row.toarray()[0] - ref[field_rows[3]]).max() <= 1e-12 * scale


def _random_split(rng, shape):
    S = sp.random(*shape, density=0.05, random_state=rng, format="csr")
    r1 = np.sort(rng.choice(shape[0], 12, replace=False))
    c1 = rng.choice(shape[1], 9, replace=False)
    r2 = np.sort(rng.choice(shape[0], 7, replace=False))
    c2 = rng.choice(shape[1], 11, replace=False)
    v1 = rng.standard_normal((12, 9))
    v1[3] = 0.0  # an all-zero block row
    v2 = rng.standard_normal((7, 11))
    # the second block carries a scale (a signed selection's factor, not a copy)
    X = _Split(S, [(r1, c1, v1), _Block(r2, c2, v2, -2.0)])
    ref = S.toarray()
    ref[np.ix_(r1, c1)] += v1
    ref[np.ix_(r2, c2)] -= 2.0 * v2
    return X, ref


def test_split_algebra_equals_dense():
    rng = np.random.default_rng(5)
    X, ref = _random_split(rng, (40, 30))
    np.testing.assert_array_equal(X.toarray(), ref)
    np.testing.assert_allclose(X.tocsr().toarray(), ref, rtol=0, atol=1e-15)
    E = sp.random(30, 18, density=0.1, random_state=rng, format="csr")
    XE = X @ E
    np.testing.assert_allclose(XE.toarray(), ref @ E.toarray(), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(X.columns(4, 13).toarray(), ref[:, 4:13], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(X.rows_with_entries(), np.any(ref != 0.0, axis=1))
    keep = np.flatnonzero(np.any(ref != 0.0, axis=1))
    np.testing.assert_allclose(X.take_rows(keep).toarray(), ref[keep], rtol=0, atol=1e-15)


@pytest.mark.parametrize("scale", [1.0, -1.0, 0.5])
@pytest.mark.parametrize("with_w21", [False, True])
@pytest.mark.parametrize("drop", [False, True])
def test_right_multiplication_of_split_equals_numpy_inverse(with_w21, drop, scale):
    """``X W^-1`` for a :class:`_Split` ``X`` of 300 rows (256-row blocks) whose block
    carries a ``scale``; with ``W21`` it is materialised first (the same result)."""
    rng = np.random.default_rng(31 + 2 * with_w21 + drop)
    n, npc, nr = 90, 50, 300
    perm = rng.permutation(n)
    pc, rest = np.sort(perm[:npc]), np.sort(perm[npc:])
    W = np.eye(n)
    A = np.diag(np.full(npc, 4.0)) + np.diag(rng.standard_normal(npc - 1), 1)
    A += np.diag(rng.standard_normal(npc - 1), -1)
    W[np.ix_(pc, pc)] = A
    if with_w21:
        W[np.ix_(rest[:5], pc[:7])] = rng.standard_normal((5, 7))
    S = sp.random(nr, n, density=0.05, random_state=rng, format="csr")
    r = np.sort(rng.choice(nr, 200, replace=False))  # the block spans two row blocks
    c = rng.permutation(n)[:70]
    V = rng.standard_normal((200, 70))
    X = _Split(S, [_Block(r, c, V, scale)])
    ref_X = S.toarray()
    ref_X[np.ix_(r, c)] += scale * V
    cols = np.setdiff1d(np.arange(n), rest[::4]) if drop else None
    got = _BlockInverse.of(sp.csr_matrix(W)).right(X, cols=cols)
    assert isinstance(got, np.ndarray)
    ref = ref_X @ np.linalg.inv(W)
    if drop:
        ref = ref[:, cols]
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())


def _components(G, nv):
    """The strongly connected components of the first ``nv`` nodes, as a set of sets."""
    _, labels = connected_components(G, directed=True, connection="strong")
    out: dict[int, set[int]] = {}
    for i in range(nv):
        out.setdefault(labels[i], set()).add(i)
    return {frozenset(s) for s in out.values()}


@pytest.mark.parametrize("zero_breaks_loop", [False, True])
def test_loop_graph_hubs_keep_the_loops(zero_breaks_loop):
    """A loop through a dense block (row 5 reads column 70 in the block; column 70
    reads row 5 in G) is found through its hub, and a zero at that entry breaks it."""
    nv = 80
    G = sp.lil_matrix((nv, nv))
    G[70, 5] = 1.0  # variable 70 depends on variable 5
    G[3, 2] = 1.0
    rows, cols = np.arange(0, 10), np.arange(60, 75)
    V = np.ones((10, 15))
    if zero_breaks_loop:
        V[5, 10] = 0.0  # row 5 no longer reads column 70
    G = G.tocsr()
    ref = G + sp.csr_matrix(_place(nv, rows, cols, V))
    assert _components(_loop_graph(G, [(rows, cols, V)]), nv) == _components(ref, nv)
    loops = [s for s in _components(ref, nv) if len(s) > 1]
    assert loops == ([] if zero_breaks_loop else [frozenset({5, 70})])


def _place(nv, rows, cols, V):  # noqa: N803
    out = np.zeros((nv, nv))
    out[np.ix_(rows, cols)] = V
    return out


def _mixed_field_graph(R, m, c):  # noqa: N803
    """Port ``k`` of the R-field on a 1-junction with an inertia ``m[k]`` (``k < len(m)``:
    it receives the flow) or on a 0-junction with a capacitor (it receives the effort);
    an effort input ``u`` on the first 1-junction."""
    g = BondGraph("mixed")
    n_e = len(m)
    g.add("RF", "r", R=R)
    for k in range(R.shape[0]):
        if k < n_e:
            g.add("1", f"j{k}")
            g.add("I", f"m{k}", I=float(m[k]))
            g.bond(f"j{k}", f"m{k}")
            g.bond(f"j{k}", f"r:{k + 1}")
        else:
            g.add("0", f"j{k}")
            g.add("C", f"c{k}", C=float(c[k - n_e]))
            g.bond(f"j{k}", f"c{k}")
            g.bond(f"j{k}", f"r:{k + 1}")
    g.add("Se", "u", effort=1.0)
    g.bond("u", "j0")
    return g


def test_wide_field_in_mixed_causality_matches_the_hand_derivation():
    """A 180-port R-field, 100 ports in resistance and 80 in conductance causality
    (four dense blocks, all wider than ``_WIDE_ROW``).

    Hand derivation: with ``e = R f`` on the field, the inertia ports give
    ``f_E = p / m`` and the capacitor ports ``e_F = q / c``; so
    ``f_F = R_FF^-1 (e_F - R_FE f_E)``, ``e_E = R_EE f_E + R_EF f_F``, and with every
    bond pointing away from its junction ``dp/dt = -e_E (+ u on port 0)``,
    ``dq/dt = -f_F``.
    """
    rng = np.random.default_rng(3)
    n_e, n_f = 100, 80
    n = n_e + n_f
    Q = rng.standard_normal((n, n))
    R = Q @ Q.T / n + np.eye(n)  # symmetric positive definite: dissipative
    m = rng.uniform(0.5, 2.0, n_e)
    c = rng.uniform(0.5, 2.0, n_f)
    lin = _mixed_field_graph(R, m, c).linearize()
    E, F = np.arange(n_e), np.arange(n_e, n)
    Rff_inv = np.linalg.inv(R[np.ix_(F, F)])
    Ree, Ref, Rfe = R[np.ix_(E, E)], R[np.ix_(E, F)], R[np.ix_(F, E)]
    A_ref = np.block(
        [
            [-(Ree - Ref @ Rff_inv @ Rfe) / m[None, :], -(Ref @ Rff_inv) / c[None, :]],
            [(Rff_inv @ Rfe) / m[None, :], -Rff_inv / c[None, :]],
        ]
    )
    names = [f"m{k}.p" for k in E] + [f"c{k}.q" for k in F]
    at = [lin.states.index(nm) for nm in names]
    A = lin.A.toarray() if sp.issparse(lin.A) else np.asarray(lin.A)
    np.testing.assert_allclose(A[np.ix_(at, at)], A_ref, rtol=1e-10, atol=1e-12)
    B = np.asarray(lin.B.toarray() if sp.issparse(lin.B) else lin.B)[at, 0]
    expected_B = np.zeros(n)
    expected_B[0] = 1.0
    np.testing.assert_array_equal(B, expected_B)


def _placed_columns(m, cols, W):  # noqa: N803
    out = np.zeros((W.shape[0], m))
    out[:, cols] = W
    return out


@pytest.mark.parametrize("kind", ["permutation", "negated", "partial", "general"])
def test_dense_times_sparse_equals_numpy(kind):
    """``V S`` over the used columns of ``S``; a permutation with one common factor
    relabels ``V`` itself (no copy) and returns the factor."""
    rng = np.random.default_rng(len(kind))
    k, m = 30, 45
    V = rng.standard_normal((12, k))
    target = rng.permutation(m)[:k]
    if kind == "permutation":
        S = sp.csr_matrix((np.ones(k), (np.arange(k), target)), shape=(k, m))
    elif kind == "negated":
        S = sp.csr_matrix((-np.ones(k), (np.arange(k), target)), shape=(k, m))
    elif kind == "partial":  # 20 of the 30 rows, with mixed signs
        rows = rng.permutation(k)[:20]
        S = sp.csr_matrix((rng.choice([-1.0, 2.0], 20), (rows, target[:20])), shape=(k, m))
    else:
        S = sp.random(k, m, density=0.2, random_state=rng, format="csr")
    cols, W, f = _dense_times(V, S)
    np.testing.assert_allclose(f * _placed_columns(m, cols, W), V @ S.toarray(), rtol=0, atol=1e-14)
    assert (W is V) == (kind in ("permutation", "negated"))
    assert f == (-1.0 if kind == "negated" else 1.0)


@pytest.mark.parametrize("kind", ["permutation", "negated", "partial", "general"])
def test_sparse_times_dense_equals_numpy(kind):
    rng = np.random.default_rng(10 + len(kind))
    r, n = 25, 8
    V = rng.standard_normal((r, n))
    labels = rng.permutation(100)[:r]
    if kind in ("permutation", "negated"):
        f = 1.0 if kind == "permutation" else -1.0
        S = sp.csr_matrix((np.full(r, f), (np.arange(r), rng.permutation(r))), shape=(r, r))
    elif kind == "partial":  # 10 rows picking distinct rows of V, mixed factors
        S = sp.csr_matrix(
            (rng.choice([-1.0, 3.0], 10), (np.arange(10), rng.permutation(r)[:10])), shape=(10, r)
        )
        labels = labels[:10]
    else:
        S = sp.random(r, r, density=0.3, random_state=rng, format="csr") + sp.identity(r)
    rows, W, f = _times_dense(S, V, labels)
    got = np.zeros((100, n))
    got[rows] = f * W
    ref = np.zeros((100, n))
    ref[labels] = S.toarray() @ V
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)
    assert (W is V) == (kind in ("permutation", "negated"))
    assert f == (-1.0 if kind == "negated" else 1.0)
