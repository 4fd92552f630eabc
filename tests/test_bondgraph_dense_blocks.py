"""Dense blocks in the numeric path: field matrices checked with NumPy, dense blocks of
``G`` built directly as CSR, ``Z`` kept as two factors, the banded LU and the dense
``X W^-1`` written block by block.

Independent references: numpy's dense assignment, products, ``numpy.linalg.solve`` and
``numpy.linalg.inv``; the error messages are the documented ones.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from flexlink.bondgraph import BondGraph
from flexlink.bondgraph.equations import (
    _WIDE_ROW,
    _BandedCholesky,
    _BandedLU,
    _BlockInverse,
    _dense_block_csr,
    _factorise,
    _neumann,
    _Product,
    _SparseLU,
    _z_rows,
)
from flexlink.errors import CausalityError, ParameterError


def _field_graph(R):  # noqa: N803
    g = BondGraph("f")
    g.add("1", "j")
    g.add("RF", "r", R=R)
    return g


@pytest.mark.parametrize(
    ("R", "message"),
    [
        (np.array([[1.0, np.nan], [0.0, 1.0]]), "R has entries that are not finite"),
        (np.array([[1.0, 0.0], [np.inf, 1.0]]), "R has entries that are not finite"),
        ([[1.0, float("nan")], [0.0, 1.0]], "R has entries that are not finite"),
        (np.ones((2, 3)), "R must be a square matrix"),
        (np.ones((2, 2, 2)), "R must be a square matrix"),
        (np.ones(3), "R must be a square matrix"),
        (np.zeros((0, 0)), "R must be a non-empty square matrix"),
        (np.array(2.0), "R must be a non-empty square matrix"),
    ],
)
def test_field_matrix_checked_with_its_name(R, message):  # noqa: N803
    with pytest.raises(ParameterError, match="element 'r'") as info:
        _field_graph(R)
    assert message in str(info.value)
    assert isinstance(info.value, ValueError)


def test_field_matrix_array_gives_the_ports():
    g = _field_graph(np.eye(3))
    for p in ("1", "2", "3"):
        g.bond("j", f"r:{p}")
    assert tuple(g.flatten().elements["r"].ports) == ("1", "2", "3")


@pytest.mark.parametrize("kind", ["writable", "read-only", "read-only view of writable"])
def test_field_matrix_shared_only_when_nothing_can_write_it(kind):
    """A read-only field matrix (the beam's 2001 x 2001 modal damping) is shared by the
    flattened graph instead of copied; one that can still change is copied, so a later
    write does not reach the flattened graph."""
    base = np.diag([1.0, 2.0, 3.0])
    R = base if kind == "writable" else base.view()
    if kind != "writable":
        R.flags.writeable = False
    if kind == "read-only":
        base.flags.writeable = False
    g = _field_graph(R)
    for p in ("1", "2", "3"):
        g.bond("j", f"r:{p}")
    got = g.flatten().elements["r"].params["R"]
    assert (got is R) == (kind == "read-only")
    if kind != "read-only":
        base[0, 0] = 9.0
        assert got[0, 0] == 1.0


@pytest.mark.parametrize("with_zeros", [False, True])
def test_dense_block_csr_equals_dense_placement(with_zeros):
    rng = np.random.default_rng(5)
    rows = rng.permutation(40)[:7]
    cols = rng.permutation(50)[:9]
    vals = rng.standard_normal((7, 9))
    if with_zeros:
        vals[rng.random((7, 9)) < 0.3] = 0.0
    ref = np.zeros((40, 50))
    ref[np.ix_(rows, cols)] = vals
    M = _dense_block_csr(rows, cols, vals, (40, 50))
    np.testing.assert_array_equal(M.toarray(), ref)
    assert M.nnz == np.count_nonzero(vals)


def test_factored_neumann_equals_dense_inverse():
    rng = np.random.default_rng(11)
    nv, ncol, n_wide = 300, 20, 6
    G = np.tril(rng.standard_normal((nv, nv)) * (rng.random((nv, nv)) < 0.02), -1)
    for r in range(nv - n_wide, nv):
        G[r, : 2 * _WIDE_ROW] = rng.standard_normal(2 * _WIDE_ROW)
    perm = rng.permutation(nv)
    G = G[np.ix_(perm, perm)]
    H = rng.standard_normal((nv, ncol)) * (rng.random((nv, ncol)) < 0.1)
    ref = np.linalg.solve(np.eye(nv) - G, H)
    Z = _neumann(sp.csr_matrix(G), sp.csr_matrix(H), factored=True)
    assert isinstance(Z, _Product)
    scale = np.abs(ref).max()
    assert np.abs(Z.toarray() - ref).max() <= 1e-12 * scale
    sel = sp.csr_matrix(([1.0, -1.0], ([0, 1], [perm[-1], 5])), shape=(2, nv))
    assert np.abs(_z_rows(sel, Z).toarray() - sel @ ref).max() <= 1e-12 * scale
    assert np.abs(Z[perm[-2]].toarray()[0] - ref[perm[-2]]).max() <= 1e-12 * scale


def _banded(rng, n, kl, ku):
    A = np.zeros((n, n))
    for k in range(-kl, ku + 1):
        A += np.diag(rng.standard_normal(n - abs(k)), k)
    A += np.diag(np.full(n, 4.0))
    return A


def _check_solver(rng, A, kind, rtol):  # noqa: N803
    """``_factorise(A)`` is a ``kind`` and solves ``A X = B`` like numpy."""
    lu = _factorise(sp.csc_matrix(A))
    assert isinstance(lu, kind)
    B = np.asfortranarray(rng.standard_normal((A.shape[0], 37)))
    ref = np.linalg.solve(A, B)
    lu.solve_in_place(B)
    np.testing.assert_allclose(B, ref, rtol=rtol, atol=1e-12 * np.abs(ref).max())


def test_banded_lu_solves_like_numpy():
    rng = np.random.default_rng(2)
    _check_solver(rng, _banded(rng, 60, 2, 3), _BandedLU, 1e-12)


def test_wide_band_goes_to_superlu():
    rng = np.random.default_rng(4)
    _check_solver(rng, _banded(rng, 80, 20, 20), _SparseLU, 1e-10)


def test_singular_banded_inertia_is_reported():
    W = np.eye(120)
    W[10:30, 10:30] = _banded(np.random.default_rng(1), 20, 1, 1)
    W[15, 10:30] = 0.0  # a zero row in the generalised inertia
    with pytest.raises(CausalityError, match="singular generalised inertia"):
        _BlockInverse.of(sp.csr_matrix(W))


@pytest.mark.parametrize("with_w21", [False, True])
@pytest.mark.parametrize("drop", [False, True])
def test_dense_right_multiplication_equals_numpy_inverse(with_w21, drop):
    """``X W^-1`` for ``W = [[W11, 0], [W21, I]]`` (permuted): 300 rows in 256-row
    blocks, a third of them without entries in the generalised-momentum columns."""
    rng = np.random.default_rng(9 + 2 * with_w21 + drop)
    n, npc, nr = 90, 50, 300
    perm = rng.permutation(n)
    pc, rest = np.sort(perm[:npc]), np.sort(perm[npc:])
    W = np.eye(n)
    d = np.logspace(-3, 0, npc)  # graded, as the FE beam's translational/rotational masses
    W11 = d[:, None] * _banded(rng, npc, 2, 2) * d[None, :]
    W[np.ix_(pc, pc)] = W11
    if with_w21:
        W[np.ix_(rest[:5], pc[:7])] = rng.standard_normal((5, 7))
    X = rng.standard_normal((nr, n)) * (rng.random((nr, n)) < 0.5)
    no_pc = rng.random(nr) < 0.3
    X[np.ix_(no_pc, pc)] = 0.0
    cols = np.setdiff1d(np.arange(n), rest[::4]) if drop else None  # 10 rest columns dropped
    inv = _BlockInverse.of(sp.csr_matrix(W))
    got = inv.right(sp.csr_matrix(X), cols=cols)
    assert isinstance(got, np.ndarray)
    ref = X @ np.linalg.inv(W)
    if drop:
        ref = ref[:, cols]
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())


@pytest.mark.parametrize("n", [60, 130, 193, 2001])
def test_banded_cholesky_solves_like_numpy(n):
    """A symmetric positive definite band (half-bandwidth 3) takes the blocked banded
    Cholesky; sizes with a last block shorter than the band (193 = 3 x 64 + 1) too."""
    rng = np.random.default_rng(n)
    A = np.zeros((n, n))
    for k in (1, 2, 3):
        off = rng.uniform(-1.0, 1.0, n - k)
        A += np.diag(off, k) + np.diag(off, -k)
    A += np.diag(rng.uniform(6.5, 9.0, n))  # diagonally dominant: positive definite
    d = np.logspace(-3, 0, n)[rng.permutation(n)]  # graded, as the FE beam's masses
    _check_solver(rng, d[:, None] * A * d[None, :], _BandedCholesky, 1e-12)


def test_symmetric_indefinite_band_goes_to_lu():
    rng = np.random.default_rng(8)
    A = _banded(rng, 60, 2, 2)
    A = A + A.T
    A[30, 30] = -50.0  # symmetric, not positive definite
    _check_solver(rng, A, _BandedLU, 1e-10)
