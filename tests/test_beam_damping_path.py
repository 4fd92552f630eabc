"""The damped beam through the bond graph: modal damping matrix, dense-field Neumann sum.

Independent references: numpy's dense inverse ``(I - G)^-1 H`` for the engine's path sum,
scipy's generalised symmetric eigensolver ``eigh(K, M)`` for the modal damping matrix,
and, for the damped bond-graph beam, the definition of modal damping (every flexible
mode has ``-Re(lambda) / |lambda| = zeta``) with the clamped-free Euler-Bernoulli
frequencies ``beta_k^2 sqrt(EI / (rho A L^4))`` for the first modes.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from flexlink.bondgraph.equations import _WIDE_ROW, _neumann
from flexlink.core.linear import as_dense
from flexlink.models import fe
from flexlink.models.registry import load_model


def _random_nilpotent(rng, nv, wide_rows, wide_cols, density=0.02):
    """A strictly lower-triangular G in a random order (so nilpotent), with dense rows."""
    G = np.tril(rng.standard_normal((nv, nv)) * (rng.random((nv, nv)) < density), -1)
    for r, cols in zip(wide_rows, wide_cols, strict=True):
        G[r, cols] = rng.standard_normal(len(cols))
    G = np.tril(G, -1)
    perm = rng.permutation(nv)
    return G[np.ix_(perm, perm)]


@pytest.mark.parametrize("back_paths", [False, True])
def test_neumann_with_dense_rows_equals_dense_inverse(back_paths):
    rng = np.random.default_rng(7 + back_paths)
    nv, ncol, n_wide = 400, 30, 12
    rows = np.arange(nv - n_wide, nv)  # the wide rows, last in triangular order
    if back_paths:  # wide rows also read earlier wide rows: paths from E back to E
        cols = [np.arange(0, r) for r in rows]
    else:  # a dense field: wide rows read a block no wide row reaches
        cols = [np.arange(0, 2 * _WIDE_ROW) for _ in rows]
    G = _random_nilpotent(rng, nv, rows, cols)
    assert (np.count_nonzero(G, axis=1) > _WIDE_ROW).sum() == n_wide
    H = rng.standard_normal((nv, ncol)) * (rng.random((nv, ncol)) < 0.1)
    ref = np.linalg.solve(np.eye(nv) - G, H)
    Z = _neumann(sp.csr_matrix(G), sp.csr_matrix(H)).toarray()
    assert np.abs(Z - ref).max() <= 1e-12 * np.abs(ref).max()


def test_neumann_without_dense_rows_equals_dense_inverse():
    rng = np.random.default_rng(3)
    G = _random_nilpotent(rng, 300, [], [], density=0.03)
    H = rng.standard_normal((300, 20))
    ref = np.linalg.solve(np.eye(300) - G, H)
    Z = _neumann(sp.csr_matrix(G), sp.csr_matrix(H)).toarray()
    assert np.abs(Z - ref).max() <= 1e-12 * np.abs(ref).max()


def _reference_damping(st, zeta):
    """``D = M Phi diag(2 zeta omega) Phi^T M`` from scipy's generalised eigh(K, M)."""
    M, K = st.M.toarray(), st.K.toarray()
    lam, Phi = sla.eigh(K, M)
    omega = np.sqrt(np.clip(lam, 0.0, None))
    omega[: st.n_rigid] = 0.0
    MPhi = M @ Phi
    return (MPhi * (2.0 * zeta * omega)) @ MPhi.T


def _rigid_rotation(st, L):
    """The kept DOFs of a unit rigid rotation about the hub: theta = 1, w = x, psi = 1."""
    N = (len(st.dofs) - 1) // 2
    r = np.ones(len(st.dofs))
    for i, name in enumerate(st.dofs):
        if name.endswith(".w"):
            r[i] = int(name[4:-2]) * L / N
    return r


@pytest.mark.parametrize(
    "over",
    [
        {"N": 30},
        {"N": 25, "hub": "free", "theory": "rayleigh", "payload_mass": 0.05},
        {"N": 20, "hub": "clamped", "theory": "timoshenko", "payload_inertia": 1e-4},
    ],
)
def test_modal_damping_matrix_equals_scipy_generalised_eigh(over):
    st = fe.beam_structure(load_model("beam", {**over, "zeta": 0.02}).values)
    ref = _reference_damping(st, 0.02)
    scale = np.abs(ref).max()
    D = fe.modal_damping_matrix(st.M, st.K, 0.02, st.n_rigid)
    assert np.abs(D - ref).max() <= 1e-10 * scale
    assert np.array_equal(D, D.T)
    if st.n_rigid:  # a rigid rotation (hub angle 1, w = x, psi = 1 at each node) is free
        r = _rigid_rotation(st, load_model("beam", over).values["L"])
        assert np.linalg.norm(D @ r) <= 1e-8 * np.abs(D).max() * np.linalg.norm(r)
    # dense input (the arm's link matrices) and the direct path's M^-1 D agree too
    Dd = fe.modal_damping_matrix(st.M.toarray(), st.K.toarray(), 0.02, st.n_rigid)
    assert np.abs(Dd - ref).max() <= 1e-10 * scale
    solver = fe.MassSolver(st.M)
    MinvD = fe.modal_damping_term(solver, solver.solve_UT(st.K.toarray()), 0.02, st.n_rigid)
    assert np.abs(st.M @ MinvD - ref).max() <= 1e-10 * scale


@pytest.mark.parametrize("hub", ["clamped", "free"])
def test_bondgraph_beam_every_flexible_mode_has_the_modal_damping_ratio(hub):
    """N = 80 (161 damping ports: the engine's dense-field path): zeta = 0.02 per mode."""
    m = load_model("beam", {"N": 80, "zeta": 0.02, "hub": hub, "assembly": "bondgraph"})
    lin = m.linearize()
    ev = np.linalg.eigvals(as_dense(lin.A))
    big = np.abs(ev) > 1.0
    # the free hub's rigid mode: a double zero, a Jordan pair, so the eigensolver splits it
    # into +-sqrt(eps |A|) ~ 1e-3 (real or imaginary); their sum, minus the rigid mode's
    # damping rate, is well conditioned: undamped (zeta omega_1 would be ~0.6 1/s)
    assert np.sum(~big) == (0 if hub == "clamped" else 2)
    assert abs(ev[~big].sum()) < 1e-8
    ratio = -ev[big].real / np.abs(ev[big])
    assert np.allclose(ratio, 0.02, rtol=1e-6)
    if hub == "clamped":
        v = m.values
        s = fe.section_properties(v)
        L = v["L"]
        beta = fe.clamped_free_betas(3)
        omega = beta**2 * np.sqrt(s["EI"] / (s["rhoA"] * L**4))
        low = np.sort(np.abs(ev[ev.imag > 0]))[:3]
        assert np.allclose(low, omega, rtol=1e-6)
