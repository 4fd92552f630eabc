"""The bond-graph beam (element capsules through the engine) equals the direct assembly."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.core.linear import as_dense
from flexlink.models.registry import load_model

CASES = [
    {"N": 4},
    {"N": 4, "hub": "free"},
    {"N": 4, "hub": "clamped"},
    {"N": 6, "zeta": 0.03, "params": "consistent"},
    {"N": 5, "La": 1e-3, "payload_mass": 0.05, "payload_inertia": 1e-4, "theory": "timoshenko"},
    {"N": 8, "theory": "rayleigh", "hub": "free", "J_hub": 2e-3},
]


def _tf(lin, s):
    A = as_dense(lin.A)
    return as_dense(lin.C) @ np.linalg.solve(s * np.eye(A.shape[0]) - A, as_dense(lin.B))


@pytest.mark.parametrize("over", CASES)
def test_bondgraph_and_direct_assembly_agree(over):
    bg = load_model("beam", {**over, "assembly": "bondgraph"})
    direct = load_model("beam", {**over, "assembly": "direct"})
    lb, ld = bg.linearize(), direct.linearize()
    assert lb.meta["assembly"] == "bondgraph"
    assert lb.n_states == ld.n_states  # no redundant or constant states
    assert lb.outputs == ld.outputs and lb.inputs == ld.inputs
    for s in (0.5j, 7j, 40.0 + 90j, 900j):
        Hb, Hd = _tf(lb, s), _tf(ld, s)
        assert np.allclose(Hb, Hd, rtol=1e-6, atol=1e-12 * np.abs(Hd).max())
    eb = np.sort(np.abs(lb.eigenvalues()))
    ed = np.sort(np.abs(ld.eigenvalues()))
    assert np.allclose(eb, ed, rtol=1e-6, atol=1e-7 * ed.max())  # double rigid pole: noise


def test_bondgraph_beam_keeps_the_rigid_body_mode_and_flags_the_loss_field():
    m = load_model("beam", {"N": 3, "assembly": "bondgraph"})
    ev = m.linearize().eigenvalues()
    assert np.sum(np.abs(ev) < 1e-6) == 1
    codes = {(d.code, (d.data or {}).get("element")) for d in m.diagnostics()}
    assert ("non-symmetric-field", "motor.loss") in codes
    # inertias at shared nodes were eliminated into the independent ones
    assert "el.2.M.p[w1]" in m.linearize().meta["derivative_causality"]


def test_auto_assembly_uses_the_bond_graph_at_every_n():
    assert load_model("beam", {"N": 10}).assembly() == "bondgraph"
    assert load_model("beam", {"N": 5000}).assembly() == "bondgraph"
    assert load_model("beam", {"N": 500, "assembly": "direct"}).assembly() == "direct"


def test_bondgraph_beam_n50_equals_the_generalised_eigenproblem():
    """Clamped link, N = 50: the engine's eigenvalues are the FE frequencies of (K, M).

    The reference is scipy's symmetric generalised eigensolver on the banded M, K of
    :mod:`flexlink.models.fe` (no state space involved). Before the elimination of the
    merged inertias was made sparse and exact, this was off by 1e-3 at N = 50 and by
    orders of magnitude at N = 200 (a cascade through inverse element mass matrices).
    """
    import scipy.linalg as sl

    from flexlink.models import fe

    m = load_model("beam", {"N": 50, "hub": "clamped", "assembly": "bondgraph"})
    st = fe.beam_structure(m.values)
    omega = np.sqrt(sl.eigh(st.K.toarray(), st.M.toarray(), eigvals_only=True))
    ev = np.linalg.eigvals(as_dense(m.linearize().A))
    got = np.sort(ev.imag[ev.imag > 0])
    assert got.shape == omega.shape
    assert np.allclose(got, omega, rtol=1e-7)
    assert np.abs(ev.real).max() < 1e-6 * omega.max()  # no damping: on the imaginary axis


@pytest.mark.parametrize("zeta", [0.0, 0.02])
def test_bondgraph_beam_n50_equals_direct_assembly(zeta):
    over = {"N": 50, "zeta": zeta}
    lb = load_model("beam", {**over, "assembly": "bondgraph"}).linearize()
    ld = load_model("beam", {**over, "assembly": "direct"}).linearize()
    eb, ed = lb.eigenvalues(), ld.eigenvalues()
    assert eb.shape == ed.shape
    # every eigenvalue of one has a partner in the other within 1e-7 relative (the
    # rigid pole near 0 within the eigensolver's noise, eps |A| ~ 1e-6 here)
    dist = np.abs(eb[:, None] - ed[None, :]).min(axis=0)
    assert np.all(dist <= 1e-7 * np.abs(ed) + 1e-5)
    for s in (0.5j, 7j, 40.0 + 90j, 900j):
        Hb, Hd = _tf_refined(lb, s), _tf_refined(ld, s)
        assert np.abs(Hb - Hd).max() <= 1e-6 * np.abs(Hd).max()


def _tf_refined(lin, s):
    """``C (sI - A)^-1 B`` with iterative refinement (A spans ~1e12 at N = 50)."""
    A = as_dense(lin.A)
    M = s * np.eye(A.shape[0]) - A
    B = as_dense(lin.B)
    x = np.linalg.solve(M, B)
    for _ in range(3):
        x = x + np.linalg.solve(M, B - M @ x)
    return as_dense(lin.C) @ x
